"""The nearest game-engine parameters for a parallax material (no bpy: plain numbers in, dicts out).

Input: the add-on's settings (api.settings()) and the surface's UV density measured from the mesh
(api-free: `surface(uv_area, world_area, ...)` below). Output per engine: the parameters, which names
were confirmed against the engine's own files, and what the engine cannot express.

Depth conventions, all derived from one relief depth:
- depth_m: the world depth between heights 0 and 1 (metres);
- depth_uv: the same depth in UV units (what a shader offsets texture coordinates by), depth_m times
  the UV units per metre of the mesh.

Each engine entry names the engine source its formula was checked against (`verified_against`);
tests/test_engines.py writes each formula out and compares the relief depth it gives.
"""

import math
from collections.abc import Sequence
from typing import Any
from urllib.parse import quote

Settings = dict[str, Any]  # what api.settings() returns (or a library JSON's "parallax")
Density = dict[str, Any]  # what surface() returns
Entry = dict[str, Any]  # one engine's parameters, sources and limits

# The tutorial's layer rule: layers = mix(max, min, max(V.z, 0)); a fixed count is min = max.
ENGINE_LAYERS = {"godot": (1, 64), "unity_hdrp": (1, 64), "unreal": (1, 256)}
HDRP_MIN_PRIMITIVE = 0.01  # SurfaceOptionUIBlock: Mathf.Max(0.01f, length / width)
HDRP_SECANT_STEPS = 3  # HDRP's pixel displacement: linear search plus 3 secant steps
GODOT_SCALE_RANGE = (-16.0, 16.0)  # the inspector's range for heightmap_scale
GLTF_EXTENSION = "KHR_materials_parallax_mapping"  # the draft's folder name (KhronosGroup/glTF PR 2196)
LAYERED = ("steep", "pom", "relief", "secant")
REFINED = ("relief", "secant")
STRETCH_TOLERANCE = 0.01  # U and V metres per unit this far apart: one UV-unit depth cannot match both

SOURCES = {
    "godot": [
        "godotengine/godot scene/resources/material.cpp, BaseMaterial3D::_update_shader: deep parallax "
        "P = view_dir.xy * heightmap_scale * 0.01 (unit view_dir in tangent space, no 1 / view_dir.z), "
        "num_layers = mix(max, min, |view_dir.z|); the single tap ofs = base_uv - view_dir.xy * depth * "
        "heightmap_scale * 0.01; depth = 1 - r unless heightmap_flip_texture",
        "godotengine/godot scene/resources/material.cpp, BaseMaterial3D::_bind_methods: the Height group "
        "(heightmap_enabled, _scale -16..16, _deep_parallax, _min_layers / _max_layers 1..64, _flip_tangent, "
        "_flip_binormal, _texture, _flip_texture)",
        "godotengine/godot servers/rendering/renderer_rd/shaders/forward_clustered/scene_forward_clustered.glsl: "
        "the fragment shader normalizes TANGENT, BINORMAL and NORMAL, so the object's scale enters only "
        "through the UV density",
    ],
    "unity_hdrp": [
        "Unity-Technologies/Graphics com.unity.render-pipelines.high-definition Runtime/Material/Lit/"
        "LitDataDisplacement.hlsl, ApplyPerPixelDisplacement: uvSpaceScale = _InvPrimScale * _BaseColorMap_ST.xy "
        "* maxHeight (maxHeight = |_HeightAmplitude|, times _InvTilingScale with lock tiling scale); viewDirTS "
        "*= GetDisplacementObjectScale(false).xzy (the inverse object scale; its normal axis only with lock "
        "object scale); numSteps = (int)lerp(_PPDMinSamples, _PPDMaxSamples, acos(viewDirUV.z) / (pi / 2))",
        "Unity-Technologies/Graphics com.unity.render-pipelines.core ShaderLibrary/PerPixelDisplacement.hlsl, "
        "ParallaxOcclusionMapping: UV offset viewDirUV.xy / -viewDirUV.z per unit depth, heights 1 (top) to 0",
        "Unity-Technologies/Graphics HDRP Runtime/Material/Lit/BaseLitAPI.cs, SetupDisplacement (run by "
        "ValidateMaterial): pixel mode sets _HeightAmplitude = _HeightPoMAmplitude * 0.01 and _HeightCenter = 1 "
        "('PoM is always inward'); _InvPrimScale is set only by the inspector (Editor/Material/UIBlocks/"
        "SurfaceOptionUIBlock.cs: 1 / _PPDPrimitiveLength, 1 / _PPDPrimitiveWidth)",
    ],
    "unreal": [
        "no published formula found: the input names are the editor's labels of the ParallaxOcclusionMapping "
        "material function as Epic's wiki tutorial 'Parallax Occlusion Mapping' (wiki.unrealengine.com, offline; "
        "archived at nerivec.github.io/old-ue4-wiki/pages/parallax-occlusion-mapping.html) shows them: a "
        "texture object into 'Heightmap Texture (T2d)', a scalar into 'Height Ratio'; Height Ratio's unit, "
        "Reference Plane's meaning and the Min / Max Steps names are not confirmed by any published source",
    ],
    "gltf": [
        "KhronosGroup/glTF PR 2196 (closed draft, not ratified): extensions/2.0/Khronos/"
        "KHR_materials_parallax_mapping/README.md and schema/parallaxMapping.schema.json: heightTexture a "
        "textureInfo (index into textures, optional texCoord), heightFactor a number >= 0 (default 1); the "
        "red channel times heightFactor offsets the other lookups in an implementation-defined way",
    ],
}


