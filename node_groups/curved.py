"""Curved relief mapping (GroupSpec.curvature): the trace follows the ray's depth below the curved
surface instead of its depth below the tangent plane (after Oliveira and Policarpo 2005, to second order).

With kappa the surface's normal curvature along the view's tangential direction (positive where the
surface falls away from the viewer) and s = t - Reference the ray's depth below the shading point's
tangent plane, in units of Scale:
- the ray's depth below the curved surface is t - K Scale s^2 (the surface drops kappa x^2 / 2 at a
  tangential distance x);
- the ray point reads the UV uv_flat(t) - P M Scale s^2, since the normals the relief is displaced
  along diverge (the UV under a point at depth z is stretched by 1 + kappa z).
K and M per unit of Scale come from surface_bend. With K = M = 0 every extra term is an exact zero
(x * -0 + y = y), so the curved groups then compute bit for bit what the flat ones do.
Each part mirrors a function of parallax_addon/numpy_parallax.py, op for op.
"""

from . import parts, trees

_STEP_IO = [
    ("UV", "VECTOR", None),
    ("T", "FLOAT", 0.0),
    ("D", "FLOAT", 0.0),
    ("Prev", "FLOAT", 0.0),
    ("Q", "FLOAT", 0.0),  # (T - Reference)^2
]
_BEND = [("NegK", "FLOAT", 0.0), ("NegPM", "VECTOR", None), ("Reference", "FLOAT", 0.0)]
_STEP_CONST = [("LD", "FLOAT", 0.0), ("NegDelta", "VECTOR", None)] + _BEND


def surface_bend(units):
    """K and M per unit of Scale (see the module docstring) and the curvature kappa (1/m) along the
    view, from the gradient of the smooth world normal (three Bump nodes fed with its components,
    as surface_view derives the UV gradients; Cycles and EEVEE alike):
    kappa |Vt|^2 = Vt . (J Vt), J the normal's surface Jacobian, Vt = V - vz W the view's part in
    the tangent plane, vz = V.Ng / (Ng.W); K = kappa |Vt|^2 / (2 vz^2 (Ng.W)), M = kappa (Ng.W)."""

    def build(t):
        t.at(0, 0)
        geo = t.add("ShaderNodeNewGeometry")
        incoming, ng = geo.outputs["Incoming"], geo.outputs["True Normal"]
        coords = t.add("ShaderNodeTexCoord")
        to_world = t.add("ShaderNodeVectorTransform", vector_type="NORMAL", convert_from="OBJECT", convert_to="WORLD")
        t.set(to_world.inputs[0], coords.outputs["Normal"])
        # The smooth normal twice over: Cycles' Bump differentiates Texture Coordinate > Normal (it
        # re-evaluates it at the offsets) and holds Geometry > Normal constant, EEVEE's Bump the other
        # way round (measured, Blender 5.0), so the gradient of the sum is the normal's in both.
        both = t.vmath("ADD", to_world.outputs[0], geo.outputs["Normal"])
        grads = parts.surface_gradients(t, tuple(t.separate(both))[:3], ng)
        t.at(4, 0)
        w = parts.displacement_direction(t, geo, units)
        t.at(5, 0)
        n_w = t.vmath("DOT_PRODUCT", ng, w)
        vz = t.math("DIVIDE", t.vmath("DOT_PRODUCT", incoming, ng), n_w)
        t.at(6, 0)
        vt = t.vmath("MULTIPLY_ADD", w, t.math("MULTIPLY", vz, -1.0), incoming)
        t.at(7, 0)
        jv = t.combine(*(t.vmath("DOT_PRODUCT", g, vt) for g in grads))
        t.at(8, 0)
        kk = t.vmath("DOT_PRODUCT", vt, jv)
        kappa = t.math("DIVIDE", kk, t.vmath("DOT_PRODUCT", vt, vt))
        t.at(9, 0)
        k = t.math("DIVIDE", kk, t.math("MULTIPLY", t.math("MULTIPLY", vz, vz), t.math("MULTIPLY", n_w, 2.0)))
        m = t.math("MULTIPLY", kappa, n_w)
        t.output(10, K=k, M=m, Curvature=kappa)

    return trees.ensure_group(
        "surface_bend",
        {"units": units},
        f".PX Surface Bend {units.title()}",
        inputs=[],
        outputs=[("K", "FLOAT", None), ("M", "FLOAT", None), ("Curvature", "FLOAT", None)],
        build=build,
    )


def _bent(t, neg_pm, uv, s_sq):
    """The ray point's UV: uv + NegPM * s^2."""
    return t.vmath("MULTIPLY_ADD", neg_pm, s_sq, uv)


