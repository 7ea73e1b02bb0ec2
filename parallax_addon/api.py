"""The scripting API: the one entry point the UI, the CLI and the tests share.

    from parallax_addon import api
    node = api.apply(material, height=bpy.data.images["bricks_height"], method="pom", layers=32)
    api.update(material, layers=64)      # rebuilds the group; a scale change only sets a value
    api.remove(material)                 # restores the material exactly as it was

Every function validates all of its input before it changes anything, and raises ParallaxError with a
message that names the problem and the fix.
"""

import json
import math

import bpy

from ._deps import node_groups
from .snapshot import snapshot  # noqa: F401  (re-exported: api.snapshot(material))

STATE_PROP = "px_state"  # on the material: what apply() changed, so remove() can undo it
NODE_NAME = "Parallax"
DEFAULT_REFINE = {"relief": 6, "secant": 3}  # Policarpo's binary steps; HDRP's secant steps


class ParallaxError(ValueError):
    """Bad input. The message says what is wrong and how to fix it; nothing was changed."""


# --------------------------------------------------------------------------------------------------
# Groups


def make_spec(
    method="pom",
    layers=32,
    height=None,
    *,
    adaptive=False,
    min_layers=8,
    max_layers=32,
    refine_steps=None,
    uv_map=None,
    channel="R",
    convention="HEIGHT",
    invert=False,
    interpolation=None,
    extension=None,
):
    """Validated GroupSpec from keyword settings (see build_group)."""
    source = _height_source(height, channel, convention, invert, interpolation, extension)
    if refine_steps is None:
        refine_steps = DEFAULT_REFINE.get(method, 0)
    spec = node_groups.GroupSpec(
        method=method,
        layers=layers,
        adaptive=bool(adaptive),
        min_layers=min_layers,
        max_layers=max_layers,
        refine_steps=refine_steps,
        uv_map=uv_map or "",
        height=source,
    )
    try:
        return spec.validate()
    except node_groups.SpecError as err:
        raise ParallaxError(str(err)) from None


def build_group(method="pom", layers=32, height=None, scale=None, **options):
    """Get or build the parallax node group; returns the bpy.types.ShaderNodeTree.

    method: parallax | offset_limited | steep | pom | relief | secant
    layers: fixed layer count (1-256), or adaptive=True with min_layers/max_layers (the tutorial's
        mix(max, min, V.z)).
    height: a bpy.types.Image, an Image Texture node (its interpolation and extension are used), or a
        shader node group with a vector input (UV) and a value output.
    refine_steps: relief/secant steps after the linear search (defaults 6 and 3).
    channel (R/G/B/A), convention (HEIGHT: 1 is the top; DEPTH: 0 is the top), invert,
    interpolation, extension (default: the image node's, else Linear/REPEAT), uv_map ("" = active).
    scale: if given, the default of the group's Scale input (relief depth in UV units).
    Identical settings return the same group.
    """
    spec = make_spec(method, layers, height, **options)
    group = _build(spec)
    if scale is not None:
        group.interface.items_tree["Scale"].default_value = _finite("scale", scale)
    return group


def _build(spec, group=None):
    try:
        return node_groups.build(spec, group=group)
    except node_groups.SpecError as err:
        raise ParallaxError(str(err)) from None


def group_spec(group):
    """The GroupSpec a parallax group was built from."""
    return node_groups.spec_from_json(group["px_settings"])


# --------------------------------------------------------------------------------------------------
# Materials


def apply(
    material,
    height=None,
    method="pom",
    layers=32,
    scale=0.05,
    uv_map=None,
    reference=0.0,
    clip_edges=False,
    **options,
):
    """Insert a parallax group into `material` and route every texture that read its UV through it.

    Image textures with no vector link, and every link from a Texture Coordinate UV output or a UV Map
    node on the same map, are rerouted to the group's UV output. clip_edges=True mixes the surface with
    a Transparent BSDF where the displaced UV leaves [0, 1]. Returns the group node (input UV, outputs
    UV, Depth, Mask). Undo with remove().
    """
    tree = _material_tree(material)
    if STATE_PROP in material:
        raise ParallaxError(
            f"material {material.name!r} already has parallax; use api.update() to change it or api.remove() first"
        )
    scale = _finite("scale", scale)
    reference = _finite("reference", reference)
    _check_uv_map(material, uv_map)
    spec = make_spec(method, layers, height, uv_map=uv_map, **options)
    consumers = _uv_consumers(tree, uv_map or "")
    output = _surface_output(tree) if clip_edges else None
    group = _build(spec)

    # From here on nothing can fail on bad input: record every change for remove().
    added, rewired = [], []
    x = min((n.location.x for n, _ in consumers), default=0.0) - 400
    y = max((n.location.y for n, _ in consumers), default=0.0)
    if uv_map:
        source = tree.nodes.new("ShaderNodeUVMap")
        source.uv_map = uv_map
        uv_out = source.outputs["UV"]
    else:
        source = tree.nodes.new("ShaderNodeTexCoord")
        uv_out = source.outputs["UV"]
    source.name = source.label = "Parallax UV"
    source.location = (x - 220, y)
    node = tree.nodes.new("ShaderNodeGroup")
    node.node_tree = group
    node.name = node.label = NODE_NAME
    node.location = (x, y)
    node.width = 200
    added += [source.name, node.name]
    tree.links.new(uv_out, node.inputs["UV"])
    node.inputs["Scale"].default_value = scale
    node.inputs["Reference"].default_value = reference

    for consumer, socket in consumers:
        old = socket.links[0].from_socket if socket.is_linked else None
        rewired.append(_link_record(socket, old))
        tree.links.new(node.outputs["UV"], socket)

    if output is not None:
        added += _clip_edges(tree, output, node, rewired)

    material[STATE_PROP] = json.dumps({"nodes": added, "links": rewired, "node": node.name})
    return node


