"""Small helpers for writing shader node trees from code: get-or-create, sockets, math, layout."""

import hashlib
import json

import bpy

from .spec import GROUP_VERSION

KIND_PROP = "px_kind"  # which builder made the group
KEY_PROP = "px_key"  # hash of the settings it was built from
SETTINGS_PROP = "px_settings"  # the settings themselves, as JSON
VERSION_PROP = "px_version"

COLUMN = 180  # x spacing of node columns
ROW = 160  # y spacing of node rows

_SOCKET_TYPES = {"VECTOR": "NodeSocketVector", "FLOAT": "NodeSocketFloat"}


def find_group(kind, key):
    for group in bpy.data.node_groups:
        if group.get(KIND_PROP) == kind and group.get(KEY_PROP) == key:
            return group
    return None


def intact(group, seen=None):
    """Whether every group node inside `group` (and inside those, recursively) still has its group:
    deleting an internal `.PX ...` group by hand leaves empty group nodes that render nothing."""
    seen = set() if seen is None else seen
    if group.name_full in seen:
        return True
    seen.add(group.name_full)
    for node in group.nodes:
        if node.bl_idname == "ShaderNodeGroup":
            if node.node_tree is None or not intact(node.node_tree, seen):
                return False
    return True


def settings_key(kind, settings):
    text = json.dumps({"kind": kind, **settings}, sort_keys=True)
    return hashlib.sha1(text.encode()).hexdigest()[:10]


def ensure_group(kind, settings, name, inputs, outputs, build, group=None):
    """Return the group of this kind built from `settings`, building it if missing or stale.

    `inputs`/`outputs` are (name, "VECTOR"|"FLOAT", default) lists. A stale group (older version) is
    rebuilt in place (nodes cleared, interface kept where it matches) so the nodes that use it keep
    their links. Passing `group` rebuilds that very group for new settings (a settings change).
    Internal groups (names starting with ".") carry their key in the name, so no two share a name.
    """
    key = settings_key(kind, settings)
    if name.startswith("."):
        name = f"{name} {key[:6]}"
    if group is None:
        group = find_group(kind, key)
        if group is not None and group.get(VERSION_PROP) == GROUP_VERSION and intact(group):
            return group
    taken = bpy.data.node_groups.get(name)
    if taken is not None and taken != group:
        name = f"{name} {key[:4]}"
    if group is None:
        group = bpy.data.node_groups.new(name, "ShaderNodeTree")
    elif group.name != name:
        group.name = name
    _ensure_interface(group, inputs, outputs)
    group.nodes.clear()
    group[KIND_PROP] = kind
    group[KEY_PROP] = key
    group[VERSION_PROP] = GROUP_VERSION
    group[SETTINGS_PROP] = json.dumps(settings, sort_keys=True)
    build(Tree(group))
    return group


def _ensure_interface(group, inputs, outputs):
    """Make the group's sockets exactly `outputs` then `inputs`, keeping every socket that already
    matches (name, side, type): group nodes keep their values and links on those."""
    wanted = [(n, "OUTPUT", t, d) for n, t, d in outputs] + [(n, "INPUT", t, d) for n, t, d in inputs]
    by_key = {(n, io): (_SOCKET_TYPES[t], d) for n, io, t, d in wanted}
    kept = {}
    for item in [i for i in group.interface.items_tree if i.item_type == "SOCKET"]:
        key = (item.name, item.in_out)
        if key in kept or by_key.get(key, (None,))[0] != item.socket_type:
            group.interface.remove(item)
        else:
            kept[key] = item
    for position, (name, in_out, stype, default) in enumerate(wanted):
        item = kept.get((name, in_out))
        if item is None:
            item = group.interface.new_socket(name, in_out=in_out, socket_type=_SOCKET_TYPES[stype])
            if default is not None and in_out == "INPUT":
                item.default_value = default
            if stype == "VECTOR" and in_out == "INPUT":
                item.hide_value = True
        group.interface.move(item, position)


