"""Parallax on textures that project a 3D vector: Flat on Texture Coordinate > Object or Generated
(through Mapping nodes or not), and Box projection (three planar traces blended as the Box blends).

The physical-units trace takes its frame per shading point from the gradients of whatever vector
feeds its UV input (node_groups/parts.py, surface view), so a Flat projection of an object-space
vector is traced by feeding that vector in: its xy is a planar projection whose density and axes the
Bumps measure. Where a face is edge-on to the projection axis the gradients vanish and so does the
shift: the trace degrades to flat, finitely.

Object coordinates follow the displaced point in true displacement (Cycles reads sd->P), Generated
ones stay on the undisplaced surface. So for Object coordinates the traced coordinate gets the
coordinate's own change along the relief's offset: (Map(W) - Map(0)) * Scale * (Reference - Depth),
with Map the Mapping chain copied (exact for its affine types) and W the displacement direction in
object space. Zero where the projection axis is the normal.

Box: per axis a normal parallax group traces that axis's 2D coordinates (node_groups/projection.py),
and every Box texture on the vector becomes three Flat copies reading the three traced coordinates,
blended by the Box weights of its Blend value. Where Blend mixes axes, each axis traces its own
projection's relief (what Cycles displaces is the blend of the three heights): exact on faces that
pick one axis.

Everything added is recorded (api/record.py) so api.remove() restores the material exactly.
"""

from dataclasses import dataclass, field

from .._deps import (
    node_groups,
    projection_groups,  # node_groups.projection
)
from . import groups, record
from .errors import ParallaxError, depth_scale, reference_plane
from .reading import output_node

KINDS = ("FLAT", "BOX")
# Texture Coordinate outputs a planar trace follows, and why the others cannot be traced
TRACEABLE = ("Object", "Generated")
UNTRACEABLE = {
    "Window": "screen coordinates move with the camera, not with the surface",
    "Reflection": "a reflection direction changes with the view, so it has no fixed frame on the surface",
    "Camera": "camera coordinates move with the camera, not with the surface",
    "Normal": "a normal is not a position on the surface",
    "From Instancer": "an instancer's coordinate is constant over the surface",
}
# Options a projection cannot take (three traces, or a vector the option's machinery cannot copy)
_REFUSED = {
    "rays": ("ALL", "one flat twin per trace is not built; keep rays='ALL'"),
    "engine_layers": ("SAME", "EEVEE's per-pixel copy is not built for projections; keep engine_layers='SAME'"),
    "lod_distance": (None, "the distance switch is not built for projections; leave lod_distance out"),
    "clip_edges": (False, "a projection has no [0, 1] UV square to clip to; leave clip_edges off"),
    "shadow": (None, "the shadow is not traced for projections; leave shadow off"),
    "curvature": (False, "the curved trace is not built for projections; leave curvature off"),
    "uv_map": (None, "the vector is the texture's own coordinate, not a UV map; leave uv_map out"),
    "band": (None, "bands are not built for projections; leave band out"),
    "shadow_softness": (None, "the shadow is not traced for projections; leave shadow_softness out"),
    "light": (None, "the shadow is not traced for projections; leave light out"),
}
_BOX_REFUSED = {"shading_normal": (False, "three traces give three normals, not blended yet; leave shading_normal off")}


@dataclass
class Layout:
    """Where a material's height texture takes its vector: `kind` FLAT or BOX, the Texture Coordinate
    `origin` output (Object / Generated), the Mapping nodes between (`chain`, nearest the texture
    first), `vector` the output socket the textures read (through Reroutes), `textures` every Image
    Texture that reads it, `height` the Displacement node's texture and the node's own settings."""

    kind: str
    origin: str
    vector: object
    height: object
    displacement: object
    chain: list = field(default_factory=list)
    textures: list = field(default_factory=list)
    channel: str = "L"


def through_reroutes(socket):
    """The output socket an input reads, past Reroute nodes (None if unlinked)."""
    while socket.is_linked:
        src = socket.links[0].from_socket
        if src.node.bl_idname != "NodeReroute":
            return src
        socket = src.node.inputs[0]
    return None