def remove(material):
    """Undo apply(): delete the nodes it added and restore every link it changed."""
    tree = _material_tree(material)
    state = _state(material)
    for name in state["nodes"]:
        node = tree.nodes.get(name)
        if node is not None:
            tree.nodes.remove(node)
    for to_node, to_id, from_node, from_id in state["links"]:
        target = _socket(tree, to_node, to_id, "inputs")
        if target is None:
            continue
        for link in list(target.links):
            tree.links.remove(link)
        if from_node is not None:
            source = _socket(tree, from_node, from_id, "outputs")
            if source is not None:
                tree.links.new(source, target)
    del material[STATE_PROP]
    purge_unused_groups()


def parallax_node(material):
    """The group node apply() added, or None."""
    if material is None or STATE_PROP not in material or material.node_tree is None:
        return None
    return material.node_tree.nodes.get(_state(material)["node"])


def settings(material):
    """The material's parallax settings: the group's spec fields plus scale and reference."""
    node = _require_node(material)
    spec = group_spec(node.node_tree)
    out = spec.canonical()
    out.update(scale=node.inputs["Scale"].default_value, reference=node.inputs["Reference"].default_value)
    return out


def update(material, scale=None, reference=None, **changes):
    """Change settings in place. Scale and reference only set socket values; anything else rebuilds
    the group in place (or switches to an existing group with those settings), keeping links."""
    node = _require_node(material)
    if scale is not None:
        scale = _finite("scale", scale)
    if reference is not None:
        reference = _finite("reference", reference)
    if changes:
        old = group_spec(node.node_tree)
        kwargs = {k: getattr(old, k) for k in ("method", "layers", "adaptive", "min_layers", "max_layers", "refine_steps")}
        h = old.height
        kwargs.update(channel=h.channel, convention=h.convention, invert=h.invert,
                      interpolation=h.interpolation, extension=h.extension, uv_map=old.uv_map)
        height = bpy.data.images.get(h.image) if h.image else bpy.data.node_groups.get(h.group)
        if "method" in changes and "refine_steps" not in changes:
            kwargs["refine_steps"] = None
        kwargs.update(changes)
        height = kwargs.pop("height", height)
        new = make_spec(kwargs.pop("method"), kwargs.pop("layers"), height, **kwargs)
        if new != old:
            _swap_group(node, new)
    if scale is not None:
        node.inputs["Scale"].default_value = scale
    if reference is not None:
        node.inputs["Reference"].default_value = reference
    return node


def _swap_group(node, spec):
    """Point `node` at the group for `spec`: an existing one, else this one rebuilt in place when no
    other material uses it, else a new one (other materials keep what they had)."""
    existing = node_groups.find(spec)
    if existing is not None:
        node.node_tree = existing
    elif node.node_tree.users > 1:
        node.node_tree = _build(spec)
    else:
        _build(spec, group=node.node_tree)
    purge_unused_groups()


def purge_unused_groups():
    """Remove parallax groups no material uses any more (internal groups included)."""
    while True:
        unused = [g for g in bpy.data.node_groups if g.get("px_kind") and g.users == 0]
        if not unused:
            return
        for g in unused:
            bpy.data.node_groups.remove(g)


# --------------------------------------------------------------------------------------------------
# Validation and helpers


def _finite(name, value):
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ParallaxError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(value):
        raise ParallaxError(f"{name} must be a finite number, got {value}; pass e.g. {name}=0.05")
    return value


def _material_tree(material):
    if not isinstance(material, bpy.types.Material):
        raise ParallaxError(f"expected a bpy.types.Material, got {type(material).__name__}")
    # Blender 5.0 deprecates use_nodes (materials always have a tree); 4.x still has the switch.
    if material.node_tree is None or (bpy.app.version < (5, 0, 0) and not material.use_nodes):
        raise ParallaxError(f"material {material.name!r} does not use nodes; enable Use Nodes first")
    return material.node_tree


