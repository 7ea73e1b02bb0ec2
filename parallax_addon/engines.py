"""The nearest game-engine parameters for a parallax material (no bpy: plain numbers in, dicts out).

Input: the add-on's settings (api.settings()) and the surface's UV density measured from the mesh
(api-free: `surface(uv_area, world_area, ...)` below). Output per engine: the parameters, which names
were confirmed against the engine's own files, and what the engine cannot express.

Depth conventions, all derived from one relief depth:
- depth_m: the world depth between heights 0 and 1 (metres);
- depth_uv: the same depth in UV units (what a shader offsets texture coordinates by), depth_m times
  the UV units per metre of the mesh.
"""

import math

# The tutorial's layer rule: layers = mix(max, min, max(V.z, 0)); a fixed count is min = max.
ENGINE_LAYERS = {"godot": (1, 64), "unity_hdrp": (1, 64), "unreal": (1, 256)}
HDRP_SECANT_STEPS = 3  # HDRP's pixel displacement: linear search plus 3 secant steps
GODOT_SCALE_RANGE = (-16.0, 16.0)  # the inspector's range for heightmap_scale
LAYERED = ("steep", "pom", "relief", "secant")
REFINED = ("relief", "secant")


def surface(uv_area, world_area, texture_width=None, object_scale=1.0, metres_per_u=None, metres_per_v=None):
    """The UV density of a mesh: UV units per metre (isotropic: sqrt of UV area over world area),
    metres per UV unit (and per U and per V unit, when measured: they differ on stretched UVs),
    texels per metre (with the height map's width), and the scale along the normal that Object-space
    depth is multiplied by. None when nothing was measured."""
    if not uv_area or not world_area or uv_area <= 0 or world_area <= 0:
        return None
    uv_per_metre = math.sqrt(uv_area / world_area)
    out = {
        "uv_area": uv_area,
        "world_area_m2": world_area,
        "uv_per_metre": uv_per_metre,
        "metres_per_uv": 1.0 / uv_per_metre,
        "metres_per_u": metres_per_u or 1.0 / uv_per_metre,
        "metres_per_v": metres_per_v or 1.0 / uv_per_metre,
        "object_scale": object_scale,
    }
    if texture_width:
        out["texels_per_metre"] = uv_per_metre * texture_width
    return out


def relief_depth(settings, density):
    """(depth_m, depth_uv, assumed): the relief depth in metres and in UV units. Without a measured
    density one UV unit is taken as one metre, and `assumed` says so."""
    assumed = density is None
    uv_per_metre = 1.0 if assumed else density["uv_per_metre"]
    scale = float(settings["scale"])
    units = settings.get("units", "UV")
    if units == "UV":
        depth_uv = scale
        depth_m = scale / uv_per_metre
    else:
        factor = 1.0 if units == "WORLD" or assumed else float(density.get("object_scale", 1.0))
        depth_m = scale * factor
        depth_uv = depth_m * uv_per_metre
    return depth_m, depth_uv, assumed


def layer_range(settings, lo, hi):
    """(min, max) layers clipped to an engine's [lo, hi]; a fixed count gives min = max. Single-tap
    methods give (1, 1)."""
    method = settings["method"]
    if method not in LAYERED:
        return 1, 1
    if settings.get("adaptive"):
        low, high = int(settings["min_layers"]), int(settings["max_layers"])
    else:
        low = high = int(settings["layers"])
    return min(max(low, lo), hi), min(max(high, lo), hi)


def _flips_depth(settings):
    """Whether the map is a depth map (0 is the top) once invert is applied."""
    h = settings.get("height") or {}
    return (h.get("convention", "HEIGHT") == "DEPTH") != bool(h.get("invert", False))


def _limits(settings, engine, extra=()):
    """What an engine cannot express of these settings, in plain words."""
    out = list(extra)
    method, lo_hi = settings["method"], ENGINE_LAYERS[engine]
    requested = layer_range(settings, 1, 10**6)
    if requested[1] > lo_hi[1]:
        out.append("layers above {} (asked for {}): clipped to {}".format(lo_hi[1], requested[1], lo_hi[1]))
    channel = (settings.get("height") or {}).get("channel", "R")
    if channel not in ("R", "L"):
        out.append("height in channel {}: the engine reads R, so move the heights there".format(channel))
    if (settings.get("height") or {}).get("group"):
        out.append("a procedural height (node group): bake it to an image first")
    if settings.get("clip_edges"):
        out.append("clip edges (transparent where the UV leaves [0, 1]): not built in")
    if method in LAYERED and settings.get("refine_steps") and engine != "unity_hdrp":
        out.append(
            "{} refinement ({} steps): the engine interpolates the last two layers (POM) instead".format(
                method, settings["refine_steps"]
            )
        )
    return out


