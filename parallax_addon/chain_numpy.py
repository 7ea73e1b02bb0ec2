"""A height chain (the scalar and colour nodes between one Image Texture and a Displacement node) in
numpy, as Cycles' SVM kernel computes it. No bpy: the chain comes as the plain description that
api/height_chain.py reads from the nodes (ramps and curves as the 256-entry tables Cycles bakes).

Exact where Cycles is: the image is sampled per channel first (the interpolation the node uses) and
the chain applied to the samples, the order the render runs them in."""

import numpy as np

from . import numpy_parallax as npx
from . import ray_math

F32 = np.float32
LUMINANCE = np.asarray(ray_math.LUMINANCE, F32)  # Blender's colour to float
_FLT_EPSILON = F32(np.finfo(np.float32).eps)


class Unsupported(ValueError):
    """A node or mode of the chain this evaluator does not model (the node group still renders it)."""


def _safe_div(a, b):
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(b != 0, a / np.where(b != 0, b, 1), F32(0)).astype(F32)


def _pow(a, b):
    bad = (a < 0) & (b != np.trunc(b))
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        return np.where(bad, F32(0), np.power(a, b)).astype(F32)


def _log(a, b):
    ok = (a > 0) & (b > 0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(ok, _safe_div(np.log(np.where(ok, a, 1)), np.log(np.where(ok, b, 2))), F32(0)).astype(F32)


_MATH = {
    "ADD": lambda a, b, c: a + b,
    "SUBTRACT": lambda a, b, c: a - b,
    "MULTIPLY": lambda a, b, c: a * b,
    "DIVIDE": lambda a, b, c: _safe_div(a, b),
    "POWER": lambda a, b, c: _pow(a, b),
    "LOGARITHM": lambda a, b, c: _log(a, b),
    "SQRT": lambda a, b, c: np.sqrt(np.maximum(a, F32(0))),
    "ABSOLUTE": lambda a, b, c: np.abs(a),
    "MINIMUM": lambda a, b, c: np.fmin(a, b),
    "MAXIMUM": lambda a, b, c: np.fmax(a, b),
    "LESS_THAN": lambda a, b, c: (a < b).astype(F32),
    "GREATER_THAN": lambda a, b, c: (a > b).astype(F32),
    "ROUND": lambda a, b, c: np.floor(a + F32(0.5)),
    "FLOOR": lambda a, b, c: np.floor(a),
    "CEIL": lambda a, b, c: np.ceil(a),
    "FRACT": lambda a, b, c: a - np.floor(a),
    "TRUNC": lambda a, b, c: np.trunc(a),
    "MODULO": lambda a, b, c: np.where(b != 0, np.fmod(a, np.where(b != 0, b, 1)), F32(0)),
    "SNAP": lambda a, b, c: np.floor(_safe_div(a, b)) * b,
    "SIGN": lambda a, b, c: np.sign(a),
    "EXPONENT": lambda a, b, c: np.exp(a),
    "SINE": lambda a, b, c: np.sin(a),
    "COSINE": lambda a, b, c: np.cos(a),
    "MULTIPLY_ADD": lambda a, b, c: a * b + c,
    "COMPARE": lambda a, b, c: ((a == b) | (np.abs(a - b) <= np.fmax(c, _FLT_EPSILON))).astype(F32),
}


def _ramp_lookup(table, f, interpolate, extrapolate):
    """Cycles' rgb_ramp_lookup / float_ramp_lookup over a (size, k) table, f (N,) -> (N, k)."""
    table = np.asarray(table, F32)
    size = table.shape[0]
    f = np.asarray(f, F32)
    fc = np.clip(np.nan_to_num(f, nan=0.0), F32(0), F32(1)) * F32(size - 1)
    i = np.clip(fc.astype(np.int64), 0, size - 1)
    t = (fc - i.astype(F32))[:, None]
    nxt = np.minimum(i + 1, size - 1)
    out = table[i]
    if interpolate:
        out = np.where(t > 0, (F32(1) - t) * out + t * table[nxt], out)
    if extrapolate:
        lo, hi = f < 0, f > 1
        low = table[0] + (table[0] - table[1]) * (-f)[:, None] * F32(size - 1)
        high = table[-1] + (table[-1] - table[-2]) * (f - F32(1))[:, None] * F32(size - 1)
        out = np.where(lo[:, None], low, np.where(hi[:, None], high, out))
    return out.astype(F32)


def _smoothstep(e0, e1, x):
    t = np.clip(_safe_div(x - e0, e1 - e0), F32(0), F32(1))
    return t * t * (F32(3) - F32(2) * t)


def _smootherstep(e0, e1, x):
    t = np.clip(_safe_div(x - e0, e1 - e0), F32(0), F32(1))
    return t * t * t * (t * (t * F32(6) - F32(15)) + F32(10))


def _map_range(p, get):
    if p.get("data_type", "FLOAT") != "FLOAT":
        raise Unsupported("Map Range in {} mode".format(p.get("data_type")))
    v, fmin, fmax, tmin, tmax = (get(k, "VALUE") for k in ("Value", "From Min", "From Max", "To Min", "To Max"))
    kind = p.get("interpolation_type", "LINEAR")
    factor = _safe_div(v - fmin, fmax - fmin)
    if kind == "STEPPED":
        steps = get("Steps", "VALUE")
        factor = np.where(steps > 0, _safe_div(np.floor(factor * (steps + F32(1))), steps), F32(0))
    elif kind in ("SMOOTHSTEP", "SMOOTHERSTEP"):
        step = _smoothstep if kind == "SMOOTHSTEP" else _smootherstep
        factor = np.where(fmin > fmax, F32(1) - step(fmax, fmin, v), step(fmin, fmax, v))
    result = np.where(fmax != fmin, tmin + factor * (tmax - tmin), F32(0))
    if p.get("clamp") and kind in ("LINEAR", "STEPPED"):
        result = np.where(tmin > tmax, np.clip(result, tmax, tmin), np.clip(result, tmin, tmax))
    return {"Result": result}


def _mix(p, get):
    kind = p.get("data_type", "FLOAT")
    f = get("Factor_Float", "VALUE")
    if p.get("clamp_factor", True):
        f = np.clip(f, F32(0), F32(1))
    if kind == "FLOAT":
        return {"Result_Float": get("A_Float", "VALUE") * (F32(1) - f) + get("B_Float", "VALUE") * f}
    if kind == "RGBA" and p.get("blend_type") == "MIX":
        out = get("A_Color", "RGBA") * (F32(1) - f)[:, None] + get("B_Color", "RGBA") * f[:, None]
        return {"Result_Color": np.clip(out, F32(0), F32(1)) if p.get("clamp_result") else out}
    raise Unsupported("Mix in {} mode{}".format(kind, "" if kind == "FLOAT" else " " + str(p.get("blend_type"))))


def _node(n, get):
    """The outputs of one chain node from its inputs (`get(identifier, socket type)`)."""
    kind, p = n["type"], n.get("props", {})
    if kind == "ShaderNodeValue":
        return {"Value": np.full(get.n, F32(n["value"]))}
    if kind == "ShaderNodeMath":
        op = p["operation"]
        if op not in _MATH:
            raise Unsupported("Math {}".format(op))
        a, b, c = (get(k, "VALUE") for k in ("Value", "Value_001", "Value_002"))
        with np.errstate(all="ignore"):
            out = _MATH[op](a, b, c).astype(F32)
        return {"Value": np.clip(out, F32(0), F32(1)) if p.get("use_clamp") else out}
    if kind == "ShaderNodeMapRange":
        return _map_range(p, get)
    if kind == "ShaderNodeClamp":
        v, lo, hi = (get(k, "VALUE") for k in ("Value", "Min", "Max"))
        swap = (p.get("clamp_type") == "RANGE") & (lo > hi)
        return {"Result": np.clip(v, np.where(swap, hi, lo), np.where(swap, lo, hi))}
    if kind == "ShaderNodeInvert":
        f, c = get("Fac", "VALUE")[:, None], get("Color", "RGBA")
        return {"Color": f * (F32(1) - c) + (F32(1) - f) * c}
    if kind == "ShaderNodeGamma":
        c, g = get("Color", "RGBA"), get("Gamma", "VALUE")[:, None]
        with np.errstate(all="ignore"):
            out = np.where(c > 0, np.power(np.where(c > 0, c, 1), g), c)
        return {"Color": np.where(g == 0, F32(1), out).astype(F32)}
    if kind == "ShaderNodeBrightContrast":
        c, b, k = get("Color", "RGBA"), get("Bright", "VALUE")[:, None], get("Contrast", "VALUE")[:, None]
        return {"Color": np.maximum((F32(1) + k) * c + (b - k * F32(0.5)), F32(0))}
    if kind == "ShaderNodeValToRGB":
        ramp = n["ramp"]
        rgba = _ramp_lookup(ramp["table"], get("Fac", "VALUE"), ramp["interpolation"] != "CONSTANT", False)
        return {"Color": rgba[:, :3], "Alpha": rgba[:, 3]}
    if kind == "ShaderNodeFloatCurve":
        curve = n["curve"]
        v, fac = get("Value", "VALUE"), get("Factor", "VALUE")
        lo, hi = curve["range"]
        rel = (v - F32(lo)) / F32(hi - lo)
        mapped = _ramp_lookup(curve["table"], rel, True, curve["extrapolate"])[:, 0]
        return {"Value": (F32(1) - fac) * v + fac * mapped}
    if kind == "ShaderNodeRGBCurve":
        curve = n["curve"]
        c, fac = get("Color", "RGBA"), get("Fac", "VALUE")[:, None]
        lo, hi = curve["range"]
        rel = (c - F32(lo)) / F32(hi - lo)
        table = curve["table"]
        mapped = np.stack([_ramp_lookup(table, rel[:, i], True, curve["extrapolate"])[:, i] for i in range(3)], axis=1)
        return {"Color": (F32(1) - fac) * c + fac * mapped}
    if kind == "ShaderNodeSeparateColor":
        if p.get("mode", "RGB") != "RGB":
            raise Unsupported("Separate Color in {} mode".format(p.get("mode")))
        c = get("Color", "RGBA")
        return {"Red": c[:, 0], "Green": c[:, 1], "Blue": c[:, 2]}
    if kind == "ShaderNodeSeparateXYZ":
        v = get("Vector", "VECTOR")
        return {"X": v[:, 0], "Y": v[:, 1], "Z": v[:, 2]}
    if kind == "ShaderNodeMix":
        return _mix(p, get)
    if kind == "ShaderNodeRGBToBW":  # Cycles' colour-to-float conversion node: luminance
        return {"Val": convert(get("Color", "RGBA"), "RGBA", "VALUE")}
    raise Unsupported(kind)


def convert(value, from_type, to_type):
    """Cycles' implicit socket conversion: colour to float is luminance, vector to float the mean,
    float to colour or vector the value three times."""
    value = np.asarray(value, F32)
    if to_type == "VALUE":
        if value.ndim == 1:
            return value
        if from_type == "RGBA":
            return (value @ LUMINANCE).astype(F32)
        return (value.sum(axis=1) * F32(1.0 / 3.0)).astype(F32)
    return value if value.ndim == 2 else np.repeat(value[:, None], 3, axis=1)


def evaluate(chain, rgba):
    """The chain's output (the Displacement node's Height) for image samples `rgba` (N, 4)."""
    rgba = np.asarray(rgba, F32).reshape(-1, 4)
    n = rgba.shape[0]
    outs = []
    for node in chain["nodes"]:

        def get(identifier, socket_type, node=node):
            entry = node["inputs"].get(identifier)
            if entry is None:
                raise Unsupported("{} has no input {}".format(node["type"], identifier))
            if "from" in entry:
                index, out, out_type = entry["from"]
                return convert(outs[index][out], out_type, socket_type)
            value = np.asarray(entry["value"], F32)
            if socket_type == "VALUE":
                return np.full(n, F32(value if value.ndim == 0 else value[0]))
            return np.broadcast_to(value[:3] if value.ndim else np.full(3, value, F32), (n, 3)).astype(F32)

        get.n = n
        if node["type"] == "ShaderNodeTexImage":
            outs.append({"Color": rgba[:, :3], "Alpha": rgba[:, 3]})
        else:
            outs.append(_node(node, get))
    index, out, out_type = chain["output"]
    return convert(outs[index][out], out_type, "VALUE")


def unsupported(chain):
    """Why evaluate() cannot model the chain (the node and mode), or ""."""
    try:
        evaluate(chain, np.full((2, 4), 0.5, F32))
    except Unsupported as err:
        return str(err)
    return ""


class ChainField:
    """A HeightField whose heights are the chain applied to the image's samples (HEIGHT convention,
    1 is the top, depth clamped to [0, 1] as the groups read a node-group height). `pixels` is the
    image as stored (H, W, 4), row 0 at v = 0; `values` the chain on the texels (for sizes and the
    panel), reads of `__call__` the chain on each interpolated sample."""

    def __init__(self, chain, pixels, interpolation="Linear", extension="REPEAT"):
        self.chain = chain
        self.pixels = np.ascontiguousarray(pixels, F32)
        self.interpolation = interpolation
        self.extension = extension
        h, w, _ = self.pixels.shape
        self.values = evaluate(chain, self.pixels.reshape(-1, 4)).reshape(h, w)

    @property
    def size(self):
        h, w = self.values.shape
        return np.array([w, h], dtype=np.float64)

    def heights(self, uv):
        uv = np.asarray(uv, F32).reshape(-1, 2)
        rgba = np.stack(
            [npx.sample_image(self.pixels[..., k], uv, self.interpolation, self.extension) for k in range(4)],
            axis=1,
        )
        return evaluate(self.chain, rgba)

    def __call__(self, uv):
        return npx.clamp_depth(self.unclamped(uv))

    def unclamped(self, uv):
        return (F32(1) - self.heights(uv)).astype(F32)
