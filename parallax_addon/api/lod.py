"""Where the relief stops being visible: the distance beyond which its largest shift on screen is under
a pixel budget, from the scene's cameras and resolution (for apply/update(lod_distance=...)).

A relief `h` deep (scene units) seen from distance d moves a surface point by at most h cos(elevation)
f / d pixels on screen, whatever the view angle (the parallax shift along the surface is h cot(e),
foreshortened by sin(e)), with f the focal length in pixels. So beyond D = h f / budget the shift is
under `budget` pixels everywhere, and a flat surface there differs from the relief by less than that.
"""

import math

from .._deps import node_groups
from . import consumers, kinds, record
from .errors import ParallaxError, finite


def focal_pixels(scene, camera):
    """The camera's focal length in pixels of the scene's render resolution."""
    r = scene.render
    rx, ry = (r.resolution_x * r.resolution_percentage / 100.0, r.resolution_y * r.resolution_percentage / 100.0)
    data = camera.data
    fit = data.sensor_fit
    side = rx if fit == "HORIZONTAL" else ry if fit == "VERTICAL" else max(rx, ry)
    return 0.5 * side / math.tan(0.5 * data.angle)


def relief_depth(material):
    """The relief's depth in scene units: Scale in World units, Scale times the largest object scale
    of the meshes using the material in Object units."""
    tree = record.material_tree(material)
    node = tree.nodes.get(record.load(material)["node"])
    spec = node_groups.spec_of(getattr(node, "node_tree", None))
    if spec is None:
        raise ParallaxError("the parallax node of {!r} was deleted or replaced".format(material.name))
    if spec.units == "UV":
        raise ParallaxError(
            "material {!r} uses UV units, which have no size in the scene; a distance switch needs "
            "units='OBJECT' or 'WORLD'".format(material.name)
        )
    scale = node.inputs["Scale"].default_value
    if spec.units == "WORLD":
        return scale
    users = consumers.users(material)
    return scale * max((max(abs(s) for s in o.matrix_world.to_scale()) for o in users), default=1.0)


def lod_distance(material, budget_px=0.5, scene=None):
    """The distance (scene units) beyond which `material`'s relief shifts by less than `budget_px`
    pixels on screen for every perspective camera of `scene` (default: the context's scene) at its
    render resolution: the largest h f / budget over the cameras. Reads only."""
    budget = finite("budget_px", budget_px)
    if budget <= 0:
        raise ParallaxError("budget_px must be above 0 pixels, got {}; 0.5 is usual".format(budget))
    scene = kinds.scene_of(scene)
    depth = relief_depth(material)
    cameras = [o for o in scene.objects if o.type == "CAMERA"]
    if not cameras:
        raise ParallaxError("scene {!r} has no camera to measure distances from; add one".format(scene.name))
    if any(c.data.type != "PERSP" for c in cameras):
        raise ParallaxError(
            "scene {!r} has a non-perspective camera, which sees the relief at one size at every distance; "
            "a distance switch does not apply there".format(scene.name)
        )
    return max(depth * focal_pixels(scene, c) / budget for c in cameras)
