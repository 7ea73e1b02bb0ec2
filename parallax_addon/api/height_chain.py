"""A height through scalar nodes: the chain that feeds a Displacement node's Height from exactly one
Image Texture (ColorRamp, Math, Map Range, Invert, Clamp, Float / RGB Curves, Separate Color / XYZ,
Gamma, Bright/Contrast, Mix, RGB to BW, with Reroutes and Value nodes), read into a plain description and rebuilt
as a generated height group (UV in, value out) that the parallax group reads like any node-group height.

Reading (read_height, constant_input) changes nothing; Chain.ensure() builds the group, in the
changing phase of apply (groups.tagged). The group is tagged as generated, so remove() purges it with
the material's parallax; an identical chain on the same image re-uses it."""

import importlib

import bpy

from .._deps import node_groups
from .errors import ParallaxError

chain_groups = importlib.import_module(node_groups.__name__ + ".chain")  # the builder (needs bpy)

CHAIN_NODES = {
    "ShaderNodeMath",
    "ShaderNodeMapRange",
    "ShaderNodeInvert",
    "ShaderNodeClamp",
    "ShaderNodeValToRGB",
    "ShaderNodeFloatCurve",
    "ShaderNodeRGBCurve",
    "ShaderNodeSeparateColor",
    "ShaderNodeSeparateXYZ",
    "ShaderNodeGamma",
    "ShaderNodeBrightContrast",
    "ShaderNodeMix",
    "ShaderNodeRGBToBW",
}
_SEPARATE = {"Red": "R", "Green": "G", "Blue": "B"}
_PER_POINT = {
    "ShaderNodeNewGeometry",
    "ShaderNodeObjectInfo",
    "ShaderNodeAttribute",
    "ShaderNodeVertexColor",
    "ShaderNodeLightPath",
    "ShaderNodeFresnel",
    "ShaderNodeLayerWeight",
    "ShaderNodeCameraData",
    "ShaderNodeAmbientOcclusion",
    "ShaderNodeParticleInfo",
    "ShaderNodeHairInfo",
}
_BASE_PROPS = None  # the props every node has (name, location...): not part of what a node computes
TABLE_SIZE = 257  # Cycles bakes ramps and curves to this many entries (measured: 256 is 1e-3 off a ramp)
_WHAT_TO_DO = (
    "parallax follows one Image Texture through ColorRamp, Math, Map Range, Invert, Clamp, Curves, "
    "Separate Color/XYZ, Gamma, Bright/Contrast, Mix, RGB to BW, Reroute and Value nodes; bake the height to an "
    "image, or pass height= an image or a node group (UV in, value out)"
)


class Chain:
    """A height chain found by read_height: `description` (plain data, see chain_numpy), the Image
    Texture node it reads (`image_node`), the names of the user's nodes it follows (`names`, nearest
    the image first) and the generated group's name (`group_name`)."""

    def __init__(self, description, image_node, names=()):
        self.description = description
        self.image_node = image_node
        self.names = list(names)
        self.key = chain_groups.key_of(description)

    @property
    def group_name(self):
        group = chain_groups.find(self.key)
        return group.name if group is not None else chain_groups.free_name(self.description, self.key)

    def ensure(self):
        """The generated height group (a write: the changing phase of apply)."""
        group = chain_groups.build(self.description, self.image_node.image)
        assert group.name == self.group_name
        return group


def chain_of(tree):
    """The description of a generated chain group, or None for any other height (reads only)."""
    return chain_groups.description_of(tree)


def through(group_name):
    """through Color Ramp, Math" for a generated chain group (what the reports say), else ""."""
    chain = chain_of(bpy.data.node_groups.get(group_name)) if group_name else None
    if chain is None:
        return ""
    kinds = [n["type"] for n in chain["nodes"] if n["type"] not in ("ShaderNodeTexImage", "ShaderNodeValue")]
    labels = [getattr(bpy.types, k).bl_rna.name for k in kinds if hasattr(bpy.types, k)]
    return " through {}".format(", ".join(labels)) if labels else ""


def chain_image(tree):
    """The Image a generated chain group reads, or None."""
    return next((n.image for n in tree.nodes if n.bl_idname == "ShaderNodeTexImage" and n.image), None)


