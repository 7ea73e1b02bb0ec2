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

Box (api/projection_box.py): per axis a normal parallax group traces that axis's 2D coordinates,
and every Box texture on the vector becomes three Flat copies reading the three traced coordinates,
blended by the Box weights of its Blend value. Where Blend mixes axes, each axis traces its own
projection's relief (what Cycles displaces is the blend of the three heights): exact on faces that
pick one axis.

use_true_displacement: Flat projections switch as UVs do; Box turns its three traces off and gives the
height texture's consumers back their Box texture (api/projection_box.py).

Everything added is recorded (api/record.py) so api.remove() restores the material exactly.
"""

from dataclasses import dataclass, field

from .._deps import node_groups
from . import bumps as bump_nodes  # the parameter is called bumps
from . import groups, height_chain, layout, normals, projection_box, record
from .errors import ParallaxError, depth_scale, reference_plane
from .reading import output_node

KINDS = ("FLAT", "BOX")
TRACEABLE = ("OBJECT", "GENERATED")  # layout.Coordinates bases this module traces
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


@dataclass
class Layout:
    """Where a material's height texture takes its vector: `kind` FLAT or BOX, the Texture Coordinate
    `origin` output (Object / Generated), the affine nodes between (`chain`, layout.Coordinates'
    transforms, nearest the Texture Coordinate first), `vector` the output socket the textures read
    (through Reroutes), `textures` every Image Texture that reads it, `height` the Displacement node's
    texture and the node's own settings."""

    kind: str
    origin: str
    vector: object
    height: object
    displacement: object
    chain: list = field(default_factory=list)
    textures: list = field(default_factory=list)
    channel: str = "L"
    source: object = None  # a height_chain.Chain when the height reaches the Displacement through nodes

    @property
    def height_source(self):
        """What the trace samples: the chain (a generated height group) or the texture itself."""
        return self.source if self.source is not None else self.height


def _height_texture(tree):
    """(Displacement node, its height Image Texture, channel, height chain or None) on the active
    output, read as api/reading.py reads it (api/height_chain.py: directly, through an RGB Separate
    Color, or through scalar nodes), or None (reading then refuses it with the reason)."""
    try:
        sock = output_node(tree).inputs["Displacement"]
    except ParallaxError:
        return None
    if not sock.is_linked or sock.links[0].from_node.bl_idname != "ShaderNodeDisplacement":
        return None
    disp = sock.links[0].from_node
    try:
        tex, channel, chain = height_chain.read_height(disp, "")
    except ParallaxError:
        return None
    return (disp, tex, channel, chain) if tex is not None and tex.image is not None else None


def detect(tree):
    """The projection Layout of the material's Displacement height, or None when there is nothing for
    this module: no image-fed Displacement, or coordinates layout.coordinates() calls UV or cannot
    trace (the UV path traces those, or refuses them with layout's reason). ParallaxError when an
    Object coordinate reaches the texture through a Mapping whose values are linked (the relief's
    offset copies them)."""
    found = _height_texture(tree)
    if found is None:
        return None
    disp, tex, channel, source = found
    if source is not None and tex.projection != "FLAT":  # each trace reads its axis's planar coordinates
        source = _flat_chain(source)
    coords = layout.coordinates(tex)
    if coords.problem or coords.base not in TRACEABLE:
        return None
    chain = [tree.nodes[name] for name in coords.transforms]  # nearest the Texture Coordinate first
    if coords.base == "OBJECT":
        for node in chain:
            linked = [s.name for s in node.inputs[1:] if s.enabled and s.is_linked]
            if linked:
                raise ParallaxError(
                    "texture {!r} reads Object coordinates through {!r} whose {} is linked: the trace "
                    "copies that node's values to follow the relief; set them as values".format(
                        tex.name, node.name, ", ".join(linked)
                    )
                )
    vector = coords.socket
    textures = [
        n for n in tree.nodes if n.bl_idname == "ShaderNodeTexImage" and layout.upstream(n.inputs["Vector"]) == vector
    ]
    return Layout(tex.projection, coords.base.title(), vector, tex, disp, chain, textures, channel, source)


