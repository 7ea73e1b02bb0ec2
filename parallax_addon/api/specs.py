"""Parallax from a stored spec: settings() written out (e.g. as JSON beside a material library) and
applied again, so that the same group, values and mode come back."""

import bpy

from .._deps import node_groups
from . import groups, materials, record
from .errors import ParallaxError

# settings() keys apply() takes as they are; the height source's fields are passed one by one.
_GROUP_KEYS = ("method", "layers", "adaptive", "min_layers", "max_layers", "refine_steps", "units")
_HEIGHT_KEYS = ("channel", "convention", "invert", "interpolation", "extension")
_OPTIONAL_KEYS = ("shading_normal", "curvature")  # absent from specs written before the options


def apply_spec(material, spec, height=None):
    """Recreate on `material` the parallax that api.settings() described as `spec` (a dict, or the
    engine JSON with it under "parallax"): same group, scale, reference plane, UV map, clip edges and
    true-displacement mode. height: the Image or node group to read, when the one the spec names is not
    in this file under that name (e.g. appended as "name.001"). The material must not have parallax
    yet. Returns the group node."""
    if isinstance(spec, dict) and "method" not in spec and isinstance(spec.get("parallax"), dict):
        spec = spec["parallax"]
    record.material_tree(material)
    if record.has_record(material):
        raise ParallaxError(
            "material {!r} already has parallax; run api.remove() first, then apply_spec".format(material.name)
        )
    missing = [k for k in (*_GROUP_KEYS, "scale", "reference", "height") if not isinstance(spec, dict) or k not in spec]
    if missing:
        raise ParallaxError(
            "the spec has no {}; pass what api.settings() returns (or its JSON)".format(", ".join(missing))
        )
    source = spec["height"]
    if height is None:
        height = _named_height(source)
    if spec.get("true_displacement") and spec["units"] == "UV":
        raise ParallaxError("the spec turns true displacement on with UV units; that needs units OBJECT or WORLD")
    options = {k: spec[k] for k in _GROUP_KEYS}
    options.update({k: source[k] for k in _HEIGHT_KEYS if k in source})
    options.update({k: bool(spec[k]) for k in _OPTIONAL_KEYS if k in spec})
    if spec.get("shadow"):  # its Sun by name where this file has it, else the scene's strongest
        light = bpy.data.objects.get(spec.get("light") or "")
        options.update(shadow=spec["shadow"], shadow_steps=spec.get("shadow_steps"), light=light)
        options["shadow_softness"] = spec.get("shadow_softness")
    if spec.get("loop") in node_groups.LOOPS:  # dicts from before the loop option have none: the default
        # A zone group from 5.0 becomes unrolled where zones do not exist, as upgrade_groups does on load.
        options["loop"] = spec["loop"] if groups.zones_supported() else "UNROLL"
    if spec.get("engine_layers") in node_groups.spec.ENGINE_LAYERS and groups.zones_supported():
        options["engine_layers"] = spec["engine_layers"]  # without zones both engines run the max count
    node = materials.apply(
        material,
        height=height,
        scale=spec["scale"],
        uv_map=spec.get("uv_map") or None,
        reference=spec["reference"],
        clip_edges=bool(spec.get("clip_edges")),
        rays=spec.get("rays", "ALL"),  # specs written before rays= existed traced every ray
        lod_distance=spec.get("lod_distance"),
        **options,
    )
    try:
        if spec.get("band"):  # specs written before bands have none
            materials.update(material, band=spec["band"])
        if spec.get("true_displacement"):
            materials.use_true_displacement(material, True, dicing_rate=spec.get("dicing_rate"))
    except ParallaxError:
        materials.remove(material)  # all or nothing
        raise
    return node


def _named_height(source):
    if source.get("image"):
        found = bpy.data.images.get(source["image"])
        kind = "image"
    else:
        found = bpy.data.node_groups.get(source.get("group", ""))
        kind = "node group"
    if found is None:
        raise ParallaxError(
            "the spec reads the {} {!r}, which is not in this file; load it or pass height=".format(
                kind, source.get("image") or source.get("group")
            )
        )
    return found
