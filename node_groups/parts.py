"""The shared building blocks of every parallax group, each a small reusable node group.

- tangent view: the view vector in the UV map's tangent frame (UV units);
- surface view: the view vector in the frame of the UV's surface gradient and the displacement
  direction (physical units: the Displacement node's Object or World space);
- height sampler: UV -> normalised depth (0 = top of the relief), the only place heights are read;
- layer step: one iteration of the tutorial's loop, carrying (UV, T, D, Prev) forward;
- layer chunk: a run of layer steps, so a 256-layer group holds 16 nodes instead of 256;
- refine step: one bisection (relief) or regula falsi (secant) step on the bracket around the hit;
- tangent frame / surface frame and relief normal: the Normal output (the relief's world normal at
  the traced UV, from four height reads).

Internal groups are named with a leading dot so Blender's group menus hide them.
"""

import bpy

from . import trees
from .image_files import image_of, image_size
from .spec import PROCEDURAL_NORMAL_STEP, SpecError, tile_bounds

CHUNK = 16  # layer steps per chunk group
_FRAME = [("A", "VECTOR", None), ("B", "VECTOR", None), ("C", "VECTOR", None)]

# The Normal Map node returns the world tangent and the signed bitangent exactly for rotated,
# mirrored and negatively scaled objects (tests/test_tangent_frame.py); the third colour gives its base normal.
_FRAME_COLOURS = ((1.0, 0.5, 0.5, 1.0), (0.5, 1.0, 0.5, 1.0), (0.5, 0.5, 1.0, 1.0))


def tangent_view(uv_map):
    def build(t):
        t.at(0, 0)
        incoming = t.add("ShaderNodeNewGeometry").outputs["Incoming"]
        axes = []
        t.at(1, 0)
        for colour in _FRAME_COLOURS:
            nm = t.add("ShaderNodeNormalMap", space="TANGENT", uv_map=uv_map)
            nm.inputs["Color"].default_value = colour
            axes.append(nm.outputs[0])
        t.at(2, 0)
        dots = [t.vmath("DOT_PRODUCT", incoming, axis) for axis in axes]
        t.at(3, 0)
        t.output(4, View=t.combine(*dots))

    return trees.ensure_group(
        "tangent_view",
        {"uv_map": uv_map},
        ".PX Tangent View",
        inputs=[],
        outputs=[("View", "VECTOR", None)],
        build=build,
    )


def surface_view(units):
    """View vector for physical depth: (V.grad'u, V.grad'v, V.grad'w) in the dual basis of
    (dP/du, dP/dv, W), where W is the Displacement node's direction per unit of Scale. Then
    V.xy / V.z * Scale is the UV shift per unit of normalised depth, exactly as true displacement.

    grad u and grad v come from Bump nodes fed with the UV's components: Bump returns
    normalize(N - Distance * surface_gradient(Height)), so grad = (N - Bump / (Bump.N)) / Distance.
    Cycles evaluates the Height input at the ray-differential offsets, which is exact for UVs that are
    affine per triangle, and it follows whatever feeds the UV input (Mapping nodes, stretched, rotated,
    mirrored or tiled UVs, non-uniform object scale). Nothing is stored on the mesh, so nothing goes
    stale when the mesh, its UVs or its modifiers change.
    """

    def build(t):
        uv = t.i("UV")
        t.at(0, 0)
        geo = t.add("ShaderNodeNewGeometry")
        incoming, ng = geo.outputs["Incoming"], geo.outputs["True Normal"]
        grads = _uv_gradients(t, uv, ng)
        t.at(4, 0)
        w = displacement_direction(t, geo, units)
        t.at(5, 0)
        v_n = t.vmath("DOT_PRODUCT", incoming, ng)
        vz = t.math("DIVIDE", v_n, t.vmath("DOT_PRODUCT", ng, w))
        t.at(6, 0)
        # grad' = grad - (grad.W) / (N.W) N, so that grad'.W = 0 when W leans off the normal.
        vx = t.math(
            "SUBTRACT",
            t.vmath("DOT_PRODUCT", incoming, grads[0]),
            t.math("MULTIPLY", t.vmath("DOT_PRODUCT", grads[0], w), vz),
        )
        vy = t.math(
            "SUBTRACT",
            t.vmath("DOT_PRODUCT", incoming, grads[1]),
            t.math("MULTIPLY", t.vmath("DOT_PRODUCT", grads[1], w), vz),
        )
        t.at(7, 0)
        t.output(8, View=t.combine(vx, vy, vz), Cos=v_n)

    return trees.ensure_group(
        "surface_view",
        {"units": units},
        f".PX Surface View {units.title()}",
        inputs=[("UV", "VECTOR", None)],
        outputs=[("View", "VECTOR", None), ("Cos", "FLOAT", None)],
        build=build,
    )


