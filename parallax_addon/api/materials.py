"""Parallax on a material: apply, update, remove, read its settings, and switch it to true displacement.

Every function validates all of its input before it changes anything. Reads (settings, parallax_node)
change nothing; stale groups are upgraded by the first write (and on file load, by the add-on)."""

import dataclasses

import bpy

from .._deps import node_groups
from . import bumps as bump_nodes  # the parameter is called bumps
from . import (
    clip,
    cones,
    consumers,
    displacement,
    groups,
    layout,
    normals,
    projection,
    projection_box,
    pyramids,
    reading,
    record,
)
from . import engine_layers as per_engine_layers  # the parameter is called engine_layers
from . import rays as ray_switch  # the parameter is called rays
from . import shadow as shadows
from .errors import ParallaxError, flag, text
from .options import KEEP, Options

NODE_NAME = "Parallax"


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
    rays="ALL",
    lod_distance=None,
    shadow_softness=None,
    light=None,
    engine_layers="SAME",
    bumps="REPLACE",
    **options,
):
    """Insert a parallax group into `material` and route every texture that read its UV through it.

    The trace goes where the height texture's coordinates enter it (api/layout.py): on the plain UV,
    Image textures with no vector link, and every link from a Texture Coordinate UV output or a UV Map
    node on the same map, are rerouted to the group's UV output; behind a Mapping (through Reroutes, as
    Node Wrangler and the Poly Haven add-on lay materials out) the group reads the mapped vector and
    everything that read it reads the traced one. A UV Map node there names the traced map. Coordinates
    that cannot be traced (Window, Reflection, an Attribute node, a vector built by other nodes) are
    refused with the reason, nothing changed.
    bumps="REPLACE" (default): Bump nodes whose Height comes from the height image give way: what read
    one reads the normal it was layered on (a normal map) or the group's Normal output (shading_normal
    is turned on for it); remove() relinks them. "KEEP" leaves them. clip_edges=True mixes the surface with
    a Transparent BSDF where the displaced UV leaves [0, 1]. shading_normal=True gives the group a
    Normal output (the relief's normal at the traced UV) and links it into every shader whose Normal
    input is free. shadow="HARD" or "SOFT" (shadow_steps reads, default 8; shadow_softness for SOFT)
    traces the relief's shadow toward `light` (a Sun object, or None: the scene's strongest Sun), whose
    direction is written into the group's Light input and kept current (update_shadow_light), and
    scales the surface shader by the group's Shadow output (api/shadow.py says what that makes exact).
    Returns the group node (input UV, outputs UV, Depth, Mask, and Normal / Shell / Shadow with
    shading_normal / curvature / shadow). Undo with remove().

    reference: depth of the polygon inside the relief (0: the polygon is the top). With physical units
    give midlevel instead, as on the Displacement node (the height that stays on the polygon);
    reference = 1 - midlevel.

    from_displacement=True takes height, channel, units, scale and midlevel from the Displacement node
    that feeds the Material Output (its Height read from an Image Texture, directly, through a
    Separate Color, or through scalar and colour nodes: api/height_chain.py), and unlinks it from the
    output (remove() links it back): the material then shows with parallax the relief it showed with
    displacement. use_true_displacement() switches back.

    rays: which rays trace the relief. "ALL"; "CAMERA" (every other ray sees the surface flat);
    "CAMERA_GLOSSY" (camera, glossy and transmission rays trace; diffuse bounces and shadow rays see it
    flat). The add-on keeps a flat copy of the nodes that read the traced UV behind a Mix Shader driven
    by Light Path (api/rays.py); what the camera sees is the same in every mode.
    lod_distance: beyond this distance from the camera (scene units) the surface is flat for every ray;
    api.lod_distance() computes where the relief's shift falls under a pixel budget. None: no ray_switch.

    engine_layers: "SAME" (both engines run max_layers) or "DYNAMIC" (adaptive layers, loop ZONE,
    Blender 5.0+): the Material Output then targets Cycles, which keeps the constant max_layers, and a
    second Material Output targeting EEVEE shows a copy of the surface whose group runs the per-pixel
    count, min(ceil(n) + 1, max_layers) (api/engine_layers.py).
    """
    tree = record.editable_tree(material)
    clip_edges, from_displacement = flag("clip_edges", clip_edges), flag("from_displacement", from_displacement)
    uv_map, method = text("uv_map", uv_map, "UVMap"), text("method", method, "pom")
    given = Options(scale=scale, reference=reference, midlevel=midlevel, clip_edges=clip_edges, uv_map=uv_map)
    given = dataclasses.replace(given, rays=rays, lod_distance=lod_distance, engine_layers=engine_layers, bumps=bumps)
    given = dataclasses.replace(given, shadow_softness=shadow_softness, light=light)
    if record.has_record(material):
        raise ParallaxError(
            "material {!r} already has parallax; use api.update() to change it or api.remove() first".format(
                material.name
            )
        )
    # A height on Object / Generated coordinates, or in Box projection: api/projection.py traces it (the
    # Bumps of the height give way to the relief's normal as below, unless bumps="KEEP").
    projected = _projection_layout(tree, from_displacement, height)
    if projected is not None:
        return _apply_projected(material, projected, method, layers, units, from_displacement, given, options)
    displacement_link = None
    if from_displacement:
        height, units, given, displacement_link = _take_displacement(material, tree, height, given, options)
    else:
        _check_chain_kept(tree, height)
    plan = _plan(material, tree, height, method, layers, units, given.depth(0.0), options, displacement_link)
    return _insert(material, tree, plan)