def _flat_chain(chain):
    """The chain with its image read in Flat projection: what each Box trace's height group samples
    (the chain's own copy of the texture would Box-project the trace's 2D coordinates again)."""
    import copy

    description = copy.deepcopy(chain.description)
    for entry in description["nodes"]:
        if entry.get("type") == "ShaderNodeTexImage":
            entry.setdefault("props", {})["projection"] = "FLAT"
    return height_chain.Chain(description, chain.image_node, chain.names)


def check_options(kind, options):
    """ParallaxError for an option this projection cannot take (before anything changes)."""
    for name, (ok, why) in _REFUSED.items():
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
    material,
    layout,
    method="pom",
    layers=32,
    *,
    scale=None,
    midlevel=None,
    units=None,
    reference=None,
    bumps="REPLACE",
    **options,
):
    """Parallax for a detected Layout; the Displacement node's scale, midlevel and space unless given.
    Returns the (first) trace group node. The Displacement is unlinked from the output (recorded), and
    the Bumps of the height give way to the relief's normal (bumps="REPLACE", as on UVs: a Bump left
    reading the traced height would run every trace three times)."""
    tree = material.node_tree
    check_options(layout.kind, options)
    for name in _REFUSED:
        options.pop(name, None)
    units, scale, reference = _depth_of(layout, units, scale, midlevel, reference)
    options.setdefault("channel", layout.channel)
    replaced, shading = bump_nodes.giving_way(tree, layout.height.image, bumps, options.get("shading_normal"))
    if shading is None:  # the Displacement shaded the relief (Bump Only, Blender's default, or Both): keep a look of it
        shading = material.displacement_method in ("BUMP", "BOTH")
    options["shading_normal"] = bool(shading) or layout.kind == "BOX"  # Box: the relief's normal picks the axes
    spec = groups.make_spec(method, layers, layout.height_source, units=units, **options)
    groups.upgrade_groups()
    group = groups.build(groups.tagged(spec, layout.height_source))

    # From here on nothing fails on bad input: record every change for remove().
    added, rewired = [], []
    node, traces, relief = _add_traces(tree, layout, group, units, scale, reference, shading, added, rewired)
    dl = output_node(tree).inputs["Displacement"].links[0]
    rewired.append(record.link_record(dl.to_socket, dl.from_socket))
    tree.links.remove(dl)
    state = {"nodes": added, "links": rewired, "node": node.name, "uv_map": "", "clip": [], "unrouted": []}
    state["projection"] = {"kind": layout.kind, "origin": layout.origin, "traces": traces, "shading": bool(shading)}
    state["projection"].update(height=layout.height.name, displacement=layout.displacement.name)
    state["vector"] = [layout.vector.node.name, layout.vector.identifier, describe(layout)]
    if shading:  # every free shader Normal reads the relief's (world-space) normal; remove() frees them
        state["normal"] = _wire_normal(tree, relief, rewired)
    if replaced:
        records = bump_nodes.replace(tree, node, replaced, rewired, normal=relief)
        state["bumps"] = {"names": [n for n, _ in replaced], "links": records}
    record.save(material, state)
    return node


def _depth_of(layout, units, scale, midlevel, reference):
    """(units, scale, reference): as given, else the Displacement node's (its inputs or Value nodes)."""
    disp = layout.displacement
    hint = "or pass scale= and midlevel= yourself"
    value = lambda name: height_chain.constant_input(disp, name, hint)  # the node's, or a Value node's
    units = units or disp.space
    if units not in ("OBJECT", "WORLD"):
        raise ParallaxError(
            "Displacement space {!r}: a projection traces in Object or World units; set the node's space".format(units)
        )
    scale = depth_scale(value("Scale") if scale is None else scale)
    if midlevel is None and reference is None:
        midlevel = value("Midlevel")
    return units, scale, reference_plane(reference, midlevel, 0.0)


