"""The max-mip method's nodes: the quadtree traversal of the baked atlas (one Closest read per step), then
the tail (a read, layered steps and secant steps on the height image) for the rays that have not hit.
Op for op parallax_addon/max_mip.trace, as unrolled step chunks or one repeat zone.

The atlas is baked by the API (api.max_mip_image) and found here by its tag: the builders never bake, so a
group is built only once its image exists. The map's size is a constant of the step's nodes: the reader
and step groups carry it in their keys, and is_intact finds a reader whose atlas changed size."""

from . import max_mip_image_of, max_mip_key, parts, trees, zones
from .spec import MAX_MIP_TAIL_LAYERS, SpecError

TOP_SIZE = 32  # parallax_addon.max_mip.TOP_SIZE: the coarsest level's cells
MIN_STEP = 1e-6  # parallax_addon.max_mip.MIN_STEP
_STATE = [("T", "FLOAT", 0.0), ("CX", "FLOAT", 0.0), ("CY", "FLOAT", 0.0), ("S", "FLOAT", 1.0), ("Done", "FLOAT", 0.0)]
_CONSTS = [(n, "FLOAT", 0.0) for n in ("S0X", "S0Y", "DX", "DY", "SX", "SY", "UX", "UY", "Reach")]


def map_size(image):
    """(W, H) of the height map an atlas image (1.5 W x H) was baked from."""
    aw, h = image.size
    return int(aw) * 2 // 3, int(h)


def reader(height):
    """Atlas UV -> (R, G, B, A): one Closest read of the atlas (level 0: a patch's four corner depths;
    above: the block's shallowest depth in all four)."""
    image = max_mip_image_of(height)
    if image is None:
        raise SpecError(
            "height image {!r} has no max-mip atlas yet; bake it with api.max_mip_image(image) "
            "(api.apply and api.update do)".format(height.image)
        )
    w, h = map_size(image)

    def build(t):
        t.at(0, 0)
        tex = t.add("ShaderNodeTexImage", image=image, interpolation="Closest", extension="EXTEND")
        t.set(tex.inputs["Vector"], t.i("UV"))
        t.at(1, 0)
        colour = tex.outputs["Color"]  # dot products pick the channels (SVM stack: see cones.reader)
        r, g, b = (t.vmath("DOT_PRODUCT", colour, axis) for axis in ((1, 0, 0), (0, 1, 0), (0, 0, 1)))
        t.output(2, R=r, G=g, B=b, A=tex.outputs["Alpha"])

    settings = {"max_mip_of": max_mip_key(height), "size": [w, h]}
    spec = ("max_mip_reader", settings, ".PX Max Mip Read", [("UV", "VECTOR", None)])
    outputs = [(c, "FLOAT", None) for c in "RGBA"]
    group = trees.ensure_group(*spec, outputs, build)
    images = [n.image for n in group.nodes if n.bl_idname == "ShaderNodeTexImage"]
    if images != [image]:  # the atlas was deleted and baked again: point the reader at the new one
        group = trees.ensure_group(*spec, outputs, build, group=group)
    return group


def reader_size(group):
    """The (W, H) a reader group was built for and the (W, H) its atlas has now (None if it has none)."""
    import json

    settings = json.loads(group[trees.SETTINGS_PROP])
    image = next((n.image for n in group.nodes if n.bl_idname == "ShaderNodeTexImage"), None)
    return tuple(settings["size"]), None if image is None else map_size(image)