@dataclasses.dataclass
class _Plan:
    """What apply() validated, for _insert() to carry out."""

    opts: Options
    spec: object  # node_groups.GroupSpec
    height: object
    point: object  # layout.trace_point's
    keep_flat: list
    replaced: list  # the Bumps that give way: [(name, has_base)]
    sun: object
    output: object  # the Surface output clip_edges mixes, or None
    unrouted: list
    displacement_link: object


def _apply_projected(material, projected, method, layers, units, from_displacement, given, options):
    bump_nodes.check_mode(given.bumps)
    if not from_displacement:
        options.update(scale=given.scale, midlevel=given.midlevel, units=None if units == "UV" else units)
    keys = ("rays", "engine_layers", "lod_distance", "clip_edges", "uv_map", "shadow_softness", "light", "reference")
    passed = {k: getattr(given, k) for k in keys}  # projection.apply validates them for its traces
    return projection.apply(material, projected, method, layers, bumps=given.bumps, **passed, **options)


def _take_displacement(material, tree, height, given, options):
    """from_displacement=True: the Displacement node's height, units, scale and midlevel (and its other
    settings into `options`); returns (height, units, given, the link to unlink from the output)."""
    taken, link = reading.from_displacement(tree)
    clash = sorted(k for k in taken if k in options or (k == "height" and height is not None))
    if clash:
        raise ParallaxError(
            "from_displacement=True sets {} from the Displacement node; "
            "drop them from the call or leave from_displacement off".format(", ".join(clash))
        )
    height, units = taken.pop("height"), taken.pop("units")
    given = dataclasses.replace(given, scale=taken.pop("scale"), midlevel=taken.pop("midlevel"), reference=None)
    options.update(taken)
    # The Displacement shaded the relief (Bump Only, Blender's default, or Both): keep a look of it.
    if material.displacement_method in ("BUMP", "BOTH") and options.get("shading_normal") is None:
        options["shading_normal"] = True
    return height, units, given, link


def _plan(material, tree, height, method, layers, units, opts, options, displacement_link):
    """Every check apply() makes on the tree before it changes anything."""
    texture = _height_texture(tree, height)
    keep_flat = [texture] if displacement_link is not None and texture is not None else []
    point = layout.trace_point(tree, texture, opts.uv_map, keep_flat)
    layout.check_units(point, units)
    uv_map = point.coords.uv_map or None
    consumers.check_uv_map(material, uv_map)
    opts = dataclasses.replace(opts, uv_map=uv_map).checked()
    replaced = _replaced_bumps(tree, height, opts.bumps, options)
    spec = groups.make_spec(method, layers, height, uv_map=uv_map, units=units, **options)
    sun = _check_shadow(material, tree, spec.shadow, opts.light) if spec.shadow else None
    output = clip.surface_output(tree) if opts.clip_edges else None
    unrouted = consumers.inside_groups(tree)
    readers = [n for n, _ in point.readers]
    ray_switch.check_can_twin(tree, readers, opts.rays, opts.lod_distance)
    per_engine_layers.check(tree, spec, opts.engine_layers, readers)
    return _Plan(opts, spec, height, point, keep_flat, replaced, sun, output, unrouted, displacement_link)


def _replaced_bumps(tree, height, mode, options):
    """The Bumps of the height that give way (bumps="REPLACE"); one with no normal below it turns
    shading_normal on in `options` (bumps.giving_way)."""
    replaced, shading = bump_nodes.giving_way(tree, _image_of(height), mode, options.get("shading_normal"))
    if shading is None:
        options.pop("shading_normal", None)
    else:
        options["shading_normal"] = shading
    return replaced