def _uv_gradients(t, uv, ng):
    """World surface gradients of the u and v components of `uv`, from two Bump nodes (columns 1-3)."""
    u, v, _ = t.separate(uv)
    return surface_gradients(t, (u, v), ng)


def surface_gradients(t, components, ng):
    """World surface gradients of scalar sockets, one Bump node each: Bump returns
    normalize(N - Distance * gradient), so gradient = N - Bump / (Bump.N) at Distance 1 (columns 1-3)."""
    grads = []
    for k, comp in enumerate(components):
        t.at(1, 2 * k)
        bump = t.add("ShaderNodeBump")
        t.set(bump.inputs["Height"], comp)
        t.set(bump.inputs["Normal"], ng)
        bump.inputs["Distance"].default_value = 1.0  # divided out below
        if "Filter Width" in bump.inputs:  # 4.3+: 1 pixel, the widest (most precise) difference
            bump.inputs["Filter Width"].default_value = 1.0
        t.at(2, 2 * k)
        cos = t.vmath("DOT_PRODUCT", bump.outputs[0], ng)
        t.at(3, 2 * k)
        grads.append(t.vmath("SUBTRACT", ng, t.vmath("SCALE", bump.outputs[0], scale=t.math("DIVIDE", 1.0, cos))))
    return grads


def displacement_direction(t, geo, units):
    """W: the Displacement node's direction per unit of Scale, in world space."""
    if units == "WORLD":
        return geo.outputs["Normal"]
    # OBJECT: Cycles displaces by M * normalize(M^T N), so non-uniform scale stretches depth
    to_obj = t.add("ShaderNodeVectorTransform", vector_type="NORMAL", convert_from="WORLD", convert_to="OBJECT")
    t.set(to_obj.inputs[0], geo.outputs["Normal"])
    to_world = t.add("ShaderNodeVectorTransform", vector_type="VECTOR", convert_from="OBJECT", convert_to="WORLD")
    t.set(to_world.inputs[0], t.vmath("NORMALIZE", to_obj.outputs[0]))
    return to_world.outputs[0]


def tangent_frame(uv_map):
    """The UV units' frame as world vectors: A = tangent, B = signed bitangent, C = shading normal
    (the axes tangent_view projects the view on), for the Normal output."""

    def build(t):
        t.at(0, 0)
        axes = []
        for colour in _FRAME_COLOURS:
            nm = t.add("ShaderNodeNormalMap", space="TANGENT", uv_map=uv_map)
            nm.inputs["Color"].default_value = colour
            axes.append(nm.outputs[0])
        t.output(1, A=axes[0], B=axes[1], C=axes[2])

    return trees.ensure_group(
        "tangent_frame",
        {"uv_map": uv_map},
        ".PX Tangent Frame",
        inputs=[],
        outputs=_FRAME,
        build=build,
    )


def surface_frame(units):
    """The physical units' frame as world vectors, for the Normal output: A = grad'u, B = grad'v,
    C = Ns / (Ns.W), the dual basis of (dP/du, dP/dv, W) taken with the shading normal Ns (so smooth
    meshes shade smooth; on a flat face Ns is the true normal and this is surface_view's basis).
    The relief surface P - Scale * depth * W then has the normal C + Scale * (d_u depth A + d_v depth B)."""

    def build(t):
        t.at(0, 0)
        geo = t.add("ShaderNodeNewGeometry")
        ns = geo.outputs["Normal"]
        grads = _uv_gradients(t, t.i("UV"), geo.outputs["True Normal"])
        t.at(4, 0)
        w = displacement_direction(t, geo, units)
        t.at(5, 0)
        c = t.vmath("SCALE", ns, scale=t.math("DIVIDE", 1.0, t.vmath("DOT_PRODUCT", ns, w)))
        t.at(6, 0)
        a, b = (t.vmath("SUBTRACT", g, t.vmath("SCALE", c, scale=t.vmath("DOT_PRODUCT", g, w))) for g in grads)
        t.output(7, A=a, B=b, C=c)

    return trees.ensure_group(
        "surface_frame",
        {"units": units},
        f".PX Surface Frame {units.title()}",
        inputs=[("UV", "VECTOR", None)],
        outputs=_FRAME,
        build=build,
    )


