"""Node groups for parallax on Box-projected Image Textures (parallax_addon/projection_math.py is
their numpy mirror; the formulas are Cycles' svm_node_tex_image_box):

- box axis (X, Y or Z): the vector a Box texture reads -> that axis's 2D coordinates, flipped by the
  sign of the object-space normal as the Box mapping flips them; a normal parallax group traces them;
- box weights (per Blend value): the three axes' weights from an object-space normal: Texture
  Coordinate > Normal is exactly the shading normal Cycles' Box mapping uses (the relief's normal,
  which true displacement shades with, is what the parallax feeds it);
- box blend: sum of three samples (colour and alpha) by those weights, in Cycles' order.
"""

import numpy as np

from . import trees

F32 = np.float32
AXES = "XYZ"


def box_axis(axis):
    """Vector -> (u, v, 0), the coordinates the Box mapping reads on `axis`:
    X (N.x < 0 ? 1 - y : y, z), Y (N.y > 0 ? 1 - x : x, z), Z (N.z > 0 ? 1 - y : y, x)."""
    k = AXES.index(axis)

    def build(t):
        t.at(0, 0)
        co = t.separate(t.i("Vector"))
        normal = t.separate(t.add("ShaderNodeTexCoord").outputs["Normal"])
        t.at(1, 0)
        flip = t.math("LESS_THAN", normal[0], 0.0) if k == 0 else t.math("GREATER_THAN", normal[k], 0.0)
        first = co[0] if k == 1 else co[1]
        t.at(2, 0)
        u = t.mix_float(flip, first, t.math("SUBTRACT", 1.0, first))
        t.at(3, 0)
        t.output(4, UV=t.combine(u, co[0] if k == 2 else co[2], 0.0))

    return trees.ensure_group(
        "box_axis",
        {"axis": axis},
        f".PX Box Axis {axis}",
        inputs=[("Vector", "VECTOR", None)],
        outputs=[("UV", "VECTOR", None)],
        build=build,
    )


def _mix_vector(t, factor, a, b):
    node = t.add("ShaderNodeMix", data_type="VECTOR", factor_mode="UNIFORM", clamp_factor=False)
    ins = {s.identifier: s for s in node.inputs}
    t.set(ins["Factor_Float"], factor)
    t.set(ins["A_Vector"], a)
    t.set(ins["B_Vector"], b)
    return next(s for s in node.outputs if s.identifier == "Result_Vector")


def box_weights(blend):
    """The X, Y, Z weights of a Box texture with this Blend, zone by zone as Cycles tests them (the
    first zone that holds wins: so the chain of mixes applies the first test last). Every divide is
    finite: Math Divide gives 0 for x / 0, and 1 / (|N.x| + |N.y| + |N.z|) has a unit normal under it."""
    blend = F32(blend)
    limit = F32(0.5) * (F32(1) + blend)
    lim, rest_lim = float(limit), float(F32(1) - limit)

    def build(t):
        t.at(0, 0)
        a = t.vmath("ABSOLUTE", t.i("Normal"))
        t.at(1, 0)
        sx, sy, sz = t.separate(a)
        t.at(2, 0)
        inv = t.math("DIVIDE", 1.0, t.math("ADD", t.math("ADD", sx, sy), sz))
        t.at(3, 0)
        x, y, z = t.separate(t.vmath("SCALE", a, scale=inv))
        t.at(4, 0)

        def above(c, p, q):  # c > limit * (p + q)
            return t.math("GREATER_THAN", c, t.math("MULTIPLY", t.math("ADD", p, q), lim))

        corner_x = t.math("MULTIPLY", above(x, x, y), above(x, x, z))
        corner_y = t.math("MULTIPLY", above(y, x, y), above(y, y, z))
        corner_z = t.math("MULTIPLY", above(z, x, z), above(z, y, z))
        t.at(6, 0)
        if blend > 0:
            low = float(F32(0.5) * (F32(1) - blend))

            def pair(p, q):  # saturate((p / (p + q) - low) / blend)
                return t.math(
                    "DIVIDE",
                    t.math("SUBTRACT", t.math("DIVIDE", p, t.math("ADD", p, q)), low),
                    float(blend),
                    clamp=True,
                )

            def small(c, p, q):  # c < (1 - limit) * (p + q)
                return t.math("LESS_THAN", c, t.math("MULTIPLY", t.math("ADD", p, q), rest_lim))

            c1, c2, c3 = float(F32(2) - limit), float(limit - F32(1)), float(F32(2) * limit - F32(1))
            corner = [t.math("DIVIDE", t.math("ADD", t.math("MULTIPLY", c, c1), c2), c3) for c in (x, y, z)]
            w_xy, w_yz, w_xz = pair(x, y), pair(y, z), pair(x, z)
            t.at(8, 0)
            pairs = [
                (small(z, y, x), t.combine(w_xy, t.math("SUBTRACT", 1.0, w_xy), 0.0)),
                (small(x, y, z), t.combine(0.0, w_yz, t.math("SUBTRACT", 1.0, w_yz))),
                (small(y, x, z), t.combine(w_xz, 0.0, t.math("SUBTRACT", 1.0, w_xz))),
            ]
            t.at(9, 0)
            w = t.combine(*corner)
            for flag, value in reversed(pairs):
                w = _mix_vector(t, flag, w, value)
        else:
            w = (1.0, 0.0, 0.0)  # Cycles' fallback outside the corners when nothing blends
        t.at(10, 0)
        for flag, one in ((corner_z, (0.0, 0.0, 1.0)), (corner_y, (0.0, 1.0, 0.0)), (corner_x, (1.0, 0.0, 0.0))):
            w = _mix_vector(t, flag, w, one)
        t.at(11, 0)
        wx, wy, wz = t.separate(w)
        t.output(12, X=wx, Y=wy, Z=wz)

    return trees.ensure_group(
        "box_weights",
        {"blend": float(blend)},
        ".PX Box Weights",
        inputs=[("Normal", "VECTOR", None)],
        outputs=[("X", "FLOAT", None), ("Y", "FLOAT", None), ("Z", "FLOAT", None)],
        build=build,
    )


def box_blend():
    """Color = X * Color X + Y * Color Y + Z * Color Z (and Alpha likewise), added in Cycles' order."""

    def build(t):
        color, alpha = None, None
        for k, axis in enumerate(AXES):
            t.at(k, 0)
            w = t.i(axis)
            c = t.vmath("SCALE", t.i(f"Color {axis}"), scale=w)
            a = t.math("MULTIPLY", t.i(f"Alpha {axis}"), w)
            color = c if color is None else t.vmath("ADD", color, c)
            alpha = a if alpha is None else t.math("ADD", alpha, a)
        t.output(3, Color=color, Alpha=alpha)

    inputs = [(f"Color {a}", "VECTOR", None) for a in AXES] + [(f"Alpha {a}", "FLOAT", 0.0) for a in AXES]
    inputs += [(a, "FLOAT", 0.0) for a in AXES]
    return trees.ensure_group(
        "box_blend",
        {},
        ".PX Box Blend",
        inputs=inputs,
        outputs=[("Color", "VECTOR", None), ("Alpha", "FLOAT", None)],
        build=build,
    )