def layer_step(sampler):
    """parts.layer_step with the depth below the curved surface: active while T - K s^2 < D, and the
    read at the bent UV. Q carries s^2 = (T - Reference)^2 of the current T."""

    def build(t):
        t.at(0, 0)
        below = t.math("MULTIPLY_ADD", t.i("Q"), t.i("NegK"), t.i("T"))
        active = t.math("LESS_THAN", below, t.i("D"))
        t.at(1, 0)
        uv = t.vmath("MULTIPLY_ADD", t.i("NegDelta"), active, t.i("UV"))
        depth_t = t.math("MULTIPLY_ADD", t.i("LD"), active, t.i("T"))
        prev = t.mix_float(active, t.i("Prev"), t.i("D"))
        t.at(2, 0)
        s = t.math("SUBTRACT", depth_t, t.i("Reference"))
        q = t.math("MULTIPLY", s, s)
        t.at(3, 0)
        d = t.group(sampler, _bent(t, t.i("NegPM"), uv, q)).outputs[0]
        t.output(4, UV=uv, T=depth_t, D=d, Prev=prev, Q=q)

    return trees.ensure_group(
        "curved_layer_step",
        {"sampler": sampler[trees.KEY_PROP]},
        ".PX Curved Layer Step",
        inputs=_STEP_IO + _STEP_CONST,
        outputs=_STEP_IO,
        build=build,
    )


def layer_chunk(step, count):
    """`count` curved layer steps in a row (parts.layer_chunk with the curved step's sockets)."""
    return parts.layer_chunk(step, count, _STEP_IO, _STEP_CONST, "curved_layer_chunk", ".PX Curved Layers")


def refine_step(sampler, kind):
    """parts.refine_step on the curved ray: the gap is T - K s^2 - depth at the bent UV."""

    def build(t):
        ta, ga, tb, gb = (t.i(n) for n, _, _ in parts._BRACKET)
        t.at(0, 0)
        if kind == "relief":
            tm = t.math("MULTIPLY", t.math("ADD", ta, tb), 0.5)
        else:
            w = parts.bracket_weight(t, ga, gb)
            tm = t.math("MULTIPLY_ADD", t.math("SUBTRACT", tb, ta), w, ta)
        t.at(1, 0)
        uv = t.vmath("MULTIPLY_ADD", t.i("NegP"), tm, t.i("Start"))
        s = t.math("SUBTRACT", tm, t.i("Reference"))
        q = t.math("MULTIPLY", s, s)
        t.at(2, 0)
        d = t.group(sampler, _bent(t, t.i("NegPM"), uv, q)).outputs[0]
        gm = t.math("SUBTRACT", t.math("MULTIPLY_ADD", q, t.i("NegK"), tm), d)
        above = t.math("LESS_THAN", gm, 0.0)
        t.at(3, 0)
        t.output(
            4,
            Ta=t.mix_float(above, ta, tm),
            Ga=t.mix_float(above, ga, gm),
            Tb=t.mix_float(above, tm, tb),
            Gb=t.mix_float(above, gm, gb),
        )

    return trees.ensure_group(
        "curved_refine_step",
        {"kind": kind, "sampler": sampler[trees.KEY_PROP]},
        f".PX Curved {kind.title()} Step",
        inputs=parts._BRACKET + parts._RAY + _BEND,
        outputs=parts._BRACKET,
        build=build,
    )


def _square_from(t, x, ref):
    """(x - ref)^2."""
    s = t.math("SUBTRACT", x, ref)
    return t.math("MULTIPLY", s, s)


def parts_for(spec, sampler):
    """(bend, chunks by size, refiner or None): the groups trace() uses."""
    step = layer_step(sampler)
    full, rest = divmod(spec.steps, parts.CHUNK)
    chunks = {count: layer_chunk(step, count) for count in {parts.CHUNK if full else 0, rest} - {0}}
    refiner = refine_step(sampler, spec.method) if spec.method in ("relief", "secant") and spec.refine_steps else None
    return surface_bend(spec.units), chunks, refiner


def ray_length(t, k):
    """Where the layers end: the t at which the ray is depth 1 below the curved surface,
    t - k t^2 = 1, so 2 / (1 + sqrt(1 - 4k)) (exactly 1 at k = 0); for k > 1/4 the ray never gets
    that deep and turns back up at t = 1 / (2k), where it leaves the relief's shell."""
    root = t.math("SQRT", t.math("MAXIMUM", t.math("MULTIPLY_ADD", k, -4.0, 1.0), 0.0))
    return t.math(
        "MINIMUM",
        t.math("DIVIDE", 2.0, t.math("ADD", 1.0, root)),
        t.math("DIVIDE", 0.5, t.math("MAXIMUM", k, 0.25)),
    )


