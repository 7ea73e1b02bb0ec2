"""Engine parameters and catalog UUIDs on numbers (no bpy); each engine's relief depth derived from
its own shader formula; the glTF fragment through the Khronos validator; the .tres through a Godot
resource parser.

What it checks (the manual's test page is generated from these docstrings):

The conversions on numbers (0.04 m -> `_HeightPoMAmplitude` 4.0 and Godot 4.0 or 2.0 by UV density, layer
clipping, flags, what each engine cannot express, the `.tres` text, stable catalog UUIDs); each engine's
relief depth from its shader formula, written out in the test with its source (HDRP `LitDataDisplacement.hlsl`
/ `PerPixelDisplacement.hlsl`, Godot `material.cpp`; Unreal and glTF taken as UV-unit POM, marked
unconfirmed), on plain, tiled, uniformly and non-uniformly scaled planes in each unit: within 1% of Blender's;
HDRP's adaptive step count against its formula; the glTF fragment through the Khronos validator (and a broken
one refused); the `.tres` through `godot-parser` (Height-group properties only, a stray line refused).
`tests/engine_checks.py` holds the validator and parser checks.
"""

import json
import math
import uuid
from typing import NamedTuple

import engine_checks
import numpy as np
import pytest

from parallax_addon import engines, numpy_parallax
from parallax_addon.tools import catalogs


def _settings(**over):
    s = {
        "method": "pom",
        "layers": 32,
        "adaptive": False,
        "min_layers": 0,
        "max_layers": 0,
        "refine_steps": 0,
        "units": "OBJECT",
        "uv_map": "",
        "height": {"image": "h", "group": "", "channel": "R", "convention": "HEIGHT", "invert": False},
        "scale": 0.04,
        "reference": 0.0,
        "midlevel": 1.0,
        "clip_edges": False,
    }
    s.update(over)
    return s


ONE_UV_PER_METRE = engines.surface(uv_area=4.0, world_area=4.0, texture_width=512)
TWO_METRE_PLANE = engines.surface(uv_area=1.0, world_area=4.0, texture_width=512)  # UVs 0..1 on 2 m


def test_surface_density_from_areas():
    assert TWO_METRE_PLANE["uv_per_metre"] == pytest.approx(0.5)
    assert TWO_METRE_PLANE["metres_per_uv"] == pytest.approx(2.0)
    assert TWO_METRE_PLANE["texels_per_metre"] == pytest.approx(256.0)
    assert engines.surface(0.0, 4.0) is None


def test_four_centimetres_of_relief():
    """0.04 m of Object-space relief: HDRP 4.0 cm; Godot 4.0 on one UV unit per metre, 2.0 on a 2 m tile."""
    out = engines.engine_parameters(_settings(), ONE_UV_PER_METRE, "h.png")
    hdrp = out["engines"]["unity_hdrp"]["parameters"]
    assert hdrp["_HeightPoMAmplitude"] == pytest.approx(4.0)
    assert hdrp["_DisplacementMode"] == 2
    assert hdrp["_PPDPrimitiveLength"] == pytest.approx(1.0)
    assert out["engines"]["godot"]["parameters"]["heightmap_scale"] == pytest.approx(4.0)
    assert out["relief"]["depth_cm"] == pytest.approx(4.0)

    out = engines.engine_parameters(_settings(), TWO_METRE_PLANE, "h.png")
    assert out["engines"]["unity_hdrp"]["parameters"]["_HeightPoMAmplitude"] == pytest.approx(4.0)
    assert out["engines"]["unity_hdrp"]["parameters"]["_PPDPrimitiveLength"] == pytest.approx(2.0)
    # Godot offsets in UV units: 0.04 m on a 2 m tile is 0.02 UV = heightmap_scale 2.0
    assert out["engines"]["godot"]["parameters"]["heightmap_scale"] == pytest.approx(2.0)
    assert out["engines"]["unreal"]["parameters"]["Height Ratio"] == pytest.approx(0.02)
    assert out["engines"]["gltf"]["parameters"]["heightFactor"] == pytest.approx(0.02)
    assert "draft" in out["engines"]["gltf"]["status"]


