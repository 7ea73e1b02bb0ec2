"""Engine parameters and catalog UUIDs on numbers (no bpy).

What it checks (the manual's test page is generated from these docstrings):

The conversions on numbers (0.04 m -> `_HeightPoMAmplitude` 4.0 and Godot 4.0 or 2.0 by UV density, layer
clipping, flags, what each engine cannot express, the `.tres` text, stable catalog UUIDs).
"""

import uuid

import pytest

from parallax_addon import engines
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
    assert out["unity_hdrp"]["parameters"]["_HeightCenter"] == 0.5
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