def normal_step(height):
    """The Normal output's difference step (du, dv) in UV: half a texel of the height image, so the
    difference spans one texel: at texel centres it is a normal map's central difference, between
    them the exact slope of the bilinear relief (one texel each side smooths the steep walls and lit
    the toybox close-up 1 dB worse than its normal map). PROCEDURAL_NORMAL_STEP for a node group."""
    if height.image:
        image = image_of(height)
        if image is None:
            raise SpecError("height image {!r} is not in this file; load it or pick another".format(height.image))
        w, h = image_size(image, height)  # a sequence's frame size; a UDIM's first tile
        return (0.5 / max(w, 1), 0.5 / max(h, 1))
    return (PROCEDURAL_NORMAL_STEP, PROCEDURAL_NORMAL_STEP)


def relief_normal(sampler, step):
    """Normal = normalize(C + Scale * (d_u depth * A + d_v depth * B)) at UV, with the depth's
    derivatives from central differences `step` apart (4 reads): the gradient of the relief
    w + Scale * depth(u, v) in a frame whose dual basis is (A, B, C)."""
    su, sv = step

    def build(t):
        uv, scale = t.i("UV"), t.i("Scale")
        derivs = []
        for k, offset in enumerate(((su, 0.0, 0.0), (0.0, sv, 0.0))):
            t.at(0, 2 * k)
            plus = t.group(sampler, t.vmath("ADD", uv, offset)).outputs[0]
            minus = t.group(sampler, t.vmath("SUBTRACT", uv, offset)).outputs[0]
            t.at(1, 2 * k)
            derivs.append(t.math("MULTIPLY", t.math("SUBTRACT", plus, minus), 0.5 / (su if k == 0 else sv)))
        t.at(2, 0)
        slope = t.vmath("MULTIPLY_ADD", t.i("B"), derivs[1], t.vmath("SCALE", t.i("A"), scale=derivs[0]))
        t.at(3, 0)
        n = t.vmath("MULTIPLY_ADD", slope, scale, t.i("C"))
        t.at(4, 0)
        t.output(5, Normal=t.vmath("NORMALIZE", n))

    return trees.ensure_group(
        "relief_normal",
        {"sampler": sampler[trees.KEY_PROP], "step": [su, sv]},
        ".PX Relief Normal",
        inputs=[("UV", "VECTOR", None), ("Scale", "FLOAT", 0.0)] + _FRAME,
        outputs=[("Normal", "VECTOR", None)],
        build=build,
    )


def read_height(t, height, uv, top=0.0, clamp=True):
    """Add the nodes that read one height sample at `uv` (a socket or None: the node's own default)
    to the tree `t` writes; return the output socket. The one place a map is read:
    top=0.0 gives the normalised depth the trace uses (0 = top of the relief), top=1.0 the height a
    Displacement node takes (1 = top), both clamped to [0, 1] like the numpy HeightField; clamp=False
    leaves the clamp out (HeightField.unclamped), for the layer march (see height_sampler)."""
    flip = (height.convention == "HEIGHT") != bool(height.invert)  # raw 1 is the top: depth = 1 - raw
    a, b = (-1.0, 1.0) if flip else (1.0, 0.0)
    if top:
        a, b = -a, 1.0 - b
    col = t.col
    if height.image:
        image = image_of(height)
        if image is None:
            raise SpecError("height image {!r} is not in this file; load it or pick another".format(height.image))
        tex = t.add("ShaderNodeTexImage", image=image, interpolation=height.interpolation, extension=height.extension)
        if height.tiles and uv is not None:
            uv = clamp_to_tiles(t, uv, height.tiles)
        if height.frames:
            follow_frames(tex, height)
        t.set(tex.inputs["Vector"], uv)
        if height.channel == "A":
            raw = tex.outputs["Alpha"]
        elif height.channel == "L":
            raw = tex.outputs["Color"]  # into a float socket: the implicit luminance conversion
        else:
            # A dot product picks the channel exactly; a Separate Color node would also do, but
            # Cycles keeps stack slots for its unused outputs and 128 layers overflow the SVM stack.
            t.at(col + 1, 0)
            axis = tuple(1.0 if c == height.channel else 0.0 for c in "RGB")
            raw = t.vmath("DOT_PRODUCT", tex.outputs["Color"], axis)
    else:
        source = bpy.data.node_groups.get(height.group)
        if source is None:
            raise SpecError("height node group {!r} does not exist; create it or pick another".format(height.group))
        raw = t.group(source, uv).outputs[0]
    t.at(col + 2, 0)
    return t.math("MULTIPLY_ADD", raw, a, b, clamp=clamp)