def test_hdrp_primitive_size_per_uv_axis():
    stretched = engines.surface(1.0, 12.0, metres_per_u=6.0, metres_per_v=2.0)
    hdrp = engines.engine_parameters(_settings(), stretched, "h")["engines"]["unity_hdrp"]["parameters"]
    assert (hdrp["_PPDPrimitiveLength"], hdrp["_PPDPrimitiveWidth"]) == (6.0, 2.0)
    assert hdrp["_HeightPoMAmplitude"] == pytest.approx(4.0)


def test_uv_units_and_object_scale():
    # UV depth 0.05 on a 2 m tile is 0.1 m of world depth
    d_m, d_uv, assumed = engines.relief_depth(_settings(units="UV", scale=0.05), TWO_METRE_PLANE)
    assert (d_m, d_uv, assumed) == (pytest.approx(0.1), pytest.approx(0.05), False)
    # Object units follow the object's scale along the normal
    scaled = engines.surface(1.0, 36.0, object_scale=3.0)
    d_m, d_uv, _ = engines.relief_depth(_settings(units="OBJECT", scale=0.02), scaled)
    assert d_m == pytest.approx(0.06) and d_uv == pytest.approx(0.06 / 6)
    d_m, _, _ = engines.relief_depth(_settings(units="WORLD", scale=0.02), scaled)
    assert d_m == pytest.approx(0.02)
    # nothing measured: one UV unit per metre, and the JSON says it was assumed
    assert engines.relief_depth(_settings(units="UV", scale=0.05), None) == (0.05, 0.05, True)


def test_layer_rule_to_engine_ranges():
    s = _settings(adaptive=True, layers=0, min_layers=8, max_layers=128)
    out = engines.engine_parameters(s, ONE_UV_PER_METRE, "h.png")["engines"]
    g, h, u = out["godot"], out["unity_hdrp"], out["unreal"]
    assert (g["parameters"]["heightmap_min_layers"], g["parameters"]["heightmap_max_layers"]) == (8, 64)
    assert (h["parameters"]["_PPDMinSamples"], h["parameters"]["_PPDMaxSamples"]) == (8, 64)
    assert (u["parameters"]["Min Steps"], u["parameters"]["Max Steps"]) == (8, 128)
    assert any("layers above 64" in c for c in g["cannot_express"])
    assert any("layers above 64" in c for c in h["cannot_express"])
    assert not any("layers above" in c for c in u["cannot_express"])
    fixed = engines.engine_parameters(_settings(layers=16), ONE_UV_PER_METRE, "h.png")["engines"]["godot"]
    assert (fixed["parameters"]["heightmap_min_layers"], fixed["parameters"]["heightmap_max_layers"]) == (16, 16)
    single = engines.engine_parameters(_settings(method="parallax", layers=0), None, "h.png")["engines"]["godot"]
    assert single["parameters"]["heightmap_deep_parallax"] is False
    assert any("1 / V.z" in c for c in single["cannot_express"])


def test_what_each_engine_cannot_express():
    s = _settings(method="secant", refine_steps=5, reference=0.5, midlevel=0.5)
    out = engines.engine_parameters(s, ONE_UV_PER_METRE, "h.png")["engines"]
    assert any("secant refinement (5 steps)" in c for c in out["godot"]["cannot_express"])
    assert any("reference plane 0.5" in c for c in out["godot"]["cannot_express"])
    assert any("fixed at 3" in c for c in out["unity_hdrp"]["cannot_express"])
    # HDRP's pixel displacement forces _HeightCenter to 1 and never reads it: the plane is a limit
    assert out["unity_hdrp"]["parameters"]["_HeightCenter"] == 1.0
    assert any("reference plane 0.5" in c and "_HeightCenter" in c for c in out["unity_hdrp"]["cannot_express"])
    assert out["unreal"]["parameters"]["Reference Plane"] == 0.5
    assert out["unreal"]["confirmed"] == ["Heightmap Texture", "Height Ratio"]
    hdrp3 = engines.engine_parameters(_settings(method="secant", refine_steps=3), None, "h")["engines"]["unity_hdrp"]
    assert not any("secant" in c for c in hdrp3["cannot_express"])


