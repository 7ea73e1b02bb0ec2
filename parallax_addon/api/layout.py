"""Where a material's textures take their coordinates from, and so where the trace goes.

Artists' tools do not feed textures the plain UV: Node Wrangler's Principled Setup runs Texture
Coordinate > Mapping > Reroute > every texture, the Poly Haven add-on scales through a Mapping, a second
UV map comes through a UV Map node. The trace belongs where the textures' common vector enters them,
after every transform: the group then reads the mapped vector, and since the physical-units frame is
the gradient of whatever vector feeds the group, a trace in mapped space has the mapped density. Every
texture that read that vector reads the traced one.

Followed upstream from a texture's Vector: Reroutes (and so frames, which only parent nodes), Mapping
nodes (Point, Texture, Vector) and Vector Math Add / Subtract / Multiply / Divide / Scale with a constant
operand (affine maps), down to an implicit UV, Texture Coordinate > UV or a UV Map node. Anything else
(Window, Reflection, an Attribute node, a vector built by other nodes) cannot be traced: it is named in
`problem`, and apply() refuses the material with it. Object and Generated coordinates have no UV map:
`base` says so, and api/projection.py traces them. Reads only."""

from dataclasses import dataclass, field

from .errors import ParallaxError

REROUTE = "NodeReroute"
_AFFINE_MATH = ("ADD", "SUBTRACT", "MULTIPLY", "DIVIDE", "SCALE")
_UV_SOURCES = ("ShaderNodeTexCoord", "ShaderNodeUVMap")
_DEPTH = 64  # a chain longer than this is a loop or a hostile file, not a layout
# Texture Coordinate outputs with no fixed place on the surface, and why
_NOT_ON_THE_SURFACE = {
    "Window": "screen coordinates move with the camera, not with the surface",
    "Camera": "camera coordinates move with the camera, not with the surface",
    "Reflection": "a reflection direction changes with the view, so it has no fixed frame on the surface",
    "Normal": "a normal is a direction, not a position on the surface",
}


@dataclass
class Coordinates:
    """What an Image Texture reads. `socket`: the output socket its Vector comes from once Reroutes are
    skipped (None: the implicit UV of an unlinked Vector). `base`: "UV", "OBJECT", "GENERATED", or ""
    when it cannot be traced (then `problem` says why). `uv_map`: the UV map ("" the active render map).
    `transforms`: the names of the affine nodes between the base and the texture, nearest the base
    first. `uniform`: they only translate and scale u and v alike, so the UV map's own tangent frame
    still points the right way (what UV units need)."""

    socket: object = None
    base: str = "UV"
    uv_map: str = ""
    transforms: list = field(default_factory=list)
    uniform: bool = True
    problem: str = ""

    @property
    def plain(self):
        """The UV itself, with nothing in between (the layout the add-on has always traced)."""
        return self.base == "UV" and not self.transforms and not self.problem


def upstream(socket):
    """The output socket that feeds input `socket`, through any Reroutes; None when nothing does."""
    for _ in range(_DEPTH):
        if not socket.is_linked:
            return None
        link = socket.links[0]
        if not link.is_valid or link.is_muted:
            return None
        source = link.from_socket
        if source.node.bl_idname != REROUTE:
            return source
        socket = source.node.inputs[0]
    return None


def coordinates(texture):
    """The Coordinates of an Image Texture node (see the class)."""
    socket = upstream(texture.inputs["Vector"])
    found = Coordinates(socket=socket)
    if texture.projection not in ("FLAT", "BOX"):
        found.base, found.problem = "", _projection_problem(texture)
        return found
    node_socket = socket
    for _ in range(_DEPTH):
        if node_socket is None:  # an unlinked Vector (or a Reroute chain ending free) reads the active UV
            if found.transforms:  # ...but a Mapping with a free Vector maps (0, 0, 0), not the UV
                found.base = ""
                found.problem = "the Mapping {!r} has nothing linked to its Vector".format(found.transforms[-1])
            break
        node = node_socket.node
        if node.bl_idname == "ShaderNodeTexCoord":
            found.base = {"UV": "UV", "Object": "OBJECT", "Generated": "GENERATED"}.get(node_socket.identifier, "")
            if node_socket.identifier == "Object" and node.object is not None:
                found.problem = _unsupported(
                    node, node_socket, "it projects from another object ({!r})".format(node.object.name)
                )
                found.base = ""
            elif not found.base:
                why = _NOT_ON_THE_SURFACE.get(node_socket.identifier, "it is no surface parameterisation")
                found.problem = _unsupported(node, node_socket, why)
            break
        if node.bl_idname == "ShaderNodeUVMap":
            found.uv_map = node.uv_map
            if node.from_instancer:
                found.base, found.problem = "", _unsupported(node, node_socket, "it reads the instancer's UV")
            break
        step = _affine_step(node)
        if isinstance(step, str):
            found.base, found.problem = "", _unsupported(node, node_socket, step)
            break
        found.transforms.insert(0, node.name)
        found.uniform = found.uniform and step
        node_socket = upstream(node.inputs[0])
    else:
        found.base, found.problem = (
            "",
            "the vector chain into {!r} is longer than {} nodes".format(texture.name, _DEPTH),
        )
    if not found.problem and texture.projection == "BOX" and found.base == "UV":
        found.base, found.problem = (
            "",
            "Box projection of a UV has no single frame to trace ({!r})".format(texture.name),
        )
    return found


