"""Parallax node groups as the API hands them out: validated settings, get-or-build, and clean-up of
the groups a change left without users."""

import dataclasses
import os

import bpy

from .._deps import node_groups
from . import cones, height_chain, pyramids
from .errors import ParallaxError, depth_scale, flag, text, whole
from .image_uids import new_image_uid

DEFAULT_REFINE = node_groups.DEFAULT_REFINE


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
    shading_normal=False,
    curvature=False,
    shadow=None,
    shadow_steps=None,
    loop=None,
):
    """Validated GroupSpec from keyword settings (see build_group). Counts may be any integral number
    (17, 17.0, numpy.int64(17)); they are stored as int."""
    method, units = text("method", method, "pom"), text("units", units, "UV")
    layers, min_layers, max_layers = (
        whole("layers", layers),
        whole("min_layers", min_layers),
        whole("max_layers", max_layers),
    )
    refine_steps = whole("refine_steps", refine_steps)
    loop = check_loop(loop)
    source = height_source(height, channel, convention, invert, interpolation, extension)
    if refine_steps is None:
        refine_steps = DEFAULT_REFINE.get(method, 0)
    shadow = shadow_mode(shadow)
    shadow_steps = whole("shadow_steps", shadow_steps)
    if shadow_steps is None:
        shadow_steps = node_groups.spec.DEFAULT_SHADOW_STEPS if shadow else 0
    spec = node_groups.GroupSpec(
        method=method,
        layers=layers,
        adaptive=bool(flag("adaptive", adaptive)),
        min_layers=min_layers,
        max_layers=max_layers,
        refine_steps=refine_steps,
        units=units,
        uv_map=uv_map or "",
        height=source,
        shading_normal=shading_normal,
        curvature=curvature,
        shadow=shadow,
        shadow_steps=shadow_steps,
        loop=loop,
    )
    try:
        return spec.validate()
    except node_groups.SpecError as err:
        raise ParallaxError(str(err)) from None


def shadow_mode(value):
    """shadow= as the spec stores it: None, False or "" is off, True is HARD, else HARD or SOFT."""
    if value is None or value is False or value == "":
        return ""
    if value is True:
        return "HARD"
    if isinstance(value, str) and value.upper() in node_groups.spec.SHADOWS:
        return value.upper()
    raise ParallaxError("shadow={!r} is not supported; use None (off), 'HARD' or 'SOFT'".format(value))


def build_group(method="pom", layers=32, height=None, scale=None, **options):
    """Get or build the parallax node group; returns the bpy.types.ShaderNodeTree.

    method: parallax | offset_limited | steep | pom | relief | secant | cone | maxmip
    layers: fixed layer count (1-256), or adaptive=True with min_layers/max_layers (the tutorial's
        mix(max, min, V.z)). For cone: its steps, each one read of the height image's baked cone image
        (api.cone_image, made or rebaked here first), which bisect by themselves once one lands inside;
        it needs an image height with extension REPEAT and Linear or Closest interpolation, and takes
        no refine_steps, adaptive, curvature or shadow. For maxmip: its traversal steps, each one read
        of the height image's baked max-mip atlas (api.max_mip_image, made or rebaked here first), then
        a tail of 1 + 4 layer reads and refine_steps secant steps (default 3) for the rays the traversal
        has not finished; it needs a power-of-two image height with extension REPEAT and Linear
        interpolation, and takes no adaptive or curvature.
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
    shading_normal: True adds a Normal output, the relief's world normal at the traced UV (4 more
        height reads, central differences half a texel each side): wire it to a BSDF's Normal for the
        lighting of the relief without a normal map.
    curvature: True traces the ray's depth below the curved surface (the surface's curvature along
        the view per shading point, from the smooth normal's gradient), for curved meshes; physical
        units and a layered method only. On a flat surface it computes what the flat trace does.
    shadow: "HARD" or "SOFT" adds a Shadow output (1 lit, 0 shadowed: the relief's shadow along the
        Light input, a world-space vector toward the light) and the inputs Light and Shadow Softness
        (SOFT: how dark one unit of normalised height above the ray is); shadow_steps (default 8,
        1-48) height reads along the shadow ray. Not with curvature.
    loop: how the layer march and the refinement are built. "ZONE": one Repeat Zone each (Blender 5.0+;
        the same UVs, Cycles speed, a tree of the same size at any layer count, EEVEE compiles it
        in about a second). "UNROLL": chains of step groups, the only kind Blender 4.2-4.5 run.
        Default: default_loop(), ZONE on 5.0 and later.
    scale: if given, the default of the group's Scale input (relief depth in `units`).
    Identical settings return the same group.
    """
    spec = make_spec(method, layers, height, **options)
    if scale is not None:
        scale = depth_scale(scale)  # validated before anything is built, as apply() does
    group = build(tagged(spec, height))
    if scale is not None:
        group.interface.items_tree["Scale"].default_value = scale
    return group


