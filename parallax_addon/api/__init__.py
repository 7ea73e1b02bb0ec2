"""The scripting API: the one entry point the UI, the CLI and the tests share.

    from parallax_addon import api
    node = api.apply(material, height=bpy.data.images["bricks_height"], method="pom", layers=32)
    api.update(material, layers=64)      # rebuilds the group; a scale change only sets a value
    api.remove(material)                 # restores the material exactly as it was

Physical depth, in the units of Blender's Displacement node:
    api.apply(material, height=img, units="OBJECT", scale=0.1, midlevel=0.5)
    api.use_true_displacement(material, True, dicing_rate=0.5)   # same relief, real geometry
    api.use_true_displacement(material, False)                   # back to parallax

Every function validates all of its input before it changes anything, and raises ParallaxError with a
message that names the problem and the fix. Reading functions (settings, parallax_node, group_spec)
change no data.

The modules behind it, one job each: groups (settings and get-or-build), materials (apply, update,
remove, settings), record (the change record remove() undoes), consumers (who reads the UV), clip
(clip edges), shadow (the Shadow output's wiring and its Sun), displacement (true displacement and
dicing), reading (an existing Output/Displacement),
detection (find_height: which texture is the height map), ensure (apply_or_update: idempotent set-up),
specs (apply_spec: parallax again from a stored settings() dict), cones (cone_image: the baked
relaxed cone step map of a height image, kept current by a hash of its pixels), pyramids
(max_mip_image: the max-mip method's baked atlas, kept current the same way),
prediction (the camera-view error prediction the panel and the batch command show),
rays (which rays trace, and how far: the flat copy behind a Light Path / distance switch),
engine_layers (adaptive layers per engine: EEVEE's own output with a per-pixel count), lod (the
distance beyond which the relief is under a pixel budget), optimize (the cheapest settings that meet
a budget for a scene's cameras).
"""

from ..snapshot import snapshot
from . import cones, pyramids
from .cones import cone_image, set_bake_limits
from .detection import HeightFound, find_height, resolve_image
from .displacement import DICING_MODIFIER, adaptive_subdivision
from .engine_layers import MODES as ENGINE_LAYERS
from .ensure import apply_or_update
from .errors import ParallaxError
from .groups import (
    DEFAULT_REFINE,
    build_group,
    check_loop,
    default_loop,
    group_spec,
    loop_for_target,
    make_spec,
    rebuild_for_target,
    upgrade_groups,
    zones_supported,
)
from .lod import lod_distance
from .materials import (
    NODE_NAME,
    apply,
    fix_bumps,
    has_displacement_node,
    parallax_node,
    remove,
    settings,
    update,
    update_shadow_light,
    use_true_displacement,
)
from .optimize import optimize
from .prediction import Prediction, predict_error
from .prediction import smallest_layers_applied as smallest_layers
from .pyramids import max_mip_image
from .rays import MODES as RAY_MODES
from .record import STATE_PROP, ForeignRecord, foreign_problem, has_record
from .shadow import strongest_sun
from .shadow import update_all as update_shadow_lights
from .specs import apply_spec

__all__ = [
    "DEFAULT_REFINE",
    "DICING_MODIFIER",
    "ENGINE_LAYERS",
    "NODE_NAME",
    "STATE_PROP",
    "ParallaxError",
    "ForeignRecord",
    "foreign_problem",
    "Prediction",
    "HeightFound",
    "RAY_MODES",
    "adaptive_subdivision",
    "apply",
    "apply_or_update",
    "apply_spec",
    "find_height",
    "fix_bumps",
    "build_group",
    "cone_image",
    "set_bake_limits",
    "cones",
    "max_mip_image",
    "pyramids",
    "check_loop",
    "default_loop",
    "group_spec",
    "has_displacement_node",
    "has_record",
    "lod_distance",
    "optimize",
    "loop_for_target",
    "make_spec",
    "parallax_node",
    "predict_error",
    "rebuild_for_target",
    "remove",
    "resolve_image",
    "settings",
    "smallest_layers",
    "snapshot",
    "strongest_sun",
    "update",
    "update_shadow_light",
    "update_shadow_lights",
    "upgrade_groups",
    "use_true_displacement",
    "zones_supported",
]