def _insert(material, tree, plan):
    """Carry out a validated apply(): nothing here can fail on bad input; every change is recorded."""
    groups.upgrade_groups()
    group = groups.build(groups.tagged(plan.spec, plan.height))
    added, rewired = [], []
    node, untraced = _add_group_node(tree, group, plan, added)
    _reroute(tree, node, untraced, plan, rewired)
    if plan.displacement_link is not None:
        link = plan.displacement_link
        rewired.append(record.link_record(link.to_socket, link.from_socket))
        tree.links.remove(link)
    clipped = clip.add(tree, plan.output, node, rewired) if plan.output is not None else []
    added += clipped
    state = {"nodes": added, "links": rewired, "node": node.name, "uv_map": plan.opts.uv_map or "", "clip": clipped}
    state["unrouted"] = plan.unrouted
    point = plan.point
    if point.socket is not None:
        state["vector"] = [point.socket.node.name, point.socket.identifier, layout.describe(point)]
    if point.unrouted:
        state["other_coordinates"] = point.unrouted
    if clipped:
        state["clip_link"] = rewired[-1]  # the Surface link clip.add recorded last
    _add_features(tree, node, state, plan)
    record.save(material, state)
    return node


def _add_group_node(tree, group, plan, added):
    """The group node, left of the textures it feeds, reading the untraced coordinates; returns it and them."""
    found, point = plan.point.readers, plan.point
    x = min((n.location.x for n, _ in found), default=0.0) - 400
    y = max((n.location.y for n, _ in found), default=0.0)
    if point.socket is None:  # the plain UV: the group reads a source node of its own
        source = _uv_source(tree, plan.opts.uv_map)
        source.name = source.label = "Parallax UV"
        source.location = (x - 220, y)
        added.append(source.name)
        untraced = source.outputs["UV"]
    else:  # behind the user's Mapping: the group reads what the textures read
        untraced = point.socket
        x = max(x, untraced.node.location.x + 220)
    node = tree.nodes.new("ShaderNodeGroup")
    node.node_tree = group
    node.name = node.label = NODE_NAME
    node[record.NODE_TAG] = "parallax"
    node.location = (x, y)
    node.width = 200
    added.append(node.name)
    tree.links.new(untraced, node.inputs["UV"])
    node.inputs["Scale"].default_value = plan.opts.scale
    node.inputs["Reference"].default_value = plan.opts.reference
    return node, untraced


def _reroute(tree, node, untraced, plan, rewired):
    """Every reader of the flat coordinates reads the traced UV; the height textures kept flat do not."""
    for _consumer, socket in plan.point.readers:
        old = socket.links[0].from_socket if socket.is_linked else None
        rewired.append(record.link_record(socket, old))
        tree.links.new(node.outputs["UV"], socket)
    for texture in plan.keep_flat:  # through a Reroute the textures share, it would now read the traced UV
        vector = texture.inputs["Vector"]
        if vector.is_linked and vector.links[0].from_socket != untraced:
            rewired.append(record.link_record(vector, vector.links[0].from_socket))
            tree.links.new(untraced, vector)


def _add_features(tree, node, state, plan):
    """One step per feature, in the order their records need."""
    if plan.spec.shading_normal:
        state["normal"] = normals.wire(tree, node, state["links"])
    if plan.replaced:
        names = [n for n, _ in plan.replaced]
        state["bumps"] = {"names": names, "links": bump_nodes.replace(tree, node, plan.replaced, state["links"])}
    if plan.sun is not None:
        _add_shadow(tree, node, state, plan.opts.light, plan.sun, plan.opts.shadow_softness)
    # before the flat copy: EEVEE's copy is of the traced network
    per_engine_layers.add(tree, node, state, plan.opts.engine_layers)
    ray_switch.add(tree, node, state, plan.opts.rays, plan.opts.lod_distance)


def remove(material):
    """Undo apply(): delete the nodes it added and restore every link it changed."""
    tree = record.editable_tree(material)
    state = record.load(material)
    node = record.find_node(tree, state)
    record.sync_node_name(state, node)
    dropped = groups.used_groups([node.node_tree] if node is not None and node.bl_idname == "ShaderNodeGroup" else [])
    if state.get("projection"):  # projection branch: the box axis, weights and blend groups go too
        dropped += groups.used_groups(projection.recorded_groups(tree, state))
    dropped += groups.used_groups(ray_switch.band_groups(tree, state))
    ray_switch.take_out(tree, state)
    per_engine_layers.take_out(tree, state)
    if state.get("displacement"):
        displacement.switch_off(material, tree, state)
    record.remove_nodes(tree, state["nodes"])
    if state.get("shadow"):
        shadows.redirect(state)  # records that name the shadow mix (a clip added after it) name its shader
    for link in state["links"]:
        record.restore_link(tree, link)
    record.forget(material)
    groups.purge(dropped)


def parallax_node(material):
    """The group node apply() added, or None."""
    if material is None or not record.has_record(material) or material.node_tree is None:
        return None
    return record.find_node(material.node_tree, record.load(material))