def default_loop():
    """The loop new groups get when none is asked for: ZONE where this Blender has shader repeat zones
    (5.0+: same UVs and Cycles speed as UNROLL, EEVEE compiles in a fraction of the time), else UNROLL."""
    return "ZONE" if zones_supported() else "UNROLL"


def zones_supported(version=None):
    """Whether Blender `version` (a tuple; default: this one) runs shader repeat zones."""
    return tuple(version or bpy.app.version)[:3] >= node_groups.spec.ZONE_MIN_VERSION


def loop_for_target(version):
    """The loop for groups that must open in Blender `version` (a tuple such as (4, 2) or (5, 0, 1),
    or a string "4.2"): UNROLL below 5.0, else ZONE. The rule the batch and library commands follow."""
    if isinstance(version, str):
        try:
            version = tuple(int(part) for part in version.split("."))
        except ValueError:
            raise ParallaxError(
                "target Blender version {!r} is not a version; write it as 4.2, 4.5 or 5.0".format(version)
            ) from None
    version = tuple(version) + (0,) * (3 - len(tuple(version)))
    if version[:2] < (4, 2):
        raise ParallaxError("target Blender {} is older than 4.2, the oldest this add-on supports".format(version))
    return "ZONE" if zones_supported(version) else "UNROLL"


def check_loop(loop):
    """`loop` checked against this Blender (None: default_loop())."""
    if loop is None:
        return default_loop()
    loops = node_groups.LOOPS
    if loop not in loops:
        raise ParallaxError("loop={!r} is not supported; use one of {}".format(loop, ", ".join(map(repr, loops))))
    if loop == "ZONE" and not zones_supported():
        raise ParallaxError(
            "loop='ZONE' needs Blender 5.0 or later (shader repeat zones); this is Blender {}: "
            "use loop='UNROLL'".format(bpy.app.version_string)
        )
    return loop


def build(spec, group=None):
    """node_groups.build with its errors as ParallaxError; the cone method's image or the max-mip
    method's atlas baked first."""
    cones.ensure_for(spec)
    pyramids.ensure_for(spec)
    try:
        return node_groups.build(spec, group=group)
    except node_groups.SpecError as err:
        raise ParallaxError(str(err)) from None


def group_spec(group):
    """The GroupSpec a parallax group was built from."""
    spec = node_groups.spec_of(group)
    if spec is None:
        raise ParallaxError("node tree {!r} is not a parallax group".format(getattr(group, "name", group)))
    return spec


def upgrade_groups():
    """Rebuild in place every parallax group saved by an older version of the add-on, or missing an
    internal group deleted by hand, and, in a Blender without shader repeat zones (4.x), every zone
    group a 5.0 file brought, as unrolled (links and values are kept); returns their names. The one
    place stale groups are upgraded: on file load (a load_post handler) and before an API call changes
    a material. Linked (library) groups cannot be rebuilt: they are left as they are (a zone group
    from a library then traces nothing in 4.x; export the library for the 4.x target instead)."""
    zones = zones_supported()
    stale = []
    for group in bpy.data.node_groups:
        spec = node_groups.spec_of(group)
        if spec is None:
            continue
        if spec.loop_used == "ZONE" and not zones:  # a dynamic (EEVEE) copy too: at the constant count
            spec = dataclasses.replace(spec, loop="UNROLL", dynamic=False)
        elif node_groups.is_current(group) and node_groups.is_intact(group):
            continue
        stale.append((group, spec))
    for group, spec in stale:
        if group.library is None and height_datablock(spec.height) is not None:
            build(spec, group=group)
        # else its height source is gone and it cannot be rebuilt: left as it is, and a call on a
        # material that uses it refuses clearly (materials._require_node) instead of every call failing
    return [g.name for g, _ in stale]


def _sampled(uid):
    """The image that the height samplers built for image tag `uid` read, or None."""
    for group in bpy.data.node_groups:
        spec = node_groups.sampler_source(group)
        if spec is not None and spec.image_uid == uid:
            images = [n.image for n in group.nodes if n.bl_idname == "ShaderNodeTexImage" and n.image]
            if images:
                return images[0]
    return None