def _add_traces(tree, layout, group, units, scale, reference, shading, added, rewired):
    """The trace group node(s) and what reads them: (first node, trace names, relief Normal socket or None)."""
    x = min(n.location.x for n in layout.textures) - 500
    y = max(n.location.y for n in layout.textures)
    if layout.kind != "FLAT":
        return projection_box.build(tree, layout, group, (x, y), scale, reference, added, rewired)
    node = _trace(tree, group, layout.vector, (x, y), "Parallax", scale, reference, added)
    node[record.NODE_TAG] = "parallax"
    traced = node.outputs["UV"]
    if layout.origin == "Object":
        traced = _follow_offset(tree, layout, node, units, (x, y - 300), added)
    for tex in layout.textures:
        _rewire(tree, tex.inputs["Vector"], traced, rewired)
    return node, [node.name], node.outputs["Normal"] if shading else None


def describe(layout):
    """What the trace follows, for reports (as layout.describe says it for UVs)."""
    where = "{} coordinates".format(layout.origin)
    if layout.chain:
        where += " through {}".format(", ".join(repr(n.name) for n in layout.chain))
    return where + (" in Box projection (three traces)" if layout.kind == "BOX" else "")


def _wire_normal(tree, socket, rewired):
    added = []
    for free in normals.free_normal_inputs(tree, None):
        added.append(record.link_record(free, None))
        tree.links.new(socket, free)
    rewired += added
    return added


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
        for j, mapping in enumerate(layout.chain):
            copy = _new(tree, mapping.bl_idname, (x + 320 + 180 * j, y - 200 * k), None, added)
            for prop in ("vector_type", "operation"):  # Mapping, or Vector Math (layout's affine nodes)
                if hasattr(mapping, prop):
                    setattr(copy, prop, getattr(mapping, prop))
            for a, b in zip(mapping.inputs[1:], copy.inputs[1:]):
                if hasattr(a, "default_value"):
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


def shading(state):
    """Whether the relief's normal shades the surface (wired to the free shader Normals and in place of
    the replaced Bumps); records from before it was stored: whether any Normal was wired."""
    return bool(state["projection"].get("shading", bool(state.get("normal"))))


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
    for name in (state.get("displacement") or {}).get("nodes", []):  # true displacement on: same values
        disp = tree.nodes.get(name)
        if disp is not None and disp.bl_idname == "ShaderNodeDisplacement":
            disp.inputs["Scale"].default_value = first.inputs["Scale"].default_value
            disp.inputs["Midlevel"].default_value = 1.0 - first.inputs["Reference"].default_value
    off = tree.nodes.get("Parallax Object Offset")
    if off is not None and off.name in state["nodes"]:
        amount = off.inputs[1].links[0].from_node  # with true displacement on (Parallax 0) no offset
        amount.inputs[1].default_value = first.inputs["Scale"].default_value * first.inputs["Parallax"].default_value
        rise = amount.inputs[0].links[0].from_node
        rise.inputs[0].default_value = first.inputs["Reference"].default_value


def check_update(state, changes, units):
    """ParallaxError for an update() a projection cannot take (`units`: the trace's now)."""
    kind = state["projection"]["kind"]
    check_options(kind, changes)
    if changes.get("units") not in (None, units):
        raise ParallaxError(
            "{} projection: units stay {} (the relief's offset is built for them); api.remove() and apply again".format(
                kind.title(), units
            )
        )
    if changes.get("shading_normal") is not None and bool(changes["shading_normal"]) != shading(state):
        raise ParallaxError(
            "{} projection: shading_normal is wired at apply; api.remove() and apply again with it".format(kind.title())
        )


def spec_of_first(material):
    state = record.load(material)
    node = traces(material, material.node_tree, state)[0]
    return node_groups.spec_of(node.node_tree)


def recorded_groups(tree, state):
    """The node groups of the group nodes a projection record added (for remove() to purge)."""
    nodes = [tree.nodes.get(n) for n in state["nodes"]]
    return [n.node_tree for n in nodes if n is not None and n.bl_idname == "ShaderNodeGroup" and n.node_tree]