def godot(settings, depth_uv, texture_path):
    """Godot 4 BaseMaterial3D. Its deep parallax marches P = view.xy * heightmap_scale * 0.01 in UV
    units, so heightmap_scale = 100 * depth_uv (on a mesh with one UV unit per metre, centimetres:
    Godot's 5.0 = 5 cm between values 0 and 255)."""
    method = settings["method"]
    lo, hi = layer_range(settings, *ENGINE_LAYERS["godot"])
    scale = 100.0 * depth_uv
    extra = []
    if float(settings.get("reference", 0.0)) != 0.0:
        extra.append(
            "reference plane {:g}: Godot's relief always hangs below the polygon (reference 0)".format(
                float(settings["reference"])
            )
        )
    if method == "parallax":
        extra.append("plain parallax's 1 / V.z: Godot's single tap is offset limiting (no 1 / V.z)")
    if method in LAYERED:
        extra.append(
            "the ray's slope: deep parallax steps view.xy per unit depth, not view.xy / view.z, "
            "so relief seen at an angle looks shallower (cos of the angle from the normal)"
        )
    if method == "steep":
        extra.append("steep (no interpolation): deep parallax always interpolates the last two layers")
    if not GODOT_SCALE_RANGE[0] <= scale <= GODOT_SCALE_RANGE[1]:
        extra.append("heightmap_scale {:.3f} is outside the inspector's range -16 to 16".format(scale))
    params = {
        "heightmap_enabled": True,
        "heightmap_texture": texture_path,
        "heightmap_scale": scale,
        "heightmap_deep_parallax": method in LAYERED,
        "heightmap_min_layers": lo,
        "heightmap_max_layers": hi,
        "heightmap_flip_tangent": False,  # both sides use MikkTSpace tangents through glTF
        "heightmap_flip_binormal": False,
        "heightmap_flip_texture": _flips_depth(settings),  # True: a depth map (white is low)
    }
    return {
        "class": "BaseMaterial3D",
        "parameters": params,
        "units": {"heightmap_scale": "0.01 UV units (cm when one UV unit spans 1 m)"},
        "confirmed": sorted(params),
        "cannot_express": _limits(settings, "godot", extra),
    }


def unity_hdrp(settings, depth_m, density, texture_path):
    """Unity HDRP Lit, pixel displacement. HDRP takes the amplitude in centimetres and turns it into
    UV offsets with the primitive's size in metres per UV unit (_PPDPrimitiveLength/Width)."""
    method = settings["method"]
    lo, hi = layer_range(settings, *ENGINE_LAYERS["unity_hdrp"])
    per_u = 1.0 if density is None else density.get("metres_per_u", density["metres_per_uv"])
    per_v = 1.0 if density is None else density.get("metres_per_v", density["metres_per_uv"])
    units = settings.get("units", "UV")
    extra = []
    if method in ("parallax", "offset_limited", "steep"):
        extra.append("{}: HDRP always runs its linear search plus secant steps".format(method))
    if method == "relief":
        extra.append("relief's binary search: HDRP refines with {} secant steps".format(HDRP_SECANT_STEPS))
    if method == "secant" and int(settings.get("refine_steps", 0)) != HDRP_SECANT_STEPS:
        extra.append(
            "{} secant steps: HDRP's count is fixed at {}".format(settings.get("refine_steps"), HDRP_SECANT_STEPS)
        )
    params = {
        "_DisplacementMode": 2,  # pixel displacement
        "_HeightMap": texture_path,
        "_HeightPoMAmplitude": 100.0 * depth_m,
        "_HeightCenter": float(settings.get("midlevel", 1.0 - float(settings.get("reference", 0.0)))),
        "_PPDMinSamples": lo,
        "_PPDMaxSamples": hi,
        "_PPDLodThreshold": 5,  # HDRP's default; the add-on has no mip fade
        "_PPDPrimitiveLength": per_u,  # along U
        "_PPDPrimitiveWidth": per_v,  # along V
        "_DisplacementLockObjectScale": 1 if units == "OBJECT" else 0,
        "_DisplacementLockTilingScale": 1 if units == "UV" else 0,
    }
    if _flips_depth(settings):
        extra.append("a depth map (0 is the top): HDRP reads heights (1 is the top); invert the texture")
    return {
        "shader": "HDRP/Lit",
        "parameters": params,
        "units": {
            "_HeightPoMAmplitude": "cm",
            "_HeightCenter": "midlevel: the height on the polygon (the nearest meaning)",
            "_PPDPrimitiveLength": "m per U unit",
            "_PPDPrimitiveWidth": "m per V unit",
        },
        "confirmed": sorted(params),
        "cannot_express": _limits(settings, "unity_hdrp", extra),
    }


