"""The generated height group of a height chain: the user's scalar and colour nodes between one Image
Texture and a Displacement node, rebuilt node for node from their description (api/height_chain.py)
with the image read at the group's UV input. UV in, Height out: a node-group height source."""

import json

import bpy

from . import trees
from .spec import GROUP_VERSION

KIND = "height_chain"
_FIRST = ("data_type", "mode", "operation")  # props that decide which sockets and options exist


def find(key):
    """The chain group built for description key `key`, or None."""
    return trees.find_group(KIND, key)


def key_of(description):
    return trees.settings_key(KIND, description)


def description_of(group):
    """The description a chain group was built from, or None for any other tree."""
    if group is None or group.get(trees.KIND_PROP) != KIND or trees.SETTINGS_PROP not in group:
        return None
    return json.loads(group[trees.SETTINGS_PROP])


def free_name(description, key):
    """The name a new chain group gets: readable, with the key so equal names mean equal chains, and
    a suffix only where a group of the user's holds it. Deterministic for a given file."""
    base = "Height Chain ({}) {}".format(description["image"], key[:6])
    name, n = base, 2
    while bpy.data.node_groups.get(name) is not None and bpy.data.node_groups[name].get(trees.KEY_PROP) != key:
        name, n = "{} {}".format(base, n), n + 1
    return name


def build(description, image):
    """Get or build the chain group for `description` reading `image` (the Image datablock)."""
    key = key_of(description)
    group = find(key)
    if group is not None and group.get(trees.VERSION_PROP) == GROUP_VERSION:
        return group
    if group is None:
        group = bpy.data.node_groups.new(free_name(description, key), "ShaderNodeTree")
        group.interface.new_socket("Height", in_out="OUTPUT", socket_type="NodeSocketFloat")
        uv = group.interface.new_socket("UV", in_out="INPUT", socket_type="NodeSocketVector")
        uv.hide_value = True
    group.nodes.clear()
    group[trees.KIND_PROP] = KIND
    group[trees.KEY_PROP] = key
    group[trees.VERSION_PROP] = GROUP_VERSION
    group[trees.SETTINGS_PROP] = json.dumps(description, sort_keys=True)
    _fill(trees.Tree(group), description, image)
    return group


def _fill(t, description, image):
    made = []
    for col, entry in enumerate(description["nodes"]):
        t.at(col, 0)
        node = t.add(entry["type"])
        props = entry.get("props", {})
        for name in sorted(props, key=lambda p: (p not in _FIRST, p)):
            value = props[name]
            setattr(node, name, set(value) if isinstance(value, list) and _is_flag(node, name) else value)
        if entry["type"] == "ShaderNodeTexImage":
            node.image = image
            t.set(node.inputs["Vector"], t.i("UV"))
        elif entry["type"] == "ShaderNodeValue":
            node.outputs[0].default_value = entry["value"]
        if "ramp" in entry:
            _set_ramp(node.color_ramp, entry["ramp"])
        if "curve" in entry:
            _set_curves(node.mapping, entry["curve"])
        sockets = {s.identifier: s for s in node.inputs}
        for ident, item in entry.get("inputs", {}).items():
            if "from" in item:
                index, out, _type = item["from"]
                t.links.new(_output(made[index], out), sockets[ident])
            elif ident in sockets and hasattr(sockets[ident], "default_value"):
                sockets[ident].default_value = item["value"]
        made.append(node)
    index, out, _type = description["output"]
    t.output(len(made), Height=_output(made[index], out))


def _output(node, identifier):
    return next(s for s in node.outputs if s.identifier == identifier)


def _is_flag(node, name):
    prop = node.bl_rna.properties[name]
    return prop.type == "ENUM" and prop.is_enum_flag


def _set_ramp(ramp, data):
    ramp.color_mode = data["color_mode"]
    ramp.hue_interpolation = data["hue_interpolation"]
    ramp.interpolation = data["interpolation"]
    elements = ramp.elements
    while len(elements) > 1:
        elements.remove(elements[-1])
    (first, colour), rest = data["elements"][0], data["elements"][1:]
    elements[0].position, elements[0].color = first, colour
    for position, colour in rest:
        elements.new(position).color = colour


def _set_curves(mapping, data):
    for name in ("extend", "use_clip", "clip_min_x", "clip_min_y", "clip_max_x", "clip_max_y"):
        setattr(mapping, name, data[name])
    for curve, points in zip(mapping.curves, data["curves"]):
        while len(curve.points) > 2:
            curve.points.remove(curve.points[-1])
        for point, (x, y, handle) in zip(curve.points, points[:2]):
            point.location, point.handle_type = (x, y), handle
        for x, y, handle in points[2:]:
            curve.points.new(x, y).handle_type = handle
    mapping.update()