def clamp_to_tiles(t, uv, tiles):
    """`uv` clamped into the UDIM rectangle of HeightSource.tiles (spec.tile_bounds): a ray that leaves
    its tile reads the neighbouring tile, as the Image Texture and true displacement do, and one that
    leaves the rectangle reads the edge of the last tile instead of a missing one (magenta)."""
    lo, hi = tile_bounds(tiles)
    return t.vmath("MINIMUM", t.vmath("MAXIMUM", uv, (lo[0], lo[1], 0.0)), (hi[0], hi[1], 0.0))


def follow_frames(tex, height):
    """Give an Image Texture node the frame mapping of the user's sequence texture (HeightSource)."""
    user = tex.image_user
    user.frame_duration = height.frames
    user.frame_start = height.frame_start
    user.frame_offset = height.frame_offset
    user.use_cyclic = height.cyclic
    user.use_auto_refresh = height.auto_refresh


def height_sampler(height, clamp=True):
    """UV -> depth for an image or a procedural group (read_height as a group). clamp=False: the
    layer march's sampler. Its only use of a depth is `T < D` with T in [0, 1), which the clamp to
    [0, 1] cannot change, so the march reads unclamped and clamps the D and Prev it ends with
    (clamp_depth): one node fewer per layer (Cycles runs a Math node's clamp as a node of its own;
    about 6% of a layer, scripts/layer_cost.py), the same results bit for bit while T stays below 1."""

    def build(t):
        t.at(0, 0)
        t.output(3, Depth=read_height(t, height, t.i("UV"), clamp=clamp))

    settings = height.settings()
    if not clamp:  # the clamped sampler's key stays what it was
        settings["clamp"] = False
    return trees.ensure_group(
        "height_sampler",
        settings,
        ".PX Height",
        inputs=[("UV", "VECTOR", None)],
        outputs=[("Depth", "FLOAT", None)],
        build=build,
    )


def clamp_depth(t, depth):
    """A depth the unclamped sampler read, clamped to [0, 1] as read_height clamps it."""
    node = t.add("ShaderNodeClamp", clamp_type="MINMAX")
    t.set(node.inputs["Value"], depth)
    node.inputs["Min"].default_value = 0.0
    node.inputs["Max"].default_value = 1.0
    return node.outputs[0]


_STEP_IO = [("UV", "VECTOR", None), ("T", "FLOAT", 0.0), ("D", "FLOAT", 0.0), ("Prev", "FLOAT", 0.0)]
_STEP_CONST = [("LD", "FLOAT", 0.0), ("NegDelta", "VECTOR", None)]
STEP_STATE = _STEP_IO  # what a layer step carries forward, also a repeat zone's items (zones.py)


def step_nodes(t, sampler, state, ld, neg_delta):
    """The nodes of one layer step, from the tree's current column: `state` is the (UV, T, D, Prev)
    sockets going in, the result those coming out. The layer step group and the repeat zone's body
    (zones.py) are both this function."""
    uv, depth_t, d, prev = state
    col = t.col
    active = t.math("LESS_THAN", depth_t, d)
    t.at(col + 1, 0)
    new_uv = t.vmath("MULTIPLY_ADD", neg_delta, active, uv)
    new_t = t.math("MULTIPLY_ADD", ld, active, depth_t)
    new_prev = t.mix_float(active, prev, d)
    t.at(col + 2, 0)
    new_d = t.group(sampler, new_uv).outputs[0]
    return [new_uv, new_t, new_d, new_prev]


