"""The tangent-space view vector is right on rotated objects, mirrored and rotated UVs, negative and
uniform scale, and the full parallax result does not change under those transforms.

What it checks (the manual's test page is generated from these docstrings):

The view vector against the analytic frame for plain, rotated object, mirrored U / V, rotated UVs, negative
and uniform scale; and POM results equal under rotation, uniform scale, mirrored UVs (u' = 1 - u) and negative
scale (= mirrored UVs).
"""

import math

import bpy  # noqa: F401  (bpy first: it provides mathutils)
import numpy as np
import pytest
from harness import RES, Rig, analytic_view, steep_field
from mathutils import Matrix

from parallax_addon import api
from parallax_addon import numpy_parallax as npx

PLAIN = [(0, 0), (1, 0), (1, 1), (0, 1)]
MIRROR_U = [(1, 0), (0, 0), (0, 1), (1, 1)]
MIRROR_V = [(0, 1), (1, 1), (1, 0), (0, 0)]
ROTATED_UV = [(1, 0), (1, 1), (0, 1), (0, 0)]  # UVs turned 90 degrees on the face
ROTATION = Matrix.Rotation(0.7, 4, "Z") @ Matrix.Rotation(-0.5, 4, "X") @ Matrix.Rotation(0.3, 4, "Y")

FRAMES = {
    "plain": {},
    "mirror_u": {"uv_corners": MIRROR_U},
    "mirror_v": {"uv_corners": MIRROR_V},
    "rotated_uv": {"uv_corners": ROTATED_UV},
    "negative_scale": {"scale": (-1, 1, 1)},
    "uniform_scale": {"size": 1.0, "scale": (2, 2, 2)},
}


def _rotate_scene(rig):
    rig.plane.matrix_world = ROTATION @ rig.plane.matrix_world
    rig.camera.matrix_world = ROTATION @ rig.camera.matrix_world


@pytest.mark.parametrize("case", list(FRAMES) + ["rotated_object"])
def test_view_vector_matches_geometry(case):
    rig = Rig(elevation=30, **FRAMES.get(case, {}))
    if case == "rotated_object":
        _rotate_scene(rig)
    uv, cover = rig.uv0()
    view = rig.view()
    expected = analytic_view(rig, uv, cover)
    err = np.abs(view[cover] - expected[cover]).max()
    assert err < 2e-4, f"{case}: tangent view off by {err}"


def _pom_uv(rig, values):
    image, _ = rig.image("h", values)
    group = api.build_group(method="pom", layers=32, height=image)
    uv, _ = rig.group_output(group, 0.06)
    return uv


def _close(a, b, cover):
    return npx.error_summary(npx.texel_error(a[cover], b[cover], (RES, RES)))["p99"] <= 0.01


# Each Rig starts a fresh file, so every comparison finishes one rig before it builds the next.


def test_rotated_object_renders_like_plain():
    values = steep_field()
    plain = Rig(elevation=30)
    _, cover = plain.uv0()
    base = _pom_uv(plain, values)
    rotated = Rig(elevation=30)
    _rotate_scene(rotated)
    assert _close(base, _pom_uv(rotated, values), cover)


def test_mirrored_uv_renders_the_mirror_image():
    """A U-mirrored plane showing the U-mirrored map shows the same relief: u' = 1 - u per pixel."""
    values = steep_field()
    plain = Rig(elevation=30)
    _, cover = plain.uv0()
    base = _pom_uv(plain, values)
    mirrored = _pom_uv(Rig(elevation=30, uv_corners=MIRROR_U), values[:, ::-1])
    mirrored[:, 0] = 1.0 - mirrored[:, 0]
    assert _close(base, mirrored, cover)


def test_negative_scale_equals_mirrored_uvs():
    """Scale x = -1 lays the UVs out mirrored in the world, like mirrored UVs on a plain plane."""
    values = steep_field()
    neg = Rig(elevation=30, scale=(-1, 1, 1))
    _, cover = neg.uv0()
    base = _pom_uv(neg, values)
    assert _close(base, _pom_uv(Rig(elevation=30, uv_corners=MIRROR_U), values), cover)


def test_uniform_scale_equals_plain():
    values = steep_field()
    plain = Rig(elevation=30)
    _, cover = plain.uv0()
    base = _pom_uv(plain, values)
    assert _close(base, _pom_uv(Rig(elevation=30, size=1.0, scale=(2, 2, 2)), values), cover)


def test_grazing_view_stays_finite():
    """At 3 degrees V.z is tiny; the offset is huge but nothing turns NaN or infinite."""
    rig = Rig(elevation=3, resolution=32)
    image, _ = rig.image("h", steep_field())
    for method in ("parallax", "pom", "secant"):
        uv, depth = rig.group_output(api.build_group(method=method, layers=16, height=image), 0.06)
        _, cover = rig.uv0()
        assert np.isfinite(uv[cover]).all() and np.isfinite(depth[cover]).all(), method
        assert math.isfinite(float(depth[cover].mean()))
