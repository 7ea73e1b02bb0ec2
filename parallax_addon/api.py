"""The scripting API: the one entry point the UI, the CLI and the tests share.

    from parallax_addon import api
    node = api.apply(material, height=bpy.data.images["bricks_height"], method="pom", layers=32)
    api.update(material, layers=64)      # rebuilds the group; a scale change only sets a value
    api.remove(material)                 # restores the material exactly as it was

Physical depth, in the units of Blender's Displacement node:
    api.apply(material, height=img, units="OBJECT", scale=0.1, midlevel=0.5)
    api.use_true_displacement(material, True, dicing_rate=0.5)   # same relief, real geometry
    api.use_true_displacement(material, False)                   # back to parallax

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
    units="UV",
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
        units=units,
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
    units: what Scale means. "UV" (default): relief depth in UV units, the tutorial's heightScale.
        "OBJECT" / "WORLD": the Scale of a Displacement node in that space, so parallax shows what true
        displacement would; the frame is derived per shading point from the UV input itself (no mesh
        data to keep current).
    channel (R/G/B/A, or L: luminance, the fastest, exact for greyscale maps), convention (HEIGHT:
    1 is the top; DEPTH: 0 is the top), invert,
    interpolation, extension (default: the image node's, else Linear/REPEAT), uv_map ("" = active).
    scale: if given, the default of the group's Scale input (relief depth in `units`).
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
    reference=None,
    clip_edges=False,
    *,
    units="UV",
    midlevel=None,
    from_displacement=False,
    **options,
):
    """Insert a parallax group into `material` and route every texture that read its UV through it.

    Image textures with no vector link, and every link from a Texture Coordinate UV output or a UV Map
    node on the same map, are rerouted to the group's UV output. clip_edges=True mixes the surface with
    a Transparent BSDF where the displaced UV leaves [0, 1]. Returns the group node (input UV, outputs
    UV, Depth, Mask). Undo with remove().

    reference: depth of the polygon inside the relief (0: the polygon is the top). With physical units
    give midlevel instead, as on the Displacement node (the height that stays on the polygon);
    reference = 1 - midlevel.

    from_displacement=True takes height, channel, units, scale and midlevel from the Displacement node
    that feeds the Material Output (its Height read from an Image Texture, directly or through a
    Separate Color), and unlinks it from the output (remove() links it back): the material then shows
    with parallax the relief it showed with displacement. use_true_displacement() switches back.
    """
    tree = _material_tree(material)
    if STATE_PROP in material:
        raise ParallaxError(
            f"material {material.name!r} already has parallax; use api.update() to change it or api.remove() first"
        )
    displacement_link = None
    if from_displacement:
        taken, displacement_link = _from_displacement(tree)
        clash = sorted(k for k in taken if k in options or (k == "height" and height is not None))
        if clash:
            raise ParallaxError(f"from_displacement=True sets {', '.join(clash)} from the Displacement node; "
                                "drop them from the call or leave from_displacement off")
        height = taken.pop("height")
        scale, midlevel, units, reference = taken.pop("scale"), taken.pop("midlevel"), taken.pop("units"), None
        options.update(taken)
    scale = _depth_scale(scale)
    reference = _reference(reference, midlevel, 0.0)
    _check_uv_map(material, uv_map)
    spec = make_spec(method, layers, height, uv_map=uv_map, units=units, **options)
    consumers = _uv_consumers(tree, uv_map or "")
    if displacement_link is not None:  # the height texture stays on its own UV, for true displacement
        consumers = [(n, sock) for n, sock in consumers if n != height]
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

    if displacement_link is not None:
        rewired.append(_link_record(displacement_link.to_socket, displacement_link.from_socket))
        tree.links.remove(displacement_link)
    clip = []
    if output is not None:
        clip = _clip_edges(tree, output, node, rewired)
        added += clip

    state = {"nodes": added, "links": rewired, "node": node.name, "uv_map": uv_map or "", "clip": clip}
    if clip:
        state["clip_link"] = rewired[-1]  # the Surface link _clip_edges recorded last
    _save(material, state)
    return node


def remove(material):
    """Undo apply(): delete the nodes it added and restore every link it changed."""
    tree = _material_tree(material)
    state = _state(material)
    if state.get("displacement"):
        _displacement_off(material, tree, state)
    for name in state["nodes"]:
        node = tree.nodes.get(name)
        if node is not None:
            tree.nodes.remove(node)
    for record in state["links"]:
        _restore_link(tree, record)
    del material[STATE_PROP]
    purge_unused_groups()


def parallax_node(material):
    """The group node apply() added, or None."""
    if material is None or STATE_PROP not in material or material.node_tree is None:
        return None
    return material.node_tree.nodes.get(_state(material)["node"])


def settings(material):
    """The material's parallax settings: the group's spec fields plus scale, reference (and midlevel,
    its Displacement-node name), clip_edges, uv_map and whether true displacement is on."""
    node = _require_node(material)
    state = _state(material)
    out = group_spec(node.node_tree).canonical()
    reference = node.inputs["Reference"].default_value
    out.update(
        scale=node.inputs["Scale"].default_value,
        reference=reference,
        midlevel=1.0 - reference,
        uv_map=state.get("uv_map", ""),
        clip_edges=bool(state.get("clip")),
        true_displacement=bool(state.get("displacement")),
        dicing_rate=(state.get("displacement") or {}).get("dicing_rate"),
    )
    return out


def update(material, scale=None, reference=None, *, midlevel=None, clip_edges=None, uv_map=None, **changes):
    """Change settings in place. Scale, reference/midlevel and clip_edges only set values or add and
    remove the clip nodes; anything else (method, layers, units, uv_map, height...) rebuilds the group
    in place (or switches to an existing group with those settings), keeping every link.
    With true displacement on, its Displacement node follows."""
    node = _require_node(material)
    tree = material.node_tree
    state = _state(material)
    if scale is not None:
        scale = _depth_scale(scale)
    reference = _reference(reference, midlevel, None)
    if uv_map is not None:
        _check_uv_map(material, uv_map)
        changes["uv_map"] = uv_map
    output = _surface_output(tree) if clip_edges and not state.get("clip") else None
    new = None
    if changes:
        old = group_spec(node.node_tree)
        kwargs = {k: getattr(old, k) for k in ("method", "layers", "adaptive", "min_layers", "max_layers", "refine_steps", "units")}
        h = old.height
        kwargs.update(channel=h.channel, convention=h.convention, invert=h.invert,
                      interpolation=h.interpolation, extension=h.extension, uv_map=state.get("uv_map", ""))
        height = bpy.data.images.get(h.image) if h.image else bpy.data.node_groups.get(h.group)
        if "method" in changes and "refine_steps" not in changes:
            kwargs["refine_steps"] = None
        kwargs.update(changes)
        height = kwargs.pop("height", height)
        new = make_spec(kwargs.pop("method"), kwargs.pop("layers"), height, **kwargs)
        if state.get("displacement") and new.units == "UV":
            raise ParallaxError("true displacement is on and needs physical units; turn it off first "
                                "(api.use_true_displacement(material, False)) or keep units OBJECT/WORLD")

    # Validated; now change things.
    displaced = state.get("displacement")
    if displaced:
        _displacement_off(material, tree, state)
    if new is not None and new != group_spec(node.node_tree):
        _swap_group(node, new)
    if uv_map is not None and uv_map != state.get("uv_map", ""):
        _set_uv_source(tree, node, state, uv_map)
    if scale is not None:
        node.inputs["Scale"].default_value = scale
    if reference is not None:
        node.inputs["Reference"].default_value = reference
    if output is not None:
        state["clip"] = _clip_edges(tree, output, node, state["links"])
        state["clip_link"] = state["links"][-1]
        state["nodes"] += state["clip"]
    elif clip_edges is False and state.get("clip"):
        _unclip(tree, state)
    if displaced:
        _displacement_on(material, tree, node, state, displaced.get("dicing_rate"))
    _save(material, state)
    return node


def use_true_displacement(material, enabled=True, dicing_rate=None):
    """Switch `material` between parallax and true displacement of the same height, units and values.

    On: the group passes its UV through (its Parallax input is 0, so Cycles compiles the trace away),
    and a Displacement node fed by the same height source drives the Material Output's Displacement,
    with displacement_method DISPLACEMENT. dicing_rate (pixels) also gives every mesh object using the
    material a last adaptive-subdivision modifier ("Parallax Dicing"), since displacement needs geometry.
    Off: everything it added is removed and every link and setting it changed is restored.
    Needs physical units (OBJECT or WORLD)."""
    node = _require_node(material)
    tree = material.node_tree
    state = _state(material)
    if dicing_rate is not None:
        dicing_rate = _finite("dicing_rate", dicing_rate)
        if dicing_rate <= 0:
            raise ParallaxError(f"dicing_rate must be above 0 pixels, got {dicing_rate}; 1 or 0.5 are usual")
    if enabled:
        if group_spec(node.node_tree).units == "UV":
            raise ParallaxError(
                f"material {material.name!r} uses UV units, which have no size on the mesh; "
                "switch to physical depth first: api.update(material, units='OBJECT', scale=...)"
            )
        _output_node(tree)  # fails early if there is nowhere to plug displacement
        if state.get("displacement"):
            _displacement_off(material, tree, state)
        _displacement_on(material, tree, node, state, dicing_rate)
    elif state.get("displacement"):
        _displacement_off(material, tree, state)
    _save(material, state)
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


def _save(material, state):
    material[STATE_PROP] = json.dumps(state)


def _restore_link(tree, record):
    to_node, to_id, from_node, from_id = record
    target = _socket(tree, to_node, to_id, "inputs")
    if target is None:
        return
    for link in list(target.links):
        tree.links.remove(link)
    if from_node is not None:
        source = _socket(tree, from_node, from_id, "outputs")
        if source is not None:
            tree.links.new(source, target)


def _set_uv_source(tree, node, state, uv_map):
    """Replace the group's UV source node with one for `uv_map` ("" = Texture Coordinate UV)."""
    old = node.inputs["UV"].links[0].from_node if node.inputs["UV"].is_linked else None
    name, location = (old.name, old.location.copy()) if old is not None else ("Parallax UV", node.location)
    if old is not None and old.name in state["nodes"]:
        tree.nodes.remove(old)
    source = tree.nodes.new("ShaderNodeUVMap" if uv_map else "ShaderNodeTexCoord")
    if uv_map:
        source.uv_map = uv_map
    source.name = source.label = name
    source.location = location
    tree.links.new(source.outputs["UV"], node.inputs["UV"])
    if source.name not in state["nodes"]:
        state["nodes"].append(source.name)
    state["uv_map"] = uv_map