def step_nodes(t, read, state, ray, w, h, top):
    """One traversal step's nodes from the current column (max_mip.step, op for op): `state` is (T, CX,
    CY, S, Done) going in, `ray` the constants (S0X, S0Y, DX, DY, SX, SY, UX, UY, Reach); returns the
    state coming out."""
    depth_t, cx, cy, s, done = state
    s0x, s0y, dx, dy, sx, sy, ux, uy, reach = ray
    m, mix = t.math, t.mix_float
    col = t.col
    leaf = m("LESS_THAN", s, 1.5)
    cells_x, cells_y = m("DIVIDE", float(w), s), m("DIVIDE", float(h), s)
    ix = m("SUBTRACT", cx, m("MULTIPLY", cells_x, m("FLOOR", m("DIVIDE", cx, cells_x))))
    iy = m("SUBTRACT", cy, m("MULTIPLY", cells_y, m("FLOOR", m("DIVIDE", cy, cells_y))))
    t.at(col + 1, 0)
    u = m("DIVIDE", m("ADD", m("ADD", m("MULTIPLY", m("SUBTRACT", 1.0, leaf), float(w)), ix), 0.5), 1.5 * w)
    row = m("MAXIMUM", m("SUBTRACT", float(h), m("DIVIDE", 2.0 * h, s)), 0.0)
    v = m("DIVIDE", m("ADD", m("ADD", row, iy), 0.5), float(h))
    t.at(col + 2, 0)
    fetch = t.group(read, t.combine(u, v, 0.0))
    r, g, b, a = (fetch.outputs[c] for c in "RGBA")
    t.at(col + 3, 0)
    top_depth = m("MINIMUM", m("MINIMUM", r, g), m("MINIMUM", b, a))
    tx = m("DIVIDE", m("SUBTRACT", m("MULTIPLY", m("ADD", cx, ux), s), s0x), dx)
    ty = m("DIVIDE", m("SUBTRACT", m("MULTIPLY", m("ADD", cy, uy), s), s0y), dy)
    exit_x = m("SUBTRACT", 1.0, m("LESS_THAN", ty, tx))
    t_exit = m("MINIMUM", tx, ty)
    t.at(col + 4, 0)  # the leaf's patch quadratic
    fx = m("SUBTRACT", m("ADD", m("MULTIPLY", dx, depth_t), s0x), cx)
    fy = m("SUBTRACT", m("ADD", m("MULTIPLY", dy, depth_t), s0y), cy)
    bu, bv = m("SUBTRACT", g, r), m("SUBTRACT", b, r)
    e = m("SUBTRACT", m("SUBTRACT", a, g), bv)
    eu = m("ADD", m("MULTIPLY", e, fy), bu)
    ev = m("ADD", m("MULTIPLY", e, fx), bv)
    t.at(col + 5, 0)
    h0 = m("ADD", m("ADD", m("MULTIPLY", eu, fx), r), m("MULTIPLY", bv, fy))
    h1 = m("ADD", m("MULTIPLY", dx, eu), m("MULTIPLY", dy, ev))
    exy = m("MULTIPLY", m("MULTIPLY", e, dx), dy)
    qb = m("SUBTRACT", 1.0, h1)
    qc = m("SUBTRACT", depth_t, h0)
    t.at(col + 6, 0)
    disc = m("ADD", m("MULTIPLY", m("MULTIPLY", exy, 4.0), qc), m("MULTIPLY", qb, qb))
    den = m("ADD", qb, m("SQRT", m("MAXIMUM", disc, 0.0)))
    tau = m("DIVIDE", m("MULTIPLY", qc, -2.0), den)
    inside = m("SUBTRACT", 1.0, m("LESS_THAN", qc, 0.0))
    span = m("SUBTRACT", t_exit, depth_t)
    t.at(col + 7, 0)
    ok = m("MULTIPLY", m("SUBTRACT", 1.0, m("LESS_THAN", disc, 0.0)), m("GREATER_THAN", den, 0.0))
    root = m("MULTIPLY", ok, m("SUBTRACT", 1.0, m("GREATER_THAN", tau, span)))
    hit = m("MULTIPLY", leaf, m("MAXIMUM", inside, root))
    t_hit = m("ADD", m("MULTIPLY", m("MAXIMUM", tau, 0.0), m("SUBTRACT", 1.0, inside)), depth_t)
    t.at(col + 8, 0)  # an inner node: down to its top plane, into the child there
    descend = m("MULTIPLY", m("SUBTRACT", 1.0, leaf), m("SUBTRACT", 1.0, m("LESS_THAN", t_exit, top_depth)))
    t_down = m("MAXIMUM", depth_t, top_depth)
    half = m("MULTIPLY", s, 0.5)
    children = []
    for d, s0, c in ((dx, s0x, cx), (dy, s0y, cy)):
        lo = m("MULTIPLY", c, 2.0)
        at = m("FLOOR", m("DIVIDE", m("ADD", m("MULTIPLY", d, t_down), s0), half))
        children.append(m("MINIMUM", m("MAXIMUM", at, lo), m("ADD", lo, 1.0)))
    t.at(col + 9, 0)  # or across the exit boundary, and up a level well above the plane
    nx = m("ADD", m("MULTIPLY", sx, exit_x), cx)
    ny = m("ADD", m("MULTIPLY", sy, m("SUBTRACT", 1.0, exit_x)), cy)
    px, py = m("FLOOR", m("MULTIPLY", nx, 0.5)), m("FLOOR", m("MULTIPLY", ny, 0.5))
    moved = m(
        "ADD",
        m("SUBTRACT", px, m("FLOOR", m("MULTIPLY", cx, 0.5))),
        m("SUBTRACT", py, m("FLOOR", m("MULTIPLY", cy, 0.5))),
    )
    crossed = m("ABSOLUTE", moved)
    far = m("SUBTRACT", 1.0, m("LESS_THAN", m("MULTIPLY", m("SUBTRACT", top_depth, t_exit), reach), s))
    up = m("MULTIPLY", m("MULTIPLY", crossed, far), m("LESS_THAN", s, float(top)))
    t.at(col + 10, 0)
    ax, ay, a_s = mix(up, nx, px), mix(up, ny, py), mix(up, s, m("MULTIPLY", s, 2.0))
    t_across = m("MAXIMUM", t_exit, depth_t)
    t.at(col + 11, 0)
    new_t = mix(hit, mix(descend, t_across, t_down), t_hit)
    new_cx = mix(descend, mix(hit, ax, cx), children[0])
    new_cy = mix(descend, mix(hit, ay, cy), children[1])
    new_s = mix(descend, mix(hit, a_s, s), half)
    t.at(col + 12, 0)
    bottom = m("SUBTRACT", 1.0, m("LESS_THAN", new_t, 1.0))
    new_done = m("MAXIMUM", hit, bottom)
    new_t = m("MINIMUM", new_t, 1.0)
    t.at(col + 13, 0)
    return [mix(done, new, old) for old, new in zip(state, (new_t, new_cx, new_cy, new_s, new_done))]


