"""A material's parallax options beside its group's GroupSpec, as one value validated once.

apply() and update() keep their keyword arguments; they gather them into an Options, validate it with
checked() (update() first merges it over the recorded values with over()), and each feature's step in
api/materials.py reads its field. KEEP, update()'s default for lod_distance and band, keeps what is
recorded (None there turns the feature off)."""

import dataclasses

from . import bumps as bump_nodes  # the field is called bumps
from . import engine_layers as per_engine_layers  # the field is called engine_layers
from . import rays as ray_switch  # the field is called rays
from .errors import depth_scale, reference_plane, softness

KEEP = ...


@dataclasses.dataclass(frozen=True)
class Options:
    """None: not given (apply: the default; update: unchanged). light is a Sun object (bpy)."""

    scale: float | None = None
    reference: float | None = None
    midlevel: float | None = None
    clip_edges: bool | None = None
    uv_map: str | None = None
    rays: str | None = None
    lod_distance: object = None
    band: object = None
    engine_layers: str | None = None
    shadow_softness: float | None = None
    light: object = None
    bumps: str = "REPLACE"

    def depth(self, default_reference, keep=False):
        """Scale and reference checked (reference from midlevel when given), before anything else.
        keep: update()'s, where scale=None keeps the node's."""
        scale = None if keep and self.scale is None else depth_scale(self.scale)
        reference = reference_plane(self.reference, self.midlevel, default_reference)
        return dataclasses.replace(self, scale=scale, reference=reference, midlevel=None)

    def checked(self):
        """Every mode and value checked: ParallaxError naming the first bad one. Modes left None stay None."""
        bump_nodes.check_mode(self.bumps)
        return dataclasses.replace(
            self,
            shadow_softness=softness(self.shadow_softness),
            lod_distance=ray_switch.check_lod(self.lod_distance),
            rays=self.rays if self.rays is None else ray_switch.check_mode(self.rays),
            engine_layers=self.engine_layers
            if self.engine_layers is None
            else per_engine_layers.check_mode(self.engine_layers),
            band=ray_switch.check_band(self.band, ray_switch.check_lod(self.lod_distance)),
        )

    def over(self, state):
        """These options with the recorded ones of `state` (a change record) where not given."""
        return dataclasses.replace(
            self,
            rays=ray_switch.mode(state) if self.rays is None else self.rays,
            lod_distance=ray_switch.lod(state) if self.lod_distance is KEEP else self.lod_distance,
            band=ray_switch.band(state) if self.band is KEEP else self.band,
            engine_layers=per_engine_layers.mode(state) if self.engine_layers is None else self.engine_layers,
        )
