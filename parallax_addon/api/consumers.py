"""Which parts of a material read its UV (and so must read the parallax UV instead), and whether the
meshes that use it have the UV map at all."""

import bpy

from .errors import ParallaxError


def uv_consumers(tree, uv_map):
    """(node, input socket) pairs that read the material's UV directly: Image Textures with no vector
    link, and every link from Texture Coordinate > UV or a UV Map node on the same map."""
    found = []
    for node in tree.nodes:
        if node.bl_idname == "ShaderNodeTexImage" and not node.inputs["Vector"].is_linked:
            found.append((node, node.inputs["Vector"]))
    for link in tree.links:
        src = link.from_node
        is_uv = (src.bl_idname == "ShaderNodeTexCoord" and link.from_socket.identifier == "UV") or (
            src.bl_idname == "ShaderNodeUVMap" and src.uv_map in (uv_map, "") and not src.from_instancer
        )
        if is_uv and not (uv_map and src.bl_idname == "ShaderNodeTexCoord"):
            found.append((link.to_node, link.to_socket))
    return found


def inside_groups(tree):
    """The UV readers uv_consumers cannot reroute because they sit inside the user's node groups:
    "Group/Node" names of Image Textures with no vector link and of nodes fed by a Texture Coordinate
    UV or a UV Map node there. A group may be shared by other materials (and by other places in this
    one), so apply() does not edit it; these textures keep the flat UV, and apply() reports them.
    The fix: give the group a Vector input, connect it to those textures, and feed it the UV."""
    from .._deps import node_groups

    found, seen = [], set()

    def walk(group, path):
        if group is None or group.name_full in seen or node_groups.is_generated(group):
            return
        seen.add(group.name_full)
        for node, _socket in uv_consumers(group, ""):
            found.append("{}/{}".format(path + group.name, node.name))
        for node in group.nodes:
            if node.bl_idname == "ShaderNodeGroup":
                walk(node.node_tree, path + group.name + "/")

    for node in tree.nodes:
        if node.bl_idname == "ShaderNodeGroup":
            walk(node.node_tree, "")
    return sorted(set(found))


def users(material):
    """The mesh objects that use `material` in any slot."""
    return [o for o in bpy.data.objects if o.type == "MESH" and any(s.material == material for s in o.material_slots)]


def check_uv_map(material, uv_map):
    """Every mesh that uses the material must have the UV map (or any UV map when none is named)."""
    for obj in users(material):
        layers = obj.data.uv_layers
        if uv_map and uv_map not in layers:
            names = ", ".join(repr(n.name) for n in layers) or "none"
            raise ParallaxError(
                "mesh {!r} (object {!r}) has no UV map {!r} (it has {}); "
                "pass one of those as uv_map or add the map".format(obj.data.name, obj.name, uv_map, names)
            )
        if not uv_map and len(layers) == 0:
            raise ParallaxError(
                "mesh {!r} (object {!r}) has no UV map; unwrap it (UV > Unwrap) first".format(obj.data.name, obj.name)
            )