def settings(material):
    """The material's parallax settings: the group's spec fields plus scale, reference (and midlevel,
    its Displacement-node name), clip_edges, uv_map, loop (UNROLL for the single-tap methods, which
    have none), engine_layers, whether true displacement is on, and `unrouted`:
    the textures inside the user's node groups that still read the flat UV (consumers.inside_groups).
    Reads only."""
    node = _require_node(material, repairable=False)
    state = record.load(material)
    spec = node_groups.spec_of(node.node_tree)
    out = spec.canonical()
    out["loop"] = spec.loop_used
    image = groups.current_height(node.node_tree) if spec.height.image else None
    if image is not None:
        out["height"]["image"] = image.name  # its name now (the group recorded the name it was built with)
    reference = node.inputs["Reference"].default_value
    out.update(
        scale=node.inputs["Scale"].default_value,
        reference=reference,
        midlevel=1.0 - reference,
        uv_map=state.get("uv_map", ""),
        clip_edges=bool(state.get("clip")),
        shading_normal=spec.shading_normal,
        curvature=spec.curvature,
        rays=ray_switch.mode(state),
        lod_distance=ray_switch.lod(state),
        engine_layers=per_engine_layers.mode(state),
        band=ray_switch.band(state),
        traced_bumps=bump_nodes.traced(material.node_tree, node),
        shadow=spec.shadow or None,
        shadow_steps=spec.shadow_steps,
        shadow_softness=node.inputs["Shadow Softness"].default_value if spec.shadow else None,
        light=(state.get("shadow") or {}).get("light", "") if spec.shadow else None,
        true_displacement=bool(state.get("displacement")),
        dicing_rate=(state.get("displacement") or {}).get("dicing_rate"),
        unrouted=list(state.get("unrouted", [])),
        vector=(state.get("vector") or [None, None, ""])[2],
        other_coordinates=list(state.get("other_coordinates", [])),
        replaced_bumps=list((state.get("bumps") or {}).get("names", [])),
        projection=(state.get("projection") or {}).get("kind"),  # FLAT / BOX / None (api/projection.py)
    )
    if state.get("projection"):  # a Box trace always has a Normal (its Box weights read the relief's)
        out["shading_normal"] = projection.shading(state)
    return out


def update(
    material,
    scale=None,
    reference=None,
    *,
    midlevel=None,
    clip_edges=None,
    uv_map=None,
    rays=None,
    lod_distance=...,
    band=...,
    shadow_softness=None,
    light=None,
    engine_layers=None,
    **changes,
):
    """Change settings in place. Scale, reference/midlevel and clip_edges only set values or add and
    remove the clip nodes; anything else (method, layers, units, uv_map, height...) rebuilds the group
    in place (or switches to an existing group with those settings), keeping every link.
    shadow_softness and light only set values (light: a Sun object to follow from now on; without it
    the Sun recorded at apply).
    With true displacement on, its Displacement node follows; with rays other than ALL the flat copy
    is rebuilt from the network as it is now (rays=... switches the mode; lod_distance=None or 0
    turns the distance switch off, leaving it out keeps it). With engine_layers="DYNAMIC" the EEVEE
    output's copy is rebuilt likewise (engine_layers=... switches; a change that makes the per-pixel
    count impossible, such as fixed layers, is refused unless it also passes engine_layers="SAME").
    band={"distance": d, "side": "near" or "far", "method": ..., "layers": n, "refine_steps": k}
    traces that config (the same group otherwise) on one side of view distance d, up to lod_distance
    (a hard switch on Camera Data > View Distance, api/rays.py); band=None turns it off, leaving it
    out keeps it."""
    record.editable_tree(material)
    clip_edges, uv_map = flag("clip_edges", clip_edges), text("uv_map", uv_map, "UVMap")
    node = _require_node(material)
    tree = material.node_tree
    state = record.load(material)
    record.sync_node_name(state, node)
    given = Options(scale=scale, reference=reference, midlevel=midlevel, clip_edges=clip_edges, uv_map=uv_map)
    given = dataclasses.replace(given, rays=rays, lod_distance=lod_distance, band=band, engine_layers=engine_layers)
    given = dataclasses.replace(given, shadow_softness=shadow_softness, light=light).depth(None, keep=True)
    if state.get("projection"):  # projection branch: every trace takes the change, or it is refused
        return _update_projected(material, node, state, given, changes)
    _check_uv_change(material, state, given.uv_map, changes)
    opts = given.over(state).checked()
    readers = [link.to_node for sock in node.outputs for link in sock.links]
    ray_switch.check_can_twin(tree, readers, opts.rays, opts.lod_distance, opts.band)
    output = clip.surface_output(tree) if opts.clip_edges and not state.get("clip") else None
    new, height = _changed_spec(node, state, changes)
    current = new or node_groups.spec_of(node.node_tree)
    per_engine_layers.check(tree, current, opts.engine_layers, readers, state)
    if state.get("displacement") and new is None:  # the path is rebuilt from the current source
        displacement.check_height_exists(material, node.node_tree)
    sun = _updated_sun(material, tree, state, current.shadow, opts)
    band_spec = _band_spec(node, state, changes, opts.band)

    # Validated; now change things. The flat copy comes out first and is rebuilt last, from the
    # network as the other changes leave it; so does EEVEE's.
    dropped = groups.used_groups(ray_switch.band_groups(tree, state))
    ray_switch.take_out(tree, state)
    per_engine_layers.take_out(tree, state)
    groups.upgrade_groups()
    displaced = state.get("displacement")
    if displaced:
        displacement.switch_off(material, tree, state)
    _rebuild_group(tree, node, state, None if new is None else groups.tagged(new, height))
    _update_shadow(tree, node, state, sun, opts)
    _update_values(tree, node, state, opts, output)
    if displaced:
        displacement.switch_on(material, tree, node, state, displaced.get("dicing_rate"))
    per_engine_layers.add(tree, node, state, opts.engine_layers)
    ray_switch.add(tree, node, state, opts.rays, opts.lod_distance, opts.band, _band_group(band_spec))
    groups.purge(dropped)
    record.save(material, state)
    return node