def test_the_cone_method_exports_as_pom_and_says_so():
    out = engines.engine_parameters(_settings(method="cone", layers=16), ONE_UV_PER_METRE, "h.png")["engines"]
    pom = engines.engine_parameters(_settings(method="pom", layers=16), ONE_UV_PER_METRE, "h.png")["engines"]
    for name, entry in out.items():
        assert entry["cannot_express"][0] == "relaxed cone steps (a baked cone map): exported as POM with 16 layers"
        assert entry["parameters"] == pom[name]["parameters"]


def test_the_max_mip_method_exports_as_pom_of_as_many_reads_and_says_so():
    out = engines.engine_parameters(_settings(method="maxmip", layers=24, refine_steps=3), None, "h.png")["engines"]
    pom = engines.engine_parameters(_settings(method="pom", layers=31), None, "h.png")["engines"]
    for name, entry in out.items():
        assert entry["cannot_express"][0].startswith("max-mip traversal (a baked pyramid): exported as POM with 31")
        assert entry["parameters"] == pom[name]["parameters"]


def test_depth_convention_flags():
    def flip(**height):
        s = _settings(height={"image": "h", "channel": "R", **height})
        return engines.engine_parameters(s, None, "h")["engines"]["godot"]["parameters"]["heightmap_flip_texture"]

    assert flip(convention="HEIGHT", invert=False) is False
    assert flip(convention="DEPTH", invert=False) is True
    assert flip(convention="DEPTH", invert=True) is False
    g = engines.engine_parameters(_settings(height={"image": "h", "channel": "G"}), None, "h")["engines"]
    assert any("channel G" in c for c in g["godot"]["cannot_express"])
    assert g["unreal"]["parameters"]["Heightmap Channel"] == [0.0, 1.0, 0.0, 0.0]


def test_godot_tres_text():
    godot = engines.engine_parameters(_settings(), TWO_METRE_PLANE, "../textures/a/h.png")["engines"]["godot"]
    text = engines.godot_tres('Bricks "old"', godot)
    assert text.startswith('[gd_resource type="StandardMaterial3D"')
    assert '[ext_resource type="Texture2D" path="../textures/a/h.png" id="1_height"]' in text
    assert 'resource_name = "Bricks \\"old\\""' in text
    scale = next(line for line in text.splitlines() if line.startswith("heightmap_scale = "))
    assert float(scale.split(" = ")[1]) == pytest.approx(2.0)
    assert "heightmap_deep_parallax = true" in text and "heightmap_min_layers = 32" in text


def test_catalog_uuids_are_stable(tmp_path):
    a = catalogs.catalog_uuid("Parallax/Bricks")
    assert a == catalogs.catalog_uuid(" Parallax//Bricks/ ") == catalogs.catalog_uuid("Parallax\\Bricks")
    assert a != catalogs.catalog_uuid("Parallax/Tiles")
    assert uuid.UUID(a).version == 5
    (tmp_path / catalogs.CATS_FILE).write_text(
        "VERSION 1\n\n0a0b0c0d-0000-4000-8000-000000000001:Mine/Rocks:Mine-Rocks\n"
    )
    first = catalogs.write(str(tmp_path), ["Parallax/Bricks"])
    text = (tmp_path / catalogs.CATS_FILE).read_text()
    assert catalogs.write(str(tmp_path), ["Parallax/Bricks"]) == first == {"Parallax/Bricks": a}
    assert (tmp_path / catalogs.CATS_FILE).read_text() == text  # a second write changes nothing
    entries = catalogs.read(str(tmp_path))
    assert entries["0a0b0c0d-0000-4000-8000-000000000001"][0] == "Mine/Rocks"  # the user's catalog kept
    assert entries[a][0] == "Parallax/Bricks" and entries[catalogs.catalog_uuid("Parallax")][0] == "Parallax"
    assert "\nVERSION 1\n" in text


# --- The relief depth each engine draws, from its own shader's formula -------------------------------
# A plane of a x b metres (in its own coordinates) with UVs spanning tu x tv, scaled (sx, sy, sz) by its
# object: Blender's X along U, Y along V, Z the normal (Unity's X, Z, Y after the usual axis conversion).