def vector_origin(texture):
    """(origin, chain, vector) for an Image Texture: origin is the Texture Coordinate output name
    (or 'UV' when unlinked); chain the Mapping nodes after it; vector the socket the texture reads.
    ParallaxError naming the node when the vector is built by something a trace cannot follow."""
    vector = through_reroutes(texture.inputs["Vector"])
    if vector is None:
        return "UV", [], None
    chain, sock = [], vector
    while True:
        node = sock.node
        if node.bl_idname == "ShaderNodeTexCoord":
            return sock.name, chain, vector
        if node.bl_idname == "ShaderNodeUVMap":
            return "UV", chain, vector
        if node.bl_idname == "ShaderNodeMapping":
            if node.vector_type == "NORMAL":
                raise ParallaxError(
                    "texture {!r} reads Mapping {!r} of type Normal, which normalises the vector (not a "
                    "position on the surface); use Point, Texture or Vector".format(texture.name, node.name)
                )
            linked = [s.name for s in node.inputs[1:] if s.enabled and s.is_linked]
            if linked:
                raise ParallaxError(
                    "texture {!r} reads Mapping {!r} whose {} is linked: the trace copies the mapping's "
                    "values; set them as values".format(texture.name, node.name, ", ".join(linked))
                )
            chain.append(node)
            sock = through_reroutes(node.inputs["Vector"])
            if sock is None:
                raise ParallaxError(
                    "Mapping {!r} has no vector in: the texture reads a constant; link a Texture Coordinate".format(
                        node.name
                    )
                )
            continue
        what = "an Attribute node" if node.bl_idname == "ShaderNodeAttribute" else "node {!r}".format(node.name)
        raise ParallaxError(
            "texture {!r} reads its vector from {} ({}), which parallax cannot follow: it traces UVs, and "
            "Object or Generated coordinates through Mapping nodes; rebuild the vector from those".format(
                texture.name, what, node.bl_idname
            )
        )


def _height_texture(tree):
    """(Displacement node, its height Image Texture, channel) on the active output, or None."""
    try:
        sock = output_node(tree).inputs["Displacement"]
    except ParallaxError:
        return None
    if not sock.is_linked or sock.links[0].from_node.bl_idname != "ShaderNodeDisplacement":
        return None
    disp = sock.links[0].from_node
    link = disp.inputs["Height"].links[0] if disp.inputs["Height"].is_linked else None
    if link is None:
        return None
    src, channel = link.from_node, "A" if link.from_socket.identifier == "Alpha" else "L"
    if src.bl_idname in ("ShaderNodeSeparateColor", "ShaderNodeSeparateRGB") and src.inputs[0].is_linked:
        channel = {"Red": "R", "Green": "G", "Blue": "B", "R": "R", "G": "G", "B": "B"}.get(link.from_socket.name)
        src = src.inputs[0].links[0].from_node
    if src.bl_idname != "ShaderNodeTexImage" or src.image is None or channel is None:
        return None
    return disp, src, channel


def detect(tree):
    """The projection Layout of the material's Displacement height, or None when there is nothing for
    this module (no image-fed Displacement, or a Flat texture on a UV: the UV path traces it).
    ParallaxError naming the node and the reason when the height's vector cannot be traced."""
    found = _height_texture(tree)
    if found is None:
        return None
    disp, tex, channel = found
    if tex.projection in ("TUBE", "SPHERE"):
        raise ParallaxError(
            "height texture {!r} uses {} projection, which wraps the image around an axis with no fixed "
            "frame on the surface; parallax traces Flat and Box projections".format(tex.name, tex.projection.title())
        )
    origin, chain, vector = vector_origin(tex)
    if origin == "UV" and tex.projection == "FLAT":
        return None
    if origin in UNTRACEABLE:
        raise ParallaxError(
            "height texture {!r} reads Texture Coordinate > {} ({!r}): {}; parallax traces UV, Object and "
            "Generated coordinates".format(tex.name, origin, vector.node.name, UNTRACEABLE[origin])
        )
    if origin not in TRACEABLE:
        raise ParallaxError(
            "height texture {!r} uses Box projection on UV coordinates; use Object or Generated "
            "coordinates, or Flat projection".format(tex.name)
        )
    textures = [n for n in tree.nodes if n.bl_idname == "ShaderNodeTexImage" and _reads(n, vector)]
    return Layout(tex.projection, origin, vector, tex, disp, chain, textures, channel)