def _update_projected(material, node, state, given, changes):
    """update() of a projection: every trace takes the change, or it is refused (projection.check_update)."""
    asked = dict(changes, clip_edges=given.clip_edges, uv_map=given.uv_map, rays=given.rays)
    asked.update(engine_layers=given.engine_layers, shadow_softness=given.shadow_softness, light=given.light)
    asked.update(lod_distance=None if given.lod_distance is KEEP else given.lod_distance)
    asked.update(band=None if given.band is KEEP else given.band)
    projection.check_update(state, asked, node_groups.spec_of(node.node_tree).units)
    changes.pop("shading_normal", None)  # as applied (check_update refuses a change)
    new, height = merged_spec(node, state, changes) if changes else (None, None)
    group = None
    if new is not None:
        spec = groups.tagged(new, height)
        group = node_groups.find(spec) or groups.build(spec)
    old = groups.used_groups([node.node_tree]) if group is not None else []
    projection.sync(material, state, given.scale, given.reference, group)
    groups.purge(old)
    return node


def _check_uv_change(material, state, uv_map, changes):
    """A new UV map is the material's, and not one a traced UV Map node names; it joins `changes`."""
    if uv_map is None:
        return
    if state.get("vector") and uv_map != state.get("uv_map", ""):
        raise ParallaxError(
            "the trace of {!r} follows {}; its UV map comes from there: change the UV Map node, or "
            "api.remove() and apply again".format(material.name, state["vector"][2])
        )
    consumers.check_uv_map(material, uv_map)
    changes["uv_map"] = uv_map


def _changed_spec(node, state, changes):
    """The (GroupSpec, height) update(**changes) builds, or (None, None) when the group stays."""
    # A group recorded by image name only is re-keyed by the image's tag on this write (as a changed
    # setting would be), so that true displacement and later calls read the image it samples.
    legacy = groups.is_untagged(node.node_tree)
    new, height = merged_spec(node, state, changes) if changes or legacy else (None, None)
    if new is not None and state.get("displacement") and new.units == "UV":
        raise ParallaxError(
            "true displacement is on and needs physical units; turn it off first "
            "(api.use_true_displacement(material, False)) or keep units OBJECT/WORLD"
        )
    return new, height


def _updated_sun(material, tree, state, mode, opts):
    """The Sun the shadow follows after update() (checked when new or turned on), or None."""
    if (opts.shadow_softness is not None or opts.light is not None) and not mode:
        raise ParallaxError("shadow_softness and light need shadow; pass shadow='HARD' or 'SOFT' too")
    light_name = (state.get("shadow") or {}).get("light", "") if opts.light is None else None
    if mode and (opts.light is not None or state.get("shadow") is None):  # a new Sun, or the shadow turns on
        return _check_shadow(material, tree, mode, opts.light, light_name)
    # other changes keep the Light input current where its Sun still exists
    return shadows.sun_of(light_name, bpy.context.scene) if mode else None


def _band_spec(node, state, changes, band):
    """The band's (GroupSpec, height): the node's settings (and any changed here) with its method and layers."""
    if band is None:
        return None
    band_changes = {k: band[k] for k in ("method", "layers", "refine_steps")}
    return merged_spec(node, state, {**changes, **band_changes, "adaptive": False})