class Plane(NamedTuple):
    a: float = 1.0
    b: float = 1.0
    tu: float = 1.0
    tv: float = 1.0
    scale: tuple = (1.0, 1.0, 1.0)

    def world_per_uv(self, axis):  # world metres per U (0) or V (1) unit
        return (self.a * self.scale[0] / self.tu, self.b * self.scale[1] / self.tv)[axis]

    def density(self):
        sx, sy, sz = self.scale
        return engines.surface(
            uv_area=self.tu * self.tv,
            world_area=self.a * sx * self.b * sy,
            object_scale=sz,
            metres_per_u=self.world_per_uv(0),
            metres_per_v=self.world_per_uv(1),
            object_metres_per_u=self.a / self.tu,
            object_metres_per_v=self.b / self.tv,
        )


def blender_depth(settings, plane, axis):
    """The add-on's relief depth in world metres (as Cycles displaces): UV units scale the UV space,
    Object units follow the object's scale along the normal, World units are metres."""
    units, scale = settings["units"], settings["scale"]
    if units == "UV":
        return scale * plane.world_per_uv(axis)
    return scale * (plane.scale[2] if units == "OBJECT" else 1.0)


def _view(axis, theta):
    v = [0.0, 0.0, math.cos(theta)]
    v[axis] = math.sin(theta)
    return v


def hdrp_depth(p, plane, axis, theta=0.5):
    """HDRP Lit, pixel displacement (Unity-Technologies/Graphics, HDRP Runtime/Material/Lit/
    LitDataDisplacement.hlsl, ApplyPerPixelDisplacement, and core ShaderLibrary/PerPixelDisplacement.hlsl):
      maxHeight = |_HeightAmplitude| (* _InvTilingScale with _DISPLACEMENT_LOCK_TILING_SCALE)
      uvSpaceScale = _InvPrimScale.xy * _BaseColorMap_ST.xy * maxHeight
      viewDirTS = TransformWorldToTangent(V) * GetDisplacementObjectScale(false).xzy
        (lengths of the world-to-object rows = 1 / object scale; the normal axis only with
         _PIXEL_DISPLACEMENT_LOCK_OBJECT_SCALE, else 1)
      viewDirUV = normalize(float3(viewDirTS.xy * uvSpaceScale, viewDirTS.z))
      ParallaxOcclusionMapping: UV offset viewDirUV.xy / -viewDirUV.z per unit of depth (1 = top)
    _HeightAmplitude as ValidateMaterial writes it (BaseLitAPI.SetupDisplacement: _HeightPoMAmplitude *
    0.01); _InvPrimScale as the inspector writes it (SurfaceOptionUIBlock: 1 / length, 1 / width)."""
    sx, sy, sz = plane.scale
    max_height = abs(p["_HeightPoMAmplitude"] * 0.01)
    st = (1.0, 1.0)  # _BaseColorMap_ST: the add-on's UVs are the mesh's
    if p["_DisplacementLockTilingScale"]:
        max_height *= 2.0 / (abs(st[0]) + abs(st[1]))  # _InvTilingScale
    inv_prim = (1.0 / p["_PPDPrimitiveLength"], 1.0 / p["_PPDPrimitiveWidth"])
    uv_space_scale = [inv_prim[i] * st[i] * max_height for i in (0, 1)]
    v = _view(axis, theta)
    view_ts = [v[0] / sx, v[1] / sy, v[2] / (sz if p["_DisplacementLockObjectScale"] else 1.0)]
    view_uv = [view_ts[0] * uv_space_scale[0], view_ts[1] * uv_space_scale[1], view_ts[2]]
    norm = math.sqrt(sum(c * c for c in view_uv))
    view_uv = [c / norm for c in view_uv]
    offset_uv = abs(view_uv[axis] / view_uv[2])  # at the bottom of the relief (height 0)
    return offset_uv * plane.world_per_uv(axis) / math.tan(theta)