def _reads(texture, vector):
    sock = through_reroutes(texture.inputs["Vector"])
    return sock is not None and sock == vector


def check_options(kind, options):
    """ParallaxError for an option this projection cannot take (before anything changes)."""
    refused = dict(_REFUSED, **(_BOX_REFUSED if kind == "BOX" else {}))
    for name, (ok, why) in refused.items():
        value = options.get(name, ok)
        if value is not None and value != ok and not (ok is False and not value):
            raise ParallaxError("{} projection: {}={!r} is not supported: {}".format(kind.title(), name, value, why))


def _new(tree, bl_idname, location, name=None, added=None):
    node = tree.nodes.new(bl_idname)
    node.location = location
    if name:
        node.name = node.label = name
    added.append(node.name)
    return node


def apply(
    material, layout, method="pom", layers=32, *, scale=None, midlevel=None, units=None, reference=None, **options
):
    """Parallax for a detected Layout; the Displacement node's scale, midlevel and space unless given.
    Returns the (first) trace group node. The Displacement is unlinked from the output (recorded)."""
    tree = material.node_tree
    check_options(layout.kind, options)
    for name in _REFUSED:
        options.pop(name, None)
    disp = layout.displacement
    for name in ("Midlevel", "Scale"):
        if disp.inputs[name].is_linked:
            raise ParallaxError("the Displacement node's {} is linked, not a value; set it as a value".format(name))
    units = units or disp.space
    if units not in ("OBJECT", "WORLD"):
        raise ParallaxError(
            "Displacement space {!r}: a projection traces in Object or World units; set the node's space".format(units)
        )
    scale = depth_scale(disp.inputs["Scale"].default_value if scale is None else scale)
    if midlevel is None and reference is None:
        midlevel = disp.inputs["Midlevel"].default_value
    reference = reference_plane(reference, midlevel, 0.0)
    options.setdefault("channel", layout.channel)
    spec = groups.make_spec(method, layers, layout.height, units=units, **options)
    groups.upgrade_groups()
    group = groups.build(groups.tagged(spec, layout.height))

    # From here on nothing fails on bad input: record every change for remove().
    added, rewired = [], []
    x = min(n.location.x for n in layout.textures) - 500
    y = max(n.location.y for n in layout.textures)
    if layout.kind == "FLAT":
        node = _trace(tree, group, layout.vector, (x, y), "Parallax", scale, reference, added)
        node[record.NODE_TAG] = "parallax"
        traced = node.outputs["UV"]
        if layout.origin == "Object":
            traced = _follow_offset(tree, layout, node, units, (x, y - 300), added)
        for tex in layout.textures:
            _rewire(tree, tex.inputs["Vector"], traced, rewired)
        traces = [node.name]
    else:
        node, traces = _box(tree, layout, group, (x, y), scale, reference, added, rewired)
    dl = output_node(tree).inputs["Displacement"].links[0]
    rewired.append(record.link_record(dl.to_socket, dl.from_socket))
    tree.links.remove(dl)
    state = {
        "nodes": added,
        "links": rewired,
        "node": node.name,
        "uv_map": "",
        "clip": [],
        "unrouted": [],
        "projection": {"kind": layout.kind, "origin": layout.origin, "traces": traces},
    }
    record.save(material, state)
    return node


def _trace(tree, group, vector, location, name, scale, reference, added):
    node = _new(tree, "ShaderNodeGroup", location, name, added)
    node.node_tree = group
    node.width = 200
    tree.links.new(vector, node.inputs["UV"])
    node.inputs["Scale"].default_value = scale
    node.inputs["Reference"].default_value = reference
    return node