def _unclip(tree, state):
    """Take the clip nodes out again and give the Material Output its shader back."""
    record = state.pop("clip_link")
    _restore_link(tree, record)
    state["links"].remove(record)
    for name in state["clip"]:
        if tree.nodes.get(name) is not None:
            tree.nodes.remove(tree.nodes[name])
    state["nodes"] = [n for n in state["nodes"] if n not in state["clip"]]
    state["clip"] = []


def has_displacement_node(material):
    """Whether a Displacement node feeds the material's active output (what from_displacement reads)."""
    try:
        sock = _output_node(_material_tree(material)).inputs["Displacement"]
    except ParallaxError:
        return False
    return sock.is_linked and sock.links[0].from_node.bl_idname == "ShaderNodeDisplacement"


def _from_displacement(tree):
    """apply() settings from the Displacement node on the active Material Output, and its link."""
    out = _output_node(tree)
    sock = out.inputs["Displacement"]
    hint = "or pass height=, scale=, midlevel= and units= yourself"
    if not sock.is_linked or sock.links[0].from_node.bl_idname != "ShaderNodeDisplacement":
        raise ParallaxError(f"from_displacement: the Material Output's Displacement is not fed by a Displacement node; {hint}")
    disp = sock.links[0].from_node
    for name in ("Midlevel", "Scale"):
        if disp.inputs[name].is_linked:
            raise ParallaxError(f"from_displacement: the Displacement node's {name} is linked, not a value; {hint}")
    if disp.space not in ("OBJECT", "WORLD"):
        raise ParallaxError(f"from_displacement: Displacement space {disp.space!r} is not supported (Object or World); {hint}")
    height = disp.inputs["Height"]
    link = height.links[0] if height.is_linked else None
    # Color into Height is Blender's colour-to-float (luminance): channel L is exactly that.
    src, channel = (link.from_node, "A" if link.from_socket.identifier == "Alpha" else "L") if link else (None, "L")
    if src is not None and src.bl_idname in ("ShaderNodeSeparateColor", "ShaderNodeSeparateRGB"):
        channel = {"Red": "R", "Green": "G", "Blue": "B", "R": "R", "G": "G", "B": "B"}.get(link.from_socket.name, "R")
        if getattr(src, "mode", "RGB") != "RGB":
            raise ParallaxError(f"from_displacement: the Separate Color node is in {src.mode} mode; use RGB, {hint}")
        inner = src.inputs[0].links[0] if src.inputs[0].is_linked else None
        src = inner.from_node if inner is not None else None
    if src is None or src.bl_idname != "ShaderNodeTexImage" or src.image is None:
        raise ParallaxError(f"from_displacement: the Displacement node's Height does not come from an Image Texture; {hint}")
    vector = src.inputs["Vector"]
    if vector.is_linked and vector.links[0].from_node.bl_idname not in ("ShaderNodeTexCoord", "ShaderNodeUVMap"):
        raise ParallaxError(
            f"from_displacement: the height texture {src.name!r} reads a transformed UV "
            f"({vector.links[0].from_node.name!r}); parallax samples heights on the plain UV, {hint}")
    settings = dict(height=src, channel=channel, units=disp.space, scale=disp.inputs["Scale"].default_value,
                    midlevel=disp.inputs["Midlevel"].default_value)
    return settings, sock.links[0]