def godot_depth(p, plane, axis, theta=1e-3):
    """Godot 4 BaseMaterial3D (godotengine/godot scene/resources/material.cpp, _update_shader):
      view_dir = normalize(normalize(-VERTEX) * mat3(TANGENT, -BINORMAL, NORMAL))  (a unit vector: the
        frame is normalized, scene_forward_clustered.glsl)
      P = view_dir.xy * heightmap_scale * 0.01; delta = P / num_layers; ofs -= delta down to depth 1
    so the offset at the bottom is P: view_dir.xy per unit depth, no 1 / view_dir.z. The depth is the
    limit toward the normal (Godot's relief flattens as cos of the view angle: a listed limit)."""
    v = _view(axis, theta)
    offset_uv = abs(v[axis] * p["heightmap_scale"] * 0.01)
    return offset_uv * plane.world_per_uv(axis) / math.tan(theta)


def uv_ratio_depth(ratio, plane, axis, theta=0.5):
    """Unreal's Height Ratio and glTF's heightFactor, taken as a POM depth in UV units (UV offset
    ratio * V.xy / V.z at the bottom). NOT from a published formula: Unreal's unit is unconfirmed and the
    glTF draft leaves the offset to the viewer ('implementation defined'); the JSON says so."""
    v = _view(axis, theta)
    return abs(ratio * v[axis] / v[2]) * plane.world_per_uv(axis) / math.tan(theta)


ISOTROPIC = {
    "plain 1 m": Plane(),
    "2 m tile": Plane(a=2.0, b=2.0),
    "tiled UVs 4x": Plane(tu=4.0, tv=4.0),
    "scaled 2x": Plane(scale=(2.0, 2.0, 2.0)),
    "scaled (1, 1, 3)": Plane(scale=(1.0, 1.0, 3.0)),
    "scaled (0.5, 0.5, 2), tiled 3x": Plane(tu=3.0, tv=3.0, scale=(0.5, 0.5, 2.0)),
}
UNITS = {"UV": 0.03, "OBJECT": 0.04, "WORLD": 0.05}


@pytest.mark.parametrize("units", sorted(UNITS))
@pytest.mark.parametrize("case", sorted(ISOTROPIC))
def test_every_engine_draws_the_same_relief_depth(case, units):
    plane = ISOTROPIC[case]
    s = _settings(units=units, scale=UNITS[units])
    out = engines.engine_parameters(s, plane.density(), "h.png")["engines"]
    for axis in (0, 1):
        want = blender_depth(s, plane, axis)
        got = {
            "unity_hdrp": hdrp_depth(out["unity_hdrp"]["parameters"], plane, axis),
            "godot": godot_depth(out["godot"]["parameters"], plane, axis),
            "unreal": uv_ratio_depth(out["unreal"]["parameters"]["Height Ratio"], plane, axis),
            "gltf": uv_ratio_depth(out["gltf"]["parameters"]["heightFactor"], plane, axis),
        }
        for engine, depth in got.items():
            assert depth == pytest.approx(want, rel=0.01), (case, units, axis, engine)
    hdrp = out["unity_hdrp"]["parameters"]
    assert hdrp["_HeightAmplitude"] == pytest.approx(hdrp["_HeightPoMAmplitude"] * 0.01)  # as ValidateMaterial
    assert hdrp["_InvPrimScale"][:2] == pytest.approx([1 / hdrp["_PPDPrimitiveLength"], 1 / hdrp["_PPDPrimitiveWidth"]])


def test_hdrp_on_scaled_objects_writes_the_object_space_size():
    """The issue's cases: a 1 m plane scaled 2x came out 0.5x as deep (world size per UV written);
    (1, 1, 3) in Object units 3x as deep (the world depth written under lock object scale)."""
    scaled = Plane(scale=(2.0, 2.0, 2.0))
    p = engines.engine_parameters(_settings(units="WORLD", scale=0.05), scaled.density(), "h")["engines"]
    p = p["unity_hdrp"]["parameters"]
    assert (p["_PPDPrimitiveLength"], p["_PPDPrimitiveWidth"]) == (1.0, 1.0)  # the mesh's own metres per UV
    assert p["_HeightPoMAmplitude"] == pytest.approx(5.0) and p["_DisplacementLockObjectScale"] == 0
    tall = Plane(scale=(1.0, 1.0, 3.0))
    p = engines.engine_parameters(_settings(units="OBJECT", scale=0.04), tall.density(), "h")["engines"]
    p = p["unity_hdrp"]["parameters"]
    assert p["_HeightPoMAmplitude"] == pytest.approx(4.0) and p["_DisplacementLockObjectScale"] == 1
    assert hdrp_depth(p, tall, 0) == pytest.approx(0.12, rel=1e-6)  # HDRP scales it by 3 along the normal
    assert not any("primitive size" in c for c in _hdrp_limits(tall))
    tiny = Plane(a=0.05, b=0.05, tu=10.0, tv=10.0)  # 5 mm per UV unit: under the inspector's 0.01 clamp
    assert any("primitive size under 0.01 m" in c for c in _hdrp_limits(tiny))