def unreal(settings, depth_uv, texture_path):
    """Unreal's ParallaxOcclusionMapping material function (inputs named as in the editor)."""
    lo, hi = layer_range(settings, *ENGINE_LAYERS["unreal"])
    channel = (settings.get("height") or {}).get("channel", "R")
    mask = [1.0 if c == channel else 0.0 for c in "RGBA"] if channel != "L" else [1.0, 0.0, 0.0, 0.0]
    extra = []
    if settings["method"] in ("parallax", "offset_limited"):
        extra.append("{}: use the BumpOffset node instead (one tap)".format(settings["method"]))
    if _flips_depth(settings):
        extra.append("a depth map (0 is the top): invert the texture")
    params = {
        "Heightmap Texture": texture_path,
        "Height Ratio": depth_uv,
        "Min Steps": lo,
        "Max Steps": hi,
        "Reference Plane": float(settings.get("midlevel", 1.0 - float(settings.get("reference", 0.0)))),
        "Heightmap Channel": mask,
    }
    return {
        "function": "ParallaxOcclusionMapping",
        "parameters": params,
        "units": {
            "Height Ratio": "UV units (not confirmed)",
            "Reference Plane": "height that stays on the polygon (midlevel; not confirmed)",
        },
        "confirmed": ["Heightmap Texture", "Height Ratio"],
        "unconfirmed": ["Min Steps", "Max Steps", "Reference Plane", "Heightmap Channel"],
        "cannot_express": _limits(settings, "unreal", extra),
    }


def gltf(settings, depth_uv, texture_path):
    """glTF has no ratified height extension; KHR_parallax_mapping (a closed draft) is the closest."""
    extra = ["everything but the texture and the factor: the draft leaves the method to the viewer"]
    if (settings.get("height") or {}).get("group"):
        extra.append("a procedural height (node group): bake it to an image first")
    if _flips_depth(settings):
        extra.append("a depth map (0 is the top): the draft reads heights; invert the texture")
    if float(settings.get("reference", 0.0)) != 0.0:
        extra.append("reference plane: not in the draft")
    return {
        "extension": "KHR_parallax_mapping",
        "status": "draft (KhronosGroup/glTF PR 2196, closed, not ratified)",
        "parameters": {"heightTexture": {"uri": texture_path, "texCoord": 0}, "heightFactor": depth_uv},
        "units": {"heightFactor": "UV units (the draft scales the red channel; its unit is not specified)"},
        "confirmed": ["heightTexture", "heightFactor"],
        "cannot_express": extra
        + (["layer count and refinement: left to the viewer"] if settings["method"] in LAYERED else []),
    }


def engine_parameters(settings, density, texture_path):
    """Everything written to a material's JSON beside the library: the add-on's own settings
    (api.apply_spec reads them back), the measured surface, the depths and each engine's parameters."""
    depth_m, depth_uv, assumed = relief_depth(settings, density)
    traced, why = settings, ""
    if settings["method"] == "cone":
        traced = dict(settings, method="pom")
        why = "relaxed cone steps (a baked cone map): exported as POM with {} layers".format(settings["layers"])
    elif settings["method"] == "maxmip":  # no engine reads a max-mip atlas: POM with as many reads
        # node_groups.reads_per_point: the traversal's reads, the tail's first read and 4 layers, its secant steps
        reads = settings["layers"] + 5 + (settings.get("refine_steps") or 0)
        traced = dict(settings, method="pom", layers=reads - 1, refine_steps=0)
        why = "max-mip traversal (a baked pyramid): exported as POM with {} layers, as many reads".format(reads - 1)
    engines = {
        "godot": godot(traced, depth_uv, texture_path),
        "unity_hdrp": unity_hdrp(traced, depth_m, density, texture_path),
        "unreal": unreal(traced, depth_uv, texture_path),
        "gltf": gltf(traced, depth_uv, texture_path),
    }
    if why:  # no engine steps from a cone map or a pyramid: the nearest is a march of as many reads
        for entry in engines.values():
            entry["cannot_express"].insert(0, why)
    return {
        "parallax": settings,
        "surface": density,
        "relief": {
            "depth_m": depth_m,
            "depth_cm": 100.0 * depth_m,
            "depth_uv": depth_uv,
            "assumed_one_uv_per_metre": assumed,
        },
        "engines": engines,
    }


def godot_tres(name, godot_entry):
    """A Godot 4 StandardMaterial3D resource (.tres, plain text) with the height parameters; the
    texture path is relative to the .tres (res:// paths depend on where the user puts the file)."""
    params = godot_entry["parameters"]
    lines = ['[gd_resource type="StandardMaterial3D" load_steps=2 format=3]', ""]
    lines.append('[ext_resource type="Texture2D" path="{}" id="1_height"]'.format(params["heightmap_texture"]))
    lines += ["", "[resource]", "resource_name = {}".format(_godot_string(name))]
    for key in (
        "heightmap_enabled",
        "heightmap_scale",
        "heightmap_deep_parallax",
        "heightmap_min_layers",
        "heightmap_max_layers",
        "heightmap_flip_tangent",
        "heightmap_flip_binormal",
        "heightmap_flip_texture",
    ):
        lines.append("{} = {}".format(key, _godot_value(params[key])))
    lines.append('heightmap_texture = ExtResource("1_height")')
    return "\n".join(lines) + "\n"


def _godot_value(value):
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    return repr(float(value))


def _godot_string(text):
    return '"{}"'.format(str(text).replace("\\", "\\\\").replace('"', '\\"'))