def _band_group(band_spec):
    if band_spec is None:
        return None
    spec = groups.tagged(*band_spec)
    return node_groups.find(spec) or groups.build(spec)


def _rebuild_group(tree, node, state, new):
    """Swap the node to `new` (a tagged GroupSpec, or None: kept) and wire or unwire what it gains or loses."""
    cones.ensure_for(new or node_groups.spec_of(node.node_tree))  # rebaked if the height pixels changed
    pyramids.ensure_for(new or node_groups.spec_of(node.node_tree))
    if new is None or new == node_groups.spec_of(node.node_tree):
        return
    _swap_group(node, new)
    if new.shading_normal and not state.get("normal"):
        state["normal"] = normals.wire(tree, node, state["links"])
    elif not new.shading_normal and state.get("normal"):
        normals.unwire(tree, state)
    if not new.shading_normal and state.get("bumps"):
        bump_nodes.restore(tree, state)
    if not new.shadow and state.get("shadow"):
        shadows.unwire(tree, state)


def _update_shadow(tree, node, state, sun, opts):
    if sun is None:
        return
    if state.get("shadow") is None:
        _add_shadow(tree, node, state, opts.light, sun, opts.shadow_softness)
        return
    if opts.light is not None:
        state["shadow"]["light"] = opts.light.name
    shadows.write_light(node, sun)
    if opts.shadow_softness is not None:
        node.inputs["Shadow Softness"].default_value = opts.shadow_softness


def _update_values(tree, node, state, opts, output):
    """The UV source, Scale, Reference and the clip nodes."""
    if opts.uv_map is not None and opts.uv_map != state.get("uv_map", ""):
        _set_uv_source(tree, node, state, opts.uv_map)
    if opts.scale is not None:
        node.inputs["Scale"].default_value = opts.scale
    if opts.reference is not None:
        node.inputs["Reference"].default_value = opts.reference
    if output is not None:
        state["clip"] = clip.add(tree, output, node, state["links"])
        state["clip_link"] = state["links"][-1]
        state["nodes"] += state["clip"]
    elif opts.clip_edges is False and state.get("clip"):
        clip.remove(tree, state)


def merged_spec(node, state, changes):
    """The GroupSpec that update(**changes) builds: the node's current settings with `changes` on top
    (a method change without refine_steps takes the method's default). Reads only."""
    old = node_groups.spec_of(node.node_tree)
    kwargs = {
        k: getattr(old, k)
        for k in (
            "method",
            "layers",
            "adaptive",
            "min_layers",
            "max_layers",
            "refine_steps",
            "units",
            "shading_normal",
            "curvature",
            "shadow",
            "shadow_steps",
            "loop",
        )
    }
    h = old.height
    kwargs.update(
        channel=h.channel,
        convention=h.convention,
        invert=h.invert,
        interpolation=h.interpolation,
        extension=h.extension,
        uv_map=state.get("uv_map", ""),
    )
    if "method" in changes and "refine_steps" not in changes:
        kwargs["refine_steps"] = None
    if "shadow" in changes and "shadow_steps" not in changes:
        if bool(old.shadow) != bool(groups.shadow_mode(changes["shadow"])):
            kwargs["shadow_steps"] = None  # turned on: the default count; turned off: 0
    kwargs.update(changes)
    height = kwargs.pop("height", None) or groups.current_height(node.node_tree)
    if height is None and h.image:
        raise ParallaxError(
            "the height image {!r} of {!r} is gone from the file; pass height= another image".format(
                h.image, node.id_data.name
            )
        )
    return groups.make_spec(kwargs.pop("method"), kwargs.pop("layers"), height, **kwargs), height


def use_true_displacement(material, enabled=True, dicing_rate=None):
    """Switch `material` between parallax and true displacement of the same height, units and values.

    On: the group passes its UV through (its Parallax input is 0, so Cycles compiles the trace away),
    and a Displacement node fed by the same height source drives the Material Output's Displacement,
    with displacement_method DISPLACEMENT. dicing_rate (pixels) also gives every mesh object using the
    material a last adaptive-subdivision modifier ("Parallax Dicing"), since displacement needs geometry.
    Off: everything it added is removed and every link and setting it changed is restored.
    Needs physical units (OBJECT or WORLD)."""
    record.editable_tree(material)
    enabled = flag("enabled", enabled)
    node = _require_node(material)
    tree = material.node_tree
    state = record.load(material)
    record.sync_node_name(state, node)
    dicing_rate = displacement.check_dicing_rate(dicing_rate)
    if projection_box.is_box(state):  # projection branch: three traces, the Box texture's own height
        return projection_box.true_displacement(material, tree, node, state, enabled, dicing_rate)
    if enabled:
        displacement.check_can_switch_on(material, tree, node.node_tree)
        legacy = merged_spec(node, state, {}) if groups.is_untagged(node.node_tree) else None
        groups.upgrade_groups()
        if legacy is not None:  # re-keyed by the image's tag first (see update), so the path reads it
            _swap_group(node, groups.tagged(*legacy))
        per_engine = per_engine_layers.take_out(tree, state)  # rebuilt after, on the switched network
        if state.get("displacement"):
            displacement.switch_off(material, tree, state)
        displacement.switch_on(material, tree, node, state, dicing_rate)
        per_engine_layers.add(tree, node, state, per_engine)
    elif state.get("displacement"):
        per_engine = per_engine_layers.take_out(tree, state)
        displacement.switch_off(material, tree, state)
        per_engine_layers.add(tree, node, state, per_engine)
    record.save(material, state)
    if state.get("projection"):  # projection branch: the Object offset follows the Parallax switch
        projection.sync(material, state)
    return node