def surface(
    uv_area: float,
    world_area: float,
    texture_width: int | None = None,
    object_scale: float = 1.0,
    metres_per_u: float | None = None,
    metres_per_v: float | None = None,
    object_metres_per_u: float | None = None,
    object_metres_per_v: float | None = None,
) -> Density | None:
    """The UV density of a mesh: UV units per metre (isotropic: sqrt of UV area over world area),
    metres per UV unit (and per U and per V unit, when measured: they differ on stretched UVs),
    the same per U and per V in the mesh's own (object-space) coordinates, before the object's scale
    (HDRP's primitive size), texels per metre (with the height map's width), and the scale along the
    normal that Object-space depth is multiplied by. None when nothing was measured."""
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
    out["object_metres_per_u"] = object_metres_per_u or out["metres_per_u"]
    out["object_metres_per_v"] = object_metres_per_v or out["metres_per_v"]
    if texture_width:
        out["texels_per_metre"] = uv_per_metre * texture_width
    return out


def relief_depth(settings: Settings, density: Density | None) -> tuple[float, float, bool]:
    """(depth_m, depth_uv, assumed): the relief depth in metres and in UV units. Without a measured
    density one UV unit is taken as one metre, and `assumed` says so."""
    assumed = density is None
    known: Density = {} if density is None else density  # read only when measured
    uv_per_metre = 1.0 if assumed else known["uv_per_metre"]
    scale = float(settings["scale"])
    units = settings.get("units", "UV")
    if units == "UV":
        depth_uv = scale
        depth_m = scale / uv_per_metre
    else:
        factor = 1.0 if units == "WORLD" or assumed else float(known.get("object_scale", 1.0))
        depth_m = scale * factor
        depth_uv = depth_m * uv_per_metre
    return depth_m, depth_uv, assumed


def layer_range(settings: Settings, lo: int, hi: int) -> tuple[int, int]:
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


def _flips_depth(settings: Settings) -> bool:
    """Whether the map is a depth map (0 is the top) once invert is applied."""
    h = settings.get("height") or {}
    return (h.get("convention", "HEIGHT") == "DEPTH") != bool(h.get("invert", False))


def _limits(settings: Settings, engine: str, extra: Sequence[str] = ()) -> list[str]:
    """What an engine cannot express of these settings, in plain words."""
    out = list(extra)
    method, lo_hi = settings["method"], ENGINE_LAYERS[engine]
    requested = layer_range(settings, 1, 10**6)
    if requested[1] > lo_hi[1]:
        out.append("layers above {} (asked for {}): clipped to {}".format(lo_hi[1], requested[1], lo_hi[1]))
    out += _channel_limits(settings)
    if settings.get("clip_edges"):
        out.append("clip edges (transparent where the UV leaves [0, 1]): not built in")
    if method in LAYERED and settings.get("refine_steps") and engine != "unity_hdrp":
        out.append(
            "{} refinement ({} steps): the engine interpolates the last two layers (POM) instead".format(
                method, settings["refine_steps"]
            )
        )
    return out


def _channel_limits(settings: Settings) -> list[str]:
    h = settings.get("height") or {}
    out = []
    channel = h.get("channel", "R")
    if channel == "L":
        out.append(
            "height in channel L (the luminance): exported as R, and the engine reads the red channel only; "
            "a colour height map reads differently: store the luminance in R (or use a grey image)"
        )
    elif channel != "R":
        out.append("height in channel {}: the engine reads R, so move the heights there".format(channel))
    if h.get("group"):
        out.append("a procedural height (node group): bake it to an image first")
    return out