def _output_node(tree):
    outputs = [n for n in tree.nodes if n.bl_idname == "ShaderNodeOutputMaterial"]
    active = [n for n in outputs if n.is_active_output] or outputs
    if not active:
        raise ParallaxError("the material has no Material Output node; add one (Shift A > Output)")
    return active[0]


def _displacement_on(material, tree, node, state, dicing_rate):
    spec = group_spec(node.node_tree)
    h = spec.height
    x, y = node.location.x, node.location.y - 320
    added = []

    def new(kind, label, dx, **props):
        n = tree.nodes.new(kind)
        for k, v in props.items():
            setattr(n, k, v)
        n.name = n.label = f"Parallax Displacement {label}".strip()
        n.location = (x + dx, y)
        added.append(n.name)
        return n

    uv = node.inputs["UV"].links[0].from_socket if node.inputs["UV"].is_linked else None
    if h.image:
        tex = new("ShaderNodeTexImage", "Height", 0, image=bpy.data.images[h.image],
                  interpolation=h.interpolation, extension=h.extension)
        raw = {"A": tex.outputs["Alpha"], "L": tex.outputs["Color"]}.get(h.channel)
        if raw is None:
            pick = new("ShaderNodeVectorMath", "Channel", 260, operation="DOT_PRODUCT")
            pick.inputs[1].default_value = tuple(1.0 if c == h.channel else 0.0 for c in "RGB")
            tree.links.new(tex.outputs["Color"], pick.inputs[0])
            raw = pick.outputs["Value"]
    else:
        tex = new("ShaderNodeGroup", "Height", 0)
        tex.node_tree = bpy.data.node_groups[h.group]
        raw = tex.outputs[0]
    if uv is not None:
        tree.links.new(uv, tex.inputs[0])
    # The sampler's depth is clamp(raw) or clamp(1 - raw); displacement wants height = 1 - depth.
    flip = (h.convention == "HEIGHT") == bool(h.invert)
    height = new("ShaderNodeMath", "Height Convention", 440, operation="MULTIPLY_ADD", use_clamp=True)
    tree.links.new(raw, height.inputs[0])
    height.inputs[1].default_value = -1.0 if flip else 1.0
    height.inputs[2].default_value = 1.0 if flip else 0.0
    disp = new("ShaderNodeDisplacement", "", 620, space=spec.units)
    tree.links.new(height.outputs[0], disp.inputs["Height"])
    disp.inputs["Midlevel"].default_value = 1.0 - node.inputs["Reference"].default_value
    disp.inputs["Scale"].default_value = node.inputs["Scale"].default_value
    out = _output_node(tree)
    sock = out.inputs["Displacement"]
    link = _link_record(sock, sock.links[0].from_socket if sock.is_linked else None)
    tree.links.new(disp.outputs[0], sock)
    node.inputs["Parallax"].default_value = 0.0
    modifiers, legacy = [], None
    if dicing_rate is not None:
        modifiers, legacy = _add_dicing(material, dicing_rate)
    state["displacement"] = {"nodes": added, "link": link, "method": material.displacement_method,
                             "modifiers": modifiers, "dicing_rate": dicing_rate, "legacy": legacy}
    material.displacement_method = "DISPLACEMENT"