def _hdrp_limits(plane):
    return engines.engine_parameters(_settings(), plane.density(), "h")["engines"]["unity_hdrp"]["cannot_express"]


@pytest.mark.parametrize("units", ["OBJECT", "WORLD"])
def test_stretched_objects_hdrp_matches_both_axes_the_others_say_they_cannot(units):
    plane = Plane(scale=(2.0, 1.0, 1.0))  # U spans 2 m, V 1 m
    s = _settings(units=units, scale=UNITS[units])
    out = engines.engine_parameters(s, plane.density(), "h.png")["engines"]
    p = out["unity_hdrp"]["parameters"]
    for axis in (0, 1):
        assert hdrp_depth(p, plane, axis) == pytest.approx(blender_depth(s, plane, axis), rel=0.01)
    for engine in ("godot", "unreal", "gltf"):
        (line,) = [c for c in out[engine]["cannot_express"] if c.startswith("stretched UVs")]
        assert "+41.4% deep along U and -29.3% along V" in line  # sqrt(2) and 1 / sqrt(2) of the mean
    assert not any(c.startswith("stretched") for c in out["unity_hdrp"]["cannot_express"])


def test_hdrp_adaptive_samples_are_flagged_with_hdrps_own_count():
    """numSteps = (int)lerp(_PPDMinSamples, _PPDMaxSamples, saturate(acos(viewDirUV.z) / (pi / 2)))
    (LitDataDisplacement.hlsl), on the UV-scaled view of hdrp_depth above; the add-on's rule is
    mix(max, min, cos)."""
    plane = Plane()
    s = _settings(adaptive=True, layers=0, min_layers=8, max_layers=64, units="OBJECT", scale=0.04)
    out = engines.engine_parameters(s, plane.density(), "h.png")["engines"]["unity_hdrp"]
    p = out["parameters"]
    theta = math.radians(45.0)
    amp = p["_HeightPoMAmplitude"] * 0.01
    view_uv_z = math.cos(theta) / math.hypot(math.sin(theta) * amp / p["_PPDPrimitiveLength"], math.cos(theta))
    hdrp = int(8 + (64 - 8) * min(max(math.acos(view_uv_z) / (math.pi / 2), 0.0), 1.0))
    # the add-on's count as its numpy march takes it (V.z in UV units is cos of the angle on this plane)
    view = np.array([[math.sin(theta), 0.0, math.cos(theta)]], np.float32)
    addon = float(numpy_parallax.layer_count(view, min_layers=8, max_layers=64)[0])
    assert engines.addon_layers(8, 64, 45.0) == pytest.approx(addon, rel=1e-5)
    assert hdrp == engines.hdrp_steps(8, 64, 45.0, 0.04) == 9 and round(addon) == 24
    (line,) = [c for c in out["cannot_express"] if c.startswith("adaptive samples")]
    assert "at 45 degrees HDRP runs 9 steps where the add-on runs 24" in line
    fixed = engines.engine_parameters(_settings(layers=16), plane.density(), "h")["engines"]["unity_hdrp"]
    assert not any(c.startswith("adaptive") for c in fixed["cannot_express"])


def test_channel_l_is_exported_as_r_and_says_so():
    s = _settings(height={"image": "h", "channel": "L", "convention": "HEIGHT", "invert": False})
    out = engines.engine_parameters(s, None, "h.png")["engines"]
    for entry in out.values():
        assert any(c.startswith("height in channel L") and "exported as R" in c for c in entry["cannot_express"])
    assert out["unreal"]["parameters"]["Heightmap Channel"] == [1.0, 0.0, 0.0, 0.0]