def fix_bumps(material):
    """Replace every Bump node whose Height depends on the traced UV (Cycles runs the whole trace three
    times for it) by the group's Normal output: shading_normal is turned on and the shader Normal inputs
    the Bumps fed read the relief's normal at the traced UV instead (4 more height reads in place of
    two more traces). Only Bumps that read the parallax's own height map; remove() relinks them.
    Returns the Bumps' names."""
    node = _require_node(material)
    tree = material.node_tree
    names = bump_nodes.check_fixable(material, tree, node)
    state = record.load(material)
    was_on = node_groups.spec_of(node.node_tree).shading_normal
    freed_links = []
    freed = bump_nodes.unlink(tree, names, freed_links)
    if was_on:  # update() wires only when it turns the output on
        for socket in freed:
            entry = record.link_record(socket, None)
            state.setdefault("normal", []).append(entry)
            state["links"].append(entry)
            tree.links.new(node.outputs["Normal"], socket)
    record.save(material, state)
    update(material, shading_normal=True)  # also rebuilds a rays= copy from the rewired network
    state = record.load(material)
    state["links"] += freed_links  # after the Normal's records, so remove() ends on the Bumps' links
    record.save(material, state)
    return names


def update_shadow_light(material, scene=None):
    """Write the direction of the Sun `material`'s shadow follows (recorded at apply / update, else the
    scene's strongest) into its group's Light input; True if it changed. The handlers call this for
    every shadowed material when the scene changes or the frame moves. ParallaxError if the material
    has no shadow or the scene has no such Sun."""
    record.editable_tree(material)
    node = _require_node(material, repairable=False)
    state = record.load(material)
    if state.get("shadow") is None:
        raise ParallaxError(
            "material {!r} has no shadow; use api.update(material, shadow='HARD')".format(material.name)
        )
    sun = shadows.require_sun(state["shadow"].get("light", ""), scene or bpy.context.scene, material)
    return shadows.write_light(node, sun)


def _check_shadow(material, tree, mode, light, name=None):
    """Validate a shadow's light and surface before anything changes; returns its Sun."""
    if mode:
        name = shadows.check_light(light) if light is not None or name is None else name
        sun = shadows.require_sun(name, bpy.context.scene, material)
        shadows.check_surface(tree)
        return sun
    return None


def _add_shadow(tree, node, state, light, sun, shadow_softness):
    added = shadows.wire(tree, node, state["links"])
    state["nodes"] += added
    state["shadow"] = {"nodes": added, "link": state["links"][-1], "light": light.name if light is not None else ""}
    shadows.write_light(node, sun)
    # A group rebuilt in place gives the node its new sockets at 0, not at the interface's default:
    # without this, a shadow turned on by update() would be SOFT with Softness 0 (never dark).
    default = node_groups.spec.DEFAULT_SHADOW_SOFTNESS
    node.inputs["Shadow Softness"].default_value = default if shadow_softness is None else shadow_softness


def has_displacement_node(material):
    """Whether a Displacement node feeds the material's active output (what from_displacement reads)."""
    try:
        return reading.has_displacement_node(record.material_tree(material))
    except ParallaxError:
        return False


def _projection_layout(tree, from_displacement, height):
    """The projection.Layout to trace, when the height is the Displacement node's (taken from it, or given
    as its texture or image) and reads Object / Generated coordinates or Box projection; None: the UV
    path goes on (and refuses what layout.coordinates cannot trace, with its reason)."""
    if not from_displacement:
        try:
            layout = projection.detect(tree)
        except ParallaxError:
            return None
        if layout is None or layout.source is not None or height not in (layout.height, layout.height.image):
            return None  # a chain's bare image: the UV path refuses it (_check_chain_kept)
        return layout
    return projection.detect(tree)