def _state(material):
    if STATE_PROP not in material:
        raise ParallaxError(f"material {material.name!r} has no parallax to change; use api.apply() first")
    return json.loads(material[STATE_PROP])


def _require_node(material):
    _material_tree(material)
    _state(material)
    node = parallax_node(material)
    if node is None or node.node_tree is None or "px_settings" not in node.node_tree:
        raise ParallaxError(
            f"the parallax node of {material.name!r} was deleted or replaced; run api.remove() to clean up"
        )
    return node


def _height_source(height, channel, convention, invert, interpolation, extension):
    hint = "pass height= a bpy.types.Image, an Image Texture node, or a shader node group (UV in, value out)"
    if height is None:
        raise ParallaxError(f"no height given; {hint}")
    group = ""
    image = ""
    if isinstance(height, bpy.types.ShaderNodeTexImage):
        interpolation = interpolation or height.interpolation
        extension = extension or height.extension
        height = height.image
        if height is None:
            raise ParallaxError("the Image Texture node given as height has no image; pick an image in it")
    if isinstance(height, bpy.types.Image):
        if height.size[0] == 0 or height.size[1] == 0:
            raise ParallaxError(f"height image {height.name!r} has no pixels (missing file?); reload or repack it")
        image = height.name
    elif isinstance(height, bpy.types.NodeTree):
        if height.bl_idname != "ShaderNodeTree":
            raise ParallaxError(f"height group {height.name!r} is a {height.bl_idname}; it must be a shader node group")
        sockets = [i for i in height.interface.items_tree if i.item_type == "SOCKET"]
        ins = [s for s in sockets if s.in_out == "INPUT"]
        outs = [s for s in sockets if s.in_out == "OUTPUT"]
        if not ins or ins[0].socket_type != "NodeSocketVector":
            raise ParallaxError(f"height group {height.name!r} needs a vector input first (the UV); add one")
        if not outs or outs[0].socket_type not in ("NodeSocketFloat", "NodeSocketColor"):
            raise ParallaxError(f"height group {height.name!r} needs a float output first (the height); add one")
        group = height.name
    else:
        raise ParallaxError(f"height is a {type(height).__name__}; {hint}")
    return node_groups.HeightSource(
        image=image,
        group=group,
        channel=channel,
        convention=convention,
        invert=bool(invert),
        interpolation=interpolation or "Linear",
        extension=extension or "REPEAT",
    )


def _check_uv_map(material, uv_map):
    """Every mesh that uses the material must have the UV map (or any UV map when none is named)."""
    for obj in bpy.data.objects:
        if obj.type != "MESH" or not any(s.material == material for s in obj.material_slots):
            continue
        layers = obj.data.uv_layers
        if uv_map and uv_map not in layers:
            names = ", ".join(repr(n.name) for n in layers) or "none"
            raise ParallaxError(
                f"mesh {obj.data.name!r} (object {obj.name!r}) has no UV map {uv_map!r} (it has {names}); "
                "pass one of those as uv_map or add the map"
            )
        if not uv_map and len(layers) == 0:
            raise ParallaxError(
                f"mesh {obj.data.name!r} (object {obj.name!r}) has no UV map; unwrap it (UV > Unwrap) first"
            )


def _uv_consumers(tree, uv_map):
    """(node, input socket) pairs that read the material's UV directly."""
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


def _surface_output(tree):
    outputs = [n for n in tree.nodes if n.bl_idname == "ShaderNodeOutputMaterial"]
    active = [n for n in outputs if n.is_active_output] or outputs
    if not active or not active[0].inputs["Surface"].is_linked:
        raise ParallaxError("clip_edges needs a Material Output with a linked Surface; connect a shader first")
    return active[0]


def _clip_edges(tree, output, node, rewired):
    surface = output.inputs["Surface"]
    shader = surface.links[0].from_socket
    transparent = tree.nodes.new("ShaderNodeBsdfTransparent")
    mix = tree.nodes.new("ShaderNodeMixShader")
    transparent.name = transparent.label = "Parallax Clip Transparent"
    mix.name = mix.label = "Parallax Clip"
    mix.location = (output.location.x - 200, output.location.y)
    transparent.location = (output.location.x - 400, output.location.y - 150)
    rewired.append(_link_record(surface, shader))
    tree.links.new(node.outputs["Mask"], mix.inputs["Fac"])
    tree.links.new(transparent.outputs[0], mix.inputs[1])
    tree.links.new(shader, mix.inputs[2])
    tree.links.new(mix.outputs[0], surface)
    return [transparent.name, mix.name]


def _link_record(to_socket, from_socket):
    return [
        to_socket.node.name,
        to_socket.identifier,
        from_socket.node.name if from_socket is not None else None,
        from_socket.identifier if from_socket is not None else None,
    ]


def _socket(tree, node_name, identifier, side):
    node = tree.nodes.get(node_name)
    if node is None:
        return None
    return next((s for s in getattr(node, side) if s.identifier == identifier), None)