def rebuild_for_target(version):
    """Rebuild in place, unrolled, every local parallax group whose loop Blender `version` cannot run
    (loop_for_target: zone groups for a 4.x target; links and values kept); returns their names.
    What the batch and library commands do before saving a file for that Blender. Groups linked from
    a library are left alone (their own file decides)."""
    loop = loop_for_target(version)
    changed = []
    for group in list(bpy.data.node_groups):
        spec = node_groups.spec_of(group)
        if spec is None or group.library is not None or loop == "ZONE" or spec.loop_used == "UNROLL":
            continue
        # the EEVEE output's dynamic copy too: unrolled, it runs the constant max count as Cycles does
        build(dataclasses.replace(spec, loop="UNROLL", dynamic=False), group=group)
        changed.append(group.name)
    return changed


def used_groups(trees):
    """Every generated group the given trees use, themselves included, before a change drops them:
    what purge() may remove afterwards."""
    found, todo = [], [t for t in trees if t is not None]
    while todo:
        tree = todo.pop()
        if tree in found or not node_groups.is_generated(tree):
            continue
        found.append(tree)
        todo += [n.node_tree for n in tree.nodes if n.bl_idname == "ShaderNodeGroup" and n.node_tree is not None]
    return found


def purge(candidates):
    """Remove those of `candidates` (from used_groups) that no longer have any user. Groups the call did
    not orphan, such as one a script built with build_group for later, are left alone."""
    names = {g.name_full for g in candidates}
    images = {n.image.name_full for g in candidates for n in g.nodes if n.bl_idname == "ShaderNodeTexImage" and n.image}
    while True:
        unused = [g for g in bpy.data.node_groups if g.name_full in names and g.users == 0]
        if not unused:
            break
        for g in unused:
            names.discard(g.name_full)
            bpy.data.node_groups.remove(g)
    # By name, looked up after each purge: one removes what the next would otherwise touch (a removed image)
    cones.purge_unused([i for i in bpy.data.images if i.name_full in images])  # what the groups alone read
    pyramids.purge_unused([i for i in bpy.data.images if i.name_full in images])


def height_source(height, channel, convention, invert, interpolation, extension):
    """The HeightSource for an Image, an Image Texture node or a node group, checked."""
    hint = "pass height= a bpy.types.Image, an Image Texture node, or a shader node group (UV in, value out)"
    if height is None:
        raise ParallaxError("no height given; {}".format(hint))
    group = ""
    image = ""
    image_uid = ""
    chain = height if isinstance(height, height_chain.Chain) else None  # from_displacement, through nodes
    extra = {}
    node = None
    if isinstance(height, bpy.types.ShaderNodeTexImage):
        node = height
        interpolation = interpolation or height.interpolation
        extension = extension or height.extension
        height = height.image
        if height is None:
            raise ParallaxError("the Image Texture node given as height has no image; pick an image in it")
    if isinstance(height, bpy.types.Image):
        extra = tiles_or_frames(height, node)
        if not extra and (height.size[0] == 0 or height.size[1] == 0):
            raise ParallaxError(
                "height image {!r} has no pixels (missing file?); reload or repack it".format(height.name)
            )
        image = height.name
        image_uid = height.get(node_groups.IMAGE_UID_PROP, "")
    elif chain is not None:
        group = chain.group_name  # built by tagged(), in the changing phase
    elif isinstance(height, bpy.types.NodeTree):
        if height.bl_idname != "ShaderNodeTree":
            raise ParallaxError(
                "height group {!r} is a {}; it must be a shader node group".format(height.name, height.bl_idname)
            )
        sockets = [i for i in height.interface.items_tree if i.item_type == "SOCKET"]
        ins = [s for s in sockets if s.in_out == "INPUT"]
        outs = [s for s in sockets if s.in_out == "OUTPUT"]
        if not ins or ins[0].socket_type != "NodeSocketVector":
            raise ParallaxError("height group {!r} needs a vector input first (the UV); add one".format(height.name))
        if not outs or outs[0].socket_type not in ("NodeSocketFloat", "NodeSocketColor"):
            raise ParallaxError(
                "height group {!r} needs a float output first (the height); add one".format(height.name)
            )
        group = height.name
    else:
        raise ParallaxError("height is a {}; {}".format(type(height).__name__, hint))
    return node_groups.HeightSource(
        image=image,
        group=group,
        channel=channel,
        convention=convention,
        invert=bool(flag("invert", invert)),
        interpolation=interpolation or "Linear",
        extension=extension or "REPEAT",
        image_uid=image_uid,
        **extra,
    )