def _displacement_off(material, tree, state):
    d = state.pop("displacement")
    for name in d["nodes"]:
        if tree.nodes.get(name) is not None:
            tree.nodes.remove(tree.nodes[name])
    _restore_link(tree, d["link"])
    material.displacement_method = d["method"]
    for obj_name in d["modifiers"]:
        obj = bpy.data.objects.get(obj_name)
        mod = obj.modifiers.get(DICING_MODIFIER) if obj is not None else None
        if mod is not None:
            obj.modifiers.remove(mod)
    if d.get("legacy"):  # 4.2-4.5 keep these on the scene and objects: put back what was there
        scene = bpy.data.scenes.get(d["legacy"]["scene"])
        if scene is not None:
            scene.cycles.feature_set = d["legacy"]["feature_set"]
            scene.cycles.dicing_rate = d["legacy"]["dicing_rate"]
        for obj_name, was in d["legacy"]["objects"].items():
            obj = bpy.data.objects.get(obj_name)
            if obj is not None:
                obj.cycles.use_adaptive_subdivision = was
    node = material.node_tree.nodes.get(state["node"])
    if node is not None:
        node.inputs["Parallax"].default_value = 1.0


DICING_MODIFIER = "Parallax Dicing"


def _add_dicing(material, pixel_size):
    """Adaptive subdivision (Cycles) as the last modifier of each mesh using `material`. Returns the
    objects changed and, on 4.x, the scene and object settings it overrode (to restore them)."""
    names = []
    legacy = None
    if bpy.app.version < (5, 0, 0):
        scene = bpy.context.scene
        legacy = {"scene": scene.name, "feature_set": scene.cycles.feature_set,
                  "dicing_rate": scene.cycles.dicing_rate, "objects": {}}
    for obj in bpy.data.objects:
        if obj.type != "MESH" or not any(s.material == material for s in obj.material_slots):
            continue
        if obj.modifiers.get(DICING_MODIFIER) is not None:
            continue
        if legacy is not None:
            legacy["objects"][obj.name] = obj.cycles.use_adaptive_subdivision
        adaptive_subdivision(obj, pixel_size, DICING_MODIFIER)
        names.append(obj.name)
    return names, legacy