def _require_node(material, repairable=True):
    record.material_tree(material)
    record.load(material)
    node = parallax_node(material)
    if node is None or node_groups.spec_of(getattr(node, "node_tree", None)) is None:
        raise ParallaxError(
            "the parallax node of {!r} was deleted or replaced; run api.remove() to clean up".format(material.name)
        )
    if repairable and not node_groups.is_intact(node.node_tree):  # the next write rebuilds it, height permitting
        displacement.check_height_exists(material, node.node_tree)
    return node


def _height_texture(tree, height):
    """The Image Texture of `tree` that reads the height: the node given, else the one with the height
    image that feeds the most (a Displacement or Bump first), else None (a node group, or an image no
    texture of the tree shows: the plain UV is traced)."""
    height = getattr(height, "image_node", height)  # a height chain (api/height_chain.py): its texture
    if isinstance(height, bpy.types.ShaderNodeTexImage):
        return height if height.id_data == tree else None
    if not isinstance(height, bpy.types.Image):
        return None
    textures = [n for n in tree.nodes if n.bl_idname == "ShaderNodeTexImage" and n.image == height]
    if not textures:
        return None

    def rank(texture):
        feeds = [link.to_node.bl_idname for out in texture.outputs for link in out.links]
        return ("ShaderNodeDisplacement" in feeds or "ShaderNodeBump" in feeds, bool(feeds))

    return max(textures, key=rank)


def _check_chain_kept(tree, height):
    """height= the image a Displacement node reads through a ColorRamp, Math...: tracing the bare image
    would silently drop them (issue 17), so it is refused with the way to keep them."""
    image = _image_of(height)
    through = reading.chain_bypassed(tree, image)
    if through:
        raise ParallaxError(
            "the Displacement node reads {!r} through {}, which shape the height; height={!r} alone would "
            "trace the image without them: pass from_displacement=True (the chain is traced too; in the "
            "panel leave Height Image empty), or height= a node group (UV in, value out)".format(
                image.name, ", ".join(map(repr, through)), image.name
            )
        )


def _image_of(height):
    height = getattr(height, "image_node", height)  # a height chain: the image it reads
    if isinstance(height, bpy.types.ShaderNodeTexImage):
        return height.image
    return height if isinstance(height, bpy.types.Image) else None


def _uv_source(tree, uv_map):
    """A UV Map node for `uv_map`, or a Texture Coordinate node for the active map ("")."""
    source = tree.nodes.new("ShaderNodeUVMap" if uv_map else "ShaderNodeTexCoord")
    if uv_map:
        source.uv_map = uv_map
    return source


def _swap_group(node, spec):
    """Point `node` at the group for `spec`: an existing one, else this one rebuilt in place when no
    other material uses it, else a new one (other materials keep what they had). The node's input
    values are kept by name, and inputs the new group adds start at its interface's defaults: Blender
    matches sockets by identifier, and a group that gains inputs (the shadow's Light and Softness) can
    hand Scale's identifier to another socket, leaving Scale at 0 (measured, Blender 5.0)."""
    kept = {i.name: _value(i) for i in node.inputs if hasattr(i, "default_value")}
    dropped = groups.used_groups([node.node_tree])
    existing = node_groups.find(spec)
    if existing is not None:
        node.node_tree = existing
    elif node.node_tree.users > 1:
        node.node_tree = groups.build(spec)
    else:
        groups.build(spec, group=node.node_tree)
    defaults = {i.name: i.default_value for i in node.node_tree.interface.items_tree if _is_input(i)}
    for socket in node.inputs:
        if hasattr(socket, "default_value"):
            value = kept.get(socket.name, defaults.get(socket.name))
            if value is not None:
                socket.default_value = value
    groups.purge(dropped)


def _value(socket):
    value = socket.default_value
    return tuple(value) if hasattr(value, "__len__") else value


def _is_input(item):
    return item.item_type == "SOCKET" and item.in_out == "INPUT" and hasattr(item, "default_value")


def _set_uv_source(tree, node, state, uv_map):
    """Replace the group's UV source node with one for `uv_map` ("" = Texture Coordinate UV)."""
    old = node.inputs["UV"].links[0].from_node if node.inputs["UV"].is_linked else None
    name, location = (old.name, old.location.copy()) if old is not None else ("Parallax UV", node.location)
    if old is not None and old.name in state["nodes"]:
        tree.nodes.remove(old)
    source = _uv_source(tree, uv_map)
    source.name = source.label = name
    source.location = location
    tree.links.new(source.outputs["UV"], node.inputs["UV"])
    if source.name not in state["nodes"]:
        state["nodes"].append(source.name)
    state["uv_map"] = uv_map