def trace(t, spec, sampler, groups, col, start, p, n, ref, scale, end):
    """The layered trace of methods._build_top on the curved ray, from the ray start and the layer
    count n on; ends in end(col, uv, depth, inside) as the flat one does, with inside = 0 where the
    ray is still above the relief when the layers end: it left the shell (numpy_parallax.trace with
    bend=(K, M))."""
    bend_group, chunks, refiner = groups
    t.begin_frame("Curvature along the view")
    t.at(col, 2)
    bend = t.group(bend_group)
    t.at(col + 1, 2)
    k = t.math("MULTIPLY", bend.outputs["K"], scale)
    neg_k = t.math("MULTIPLY", k, -1.0)
    neg_pm = t.vmath("SCALE", p, scale=t.math("MULTIPLY", t.math("MULTIPLY", bend.outputs["M"], scale), -1.0))
    length = ray_length(t, k)
    t.at(col + 2, 2)
    ld = t.math("DIVIDE", length, n)
    neg_delta = t.vmath("SCALE", t.vmath("DIVIDE", p, n), scale=t.math("MULTIPLY", length, -1.0))
    q0 = t.math("MULTIPLY", ref, ref)
    d0 = t.group(sampler, _bent(t, neg_pm, start, q0)).outputs[0]
    t.end_frame()
    col += 3

    t.begin_frame(f"Curved layers ({spec.steps})")
    state = [start, 0.0, d0, 0.0, q0]
    remaining = spec.steps
    while remaining:
        count = parts.CHUNK if remaining >= parts.CHUNK else remaining
        t.at(col, 0)
        node = t.group(chunks[count], *state, LD=ld, NegDelta=neg_delta, NegK=neg_k, NegPM=neg_pm, Reference=ref)
        node.label = f"Layers {spec.steps - remaining + 1}-{spec.steps - remaining + count}"
        state = list(node.outputs)
        remaining -= count
        col += 1
    t.end_frame()
    uv, depth_t, d, prev, q = state
    inside = t.math("SUBTRACT", 1.0, t.math("LESS_THAN", t.math("MULTIPLY_ADD", q, neg_k, depth_t), d))

    if spec.method == "steep":
        end(col, _bent(t, neg_pm, uv, q), depth_t, inside)
        return

    if spec.method == "pom":
        t.begin_frame("Occlusion interpolation")
        t.at(col, 0)
        prev_uv = t.vmath("SUBTRACT", uv, neg_delta)
        below = t.math("MULTIPLY_ADD", q, neg_k, depth_t)
        after = t.math("SUBTRACT", d, below)
        q_above = _square_from(t, t.math("SUBTRACT", depth_t, ld), ref)
        before = t.math(
            "MULTIPLY_ADD",
            neg_k,
            t.math("SUBTRACT", q, q_above),
            t.math("ADD", t.math("SUBTRACT", prev, below), ld),
        )
        t.at(col + 1, 0)
        weight = t.math("DIVIDE", after, t.math("SUBTRACT", after, before), clamp=True)
        one_minus = t.math("SUBTRACT", 1.0, weight)
        t.at(col + 2, 0)
        out_uv = t.vmath("MULTIPLY_ADD", prev_uv, weight, t.vmath("SCALE", uv, scale=one_minus))
        depth = t.math("MULTIPLY_ADD", t.math("SUBTRACT", depth_t, ld), weight, t.math("MULTIPLY", depth_t, one_minus))
        out_uv = _bent(t, neg_pm, out_uv, _square_from(t, depth, ref))
        t.end_frame()
        end(col + 3, out_uv, depth, inside)
        return

    t.begin_frame(f"{spec.method.title()} refinement ({spec.refine_steps})")
    t.at(col, 0)
    ta = t.math("SUBTRACT", depth_t, ld)
    ga = t.math("SUBTRACT", t.math("MULTIPLY_ADD", _square_from(t, ta, ref), neg_k, ta), prev)
    gb = t.math("SUBTRACT", t.math("MULTIPLY_ADD", q, neg_k, depth_t), d)
    neg_p = t.vmath("SCALE", p, scale=-1.0)
    bracket = [ta, ga, depth_t, gb]
    col += 1
    for k in range(spec.refine_steps):
        t.at(col, 0)
        node = t.group(refiner, *bracket, Start=start, NegP=neg_p, NegK=neg_k, NegPM=neg_pm, Reference=ref)
        node.label = f"Refine {k + 1}"
        bracket = list(node.outputs)
        col += 1
    ta, ga, tb, gb = bracket
    t.at(col, 0)
    w = parts.bracket_weight(t, ga, gb)
    t_f = t.math("MULTIPLY_ADD", t.math("SUBTRACT", tb, ta), w, ta)
    out_uv = _bent(t, neg_pm, t.vmath("MULTIPLY_ADD", neg_p, t_f, start), _square_from(t, t_f, ref))
    t.end_frame()
    end(col + 1, out_uv, t_f, inside)