def adaptive_subdivision(obj, pixel_size=0.5, name="Adaptive"):
    """Cycles adaptive dicing of `obj` to `pixel_size` pixels: on 5.0 a last Subdivision modifier;
    on 4.2-4.5 also the experimental feature set and the object and scene settings it needs."""
    mod = obj.modifiers.new(name, "SUBSURF")
    mod.subdivision_type = "SIMPLE"
    if bpy.app.version >= (5, 0, 0):
        mod.use_adaptive_subdivision = True
        mod.adaptive_space = "PIXEL"
        mod.adaptive_pixel_size = pixel_size
    else:
        bpy.context.scene.cycles.feature_set = "EXPERIMENTAL"
        obj.cycles.use_adaptive_subdivision = True
        bpy.context.scene.cycles.dicing_rate = pixel_size
    return mod


def _depth_scale(value):
    value = _finite("scale", value)
    if value < 0:
        raise ParallaxError(
            f"scale={value} is negative; use a positive depth and flip the heights with invert=True "
            "(and midlevel -> 1 - midlevel)"
        )
    return value


def _reference(reference, midlevel, default):
    if reference is not None and midlevel is not None:
        raise ParallaxError("give reference or midlevel, not both (reference = 1 - midlevel)")
    if midlevel is not None:
        return 1.0 - _finite("midlevel", midlevel)
    return default if reference is None else _finite("reference", reference)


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
    if node.node_tree.get("px_version") != node_groups.GROUP_VERSION:
        # Saved by an older version of the add-on: rebuild in place (links and values are kept).
        _build(group_spec(node.node_tree), group=node.node_tree)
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
    out = _output_node(tree)
    if not out.inputs["Surface"].is_linked:
        raise ParallaxError("clip_edges needs a Material Output with a linked Surface; connect a shader first")
    return out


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
