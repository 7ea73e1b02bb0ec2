"""A serialisable picture of a node tree (nodes, their settings and socket values, links), used to
prove that remove() restores a material exactly."""

import bpy

_SKIP = {"rna_type", "inputs", "outputs", "internal_links", "dimensions", "type", "select", "is_active_output"}


def _value(v):
    if isinstance(v, (bool, int, float, str)) or v is None:
        return v
    if isinstance(v, bpy.types.ID):
        return f"ID:{v.name}"
    if isinstance(v, bpy.types.bpy_struct):
        return getattr(v, "name", None) or type(v).__name__
    try:
        return [_value(x) for x in v]
    except TypeError:
        return repr(v)


def _props(struct):
    out = {}
    for prop in struct.bl_rna.properties:
        if prop.identifier in _SKIP or prop.type == "COLLECTION":
            continue
        out[prop.identifier] = _value(getattr(struct, prop.identifier))
    return out


def snapshot(material_or_tree):
    tree = getattr(material_or_tree, "node_tree", material_or_tree)
    nodes = {}
    for node in tree.nodes:
        entry = _props(node)
        entry["inputs"] = [(s.identifier, _value(getattr(s, "default_value", None)), s.is_linked) for s in node.inputs]
        nodes[node.name] = entry
    links = sorted(
        (link.from_node.name, link.from_socket.identifier, link.to_node.name, link.to_socket.identifier)
        for link in tree.links
    )
    return {"nodes": nodes, "links": links}