def layer_step(sampler):
    """One loop iteration. Active while the layer is above the surface (T < D); inactive is a no-op.

    uv += NegDelta * active and t += LD * active are exact for active in {0, 1}, so the carried
    state matches the tutorial's `currentTexCoords -= deltaTexCoords` bit for bit.
    """

    def build(t):
        t.at(0, 0)
        state = step_nodes(t, sampler, [t.i(n) for n, _, _ in _STEP_IO], t.i("LD"), t.i("NegDelta"))
        t.output(t.col + 1, **{n: s for (n, _, _), s in zip(_STEP_IO, state)})

    return trees.ensure_group(
        "layer_step",
        {"sampler": sampler[trees.KEY_PROP]},
        ".PX Layer Step",
        inputs=_STEP_IO + _STEP_CONST,
        outputs=_STEP_IO,
        build=build,
    )


def layer_chunk(step, count, state_io=_STEP_IO, consts=_STEP_CONST, kind="layer_chunk", name=".PX Layers"):
    """`count` layer steps in a row, one column each: the carried state `state_io` flows from step to
    step, the `consts` feed every step. The curved trace chains its own step with its own sockets."""

    def build(t):
        state = [t.i(n) for n, _, _ in state_io]
        fixed = {n: t.i(n) for n, _, _ in consts}
        for k in range(count):
            t.at(k, 0)
            node = t.group(step, *state, **fixed)
            node.label = f"Layer {k + 1}"
            state = list(node.outputs)
        t.output(count, **{n: s for (n, _, _), s in zip(state_io, state)})

    return trees.ensure_group(
        kind,
        {"step": step[trees.KEY_PROP], "count": count},
        f"{name} x{count}",
        inputs=state_io + consts,
        outputs=state_io,
        build=build,
    )


_BRACKET = [("Ta", "FLOAT", 0.0), ("Ga", "FLOAT", 0.0), ("Tb", "FLOAT", 0.0), ("Gb", "FLOAT", 0.0)]
_RAY = [("Start", "VECTOR", None), ("NegP", "VECTOR", None)]
BRACKET = _BRACKET


def bracket_weight(t, ga, gb):
    """Where the chord between (Ta, Ga) and (Tb, Gb) crosses zero, as a fraction of the bracket."""
    return t.math("DIVIDE", ga, t.math("SUBTRACT", ga, gb), clamp=True)


def refine_nodes(t, sampler, kind, bracket, start, neg_p):
    """The nodes of one refinement step from the current column: `bracket` is (Ta, Ga, Tb, Gb) going
    in, the result the bracket coming out. The refine step group and the refinement zone's body."""
    ta, ga, tb, gb = bracket
    col = t.col
    if kind == "relief":
        tm = t.math("MULTIPLY", t.math("ADD", ta, tb), 0.5)
    else:
        w = bracket_weight(t, ga, gb)
        tm = t.math("MULTIPLY_ADD", t.math("SUBTRACT", tb, ta), w, ta)
    t.at(col + 1, 0)
    uv = t.vmath("MULTIPLY_ADD", neg_p, tm, start)
    d = t.group(sampler, uv).outputs[0]
    t.at(col + 2, 0)
    gm = t.math("SUBTRACT", tm, d)
    above = t.math("LESS_THAN", gm, 0.0)
    t.at(col + 3, 0)
    return [
        t.mix_float(above, ta, tm),
        t.mix_float(above, ga, gm),
        t.mix_float(above, tm, tb),
        t.mix_float(above, gm, gb),
    ]


def refine_step(sampler, kind):
    """Split the bracket [a above, b below] at its middle (relief) or its secant root (secant)."""

    def build(t):
        t.at(0, 0)
        bracket = refine_nodes(t, sampler, kind, [t.i(n) for n, _, _ in _BRACKET], t.i("Start"), t.i("NegP"))
        t.output(t.col + 1, **{n: s for (n, _, _), s in zip(_BRACKET, bracket)})

    return trees.ensure_group(
        "refine_step",
        {"kind": kind, "sampler": sampler[trees.KEY_PROP]},
        f".PX {kind.title()} Step",
        inputs=_BRACKET + _RAY,
        outputs=_BRACKET,
        build=build,
    )
