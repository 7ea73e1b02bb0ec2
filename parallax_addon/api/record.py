"""The change record apply() stores on the material, so that remove() can undo exactly what it did:
the nodes it added, the links it replaced (as node name + socket identifier pairs) and its settings."""

import json

import bpy

from .errors import ParallaxError

STATE_PROP = "px_state"  # on the material: what apply() changed, as JSON
NODE_TAG = "px_node"  # on the group node apply() added: found by this, not by its name, which users rename
COPY_TAG = "eevee"  # NODE_TAG's value on the second group node of engine_layers="DYNAMIC" (its EEVEE output)


def has_record(material):
    return STATE_PROP in material


class ForeignRecord(ParallaxError):
    """A px_state this add-on did not write (or that was damaged): not JSON, not the shape apply() writes,
    or with keys it never writes. Nothing is changed; the message says how to start afresh."""


# The record's keys and the JSON type of each (None: any); "projection" is in records of older versions.
_KEYS = {"node": str, "nodes": list, "links": list}
_OPTIONAL = {
    "uv_map": str,
    "clip": list,
    "clip_link": list,
    "unrouted": list,
    "other_coordinates": list,
    "vector": list,
    "normal": list,
    "bumps": dict,
    "shadow": dict,
    "displacement": dict,
    "engine_layers": dict,
    "rays": dict,
    "projection": None,
}


def load(material):
    if STATE_PROP not in material:
        raise ParallaxError("material {!r} has no parallax to change; use api.apply() first".format(material.name))
    return parse(material.name, material[STATE_PROP])


def parse(name, raw):
    """The record of material `name` from its stored value; ForeignRecord when it is not one apply() wrote."""
    try:
        state = json.loads(raw) if isinstance(raw, (str, bytes)) else None
    except (ValueError, RecursionError):
        state = None
    problem = _shape_problem(state) if state is not None else "it is not JSON text"
    if problem:
        raise ForeignRecord(
            "material {!r} has a {} property this add-on did not write ({}): it was damaged or made by "
            "something else; delete the property (del material[{!r}]) and apply parallax afresh".format(
                name, STATE_PROP, problem, STATE_PROP
            )
        )
    return state


def _shape_problem(state):
    if not isinstance(state, dict):
        return "not a JSON object"
    missing = [k for k in _KEYS if k not in state]
    if missing:
        return "no {}".format(", ".join(missing))
    unknown = sorted(k for k in state if k not in _KEYS and k not in _OPTIONAL)
    if unknown:
        return "unknown key(s) {}".format(", ".join(repr(k)[:40] for k in unknown[:3]))
    for key, kind in {**_KEYS, **_OPTIONAL}.items():
        if key in state and kind is not None and not isinstance(state[key], kind):
            return "{!r} is a {}, not a {}".format(key, type(state[key]).__name__, kind.__name__)
    if not all(isinstance(n, str) for n in state["nodes"]):
        return "'nodes' holds something other than node names"
    if not all(_is_link(link) for link in state["links"]):
        return "'links' holds something other than links"
    return ""


def _is_link(link):
    return (
        isinstance(link, list)
        and len(link) == 4
        and isinstance(link[0], str)
        and isinstance(link[1], str)
        and all(v is None or isinstance(v, str) for v in link[2:])
    )


def foreign_problem(material):
    """Why the material's px_state is not a record this add-on wrote ("" when it is one, or has none)."""
    if STATE_PROP not in material:
        return ""
    try:
        parse(material.name, material[STATE_PROP])
    except ForeignRecord as err:
        return str(err)
    return ""


def save(material, state):
    material[STATE_PROP] = json.dumps(state)


def forget(material):
    del material[STATE_PROP]


def material_tree(material):
    """The material's node tree, or a ParallaxError saying why there is none to work on."""
    if not isinstance(material, bpy.types.Material):
        raise ParallaxError("expected a bpy.types.Material, got {}".format(type(material).__name__))
    # Blender 5.0 deprecates use_nodes (materials always have a tree); 4.x still has the switch.
    if material.node_tree is None or (bpy.app.version < (5, 0, 0) and not material.use_nodes):
        raise ParallaxError("material {!r} does not use nodes; enable Use Nodes first".format(material.name))
    return material.node_tree


def editable_tree(material):
    """material_tree() for a change: a linked (library) material or a library override is refused,
    since edits to its node tree are not saved (and orphan groups would be saved into the file)."""
    tree = material_tree(material)
    if material.library is not None:
        raise ParallaxError(
            "material {!r} is linked from {!r}, so changes to it are not saved; make it local first "
            "(Object > Relations > Make Local, or material.make_local()) or change it in that file".format(
                material.name, material.library.filepath
            )
        )
    if material.override_library is not None:
        raise ParallaxError(
            "material {!r} is a library override, whose node tree cannot be changed and saved; "
            "make it local first (Object > Relations > Make Local, or material.make_local())".format(material.name)
        )
    return tree


def link_record(to_socket, from_socket):
    """A link as [to node, to socket id, from node, from socket id] (from None: the input was free)."""
    return [
        to_socket.node.name,
        to_socket.identifier,
        from_socket.node.name if from_socket is not None else None,
        from_socket.identifier if from_socket is not None else None,
    ]


def restore_link(tree, record):
    """Make the recorded input read what it read before (or nothing)."""
    to_node, to_id, from_node, from_id = record
    target = _socket(tree, to_node, to_id, "inputs")
    if target is None and to_node not in tree.nodes and to_id in _OUTPUT_INPUTS:
        target = _renamed_output_input(tree, to_id)
    if target is None:
        return
    for link in list(target.links):
        tree.links.remove(link)
    if from_node is not None:
        source = _socket(tree, from_node, from_id, "outputs")
        if source is not None:
            tree.links.new(source, target)


# Only a Material Output has inputs with these identifiers: a recorded link into one of them whose node
# is gone by name went into the Material Output, renamed by hand since (a user's edit)
_OUTPUT_INPUTS = ("Surface", "Volume", "Displacement", "Thickness")


def _renamed_output_input(tree, identifier):
    from .reading import output_node

    outputs = [n for n in tree.nodes if n.bl_idname == "ShaderNodeOutputMaterial"]
    if not outputs:
        return None
    return next((s for s in output_node(tree).inputs if s.identifier == identifier), None)


def find_node(tree, state):
    """The group node apply() added: the recorded name if that node carries the tag, else the tagged
    node (renamed by hand), else the recorded name (records made before the tag existed)."""
    named = tree.nodes.get(state["node"])
    if named is not None and named.get(NODE_TAG) == "parallax":
        return named
    tagged = [n for n in tree.nodes if n.get(NODE_TAG) == "parallax"]
    if tagged:
        return tagged[0]
    return named


def copies(node):
    """The second group nodes that copy `node`'s input values (engine_layers="DYNAMIC"), in its tree."""
    return [n for n in node.id_data.nodes if n.get(NODE_TAG) == COPY_TAG]


def sync_node_name(state, node):
    """After a hand rename of the node, make the record use its new name (a write: before record.save)."""
    if node is not None and state["node"] != node.name:
        state["nodes"] = [node.name if n == state["node"] else n for n in state["nodes"]]
        state["node"] = node.name


def remove_nodes(tree, names):
    for name in names:
        node = tree.nodes.get(name)
        if node is not None:
            tree.nodes.remove(node)


def _socket(tree, node_name, identifier, side):
    node = tree.nodes.get(node_name)
    if node is None:
        return None
    return next((s for s in getattr(node, side) if s.identifier == identifier), None)