def _rewire(tree, socket, source, rewired):
    old = socket.links[0].from_socket if socket.is_linked else None
    rewired.append(record.link_record(socket, old))
    tree.links.new(source, socket)


def _follow_offset(tree, layout, node, units, location, added):
    """Traced + (Map(W) - Map(0)) * Scale * (Reference - Depth): the Object coordinate of the point on
    the relief, which true displacement shows (Map: copies of the Mapping chain; W: the displacement
    direction per unit Scale in object space)."""
    x, y = location
    if units == "OBJECT":  # Cycles displaces along normalize(M^T N) in object space: that normal
        w = _new(tree, "ShaderNodeTexCoord", (x, y), None, added).outputs["Normal"]
    else:
        geo = _new(tree, "ShaderNodeNewGeometry", (x, y), None, added)
        to_obj = _new(tree, "ShaderNodeVectorTransform", (x + 160, y), None, added)
        to_obj.vector_type, to_obj.convert_from, to_obj.convert_to = "VECTOR", "WORLD", "OBJECT"
        tree.links.new(geo.outputs["Normal"], to_obj.inputs[0])
        w = to_obj.outputs[0]
    mapped = []
    for k, start in enumerate((w, None)):
        sock = start
        for j, mapping in enumerate(reversed(layout.chain)):
            copy = _new(tree, "ShaderNodeMapping", (x + 320 + 180 * j, y - 200 * k), None, added)
            copy.vector_type = mapping.vector_type
            for a, b in zip(mapping.inputs[1:], copy.inputs[1:]):
                b.default_value = a.default_value
            if sock is not None:
                tree.links.new(sock, copy.inputs["Vector"])
            else:
                copy.inputs["Vector"].default_value = (0.0, 0.0, 0.0)
            sock = copy.outputs[0]
        mapped.append(sock)
    x += 320 + 180 * len(layout.chain)
    rise = _new(tree, "ShaderNodeMath", (x, y - 400), None, added)  # Scale * (Reference - Depth)
    rise.operation = "SUBTRACT"
    tree.links.new(node.outputs["Depth"], rise.inputs[1])
    rise.inputs[0].default_value = node.inputs["Reference"].default_value
    amount = _new(tree, "ShaderNodeMath", (x + 160, y - 400), None, added)
    amount.operation = "MULTIPLY"
    tree.links.new(rise.outputs[0], amount.inputs[0])
    amount.inputs[1].default_value = node.inputs["Scale"].default_value
    if mapped[0] is None or mapped[1] is None:  # no Mapping: the coordinate is the object position itself
        along = w
    else:
        sub = _new(tree, "ShaderNodeVectorMath", (x, y), None, added)
        sub.operation = "SUBTRACT"
        tree.links.new(mapped[0], sub.inputs[0])
        tree.links.new(mapped[1], sub.inputs[1])
        along = sub.outputs[0]
    out = _new(tree, "ShaderNodeVectorMath", (x + 320, y), "Parallax Object Offset", added)
    out.operation = "MULTIPLY_ADD"
    tree.links.new(along, out.inputs[0])
    tree.links.new(amount.outputs[0], out.inputs[1])
    tree.links.new(node.outputs["UV"], out.inputs[2])
    # Scale and Reference live on the group node too: update() keeps these two in step (sync_offset)
    return out.outputs[0]


