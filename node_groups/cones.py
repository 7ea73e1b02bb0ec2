"""The cone method's nodes: one read of the baked cone image per step (R depth, G cone ratio), a cone
step until a read lands inside the relief, then bisection of the bracket, and the secant point of the
last bracket. Op for op parallax_addon/cone_maps.cone_trace, as unrolled step chunks or one repeat zone.

The cone image is baked by the API (api.cone_image) and found here by its tag: the builders never
bake, so a group is built only once its image exists."""

from . import cone_image_of, cone_key, parts, trees, zones
from .spec import SpecError

_STATE = [
    ("T", "FLOAT", 0.0),
    ("Ta", "FLOAT", 0.0),
    ("Ga", "FLOAT", 0.0),
    ("Tb", "FLOAT", 0.0),
    ("Gb", "FLOAT", 0.0),
    ("Found", "FLOAT", 0.0),
    ("D", "FLOAT", 0.0),
]
_CONSTS = [("Start", "VECTOR", None), ("NegP", "VECTOR", None), ("PLen", "FLOAT", 0.0)]


def reader(height):
    """UV -> (Depth, Cone): the one read of the cone image a step makes (REPEAT: the bake tiles)."""
    image = cone_image_of(height)
    if image is None:
        raise SpecError(
            "height image {!r} has no cone image yet; bake it with api.cone_image(image) "
            "(api.apply and api.update do)".format(height.image)
        )

    def build(t):
        t.at(0, 0)
        tex = t.add("ShaderNodeTexImage", image=image, interpolation=height.interpolation, extension="REPEAT")
        t.set(tex.inputs["Vector"], t.i("UV"))
        t.at(1, 0)
        # Dot products pick the channels: a Separate XYZ's unused output keeps an SVM stack slot per
        # step, and 256 steps overflow the stack (measured)
        colour = tex.outputs["Color"]
        depth, cone = (t.vmath("DOT_PRODUCT", colour, axis) for axis in ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0)))
        t.output(2, Depth=depth, Cone=cone)

    settings = {"cone_of": cone_key(height), "interpolation": height.interpolation}
    spec = ("cone_reader", settings, ".PX Cone Read", [("UV", "VECTOR", None)])
    outputs = [("Depth", "FLOAT", None), ("Cone", "FLOAT", None)]
    group = trees.ensure_group(*spec, outputs, build)
    images = [n.image for n in group.nodes if n.bl_idname == "ShaderNodeTexImage"]
    if images != [image]:  # the cone image was deleted and baked again: point the reader at the new one
        group = trees.ensure_group(*spec, outputs, build, group=group)
    return group


def step_nodes(t, read, state, start, neg_p, plen):
    """One step's nodes from the current column (cone_trace's loop body): `state` is (T, Ta, Ga, Tb, Gb,
    Found, D) going in, the result the state coming out."""
    depth_t, ta, ga, tb, gb, found, _ = state
    col = t.col
    uv = t.vmath("MULTIPLY_ADD", neg_p, depth_t, start)
    t.at(col + 1, 0)
    fetch = t.group(read, uv)
    d, c = fetch.outputs["Depth"], fetch.outputs["Cone"]
    t.at(col + 2, 0)
    g = t.math("SUBTRACT", depth_t, d)
    above = t.math("LESS_THAN", g, 0.0)
    step = t.math("MULTIPLY", t.math("DIVIDE", c, t.math("ADD", plen, c)), t.math("SUBTRACT", d, depth_t))
    t.at(col + 3, 0)
    found = t.math("MAXIMUM", found, t.math("SUBTRACT", 1.0, above))
    ta, ga = t.mix_float(above, ta, depth_t), t.mix_float(above, ga, g)
    tb, gb = t.mix_float(above, depth_t, tb), t.mix_float(above, g, gb)
    t.at(col + 4, 0)
    new_t = t.mix_float(found, t.math("ADD", depth_t, step), t.math("MULTIPLY", t.math("ADD", ta, tb), 0.5))
    return [new_t, ta, ga, tb, gb, found, d]


def step(read):
    """One cone step as a group (the unrolled loop's part)."""

    def build(t):
        t.at(0, 0)
        fixed = [t.i(n) for n, _, _ in _CONSTS]
        state = step_nodes(t, read, [t.i(n) for n, _, _ in _STATE], *fixed)
        t.output(t.col + 1, **{n: s for (n, _, _), s in zip(_STATE, state)})

    return trees.ensure_group(
        "cone_step", {"reader": read[trees.KEY_PROP]}, ".PX Cone Step", _STATE + _CONSTS, _STATE, build
    )


def chunks(read, steps):
    """{count: chunk group} for `steps` unrolled steps (parts.CHUNK a chunk, and the rest)."""
    one = step(read)
    full, rest = divmod(steps, parts.CHUNK)
    return {
        count: parts.layer_chunk(one, count, _STATE, _CONSTS, kind="cone_chunk", name=".PX Cone Steps")
        for count in {parts.CHUNK if full else 0, rest} - {0}
    }


def trace(t, spec, read, col, start, p, end):
    """The steps and the final secant point from column `col`; calls end(col, uv, depth)."""
    t.begin_frame(f"Cone steps ({spec.steps})")
    t.at(col, 0)
    neg_p = t.vmath("SCALE", p, scale=-1.0)
    plen = t.vmath("LENGTH", p)
    state = [0.0] * len(_STATE)
    col += 1
    if spec.loop_used == "ZONE":
        items = [(n, k) for n, k, _ in _STATE]
        state = zones.repeat(
            t.at(col, 0), spec.steps, items, state, lambda t, s: step_nodes(t, read, s, start, neg_p, plen)
        )
        col = t.col
    else:
        groups, remaining = chunks(read, spec.steps), spec.steps
        while remaining:
            count = min(parts.CHUNK, remaining)
            t.at(col, 0)
            node = t.group(groups[count], *state, Start=start, NegP=neg_p, PLen=plen)
            node.label = f"Steps {spec.steps - remaining + 1}-{spec.steps - remaining + count}"
            state = list(node.outputs)
            remaining -= count
            col += 1
    t.end_frame()
    _, ta, ga, tb, gb, found, d = state
    t.begin_frame("Secant point")
    t.at(col, 0)
    w = parts.bracket_weight(t, ga, gb)
    hit = t.math("MULTIPLY_ADD", t.math("SUBTRACT", tb, ta), w, ta)
    t.at(col + 1, 0)
    # No read inside: the steps closed in on a surface they never crossed; end on the last depth read.
    depth = t.mix_float(found, t.math("MAXIMUM", d, ta), hit)
    out_uv = t.vmath("MULTIPLY_ADD", neg_p, depth, start)
    t.end_frame()
    end(col + 2, out_uv, depth)