def read_height(disp, hint):
    """(image node, channel, chain) of a Displacement node's Height: channel L / A / R / G / B with
    chain None for an Image Texture read directly or through an RGB Separate Color (the plain image
    height), else a Chain. ParallaxError naming the node that cannot be followed."""
    height = disp.inputs["Height"]
    if not _live(height):
        raise ParallaxError(
            "from_displacement: the Displacement node's Height is not linked; link the height map to it, {}".format(
                hint
            )
        )
    from_socket = _source(height, hint)
    node = from_socket.node
    if node.bl_idname == "ShaderNodeTexImage" and not node.mute:
        _check_image(node, hint)
        return node, "A" if from_socket.identifier == "Alpha" else "L", None
    if node.bl_idname == "ShaderNodeSeparateColor" and node.mode == "RGB" and not node.mute and _live(node.inputs[0]):
        inner = _source(node.inputs[0], hint)
        if inner.node.bl_idname == "ShaderNodeTexImage" and inner.identifier == "Color" and not inner.node.mute:
            _check_image(inner.node, hint)
            return inner.node, _SEPARATE[from_socket.identifier], None
    reader = _Reader(disp.id_data, hint)
    index = reader.visit(node)
    description = {
        "image": reader.image.image.name,
        "image_uid": reader.image.image.get(node_groups.IMAGE_UID_PROP, ""),
        "nodes": reader.entries,
        "output": [index, from_socket.identifier, from_socket.type],
    }
    names = [n for n in sorted(reader.index, key=reader.index.get) if n != reader.image.name]
    return reader.image, "R", Chain(description, reader.image, names)


def constant_input(disp, name, hint):
    """The value of the Displacement node's input `name`: its own value, or that of the Value node
    (through Reroutes) linked to it. ParallaxError for anything else."""
    socket = disp.inputs[name]
    if not _live(socket):
        return socket.default_value
    source = _source(socket, hint).node
    if source.bl_idname == "ShaderNodeValue" and not source.mute:
        _check_not_animated(source, hint)
        return source.outputs[0].default_value
    raise ParallaxError(
        "from_displacement: the Displacement node's {} is fed by {!r} ({}), not a value: parallax takes "
        "one {} for the material; set it on the Displacement node or feed it from a Value node, {}".format(
            name, source.name, source.bl_label, name.lower(), hint
        )
    )


class _Reader:
    """Walks the chain upstream from the Displacement node, depth first, so that every node's entry
    comes after those of the nodes it reads (the order chain_numpy evaluates and the builder adds)."""

    def __init__(self, tree, hint):
        self.tree, self.hint = tree, hint
        self.entries, self.index, self.image = [], {}, None

    def visit(self, node, path=()):
        if node.name in self.index:
            return self.index[node.name]
        if node.name in path:
            raise ParallaxError("from_displacement: the height chain loops through {!r}".format(node.name))
        if node.mute:
            raise ParallaxError(
                "from_displacement: the height chain goes through the muted node {!r}; unmute or delete it, {}".format(
                    node.name, self.hint
                )
            )
        kind = node.bl_idname
        if kind == "ShaderNodeTexImage":
            entry = self._image(node)
        elif kind == "ShaderNodeValue":
            _check_not_animated(node, self.hint)
            entry = {"type": kind, "value": node.outputs[0].default_value, "inputs": {}}
        elif kind in CHAIN_NODES:
            _check_not_animated(node, self.hint)
            entry = {"type": kind, "props": _props(node), "inputs": {}}
            for socket in node.inputs:
                if _live(socket):
                    source = _source(socket, self.hint)
                    entry["inputs"][socket.identifier] = {
                        "type": socket.type,
                        "from": [self.visit(source.node, path + (node.name,)), source.identifier, source.type],
                    }
                elif hasattr(socket, "default_value"):
                    entry["inputs"][socket.identifier] = {"type": socket.type, "value": _plain(socket.default_value)}
            if kind == "ShaderNodeValToRGB":
                entry["ramp"] = _ramp(node.color_ramp)
            elif kind in ("ShaderNodeFloatCurve", "ShaderNodeRGBCurve"):
                entry["curve"] = _curve(node.mapping, rgb=kind == "ShaderNodeRGBCurve")
        else:
            raise ParallaxError(_refusal(node, self.hint))
        self.index[node.name] = len(self.entries)
        self.entries.append(entry)
        return self.index[node.name]

    def _image(self, node):
        if self.image is not None and self.image != node:
            raise ParallaxError(
                "from_displacement: the height chain reads two textures, {!r} and {!r}; parallax traces "
                "one height map: bake the combination to one image, {}".format(self.image.name, node.name, self.hint)
            )
        _check_image(node, self.hint)
        kind = {"TILED": "a UDIM", "SEQUENCE": "an image sequence", "MOVIE": "a movie"}.get(node.image.source)
        if kind is not None:  # the generated group reads one still image (its tiles and frames are not mirrored)
            raise ParallaxError(
                "from_displacement: the height chain reads {!r}, {}: parallax follows scalar nodes only on a "
                "still image; bake the chain to an image, or link the image to the Displacement node directly, "
                "{}".format(node.image.name, kind, self.hint)
            )
        self.image = node
        props = {"interpolation": node.interpolation, "extension": node.extension, "projection": node.projection}
        return {"type": "ShaderNodeTexImage", "props": props, "inputs": {}}