def _affine_step(node):
    """True for a transform that keeps the UV frame's directions (translation, uniform u/v scale), False
    for any other affine map, or the reason the node is not an affine map of its first input."""
    if node.bl_idname == "ShaderNodeMapping":
        if node.vector_type == "NORMAL":
            return "a Normal-type Mapping normalises its result (not an affine map)"
        rotation, scale = node.inputs.get("Rotation"), node.inputs.get("Scale")
        if (rotation is not None and rotation.is_linked) or (scale is not None and scale.is_linked):
            return False  # affine per point still, but nothing to say about the frame
        still = rotation is None or all(abs(a) < 1e-7 for a in rotation.default_value)
        s = scale.default_value if scale is not None else (1.0, 1.0, 1.0)
        return bool(still and abs(s[0] - s[1]) <= 1e-6 * max(abs(s[0]), abs(s[1]), 1e-30) and s[0] != 0)
    if node.bl_idname == "ShaderNodeVectorMath" and node.operation in _AFFINE_MATH:
        if node.operation != "SCALE" and node.inputs[1].is_linked:
            return "its second operand is linked (a vector built per point)"
        if node.operation == "SCALE":
            if node.inputs["Scale"].is_linked:
                return "its Scale is linked (a vector built per point)"
            return node.inputs["Scale"].default_value != 0
        if node.inputs[0].is_linked is False:
            return "its first operand is not linked"
        b = node.inputs[1].default_value
        if node.operation in ("ADD", "SUBTRACT"):
            return True
        return abs(b[0] - b[1]) <= 1e-6 * max(abs(b[0]), abs(b[1]), 1e-30) and b[0] != 0
    label = node.bl_label or node.bl_idname
    return "the add-on cannot follow {} {} node".format("an" if label[:1] in "AEIOU" else "a", label)


def _unsupported(node, socket, why):
    return "the textures read {} > {}, and {}: parallax cannot trace it".format(repr(node.name), socket.name, why)


def _projection_problem(texture):
    return "Image Texture {!r} uses {} projection, which has no planar frame to trace; use Flat or Box".format(
        texture.name, texture.projection.title()
    )


@dataclass
class TracePoint:
    """Where apply() puts the group: `coords` (the height texture's Coordinates), `readers`: the
    (node, input) pairs to relink to the group's UV output, `unrouted`: the names of Image Textures that
    read other coordinates and keep them (reported), `socket`: the output the group reads (None: the
    add-on adds its own Texture Coordinate / UV Map node, as for the plain UV)."""

    coords: Coordinates
    readers: list = field(default_factory=list)
    unrouted: list = field(default_factory=list)

    @property
    def socket(self):
        return None if self.coords.plain else self.coords.socket


def trace_point(tree, height_texture, uv_map=None, keep_flat=()):
    """The TracePoint of `tree` for the height read by the Image Texture `height_texture` (None: a
    height image not on any texture of the tree, or a node-group height: the plain UV is traced).
    `keep_flat`: textures that keep reading the untraced vector (the Displacement's height, for true
    displacement). ParallaxError when the height's coordinates cannot be traced or disagree with
    `uv_map`."""
    from .consumers import uv_consumers

    coords = coordinates(height_texture) if height_texture is not None else Coordinates()
    if coords.problem:
        raise ParallaxError(coords.problem)
    if coords.base != "UV":
        # api/projection.py traces these, with the depth, midlevel and space of the Displacement node
        # the height feeds; a height given without one has none of them.
        raise ParallaxError(
            "the height texture {!r} reads {} coordinates{}: parallax traces them from the Displacement "
            "node the height feeds (its Scale, Midlevel and space); link the height into a Displacement "
            "node on the Material Output, or give the textures a UV map".format(
                height_texture.name,
                coords.base.title(),
                " in Box projection" if height_texture.projection == "BOX" else "",
            )
        )
    if uv_map is not None and coords.uv_map and coords.uv_map != uv_map:
        raise ParallaxError(
            "uv_map={!r}, but the height texture {!r} reads UV map {!r} (a UV Map node); drop uv_map, and "
            "that map is traced".format(uv_map, height_texture.name, coords.uv_map)
        )
    if uv_map is not None:
        coords.uv_map = uv_map
    point = TracePoint(coords)
    textures = [n for n in tree.nodes if n.bl_idname == "ShaderNodeTexImage" and n not in keep_flat]
    if coords.plain:
        point.readers = [(n, s) for n, s in uv_consumers(tree, coords.uv_map) if n not in keep_flat]
        point.unrouted = [t.name for t in textures if not _on_map(coordinates(t), coords.uv_map)]
        return point
    source = coords.socket
    point.readers = [(link.to_node, link.to_socket) for link in source.links if link.to_node not in keep_flat]
    point.unrouted = [t.name for t in textures if source.node.name not in coordinates(t).transforms]
    return point


def _on_map(coords, uv_map):
    """Whether a texture's coordinates are the UV of `uv_map`, or a transform of it (traced too: the
    transform reads the traced UV)."""
    return coords.base == "UV" and not coords.problem and coords.uv_map == uv_map


def check_units(point, units):
    """UV units trace in the UV map's own tangent frame: behind a rotation or an uneven scale of u and v
    that frame points the wrong way. Physical units derive the frame from the mapped vector itself."""
    if units == "UV" and not point.coords.uniform:
        raise ParallaxError(
            "the textures read the UV through {} (a rotation or an uneven scale), which UV units cannot trace; "
            "use physical units (units='OBJECT' and scale= a Displacement node's Scale, or --units OBJECT "
            "--scale S), which follow any Mapping".format(", ".join(repr(n) for n in point.coords.transforms))
        )


def describe(point):
    """A short phrase for reports: what the trace follows."""
    c = point.coords
    where = "UV map {!r}".format(c.uv_map) if c.uv_map else "the active UV map"
    if c.base != "UV":
        where = "{} coordinates".format(c.base.title())
    if c.transforms:
        where += " through {}".format(", ".join(repr(n) for n in c.transforms))
    return where