def _reference(settings: Settings) -> float:
    """The add-on's reference plane (0: the relief hangs below the polygon; 1 - midlevel)."""
    if "reference" in settings:
        return float(settings["reference"])
    return 1.0 - float(settings.get("midlevel", 1.0))


def _stretch_limits(density: Density | None) -> list[str]:
    """On stretched UVs one depth in UV units is right along one axis only: the export uses the
    isotropic density (sqrt of UV area over world area), so the error is split between U and V."""
    if density is None:
        return []
    per_u, per_v = density["metres_per_u"], density["metres_per_v"]
    if abs(per_u / per_v - 1.0) <= STRETCH_TOLERANCE:
        return []
    mean = density["metres_per_uv"]
    return [
        "stretched UVs ({:.4g} m per U, {:.4g} m per V): one depth in UV units for both axes, so the relief "
        "is {:+.1f}% deep along U and {:+.1f}% along V".format(
            per_u, per_v, 100.0 * (per_u / mean - 1.0), 100.0 * (per_v / mean - 1.0)
        )
    ]


def addon_layers(lo: float, hi: float, angle_deg: float) -> float:
    """The add-on's layer count at a view angle from the normal: mix(max, min, cos)."""
    return hi + (lo - hi) * max(math.cos(math.radians(angle_deg)), 0.0)


def hdrp_steps(lo: int, hi: int, angle_deg: float, depth_uv: float) -> int:
    """HDRP's linear-search count at a view angle (LitDataDisplacement.hlsl): the angle of the view in
    UV space, whose slope is the view's slope times the depth in UV units (uvSpaceScale x the inverse
    object scale), interpolated from _PPDMinSamples to _PPDMaxSamples and truncated."""
    slope = math.tan(math.radians(angle_deg)) * depth_uv
    unit_angle = min(max(math.atan(slope) / (0.5 * math.pi), 0.0), 1.0)
    return int(lo + (hi - lo) * unit_angle)