def _box(tree, layout, group, location, scale, reference, added, rewired):
    ng = projection_groups
    x, y = location
    traced = {}
    first = None
    names = []
    for k, axis in enumerate(ng.AXES):
        ax = _new(tree, "ShaderNodeGroup", (x - 220, y - 260 * k), "Parallax Box {}".format(axis), added)
        ax.node_tree = ng.box_axis(axis)
        tree.links.new(layout.vector, ax.inputs["Vector"])
        name = "Parallax" if k == 0 else "Parallax {}".format(axis)
        node = _trace(tree, group, ax.outputs["UV"], (x, y - 260 * k), name, scale, reference, added)
        node[record.NODE_TAG] = "parallax" if k == 0 else "box"
        traced[axis] = node.outputs["UV"]
        names.append(node.name)
        first = first or node
    weights = {}
    for tex in layout.textures:
        if tex.projection != "BOX":
            continue  # a Flat texture on the box vector keeps reading it
        blend = round(float(tex.projection_blend), 6)
        if blend not in weights:
            wn = _new(tree, "ShaderNodeGroup", (x + 240, y + 200 + 160 * len(weights)), None, added)
            wn.node_tree = ng.box_weights(blend)
            wn.label = "Box Weights {:g}".format(blend)
            weights[blend] = wn
        mix = _new(tree, "ShaderNodeGroup", (tex.location.x + 300, tex.location.y), None, added)
        mix.node_tree = ng.box_blend()
        mix.label = "{} (Box)".format(tex.label or tex.name)
        for axis in ng.AXES:
            tree.links.new(weights[blend].outputs[axis], mix.inputs[axis])
        for k, axis in enumerate(ng.AXES):
            copy = _new(tree, "ShaderNodeTexImage", (tex.location.x, tex.location.y - 60 * (k + 1)), None, added)
            copy.label = "{} {}".format(tex.label or tex.name, axis)
            copy.hide = True
            for prop in ("image", "interpolation", "extension"):
                setattr(copy, prop, getattr(tex, prop))
            copy.projection = "FLAT"
            tree.links.new(traced[axis], copy.inputs["Vector"])
            tree.links.new(copy.outputs["Color"], mix.inputs["Color {}".format(axis)])
            tree.links.new(copy.outputs["Alpha"], mix.inputs["Alpha {}".format(axis)])
        for out_name in ("Color", "Alpha"):
            for link in list(tex.outputs[out_name].links):
                _rewire(tree, link.to_socket, mix.outputs[out_name], rewired)
    return first, names


def traces(material, tree, state):
    """The trace group nodes of a projection record (the first is the one record.find_node finds)."""
    return [tree.nodes[n] for n in (state.get("projection") or {}).get("traces", []) if n in tree.nodes]


def sync(material, state, scale=None, reference=None, group=None):
    """update() on a projection: the same Scale, Reference and group on every trace, and the Object
    offset's copies of Scale and Reference."""
    tree = material.node_tree
    for node in traces(material, tree, state):
        if scale is not None:
            node.inputs["Scale"].default_value = scale
        if reference is not None:
            node.inputs["Reference"].default_value = reference
        if group is not None and node.node_tree != group:
            node.node_tree = group
    first = traces(material, tree, state)[0]
    off = tree.nodes.get("Parallax Object Offset")
    if off is not None and off.name in state["nodes"]:
        amount = off.inputs[1].links[0].from_node  # with true displacement on (Parallax 0) no offset
        amount.inputs[1].default_value = first.inputs["Scale"].default_value * first.inputs["Parallax"].default_value
        rise = amount.inputs[0].links[0].from_node
        rise.inputs[0].default_value = first.inputs["Reference"].default_value


def check_update(state, changes):
    """ParallaxError for an update() a projection cannot take."""
    kind = state["projection"]["kind"]
    check_options(kind, changes)
    if changes.get("units") is not None and changes["units"] not in ("OBJECT", "WORLD"):
        raise ParallaxError("{} projection: units must stay OBJECT or WORLD".format(kind.title()))


def spec_of_first(material):
    state = record.load(material)
    node = traces(material, material.node_tree, state)[0]
    return node_groups.spec_of(node.node_tree)


def recorded_groups(tree, state):
    """The node groups of the group nodes a projection record added (for remove() to purge)."""
    nodes = [tree.nodes.get(n) for n in state["nodes"]]
    return [n.node_tree for n in nodes if n is not None and n.bl_idname == "ShaderNodeGroup" and n.node_tree]


def check_true_displacement(state):
    """use_true_displacement on a Box projection is refused: its Displacement node reads the Box blend of
    three heights, which api.remove() gives back (Flat projections switch as UVs do)."""
    if (state.get("projection") or {}).get("kind") == "BOX":
        raise ParallaxError(
            "Box projection: use_true_displacement is not built for three traces; api.remove() links the "
            "material's own Displacement node back"
        )