def test_unreal_stays_marked_unconfirmed_and_every_engine_cites_its_source():
    out = engines.engine_parameters(_settings(), ONE_UV_PER_METRE, "h.png")["engines"]
    assert "Height Ratio's unit" in out["unreal"]["unconfirmed"] and "Reference Plane" in out["unreal"]["unconfirmed"]
    assert "not confirmed" in out["unreal"]["units"]["Height Ratio"]
    assert "material.cpp" in out["godot"]["verified_against"][0]
    assert any("LitDataDisplacement.hlsl" in v for v in out["unity_hdrp"]["verified_against"])
    assert any("PR 2196" in v for v in out["gltf"]["verified_against"])
    assert any("_InvPrimScale" in n for n in out["unity_hdrp"]["notes"])


# --- The glTF fragment through the Khronos validator -------------------------------------------------


def test_gltf_fragment_passes_the_khronos_validator(tmp_path):
    out = engines.engine_parameters(_settings(), TWO_METRE_PLANE, "../../textures/a/h.png", name="Bricks")
    entry = out["engines"]["gltf"]
    document = entry["document"]
    assert entry["extension"] == "KHR_materials_parallax_mapping" == document["extensionsUsed"][0]
    material = document["materials"][0]
    assert material["name"] == "Bricks"
    ext = material["extensions"]["KHR_materials_parallax_mapping"]
    engine_checks.check_texture_info(ext["heightTexture"], document)
    assert ext["heightFactor"] == pytest.approx(0.02) and ext["heightFactor"] >= 0.0  # the draft's minimum
    engine_checks.png(tmp_path / "textures" / "a" / "h.png")
    report = engine_checks.gltf_report(document, tmp_path / "engines" / "a" / "Bricks.gltf")
    issues = report["issues"]
    assert issues["numErrors"] == 0 and issues["numWarnings"] == 0, issues["messages"]
    codes = {m["code"] for m in issues["messages"]}
    assert "UNSUPPORTED_EXTENSION" in codes  # the draft: the validator reads it as unknown, not as wrong
    assert report["info"]["extensionsUsed"] == ["KHR_materials_parallax_mapping"]
    images = [r for r in report["info"]["resources"] if r["pointer"] == "/images/0"]
    assert images and images[0]["mimeType"] == "image/png"  # the height map was read and recognised

    # the validator does fail a broken fragment: a texture pointing at no image, an undeclared extension
    broken = json.loads(json.dumps(document))
    broken["textures"][0]["source"] = 3
    broken["extensionsUsed"] = []
    report = engine_checks.gltf_report(broken, tmp_path / "engines" / "a" / "Broken.gltf")
    codes = {m["code"] for m in report["issues"]["messages"]}
    assert {"UNRESOLVED_REFERENCE", "UNDECLARED_EXTENSION"} <= codes


def test_gltf_limits_of_the_draft():
    out = engines.engine_parameters(_settings(uv_map="Tiles"), None, "h.exr")["engines"]["gltf"]
    assert any("height map is EXR" in c and "PNG or JPEG" in c for c in out["cannot_express"])
    assert any("UV map 'Tiles'" in c for c in out["cannot_express"])
    assert engines.engine_parameters(_settings(), None, None)["engines"]["gltf"]["document"] is None


# --- The Godot .tres through a Godot resource parser -------------------------------------------------


@pytest.mark.parametrize("method", ["pom", "parallax", "secant"])
def test_godot_tres_parses_as_a_standard_material(method):
    import pyparsing  # here, not at the top: the LTS smoke venvs collect this module without it

    godot = engines.engine_parameters(_settings(method=method), TWO_METRE_PLANE, "../../textures/a/h.png")
    props, path = engine_checks.check_tres(engines.godot_tres('Bricks "old"', godot["engines"]["godot"]))
    assert path == "../../textures/a/h.png" and props["resource_name"] == 'Bricks "old"'
    assert props["heightmap_scale"] == pytest.approx(2.0)
    assert props["heightmap_deep_parallax"] is (method != "parallax")
    with pytest.raises(pyparsing.ParseException):  # the parser is strict: a stray line is refused
        engine_checks.parse_tres(engines.godot_tres("x", godot["engines"]["godot"]) + "heightmap_scale 2.0\n")