def tiles_or_frames(image, node):
    """The HeightSource fields of a UDIM (tiles) or an image sequence (its frame mapping: the given
    Image Texture node's, else that of the user's Image Texture nodes showing it), checked; {} for a
    plain image. A movie is refused: the numpy reference and the cone bake cannot read its frames."""
    if image.source == "MOVIE":
        raise ParallaxError(
            "height image {!r} is a movie: parallax reads heights frame by frame from image files; "
            "export the movie as an image sequence and use that".format(image.name)
        )
    if image.source == "TILED":
        try:
            return {"tiles": node_groups.image_files.tile_rect(image)}
        except node_groups.SpecError as err:
            raise ParallaxError(str(err)) from None
    if image.source != "SEQUENCE":
        return {}
    user = node.image_user if node is not None else _sequence_user(image)
    extra = {
        "frames": user.frame_duration,
        "frame_start": user.frame_start,
        "frame_offset": user.frame_offset,
        "cyclic": user.use_cyclic,
        "auto_refresh": user.use_auto_refresh,
    }
    if user.frame_duration < 1:
        raise ParallaxError("sequence image {!r}: its Image Texture plays 0 frames; set its Frames".format(image.name))
    source = node_groups.HeightSource(image=image.name, **extra)
    try:
        path = node_groups.image_files.first_frame_path(image, source)
    except node_groups.SpecError as err:
        raise ParallaxError(str(err)) from None
    if not os.path.isfile(path):
        raise ParallaxError(
            "sequence image {!r}: its first frame's file {!r} does not exist; check the file path and the "
            "Image Texture's Offset".format(image.name, path)
        )
    return extra


def _sequence_user(image):
    """The frame mapping (an ImageUser) of the user's Image Texture nodes that show the sequence
    `image`: the trace follows the frame the material shows. Refused when they disagree or none does."""
    users = [
        n.image_user
        for tree in [m.node_tree for m in bpy.data.materials if m.node_tree] + list(bpy.data.node_groups)
        if not node_groups.is_generated(tree)
        for n in tree.nodes
        if n.bl_idname == "ShaderNodeTexImage" and n.image == image
    ]
    keys = {(u.frame_duration, u.frame_start, u.frame_offset, u.use_cyclic, u.use_auto_refresh) for u in users}
    if len(keys) != 1:
        raise ParallaxError(
            "height image {!r} is an image sequence {}: pass its Image Texture node as height= (the "
            "trace reads the frame that node's Frames, Start Frame and Offset pick)".format(
                image.name, "shown with different frame settings" if keys else "that no Image Texture shows"
            )
        )
    return users[0]


def height_datablock(source):
    """The Image (by its identity tag, see node_groups.image_of) or node group a HeightSource reads, or
    None when it is gone."""
    return node_groups.image_of(source) if source.image else bpy.data.node_groups.get(source.group)


def current_height(group):
    """The height datablock a parallax group reads now: its node group; its image by tag; for a group
    built before images were tagged, the image its sampler points at (not the recorded name, which an
    append may have given to another image)."""
    source = node_groups.spec_of(group).height
    if source.group:
        return bpy.data.node_groups.get(source.group)
    if source.image_uid:
        return node_groups.image_of(source)
    return node_groups.sampled_image(group) or node_groups.image_of(source)


def is_untagged(group):
    """A group whose image source was recorded by name only (built before images were tagged)."""
    source = node_groups.spec_of(group).height
    return bool(source.image) and not source.image_uid


def tagged(spec, height):
    """`spec` with its image identified by the tag on the datablock `height` (an Image or Image Texture
    node), tagging the image first when it has no tag: a write, for the changing phase of apply /
    update / build_group. Image.copy() copies the tag too: of the images sharing one, the image the
    existing groups sample keeps it and the others get new tags. A height chain (height_chain.Chain)
    has its generated height group built here instead."""
    if isinstance(height, height_chain.Chain):
        height.ensure()
        return spec
    if isinstance(height, bpy.types.ShaderNodeTexImage):
        height = height.image
    if not isinstance(height, bpy.types.Image) or not spec.height.image:
        return spec
    prop = node_groups.IMAGE_UID_PROP
    uid = height.get(prop, "")
    sharing = [i for i in bpy.data.images if i != height and uid and i.get(prop) == uid]
    if sharing and _sampled(uid) not in (None, height):
        sharing = [height]  # another image owns the tag: this one is the copy
    if not uid:
        sharing = [height]
    for image in sharing:
        image[prop] = new_image_uid(image)
    uid = height[prop]
    if uid == spec.height.image_uid:
        return spec
    return dataclasses.replace(spec, height=dataclasses.replace(spec.height, image_uid=uid))
