"""Self-shadowing (GroupSpec.shadow): a ray from the traced hit toward the Light input, marched in
the trace's own frame, whose result is the group's Shadow output (1 lit, 0 shadowed). Mirrors
parallax_addon/numpy_parallax.shadow op for op.

The light vector L (world space, toward the light) is taken into the frame the view is traced in by
the Normal output's frame groups: (L.A, L.B, L.C), so its UV shift per unit of normalised depth is
L.xy / max(L.z, MIN_VIEW_Z) * Scale, exactly as the view's is. From the hit (UV, depth T) the ray rises to the top of
the relief in `shadow_steps` equal steps; each step reads the height and keeps the largest
(ray depth - relief depth) x falloff: the relief's height above the ray. HARD: shadowed where that
exceeds SHADOW_BIAS (falloff 1). SOFT: 1 - Softness x it, clamped, with a falloff from 1 at the
first step to 1/steps at the last (Tatarchuk 2006)."""

from . import parts, trees
from .spec import DEFAULT_SHADOW_SOFTNESS, MIN_VIEW_Z, SHADOW_BIAS

LIGHT_INPUT = ("Light", "VECTOR", (0.0, 0.0, 1.0))  # world space, toward the light; the API keeps it current
SOFTNESS_INPUT = ("Shadow Softness", "FLOAT", DEFAULT_SHADOW_SOFTNESS)
SHADOW_OUTPUT = ("Shadow", "FLOAT", None)
_STATE = [("UV", "VECTOR", None), ("T", "FLOAT", 0.0), ("Occ", "FLOAT", 0.0), ("F", "FLOAT", 1.0)]
_CONST = [("Delta", "VECTOR", None), ("LD", "FLOAT", 0.0), ("FD", "FLOAT", 0.0)]


def frame_for(spec):
    """The frame group whose (A, B, C) is the trace's dual basis (as the Normal output uses)."""
    return parts.tangent_frame(spec.uv_map) if spec.units == "UV" else parts.surface_frame(spec.units)


def shadow_step(sampler):
    """One step toward the light: UV += Delta, T -= LD, Occ = max(Occ, (T - depth(UV)) * F), F -= FD."""

    def build(t):
        t.at(0, 0)
        uv = t.vmath("ADD", t.i("UV"), t.i("Delta"))
        depth_t = t.math("SUBTRACT", t.i("T"), t.i("LD"))
        t.at(1, 0)
        d = t.group(sampler, uv).outputs[0]
        t.at(2, 0)
        above = t.math("MULTIPLY", t.math("SUBTRACT", depth_t, d), t.i("F"))
        t.at(3, 0)
        occ = t.math("MAXIMUM", t.i("Occ"), above)
        f = t.math("SUBTRACT", t.i("F"), t.i("FD"))
        t.output(4, UV=uv, T=depth_t, Occ=occ, F=f)

    return trees.ensure_group(
        "shadow_step",
        {"sampler": sampler[trees.KEY_PROP]},
        ".PX Shadow Step",
        inputs=_STATE + _CONST,
        outputs=_STATE,
        build=build,
    )


def trace(t, col, spec, sampler, step, uv, depth, scale):
    """Add the shadow ray from the hit (uv, depth) to tree `t` at column `col`; returns the Shadow socket."""
    t.begin_frame(f"Shadow ({spec.shadow.lower()}, {spec.shadow_steps} steps)")
    t.at(col, 8)
    if spec.units == "UV":
        frame = t.group(frame_for(spec))
    else:  # UV * Parallax, as the surface view reads it: at Parallax 0 its Bumps fold away
        frame = t.group(frame_for(spec), t.vmath("SCALE", t.i("UV"), scale=t.i("Parallax")))
    light = t.i("Light")
    t.at(col + 1, 8)
    lx, ly, lz = (t.vmath("DOT_PRODUCT", light, frame.outputs[k]) for k in ("A", "B", "C"))
    t.at(col + 2, 8)
    # L.z floored as the view's V.z is (spec.MIN_VIEW_Z): a grazing sun's shift stays bounded
    p = t.vmath("SCALE", t.vmath("DIVIDE", t.combine(lx, ly, 0.0), t.math("MAXIMUM", lz, MIN_VIEW_Z)), scale=scale)
    ld = t.math("MULTIPLY", depth, 1.0 / spec.shadow_steps)
    delta = t.vmath("SCALE", p, scale=ld)
    fd = 1.0 / spec.shadow_steps if spec.shadow == "SOFT" else 0.0
    state = [uv, depth, 0.0, 1.0]
    for k in range(spec.shadow_steps):
        t.at(col + 3 + k, 8)
        node = t.group(step, *state, Delta=delta, LD=ld, FD=fd)
        node.label = f"Shadow {k + 1}"
        state = list(node.outputs)
    occ = state[2]
    c = col + 3 + spec.shadow_steps
    t.at(c, 8)
    if spec.shadow == "HARD":
        lit = t.math("SUBTRACT", 1.0, t.math("GREATER_THAN", occ, SHADOW_BIAS))
    else:
        lit = t.math("SUBTRACT", 1.0, t.math("MULTIPLY", occ, t.i(SOFTNESS_INPUT[0]), clamp=True))
    t.at(c + 1, 8)
    shade = t.math("MULTIPLY", lit, t.math("GREATER_THAN", lz, 0.0))  # 0 when the light is below the surface
    t.end_frame()
    return shade