class Tree:
    """A thin writer over one node tree: every call adds a node at the current column and row."""

    def __init__(self, tree, origin=(0.0, 0.0)):
        self.tree = tree
        self.origin = origin
        self.added = []  # every node this writer made, in order
        self.nodes = tree.nodes
        self.links = tree.links
        self.col = 0
        self.row = 0
        self.frame = None
        self._input = None
        self._output = None

    # -- placement ---------------------------------------------------------------------------------
    def at(self, col, row=0):
        self.col, self.row = col, row
        return self

    def begin_frame(self, label):
        self.frame = self.nodes.new("NodeFrame")
        self.frame.label = label
        self.frame.label_size = 16
        return self.frame

    def end_frame(self):
        self.frame = None

    def add(self, bl_idname, **props):
        node = self.nodes.new(bl_idname)
        for k, v in props.items():
            setattr(node, k, v)
        node.location = (self.origin[0] + self.col * COLUMN, self.origin[1] - self.row * ROW)
        if self.frame is not None:
            node.parent = self.frame
        self.row += 1
        self.added.append(node)
        return node

    # -- group sockets -----------------------------------------------------------------------------
    @property
    def input(self):
        if self._input is None:
            self._input = self.nodes.new("NodeGroupInput")
            self._input.location = (-2 * COLUMN, 0)
        return self._input

    def output(self, col, **sockets):
        node = self.nodes.new("NodeGroupOutput")
        node.location = (col * COLUMN, 0)
        for name, sock in sockets.items():
            self.set(node.inputs[name], sock)
        return node

    def i(self, name):
        return self.input.outputs[name]

    # -- wiring ------------------------------------------------------------------------------------
    def set(self, socket, value):
        if isinstance(value, bpy.types.NodeSocket):
            self.links.new(value, socket)
        elif value is not None:
            if isinstance(value, (int, float)) and socket.type == "VECTOR":
                value = (value, value, value)  # a scalar into a vector socket, as a link would convert it
            socket.default_value = value

    def math(self, op, a, b=None, c=None, clamp=False):
        node = self.add("ShaderNodeMath", operation=op, use_clamp=clamp)
        for sock, val in zip(node.inputs, (a, b, c)):
            self.set(sock, val)
        return node.outputs[0]

    def vmath(self, op, a, b=None, c=None, scale=None):
        node = self.add("ShaderNodeVectorMath", operation=op)
        for sock, val in zip(node.inputs, (a, b, c)):
            self.set(sock, val)
        if scale is not None:
            self.set(node.inputs["Scale"], scale)
        return node.outputs[1] if op in ("DOT_PRODUCT", "LENGTH", "DISTANCE") else node.outputs[0]

    def mix_float(self, factor, a, b):
        # ShaderNodeMix keeps hidden sockets per data type: pick them by identifier.
        node = self.add("ShaderNodeMix", data_type="FLOAT", clamp_factor=False)
        ins = {s.identifier: s for s in node.inputs}
        self.set(ins["Factor_Float"], factor)
        self.set(ins["A_Float"], a)
        self.set(ins["B_Float"], b)
        return next(s for s in node.outputs if s.identifier == "Result_Float")

    def group(self, tree, *args, **kwargs):
        """A group node; positional args feed its inputs in order, keywords by name."""
        node = self.add("ShaderNodeGroup")
        node.node_tree = tree
        for sock, val in zip(node.inputs, args):
            self.set(sock, val)
        for name, val in kwargs.items():
            self.set(node.inputs[name], val)
        return node

    def combine(self, x=0.0, y=0.0, z=0.0):
        node = self.add("ShaderNodeCombineXYZ")
        for sock, val in zip(node.inputs, (x, y, z)):
            self.set(sock, val)
        return node.outputs[0]

    def separate(self, vector):
        node = self.add("ShaderNodeSeparateXYZ")
        self.set(node.inputs[0], vector)
        return node.outputs


def node_counts(group):
    """(nodes in the distinct trees `group` uses, itself included; nodes after flattening every group
    node, without group inputs/outputs and frames): what the panel and bench-build report."""
    seen = {}

    def walk(tree):
        if tree.name_full not in seen:
            seen[tree.name_full] = len(tree.nodes)
            for node in tree.nodes:
                if node.bl_idname == "ShaderNodeGroup" and node.node_tree:
                    walk(node.node_tree)

    def flat(tree):
        total = 0
        repeats = _zone_repeats(tree)
        for node in tree.nodes:
            times = repeats.get(node.name, 1)
            if node.bl_idname == "ShaderNodeGroup" and node.node_tree:
                total += times * flat(node.node_tree)
            elif node.bl_idname not in _NOT_COUNTED:
                total += times
        return total

    walk(group)
    return sum(seen.values()), flat(group)


_NOT_COUNTED = ("NodeGroupInput", "NodeGroupOutput", "NodeFrame", "GeometryNodeRepeatInput", "GeometryNodeRepeatOutput")


def _zone_repeats(tree):
    """{node name: iterations} for the nodes inside the tree's repeat zones (Cycles unrolls each zone
    into that many copies of its body): the nodes both downstream of a zone's input and upstream of
    its output."""
    out = {}
    for zone_in in [n for n in tree.nodes if n.bl_idname == "GeometryNodeRepeatInput"]:
        zone_out = zone_in.paired_output
        if zone_out is None:
            continue
        after = _reach(zone_in, lambda n: [k.to_node for s in n.outputs for k in s.links])
        before = _reach(zone_out, lambda n: [k.from_node for s in n.inputs for k in s.links])
        count = zone_in.inputs["Iterations"].default_value
        for name in (after & before) - {zone_in.name, zone_out.name}:
            out[name] = out.get(name, 1) * count
    return out


def _reach(start, step):
    seen, todo = set(), [start]
    while todo:
        node = todo.pop()
        if node.name not in seen:
            seen.add(node.name)
            todo += step(node)
    return seen
