"""What a parallax node group is made of: its settings, their validation and a stable key. No bpy."""

import json
import math
from dataclasses import asdict, dataclass, field

METHODS = ("parallax", "offset_limited", "steep", "pom", "relief", "secant")
LAYERED = ("steep", "pom", "relief", "secant")
REFINED = ("relief", "secant")
# L: Blender's colour-to-float conversion (luminance), one node fewer per height read (10-15% of a
# layer's cost); equal to R, G and B for greyscale maps, which most height maps are.
CHANNELS = ("R", "G", "B", "A", "L")
CONVENTIONS = ("HEIGHT", "DEPTH")
INTERPOLATIONS = ("Closest", "Linear", "Cubic", "Smart")
EXTENSIONS = ("REPEAT", "EXTEND", "CLIP", "MIRROR")
# UV: Scale is the relief depth in UV units (the tutorial's heightScale), frame from the UV map's tangents.
# OBJECT / WORLD: Scale is the Displacement node's Scale in that space, frame from the UV's surface gradient.
UNITS = ("UV", "OBJECT", "WORLD")
MAX_LAYERS = 256
MAX_REFINE = 32

# Bump when the generated trees change shape, so stored groups are rebuilt in place.
GROUP_VERSION = 3


class SpecError(ValueError):
    """Invalid settings; the message names the setting and the fix."""


@dataclass(frozen=True)
class HeightSource:
    """Where heights come from: an image (by name) or a node group (UV in, value out)."""

    image: str = ""
    group: str = ""
    channel: str = "R"
    convention: str = "HEIGHT"
    invert: bool = False
    interpolation: str = "Linear"
    extension: str = "REPEAT"

    def validate(self):
        if bool(self.image) == bool(self.group):
            raise SpecError("height: give exactly one of an image or a node group (UV in, value out)")
        _one_of("channel", self.channel, CHANNELS)
        _one_of("convention", self.convention, CONVENTIONS)
        _one_of("interpolation", self.interpolation, INTERPOLATIONS)
        _one_of("extension", self.extension, EXTENSIONS)


@dataclass(frozen=True)
class GroupSpec:
    """Everything that shapes the generated tree. Scale and reference plane are sockets, not settings."""

    method: str = "pom"
    layers: int = 32  # fixed layer count; ignored when adaptive
    adaptive: bool = False  # angle-adaptive layers between min_layers and max_layers
    min_layers: int = 8
    max_layers: int = 32
    refine_steps: int = 0  # relief and secant only
    units: str = "UV"  # what the Scale input means (see UNITS)
    uv_map: str = ""  # "" is the active render UV map; only the UV units' tangent frame uses it
    height: HeightSource = field(default_factory=HeightSource)

    def validate(self):
        _one_of("method", self.method, METHODS)
        _one_of("units", self.units, UNITS)
        self.height.validate()
        if self.method in LAYERED:
            if self.adaptive:
                _count("min_layers", self.min_layers, 1, MAX_LAYERS)
                _count("max_layers", self.max_layers, 1, MAX_LAYERS)
                if self.min_layers > self.max_layers:
                    raise SpecError(
                        f"min_layers ({self.min_layers}) is above max_layers ({self.max_layers}); "
                        "swap them or raise max_layers"
                    )
            else:
                _count("layers", self.layers, 1, MAX_LAYERS)
        if self.method in REFINED:
            _count("refine_steps", self.refine_steps, 0, MAX_REFINE)
        return self

    @property
    def steps(self):
        """Layer steps the group unrolls (0 for the single-tap methods)."""
        if self.method not in LAYERED:
            return 0
        return self.max_layers if self.adaptive else self.layers

    @property
    def reads(self):
        """Height reads per shading point: one per layer plane and one per refinement step."""
        if self.method not in LAYERED:
            return 1
        if self.method == "steep":
            return self.steps  # the last plane's read feeds nothing and is dropped
        return self.steps + 1 + (self.refine_steps if self.method in REFINED else 0)

    def canonical(self):
        """The settings that matter for this method, as a plain dict (unused ones at defaults)."""
        d = asdict(self)
        if self.method not in LAYERED:
            d.update(layers=0, adaptive=False, min_layers=0, max_layers=0)
        elif self.adaptive:
            d["layers"] = 0
        else:
            d.update(min_layers=0, max_layers=0)
        if self.method not in REFINED:
            d["refine_steps"] = 0
        if self.units != "UV":
            d["uv_map"] = ""  # the frame comes from whatever UV is plugged in
        return d

    def label(self):
        """A readable group name, e.g. 'Parallax POM 32 (bricks)' or 'Parallax Secant 8-32 +3 (tiles)'."""
        names = {"offset_limited": "Offset Limited", "pom": "POM"}
        name = names.get(self.method, self.method.title())
        if self.method in LAYERED:
            name += f" {self.min_layers}-{self.max_layers}" if self.adaptive else f" {self.layers}"
        if self.method in REFINED:
            name += f" +{self.refine_steps}"
        if self.units != "UV":
            name += f" {self.units.title()}"
        return f"Parallax {name} ({self.height.image or self.height.group})"


def spec_from_json(text):
    d = json.loads(text)
    d["height"] = HeightSource(**d["height"])
    d.setdefault("units", "UV")  # groups saved before physical units existed
    return GroupSpec(**d)


def _one_of(name, value, allowed):
    if value not in allowed:
        raise SpecError(f"{name}={value!r} is not supported; use one of {', '.join(map(repr, allowed))}")


def _count(name, value, lo, hi):
    if isinstance(value, bool) or not isinstance(value, int) and not (
        isinstance(value, float) and math.isfinite(value) and value == int(value)
    ):
        raise SpecError(f"{name} must be a whole number from {lo} to {hi}, got {value!r}")
    if not lo <= value <= hi:
        raise SpecError(f"{name}={value} is out of range; use a whole number from {lo} to {hi}")
