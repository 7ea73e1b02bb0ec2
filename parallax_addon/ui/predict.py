"""The panel's camera-view error prediction: the prediction core (api.prediction) fed with the
material's Parallax settings, and the last result per material, which the panel shows (computed by an
operator, never in draw())."""

from ..api import prediction
from ..api.prediction import (  # noqa: F401  (the UI's and the tests' names for the core)
    LADDER,
    MAX_POINTS,
    MIN_SEEN_COS,
    Prediction,
    _frame_coords,
    cast,
    clear_cache,
    height_field,
    image_key,
    view_samples,
)
from .properties import height_of


def quick_reason(material, cameras):
    """Why no prediction can be made, from what costs nothing to check (the panel shows it), or ""."""
    return prediction.quick_reason(height_of(material), cameras)


def predict(material, cameras=None, scene=None, max_points=MAX_POINTS):
    """Prediction for the material's Parallax settings as the cameras (default: the scene camera) see it."""
    return prediction.predict(material, material.parallax, height_of(material), cameras, scene, max_points)


def smallest_layers(material, budget, cameras=None, scene=None, max_points=MAX_POINTS):
    """(layers, Prediction, met) for the material's Parallax settings (see api.prediction.smallest_layers)."""
    return prediction.smallest_layers(
        material, material.parallax, height_of(material), budget, cameras, scene, max_points
    )


_shown = {}


def _shown_key(material, scene):
    """What the shown prediction depends on that the panel can check for free (not the meshes)."""
    s = material.parallax
    camera = scene.camera.name if scene.camera else ""
    height = getattr(height_of(material), "name", "")
    return (
        scene.name,
        camera,
        height,
        s.method,
        s.layers,
        s.adaptive,
        s.min_layers,
        s.max_layers,
        s.refine_steps,
        s.units,
        s.scale,
        s.reference,
        s.channel,
        s.convention,
        s.invert,
        s.interpolation,
        s.extension,
        s.uv_map,
        s.curvature,
        s.shadow,
        s.shadow_steps,
        s.shadow_softness,
        s.shadow_light.name if s.shadow_light else "",
    )


def store(material, scene, result):
    """Keep `result` as the prediction the panel shows for `material`."""
    _shown[material.session_uid] = (_shown_key(material, scene), result)


def shown(material, scene):
    """(the last stored Prediction or None, whether the settings are still those it was made for)."""
    entry = _shown.get(material.session_uid)
    if entry is None:
        return None, False
    key, result = entry
    return result, key == _shown_key(material, scene)
