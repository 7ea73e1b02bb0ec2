"""Bump triplication: Cycles evaluates a Bump node's Height input three times (at the point and at its
two ray-differential offsets), and with it everything that feeds it. A Bump whose Height depends on the
traced UV therefore runs the whole trace three times. apply() records such Bumps (settings() reports
them as `traced_bumps`); fix_bumps() replaces them by the group's Normal output (shading_normal: the
relief's normal at the traced UV from 4 more height reads), when the Bump reads the parallax's own
height map."""

from .._deps import node_groups
from . import record
from .errors import ParallaxError


def _upstream(node):
    seen, todo = set(), [node]
    while todo:
        n = todo.pop()
        for sock in n.inputs:
            for link in sock.links:
                if link.from_node.name not in seen:
                    seen.add(link.from_node.name)
                    todo.append(link.from_node)
    return seen


def traced(tree, node):
    """Names of the Bump nodes whose Height input depends on the parallax node `node` and whose output is
    used (an unlinked one is dropped by Cycles, and its trace with it)."""
    found = []
    for bump in tree.nodes:
        if bump.bl_idname != "ShaderNodeBump" or not bump.inputs["Height"].is_linked:
            continue
        if not bump.outputs["Normal"].is_linked:
            continue
        source = bump.inputs["Height"].links[0].from_node
        if source == node or node.name in _upstream(source):
            found.append(bump.name)
    return found


def _reads_the_height(bump, image_name):
    """Whether the Bump's Height comes from an Image Texture of `image_name` (directly, or through a
    Separate Color / Separate RGB node)."""
    src = bump.inputs["Height"].links[0].from_node
    if src.bl_idname in ("ShaderNodeSeparateColor", "ShaderNodeSeparateRGB", "ShaderNodeSeparateXYZ"):
        if not src.inputs[0].is_linked:
            return False
        src = src.inputs[0].links[0].from_node
    return src.bl_idname == "ShaderNodeTexImage" and src.image is not None and src.image.name == image_name


def check_fixable(material, tree, node):
    """The traced Bumps, each reading the parallax height map (else a ParallaxError naming it)."""
    names = traced(tree, node)
    if not names:
        raise ParallaxError(
            "material {!r} has no Bump node whose Height depends on the traced UV".format(material.name)
        )
    image = node_groups.spec_of(node.node_tree).height.image
    other = [n for n in names if not image or not _reads_the_height(tree.nodes[n], image)]
    if other:
        raise ParallaxError(
            "Bump {} of {!r} reads another height than the parallax map, so the relief's normal would change "
            "the look; bake it into a normal map or feed it the untraced UV".format(
                ", ".join(map(repr, other)), material.name
            )
        )
    return names


def unlink(tree, names, links):
    """Unlink the Bumps' Normal outputs; the replaced links are appended to `links` (remove() relinks
    them). Returns the inputs that are now free."""
    freed = []
    for name in names:
        for link in list(tree.nodes[name].outputs["Normal"].links):
            links.append(record.link_record(link.to_socket, link.from_socket))
            freed.append(link.to_socket)
            tree.links.remove(link)
    return freed


# --------------------------------------------------------------------------------------------------
# Bumps fed by the height: at apply they would hide the relief (a Bump of the untraced height shades
# the flat surface) or run the trace three times (a Bump of the traced one). apply(bumps="REPLACE")
# takes them out of the shading: what read a Bump reads the normal it was layered on (a normal map,
# itself traced) or, when it had none, the group's Normal output (the relief's normal at the traced UV).

BUMP_MODES = ("REPLACE", "KEEP")
_SEARCH = 64  # nodes upstream of a Bump's Height; a longer chain is not a height map's


def check_mode(value):
    if value not in BUMP_MODES:
        raise ParallaxError(
            "bumps={!r} is not supported; use 'REPLACE' (the Bumps fed by the height give way to the "
            "relief's normal) or 'KEEP'".format(value)
        )
    return value


def giving_way(tree, image, mode, shading_normal):
    """(the Bumps of `image` that give way under bumps=`mode`, the shading_normal that leaves): True when
    one has no normal below it (refused where shading_normal=False was asked), else as given."""
    replaced = height_bumps(tree, image) if check_mode(mode) == "REPLACE" else []
    if any(not has_base for _name, has_base in replaced):
        if shading_normal is False:
            raise ParallaxError(
                "Bump {} read the height and give way to the relief's normal, which needs shading_normal; "
                "drop shading_normal=False or pass bumps='KEEP'".format(", ".join(repr(n) for n, _ in replaced))
            )
        shading_normal = True
    return replaced, shading_normal


def height_bumps(tree, image):
    """Names of the Bump nodes whose Height depends on an Image Texture of `image` (a bpy Image) and whose
    output is used, each with whether it was layered on another normal: [(name, has_base), ...]."""
    found = []
    for bump in tree.nodes:
        if bump.bl_idname != "ShaderNodeBump" or bump.mute or not bump.outputs["Normal"].is_linked:
            continue
        if image is not None and _depends_on(bump.inputs["Height"], image):
            found.append((bump.name, bump.inputs["Normal"].is_linked))
    return found


def _depends_on(socket, image):
    seen, todo = set(), [socket]
    while todo and len(seen) < _SEARCH:
        for link in todo.pop().links:
            n = link.from_node
            if n.name in seen:
                continue
            seen.add(n.name)
            if n.bl_idname == "ShaderNodeTexImage" and n.image == image:
                return True
            todo += [s for s in n.inputs if s.is_linked]
    return False


def replace(tree, node, found, links, normal=None):
    """Relink what read each Bump of `found` (height_bumps) to its base normal or to `node`'s Normal
    output (or the socket `normal`: a Box projection's blended relief normal); the replaced links are
    appended to `links` (remove() relinks the Bumps). Returns the records."""
    from .layout import upstream

    records = []
    for name, _has_base in found:
        bump = tree.nodes[name]
        base = upstream(bump.inputs["Normal"])
        source = base if base is not None else (normal if normal is not None else node.outputs["Normal"])
        for link in list(bump.outputs["Normal"].links):
            records.append(record.link_record(link.to_socket, link.from_socket))
            tree.links.new(source, link.to_socket)
    links += records
    return records


def restore(tree, state):
    """Relink the Bumps replace() took out (update() turning the Normal output off)."""
    for link in state.pop("bumps", {}).get("links", []):
        record.restore_link(tree, link)
        if link in state["links"]:
            state["links"].remove(link)