def _refusal(node, hint):
    kind = node.bl_idname
    if kind in ("ShaderNodeTexCoord", "ShaderNodeUVMap", "ShaderNodeMapping", "ShaderNodeVectorMath"):
        what = "coordinates, which change along the trace: the chain can only mirror constant inputs"
    elif kind.startswith("ShaderNodeTex"):
        what = "a procedural texture, not an image: parallax needs the height as pixels"
    elif kind in _PER_POINT:
        what = "per-object or per-point data, which a height map cannot hold"
    elif kind == "ShaderNodeGroup":
        what = "a node group: ungroup it (Ctrl Alt G) so its nodes can be followed"
    else:
        what = "a node parallax cannot follow"
    return "from_displacement: the Displacement node's Height reads {!r} ({}), {}; {}, {}".format(
        node.name, node.bl_label, what, _WHAT_TO_DO, hint
    )


def _check_image(node, hint):
    image = node.image
    if image is None:
        raise ParallaxError(
            "from_displacement: the height texture {!r} has no image; pick one, {}".format(node.name, hint)
        )
    # Its projection and coordinates: layout.coordinates, as for a plain image height.


def _check_not_animated(node, hint):
    anim = node.id_data.animation_data
    prefix = 'nodes["{}"]'.format(node.name)
    paths = [d.data_path for d in anim.drivers] if anim is not None else []
    action = anim.action if anim is not None else None
    if action is not None:
        paths += [c.data_path for c in _fcurves(action)]
    if any(p.startswith(prefix) for p in paths):
        raise ParallaxError(
            "from_displacement: {!r} in the height chain is driven or animated; parallax bakes the chain "
            "once: remove the driver or keyframes, {}".format(node.name, hint)
        )


def _fcurves(action):
    """An action's F-Curves in Blender 4.2 (action.fcurves) and 4.4+ (layered: channel bags)."""
    curves = list(getattr(action, "fcurves", None) or [])
    for layer in getattr(action, "layers", []):
        for strip in layer.strips:
            for bag in getattr(strip, "channelbags", []):
                curves += list(bag.fcurves)
    return curves


def _live(socket):
    """Whether an input takes its value from a link (an enabled socket, an unmuted valid link)."""
    return socket.enabled and socket.is_linked and socket.links[0].is_valid and not socket.links[0].is_muted


def _source(socket, hint):
    """The output socket feeding `socket`, through Reroutes."""
    for _ in range(256):
        link = socket.links[0]
        if not link.is_valid:
            raise ParallaxError("from_displacement: the link into {!r} is invalid; {}".format(socket.node.name, hint))
        node = link.from_node
        if node.bl_idname != "NodeReroute":
            return link.from_socket
        if not _live(node.inputs[0]):
            raise ParallaxError(
                "from_displacement: the Reroute {!r} in the height chain has no input; link it, {}".format(
                    node.name, hint
                )
            )
        socket = node.inputs[0]
    raise ParallaxError("from_displacement: too many Reroutes in the height chain; {}".format(hint))


def _props(node):
    """What a node computes with, beyond its sockets: its options (operation, clamp, mode...)."""
    global _BASE_PROPS
    if _BASE_PROPS is None:
        _BASE_PROPS = {p.identifier for p in bpy.types.ShaderNode.bl_rna.properties}
    out = {}
    for prop in node.bl_rna.properties:
        if prop.identifier in _BASE_PROPS or prop.is_readonly or prop.type not in ("ENUM", "BOOLEAN", "INT", "FLOAT"):
            continue
        value = getattr(node, prop.identifier)
        out[prop.identifier] = sorted(value) if isinstance(value, set) else _plain(value)
    return out


def _plain(value):
    return [float(v) for v in value] if hasattr(value, "__len__") and not isinstance(value, str) else value


def _ramp(ramp):
    return {
        "interpolation": ramp.interpolation,
        "color_mode": ramp.color_mode,
        "hue_interpolation": ramp.hue_interpolation,
        "elements": [[e.position, list(e.color)] for e in ramp.elements],
        # Cycles renders a ramp from this table (colorramp_to_array), linearly between entries
        "table": [list(ramp.evaluate(i / (TABLE_SIZE - 1))) for i in range(TABLE_SIZE)],
    }


def _curve(mapping, rgb):
    """A curve mapping's points and the table Cycles bakes from it (curvemapping_*_to_array): over
    the points' x extent, the combined curve applied first for RGB Curves."""
    mapping.initialize()
    curves = list(mapping.curves)[: 4 if rgb else 1]
    lo = min(c.points[0].location[0] for c in curves)
    hi = max(c.points[-1].location[0] for c in curves)
    ts = [lo + (hi - lo) * i / (TABLE_SIZE - 1) for i in range(TABLE_SIZE)]
    if rgb:
        table = [[mapping.evaluate(curves[k], mapping.evaluate(curves[3], t)) for k in range(3)] for t in ts]
    else:
        table = [[mapping.evaluate(curves[0], t)] for t in ts]
    return {
        "extend": mapping.extend,
        "use_clip": mapping.use_clip,
        **{k: getattr(mapping, k) for k in ("clip_min_x", "clip_min_y", "clip_max_x", "clip_max_y")},
        "curves": [[[p.location[0], p.location[1], p.handle_type] for p in c.points] for c in mapping.curves],
        "range": [lo, hi],
        "extrapolate": mapping.extend == "EXTRAPOLATED",
        "table": table,
    }