def godot(settings: Settings, depth_uv: float, texture_path: str | None, density: Density | None = None) -> Entry:
    """Godot 4 BaseMaterial3D. Its deep parallax marches P = view_dir.xy * heightmap_scale * 0.01 in UV
    units, so heightmap_scale = 100 * depth_uv (on a mesh with one UV unit per metre, centimetres:
    Godot's 5.0 = 5 cm between values 0 and 255). Godot normalizes the tangent frame, so the object's
    scale enters only through the measured UV density."""
    method = settings["method"]
    lo, hi = layer_range(settings, *ENGINE_LAYERS["godot"])
    scale = 100.0 * depth_uv
    extra = []
    if _reference(settings) != 0.0:
        extra.append(
            "reference plane {:g}: Godot's relief always hangs below the polygon (reference 0)".format(
                _reference(settings)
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
    extra += _stretch_limits(density)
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
        "verified_against": SOURCES["godot"],
        "cannot_express": _limits(settings, "godot", extra),
    }


def unity_hdrp(
    settings: Settings, depth_m: float, depth_uv: float, density: Density | None, texture_path: str | None
) -> Entry:
    """Unity HDRP Lit, pixel displacement. HDRP divides the tangent-space view by the object's scale
    and multiplies it by _InvPrimScale * maxHeight, so the primitive size is written in the mesh's own
    metres per U and V (before the object's scale) and the amplitude in world metres; with
    _DisplacementLockObjectScale (Object units) HDRP also scales the depth by the object's scale along
    the normal, so the amplitude is the object-space depth. _HeightAmplitude, _HeightCenter and
    _InvPrimScale are written as ValidateMaterial and the inspector would derive them, so a scripted
    import that never opens the inspector reads the same numbers."""
    method = settings["method"]
    lo, hi = layer_range(settings, *ENGINE_LAYERS["unity_hdrp"])
    per_u = 1.0 if density is None else density["object_metres_per_u"]
    per_v = 1.0 if density is None else density["object_metres_per_v"]
    units = settings.get("units", "UV")
    lock_object = units == "OBJECT"
    normal_scale = 1.0 if density is None else float(density.get("object_scale", 1.0))
    amplitude_m = depth_m / normal_scale if lock_object else depth_m
    extra = []
    if method in ("parallax", "offset_limited", "steep"):
        extra.append("{}: HDRP always runs its linear search plus secant steps".format(method))
    if method == "relief":
        extra.append("relief's binary search: HDRP refines with {} secant steps".format(HDRP_SECANT_STEPS))
    if method == "secant" and int(settings.get("refine_steps", 0)) != HDRP_SECANT_STEPS:
        extra.append(
            "{} secant steps: HDRP's count is fixed at {}".format(settings.get("refine_steps"), HDRP_SECANT_STEPS)
        )
    if _reference(settings) != 0.0:
        extra.append(
            "reference plane {:g}: HDRP's pixel displacement always hangs the relief below the polygon "
            "(ValidateMaterial sets _HeightCenter to 1, 'PoM is always inward', and the march never reads "
            "it); nothing else shifts it".format(_reference(settings))
        )
    if method in LAYERED and lo != hi:
        extra.append(
            "adaptive samples: HDRP interpolates on the angle of the view in UV space (its slope times the "
            "depth in UV units, {:.4g}), not on cos of the view angle: at 45 degrees HDRP runs {} steps where "
            "the add-on runs {:.0f}, at 75 degrees {} where it runs {:.0f} (equal at 0 and 90 degrees)".format(
                depth_uv,
                hdrp_steps(lo, hi, 45.0, depth_uv),
                addon_layers(lo, hi, 45.0),
                hdrp_steps(lo, hi, 75.0, depth_uv),
                addon_layers(lo, hi, 75.0),
            )
        )
    if min(per_u, per_v) < HDRP_MIN_PRIMITIVE:
        extra.append(
            "a primitive size under {} m per UV unit ({:.4g} x {:.4g}): HDRP's inspector clamps Length and Width "
            "to {} and rewrites _InvPrimScale; keep the written values (do not edit them in the inspector)".format(
                HDRP_MIN_PRIMITIVE, per_u, per_v, HDRP_MIN_PRIMITIVE
            )
        )
    params = {
        "_DisplacementMode": 2,  # pixel displacement
        "_HeightMap": texture_path,
        "_HeightPoMAmplitude": 100.0 * amplitude_m,
        "_HeightAmplitude": amplitude_m,  # what the shader reads; ValidateMaterial derives it from the cm
        "_HeightCenter": 1.0,  # ValidateMaterial forces 1 in pixel mode
        "_PPDMinSamples": lo,
        "_PPDMaxSamples": hi,
        "_PPDLodThreshold": 5,  # HDRP's default; the add-on has no mip fade
        "_PPDPrimitiveLength": per_u,  # along U
        "_PPDPrimitiveWidth": per_v,  # along V
        "_InvPrimScale": [1.0 / per_u, 1.0 / per_v, 0.0, 0.0],  # only the inspector derives it
        "_InvTilingScale": 1.0,  # 2 / (|ST.x| + |ST.y|) for _BaseColorMap_ST (1, 1)
        "_DisplacementLockObjectScale": 1 if lock_object else 0,
        "_DisplacementLockTilingScale": 1 if units == "UV" else 0,
    }
    if _flips_depth(settings):
        extra.append("a depth map (0 is the top): HDRP reads heights (1 is the top); invert the texture")
    return {
        "shader": "HDRP/Lit",
        "parameters": params,
        "units": {
            "_HeightPoMAmplitude": "cm ({} depth)".format("object-space" if lock_object else "world"),
            "_HeightAmplitude": "m",
            "_HeightCenter": "1: pixel displacement hangs the relief below the polygon",
            "_PPDPrimitiveLength": "object-space m per U unit (before the object's scale)",
            "_PPDPrimitiveWidth": "object-space m per V unit (before the object's scale)",
            "_InvTilingScale": "for _BaseColorMap_ST (1, 1): the add-on's UVs are the mesh's",
        },
        "notes": [
            "set every parameter here, _HeightAmplitude, _HeightCenter and _InvPrimScale included: HDRP's "
            "ValidateMaterial (BaseLitAPI.SetupDisplacement) rewrites _HeightAmplitude and _HeightCenter from "
            "_HeightPoMAmplitude, but only the material inspector derives _InvPrimScale from Length and Width; "
            "or select the material once in the inspector after the import",
            "the object's scale is read from its transform as HDRP does (U along the object's X, V along its "
            "Z, the normal along Y in Unity: Blender's X, Y, Z): rescaling the object in Unity changes the depth "
            "unless Object units lock it",
        ],
        "confirmed": sorted(params),
        "verified_against": SOURCES["unity_hdrp"],
        "cannot_express": _limits(settings, "unity_hdrp", extra),
    }


def unreal(settings: Settings, depth_uv: float, texture_path: str | None, density: Density | None = None) -> Entry:
    """Unreal's ParallaxOcclusionMapping material function (inputs named as in the editor)."""
    lo, hi = layer_range(settings, *ENGINE_LAYERS["unreal"])
    channel = (settings.get("height") or {}).get("channel", "R")
    mask = [1.0 if c == channel else 0.0 for c in "RGBA"] if channel != "L" else [1.0, 0.0, 0.0, 0.0]
    extra = []
    if settings["method"] in ("parallax", "offset_limited"):
        extra.append("{}: use the BumpOffset node instead (one tap)".format(settings["method"]))
    if _flips_depth(settings):
        extra.append("a depth map (0 is the top): invert the texture")
    extra += _stretch_limits(density)
    params = {
        "Heightmap Texture": texture_path,
        "Height Ratio": depth_uv,
        "Min Steps": lo,
        "Max Steps": hi,
        "Reference Plane": 1.0 - _reference(settings),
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
        "unconfirmed": ["Height Ratio's unit", "Min Steps", "Max Steps", "Reference Plane", "Heightmap Channel"],
        "verified_against": SOURCES["unreal"],
        "cannot_express": _limits(settings, "unreal", extra),
    }


def gltf(settings: Settings, depth_uv: float, texture_path: str | None, density: Density | None = None) -> Entry:
    """glTF has no ratified height extension; KHR_materials_parallax_mapping (a closed draft) is the
    closest. heightTexture is a textureInfo: an index into the document's textures (gltf_document)."""
    extra = ["everything but the texture and the factor: the draft leaves the method to the viewer"]
    extra += _channel_limits(settings)
    if _flips_depth(settings):
        extra.append("a depth map (0 is the top): the draft reads heights; invert the texture")
    if _reference(settings) != 0.0:
        extra.append("reference plane: not in the draft")
    if depth_uv < 0.0:
        extra.append("a negative depth: the draft's heightFactor is >= 0; invert the texture instead")
    if texture_path and not texture_path.lower().endswith((".png", ".jpg", ".jpeg")):
        kind = texture_path.rsplit(".", 1)[-1].upper()
        extra.append("the height map is {}: glTF images are PNG or JPEG; convert it".format(kind))
    if settings.get("uv_map"):
        extra.append("UV map {!r}: texCoord 0 assumes it is exported first (TEXCOORD_0)".format(settings["uv_map"]))
    extra += _stretch_limits(density)
    if settings["method"] in LAYERED:
        extra.append("layer count and refinement: left to the viewer")
    entry: dict[str, Any] = {
        "extension": GLTF_EXTENSION,
        "status": "draft (KhronosGroup/glTF PR 2196, closed, not ratified)",
        "parameters": {"heightTexture": {"index": 0, "texCoord": 0}, "heightFactor": max(depth_uv, 0.0)},
        "units": {"heightFactor": "UV units (the draft scales the red channel; its unit is not specified)"},
        "confirmed": ["heightTexture", "heightFactor"],
        "verified_against": SOURCES["gltf"],
        "cannot_express": extra,
    }
    entry["document"] = gltf_document(entry, texture_path) if texture_path else None
    return entry


def gltf_document(entry: Entry, texture_path: str, name: str | None = None) -> dict[str, Any]:
    """A glTF 2.0 fragment with the material alone (no meshes): its image (the height map, relative to
    the JSON beside it), a repeating sampler, the texture and the material with the extension."""
    material: dict[str, Any] = {"extensions": {GLTF_EXTENSION: entry["parameters"]}}
    if name:
        material["name"] = str(name)
    return {
        "asset": {"version": "2.0", "generator": "parallax add-on engine export (a material, no meshes)"},
        "extensionsUsed": [GLTF_EXTENSION],
        "images": [{"uri": quote(texture_path)}],
        "samplers": [{"magFilter": 9729, "minFilter": 9987, "wrapS": 10497, "wrapT": 10497}],
        "textures": [{"sampler": 0, "source": 0}],
        "materials": [material],
    }


def engine_parameters(
    settings: Settings, density: Density | None, texture_path: str | None, name: str | None = None
) -> dict[str, Any]:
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
        "godot": godot(traced, depth_uv, texture_path, density),
        "unity_hdrp": unity_hdrp(traced, depth_m, depth_uv, density, texture_path),
        "unreal": unreal(traced, depth_uv, texture_path, density),
        "gltf": gltf(traced, depth_uv, texture_path, density),
    }
    if name and engines["gltf"]["document"]:
        engines["gltf"]["document"]["materials"][0]["name"] = str(name)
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


def godot_tres(name: str, godot_entry: Entry) -> str:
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


def _godot_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    return repr(float(value))


def _godot_string(text: str) -> str:
    return '"{}"'.format(str(text).replace("\\", "\\\\").replace('"', '\\"'))