def step(read, w, h, top):
    """One traversal step as a group (the unrolled loop's part)."""

    def build(t):
        t.at(0, 0)
        ray = [t.i(n) for n, _, _ in _CONSTS]
        state = step_nodes(t, read, [t.i(n) for n, _, _ in _STATE], ray, w, h, top)
        t.output(t.col + 1, **{n: s for (n, _, _), s in zip(_STATE, state)})

    settings = {"reader": read[trees.KEY_PROP], "size": [w, h], "top": top}
    return trees.ensure_group("max_mip_step", settings, ".PX Max Mip Step", _STATE + _CONSTS, _STATE, build)


def chunks(read, steps, w, h, top):
    """{count: chunk group} for `steps` unrolled steps (parts.CHUNK a chunk, and the rest)."""
    one = step(read, w, h, top)
    full, rest = divmod(steps, parts.CHUNK)
    return {
        count: parts.layer_chunk(one, count, _STATE, _CONSTS, kind="max_mip_chunk", name=".PX Max Mip Steps")
        for count in {parts.CHUNK if full else 0, rest} - {0}
    }


def _ray_constants(t, start, p, w, h):
    """max_mip.ray_constants: (S0X, S0Y, DX, DY, SX, SY, UX, UY, Reach) from Start and P."""
    m = t.math
    sx_, sy_, _ = t.separate(start)
    px, py, _ = t.separate(p)
    out, signs, ups, mags = [], [], [], []
    for st, n in ((sx_, w), (sy_, h)):
        out.append(m("SUBTRACT", m("MULTIPLY", st, float(n)), 0.5))
    for pc, n in ((px, w), (py, h)):
        d = m("MULTIPLY", pc, -float(n))
        up = m("SUBTRACT", 1.0, m("LESS_THAN", d, 0.0))
        sign = m("SUBTRACT", m("MULTIPLY", up, 2.0), 1.0)
        mag = m("MAXIMUM", m("ABSOLUTE", d), MIN_STEP)
        out.append(m("MULTIPLY", mag, sign))
        signs.append(sign)
        ups.append(up)
        mags.append(mag)
    return [*out, *signs, *ups, m("MAXIMUM", mags[0], mags[1])]


def _tail(t, sampler, spec, col, start, neg_p, t_low):
    """max_mip.tail from column `col`: the bracket (Ta, Ga, Tb, Gb) after its read, layers and secant
    steps; returns (hit depth, next column)."""
    m, mix = t.math, t.mix_float
    t.at(col, 0)
    ta = t_low
    ga = m("SUBTRACT", ta, t.group(sampler, t.vmath("MULTIPLY_ADD", neg_p, ta, start)).outputs[0])
    found = m("SUBTRACT", 1.0, m("LESS_THAN", ga, 0.0))
    tb, gb = mix(found, 1.0, ta), mix(found, 0.0, ga)
    dt = m("MULTIPLY", m("SUBTRACT", 1.0, ta), 1.0 / MAX_MIP_TAIL_LAYERS)
    base = ta
    for j in range(1, MAX_MIP_TAIL_LAYERS + 1):
        t.at(col + j, 0)
        tj = m("ADD", m("MULTIPLY", dt, float(j)), base)
        gj = m("SUBTRACT", tj, t.group(sampler, t.vmath("MULTIPLY_ADD", neg_p, tj, start)).outputs[0])
        newly = m("MULTIPLY", m("SUBTRACT", 1.0, found), m("SUBTRACT", 1.0, m("LESS_THAN", gj, 0.0)))
        still = m("MULTIPLY", m("SUBTRACT", 1.0, found), m("SUBTRACT", 1.0, newly))
        tb, gb = mix(newly, tb, tj), mix(newly, gb, gj)
        ta, ga = mix(still, ta, tj), mix(still, ga, gj)
        found = m("MAXIMUM", found, newly)
    col += MAX_MIP_TAIL_LAYERS + 1
    bracket = [ta, ga, tb, gb]
    unrolled = spec.refine_steps and spec.loop_used != "ZONE"
    refiner = parts.refine_step(sampler, "secant") if unrolled else None
    steps = spec.refine_steps
    bracket, col = zones.refine_chain(t, col, sampler, "secant", bracket, steps, start, neg_p, refiner, "Secant")
    ta, ga, tb, gb = bracket
    t.at(col, 0)
    w = parts.bracket_weight(t, ga, gb)
    return m("ADD", m("MULTIPLY", m("SUBTRACT", tb, ta), w), ta), col + 1


def trace(t, spec, read, sampler, col, start, p, end):
    """The traversal, the tail and the result from column `col`; calls end(col, uv, depth)."""
    image = max_mip_image_of(spec.height)
    w, h = map_size(image)
    top = int(min(TOP_SIZE, w, h))
    t.begin_frame(f"Max-mip traversal ({spec.steps})")
    t.at(col, 0)
    neg_p = t.vmath("SCALE", p, scale=-1.0)
    ray = _ray_constants(t, start, p, w, h)
    t.at(col + 1, 0)
    state = [
        0.0,
        t.math("FLOOR", t.math("DIVIDE", ray[0], float(top))),
        t.math("FLOOR", t.math("DIVIDE", ray[1], float(top))),
        float(top),
        0.0,
    ]
    col += 2
    if spec.loop_used == "ZONE":
        items = [(n, k) for n, k, _ in _STATE]
        state = zones.repeat(
            t.at(col, 0), spec.steps, items, state, lambda t, s: step_nodes(t, read, s, ray, w, h, top)
        )
        col = t.col
    else:
        groups, remaining = chunks(read, spec.steps, w, h, top), spec.steps
        consts = {n: v for (n, _, _), v in zip(_CONSTS, ray)}
        while remaining:
            count = min(parts.CHUNK, remaining)
            t.at(col, 0)
            node = t.group(groups[count], *state, **consts)
            node.label = f"Steps {spec.steps - remaining + 1}-{spec.steps - remaining + count}"
            state = list(node.outputs)
            remaining -= count
            col += 1
    t.end_frame()
    depth_t, done = state[0], state[4]
    t.begin_frame("Tail: layers and secant steps for the rays that have not hit")
    tail_t, col = _tail(t, sampler, spec, col, start, neg_p, depth_t)
    t.end_frame()
    t.at(col, 0)
    depth = t.mix_float(done, tail_t, depth_t)
    out_uv = t.vmath("MULTIPLY_ADD", neg_p, depth, start)
    end(col + 1, out_uv, depth)
