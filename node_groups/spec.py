"""What a parallax node group is made of: its settings, their validation and a stable key. No bpy."""

import json
import math
from dataclasses import asdict, dataclass, field

# The vocabulary, written once: the API validates against these, the UI derives its enum items
# (identifier, label, description) from them and the numpy module uses the same method names.
METHOD_INFO = {
    "parallax": ("Parallax", "Plain offset mapping: one height read, for shallow relief seen from above"),
    "offset_limited": ("Offset Limited", "Offset mapping without the 1/V.z term: no swimming at grazing angles"),
    "steep": ("Steep", "Steep parallax: march the layers, take the first one below the surface"),
    "pom": ("Parallax Occlusion", "Steep parallax plus linear interpolation between the last two layers"),
    "relief": ("Relief", "Layer march followed by binary-search refinement steps"),
    "secant": ("Secant", "Layer march followed by secant (regula falsi) refinement steps"),
    "cone": (
        "Relaxed Cone",
        "Steps safely from a baked cone step map (one read gives depth and cone), then bisects: "
        "fewer reads than POM for the same error on rough maps; needs a tiling height image",
    ),
    "maxmip": (
        "Max Mip",
        "Maximum-mipmap (quadtree) traversal of a baked pyramid: steps over whole cells above the ray and "
        "solves each texel's patch exactly, so it never skips a feature; a short layered and secant tail "
        "takes the rays it has not finished. Needs a tiling, power-of-two height image",
    ),
}
METHODS = tuple(METHOD_INFO)
LAYERED = ("steep", "pom", "relief", "secant")
# Methods with a step count and a loop: the layered ones and the cone method, whose `layers` are its
# steps (each one read of the cone image: a cone step until a read lands inside the relief, then a
# bisection of the bracket; cone_maps.cone_trace). It has no separate refinement count: its loop
# switches to bisection by itself, so refine_steps would only be more of the same steps.
# The max-mip method's `layers` are its traversal steps (one atlas read each), its `refine_steps` the
# secant steps of the tail that follows them (max_mip.tail: one read, TAIL_LAYERS layers, then those).
STEPPED = LAYERED + ("cone", "maxmip")
MAX_MIP_TAIL_LAYERS = 4  # parallax_addon.max_mip.TAIL_LAYERS (a test keeps the two equal)
CONE_INTERPOLATIONS = ("Linear", "Closest")  # the bake's guard keeps cones safe under these two
REFINED = ("relief", "secant")
REFINE_COUNTED = REFINED + ("maxmip",)  # the methods with a refine_steps count
DEFAULT_REFINE = {"relief": 6, "secant": 3, "maxmip": 3}  # Policarpo's binary steps; HDRP's secant steps
# L: Blender's colour-to-float conversion (luminance), one node fewer per height read (10-15% of a
# layer's cost); equal to R, G and B for greyscale maps, which most height maps are.
CHANNEL_INFO = {
    "R": ("R", "Read the red channel"),
    "G": ("G", "Read the green channel"),
    "B": ("B", "Read the blue channel"),
    "A": ("A", "Read the alpha channel"),
    "L": ("L", "Luminance (Blender's colour to float): the fastest, the same as R, G or B for greyscale maps"),
}
CHANNELS = tuple(CHANNEL_INFO)
CONVENTION_INFO = {
    "HEIGHT": ("Height", "1 (white) is the top of the relief"),
    "DEPTH": ("Depth", "0 (black) is the top of the relief"),
}
CONVENTIONS = tuple(CONVENTION_INFO)
INTERPOLATION_INFO = {i: (i, f"{i} image interpolation") for i in ("Linear", "Closest", "Cubic", "Smart")}
INTERPOLATIONS = tuple(INTERPOLATION_INFO)
EXTENSION_INFO = {
    e: (e.title(), f"{e.title()} the image outside [0, 1]") for e in ("REPEAT", "EXTEND", "CLIP", "MIRROR")
}
EXTENSIONS = tuple(EXTENSION_INFO)
# UV: Scale is the relief depth in UV units (the tutorial's heightScale), frame from the UV map's tangents.
# OBJECT / WORLD: Scale is the Displacement node's Scale in that space, frame from the UV's surface gradient.
UNIT_INFO = {
    "UV": (
        "UV",
        "Scale is the relief depth in UV units (the tutorial's height scale): 0.05 is a twentieth of "
        "the texture's width, whatever the size of the mesh",
    ),
    "OBJECT": (
        "Object",
        "Scale is the Scale of a Displacement node in Object space: the depth in the object's "
        "own units, so it grows with the object's scale; True Displacement shows the same relief",
    ),
    "WORLD": (
        "World",
        "Scale is the Scale of a Displacement node in World space: the depth in scene units "
        "(metres), whatever the object's scale; True Displacement shows the same relief",
    ),
}
UNITS = tuple(UNIT_INFO)
# How the layer march and the refinement loop are built (zones.py). ZONE needs Blender 5.0+.
LOOP_INFO = {
    "UNROLL": (
        "Unrolled",
        "Chains of layer-step groups: runs in every supported Blender (4.2 and later); "
        "EEVEE's compile time grows with the layer count",
    ),
    "ZONE": (
        "Repeat Zone",
        "One Repeat Zone per loop (Blender 5.0 and later): the same UVs and Cycles speed, a group of "
        "the same size at any layer count, and EEVEE compiles it in about the time of one layer; "
        "files with it do not open in Blender 4.x",
    ),
}
LOOPS = tuple(LOOP_INFO)
ZONE_MIN_VERSION = (5, 0, 0)
# How adaptive layers reach each engine (a material setting, api.apply(engine_layers=...)). Cycles runs a
# zone only with a count that folds to a constant; EEVEE runs a per-pixel count. DYNAMIC gives EEVEE its
# own Material Output, reading a copy of the group whose zone count is per pixel (GroupSpec.dynamic).
ENGINE_LAYERS_INFO = {
    "SAME": (
        "Same",
        "Both engines run max layers: the steps past the per-pixel count change nothing",
    ),
    "DYNAMIC": (
        "Per Engine",
        "EEVEE runs the per-pixel count, ceil(mix(max, min, cos)) + 1, through a second Material Output "
        "(target EEVEE) with a copy of the surface; Cycles, which needs a constant count, runs max layers. "
        "Adaptive layers with a Repeat Zone loop (Blender 5.0 and later)",
    ),
}
ENGINE_LAYERS = tuple(ENGINE_LAYERS_INFO)
PHYSICAL = ("OBJECT", "WORLD")
MAX_LAYERS = 256
MAX_REFINE = 32
# The Normal output's reads: central differences along u and v at the traced UV, half a texel each side.
NORMAL_READS = 4
# Self-shadowing (GroupSpec.shadow): HARD is 0 or 1, SOFT Tatarchuk's (2006) penumbra heuristic.
SHADOW_INFO = {
    "HARD": ("Hard", "Shadowed wherever the relief rises above the ray toward the light"),
    "SOFT": (
        "Soft",
        "1 - Softness x the largest height above the ray toward the light, each sample weighted by a "
        "falloff from 1 at the hit to 1/steps at the top (Tatarchuk 2006)",
    ),
}
SHADOWS = tuple(SHADOW_INFO)
# Cycles compiles the unrolled shadow ray into its shader stack: above about 56 steps it runs out of
# SVM stack space and the material renders black (measured, Blender 5.0: 58 steps with parallax, 60 with
# secant 8+3 fail; 56 with a Normal output still renders). 48 keeps a margin.
MAX_SHADOW_STEPS = 48
DEFAULT_SHADOW_STEPS = 8
# The hard shadow's bias, in normalised depth: a sample shadows only where the relief rises more than
# this above the ray, so hits on the one-texel bilinear slope of a wall's rim do not shadow themselves
# (shadow acne). Toybox close-up, 128 px, 8 steps: 0.01 cost 0.8 dB against no shadow, 0.05 gained 0.2.
SHADOW_BIAS = 0.05
DEFAULT_SHADOW_SOFTNESS = 20.0  # SOFT: how dark one unit of normalised height above the ray is
# The difference step of a procedural height (no texel size to take it from), in UV units.
PROCEDURAL_NORMAL_STEP = 1.0 / 1024.0

# P = V.xy / V.z * scale takes V.z floored at sin(1 degree): at grazing views, and on the silhouettes of
# smooth-shaded meshes where V.z reaches 0 and turns negative, the UV shift stays finite and continuous,
# at most MAX_SHIFT_RATIO * scale (V.xy is at most 1 in UV units); exact for views 1 degree or more above
# the surface. The cost: one Math node per group, and below 1 degree the relief shifts as at 1 degree.
MIN_VIEW_Z = math.sin(math.radians(1.0))
MAX_SHIFT_RATIO = 1.0 / MIN_VIEW_Z

# Bump when the generated trees change shape, so stored groups are rebuilt in place.
GROUP_VERSION = 6  # 6: adaptive marches read clamped again (5 had them unclamped)


class SpecError(ValueError):
    """Invalid settings; the message names the setting and the fix."""


@dataclass(frozen=True)
class HeightSource:
    """Where heights come from: an image or a node group (UV in, value out). An image is named and, once
    the API has tagged it, identified by `image_uid` (the tag on the datablock), which renames and
    appends keep: two images that share a name never share a group."""

    image: str = ""
    group: str = ""
    channel: str = "R"
    convention: str = "HEIGHT"
    invert: bool = False
    interpolation: str = "Linear"
    extension: str = "REPEAT"
    image_uid: str = ""
    # A UDIM (tiled) image: "u0 v0 u1 v1", the rectangle of UV its tiles fill (tile 1001 is 0 0 1 1);
    # every read is clamped into it (tile_bounds), so no read lands in a missing tile. "" otherwise.
    tiles: str = ""
    # An image sequence: the Image Texture's frame mapping (its image_user), which the group's own
    # Image Texture nodes copy so they read the frame the user's texture reads. frames 0: no sequence.
    frames: int = 0
    frame_start: int = 1
    frame_offset: int = 0
    cyclic: bool = False
    auto_refresh: bool = False

    def validate(self):
        if bool(self.image) == bool(self.group):
            raise SpecError("height: give exactly one of an image or a node group (UV in, value out)")
        _one_of("channel", self.channel, CHANNELS)
        _one_of("convention", self.convention, CONVENTIONS)
        _one_of("interpolation", self.interpolation, INTERPOLATIONS)
        _one_of("extension", self.extension, EXTENSIONS)
        if not isinstance(self.invert, bool):
            raise SpecError("invert must be True or False, got {!r}".format(self.invert))
        if self.tiles:
            lo_u, lo_v, hi_u, hi_v = tile_rect(self.tiles)
            if not (0 <= lo_u < hi_u <= 10 and 0 <= lo_v < hi_v):
                raise SpecError("tiles={!r} is not a UDIM rectangle (u from 0 to 10, v from 0)".format(self.tiles))
        if self.frames and self.tiles:
            raise SpecError("height: an image is either a UDIM or a sequence, not both")
        if self.frames < 0:
            raise SpecError("frames={} must be 0 (no sequence) or the sequence's frame count".format(self.frames))

    def settings(self):
        """The fields that shape the sampler, as a dict: tiles and the frame mapping only where they
        are used, so the keys of groups built before they existed stay what they were."""
        d = asdict(self)
        if not self.tiles:
            del d["tiles"]
        if not self.frames:
            for name in SEQUENCE_FIELDS:
                del d[name]
        return d


SEQUENCE_FIELDS = ("frames", "frame_start", "frame_offset", "cyclic", "auto_refresh")
# A read is clamped this far inside the tiles' upper edges, so that it stays in the last tile (the
# Image Texture picks tile floor(u), floor(v)); float32 keeps 2^-16 apart from any u below 10 and v
# below 128, about 0.06 texel of a 4096 map.
TILE_EDGE = 2.0**-16


def tile_rect(text):
    """(u0, v0, u1, v1) as ints from HeightSource.tiles."""
    parts = [int(p) for p in text.split()]
    if len(parts) != 4:
        raise SpecError("tiles={!r} must be four whole numbers 'u0 v0 u1 v1'".format(text))
    return tuple(parts)


def tile_bounds(text):
    """(low (u, v), high (u, v)) a read in the UDIM rectangle `text` is clamped to."""
    u0, v0, u1, v1 = tile_rect(text)
    return (float(u0), float(v0)), (u1 - TILE_EDGE, v1 - TILE_EDGE)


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
    shading_normal: bool = False  # a Normal output: the relief's world normal at the traced UV
    curvature: bool = False  # trace below the curved surface (curvature along the view, per point)
    shadow: str = ""  # "" (off), HARD or SOFT: a Shadow output, the relief's shadow toward the Light input
    shadow_steps: int = 0  # height reads along the shadow ray (with shadow only)
    loop: str = "UNROLL"  # how the loops are built (see LOOPS); the single-tap methods have none
    # The zone's count is per pixel, min(ceil(n) + 1, max_layers), n the adaptive layer count: EEVEE only
    # (Cycles runs such a zone 0 times). The group an engine_layers="DYNAMIC" material's EEVEE output reads.
    dynamic: bool = False

    def validate(self):
        _one_of("method", self.method, METHODS)
        if self.method == "cone":  # first: the general rules below would name other methods' limits
            self._validate_cone()
        if self.method == "maxmip":
            self._validate_max_mip()
        for name in ("shading_normal", "curvature"):
            if not isinstance(getattr(self, name), bool):
                raise SpecError("{} must be True or False, got {!r}".format(name, getattr(self, name)))
        if self.curvature and self.units not in PHYSICAL:
            raise SpecError("curvature needs physical units (OBJECT or WORLD): it is measured in scene units")
        if self.curvature and self.method not in LAYERED:
            raise SpecError(
                "curvature needs a layered method ({}); {!r} reads only once".format(", ".join(LAYERED), self.method)
            )
        _one_of("units", self.units, UNITS)
        if self.shadow:
            _one_of("shadow", self.shadow, SHADOWS)
            if self.curvature:
                raise SpecError("shadow is traced in the tangent plane, not below a curved one; turn off curvature")
            _count("shadow_steps", self.shadow_steps, 1, MAX_SHADOW_STEPS)
        elif self.shadow_steps:
            raise SpecError("shadow_steps needs shadow (HARD or SOFT); set shadow or leave shadow_steps at 0")
        _one_of("loop", self.loop, LOOPS)
        if not isinstance(self.dynamic, bool):
            raise SpecError("dynamic must be True or False, got {!r}".format(self.dynamic))
        if self.dynamic:
            problem = dynamic_problem(self, "dynamic=True")
            if problem:
                raise SpecError(problem)
        self.height.validate()
        if self.method in STEPPED:
            if self.adaptive:
                _count("min_layers", self.min_layers, 1, MAX_LAYERS)
                _count("max_layers", self.max_layers, 1, MAX_LAYERS)
                if self.min_layers > self.max_layers:
                    raise SpecError(
                        "min_layers ({}) is above max_layers ({}); swap them or raise max_layers".format(
                            self.min_layers, self.max_layers
                        )
                    )
            else:
                _count("layers", self.layers, 1, MAX_LAYERS)
        if self.method in REFINE_COUNTED:
            _count("refine_steps", self.refine_steps, 0, MAX_REFINE)
        return self

    def _validate_max_mip(self):
        h = self.height
        what = "method 'maxmip'"
        if not h.image:
            raise SpecError("{} needs a height image: its pyramid is baked from the pixels; pass an image".format(what))
        if h.extension != "REPEAT":
            raise SpecError(
                "{} needs extension 'REPEAT' (the pyramid is baked for a tiling image), got {!r}; set the "
                "extension to REPEAT or use another method".format(what, h.extension)
            )
        if h.interpolation != "Linear":
            raise SpecError(
                "{} solves the bilinear patches of Linear interpolation exactly, got {!r}; use Linear "
                "or another method".format(what, h.interpolation)
            )
        for name, hint in (("adaptive", "give a fixed layers count"), ("curvature", "turn off curvature")):
            if getattr(self, name):
                raise SpecError("{} does not support {}; {}".format(what, name, hint))

    def _validate_cone(self):
        h = self.height
        if not h.image:
            raise SpecError("method 'cone' needs a height image: its cone map is baked from the pixels; pass an image")
        if h.tiles or h.frames:
            raise SpecError(
                "method 'cone' bakes its cone map from one image, and this height is a {}: use pom, relief "
                "or secant".format("UDIM (tiled image)" if h.tiles else "image sequence, whose frame changes")
            )
        if h.extension != "REPEAT":
            raise SpecError(
                "method 'cone' needs extension 'REPEAT' (the cone map is baked for a tiling image), "
                "got {!r}; set the extension to REPEAT or use another method".format(h.extension)
            )
        if h.interpolation not in CONE_INTERPOLATIONS:
            raise SpecError(
                "method 'cone' reads its cone map with Linear or Closest interpolation, got {!r}; "
                "use one of those".format(h.interpolation)
            )
        for name, hint in (
            ("adaptive", "give a fixed layers count"),
            ("curvature", "turn off curvature"),
            ("shadow", "turn off shadow or use a layered method"),
        ):
            if getattr(self, name):
                raise SpecError("method 'cone' does not support {}; {}".format(name, hint))
        if self.refine_steps:
            raise SpecError(
                "method 'cone' has no refine_steps: its steps bisect by themselves once one lands inside "
                "the relief; add them to layers instead (got refine_steps={!r})".format(self.refine_steps)
            )

    @property
    def steps(self):
        """Layer steps the group unrolls (the cone method's steps; 0 for the single-tap methods)."""
        if self.method not in STEPPED:
            return 0
        return self.max_layers if self.adaptive else self.layers

    @property
    def loop_used(self):
        """The loop the group is built with: `loop` for the layered methods, UNROLL otherwise (the
        single-tap methods have no loop; the curved trace is built unrolled only, for now)."""
        return self.loop if self.method in STEPPED and not self.curvature else "UNROLL"

    @property
    def reads(self):
        """Height reads per shading point (reads_per_point), the Normal output's included."""
        shadow_steps = self.shadow_steps if self.shadow else 0
        return total_reads(
            self.method, self.steps, self.refine_steps, self.shading_normal, self.curvature, shadow_steps
        )

    def canonical(self):
        """The settings that matter for this method, as a plain dict (unused ones at defaults)."""
        d = asdict(self)
        d["height"] = self.height.settings()
        if self.method not in STEPPED:
            d.update(layers=0, adaptive=False, min_layers=0, max_layers=0)
        elif self.adaptive:
            d["layers"] = 0
        else:
            d.update(min_layers=0, max_layers=0)
        if self.method not in REFINE_COUNTED:
            d["refine_steps"] = 0
        if self.units != "UV":
            d["uv_map"] = ""  # the frame comes from whatever UV is plugged in
        for name in ("shading_normal", "curvature", "dynamic"):
            if not d[name]:
                del d[name]  # off: so groups built before the option keep their keys
        if not self.shadow:
            del d["shadow"], d["shadow_steps"]
        if self.loop_used == "UNROLL":
            del d["loop"]  # so unrolled groups keep the keys they had before loops had a choice
        return d

    def label(self):
        """A readable group name, e.g. 'Parallax POM 32 (bricks)' or 'Parallax Secant 8-32 +3 (tiles)'."""
        names = {"offset_limited": "Offset Limited", "pom": "POM", "maxmip": "Max Mip"}
        name = names.get(self.method, self.method.title())
        if self.method in STEPPED:
            name += f" {self.min_layers}-{self.max_layers}" if self.adaptive else f" {self.layers}"
        if self.method in REFINE_COUNTED:
            name += f" +{self.refine_steps}"
        if self.units != "UV":
            name += f" {self.units.title()}"
        if self.loop_used == "ZONE":
            name += " Zone"
        if self.dynamic:
            name += " Dynamic"
        if self.curvature:
            name += " Curved"
        if self.shading_normal:
            name += " Normal"
        if self.shadow:
            name += f" Shadow {self.shadow.title()} {self.shadow_steps}"
        return "Parallax {} ({})".format(name, self.height.image or self.height.group)


def dynamic_problem(spec, what, fallback="leave it off"):
    """Why `spec` cannot have a per-pixel layer count (`what` names the setting asked for), or ""."""
    if spec.method not in LAYERED or not spec.adaptive:
        need = "adaptive layers (adaptive=True with min_layers and max_layers)"
    elif spec.curvature:
        need = "the flat trace (the curved one is unrolled only); turn off curvature"
    elif spec.loop != "ZONE":
        need = "loop='ZONE' (an unrolled group runs every step in both engines)"
    else:
        return ""
    if spec.method not in LAYERED:
        need += " and a layered method ({}), not {!r}".format(", ".join(LAYERED), spec.method)
    return "{} needs {}; {}".format(what, need, fallback)


def reads_per_point(method, steps, refine_steps=0):
    """Height reads per shading point of a method that unrolls `steps` layer steps: one per layer plane
    and one per refinement step; steep drops the last plane's read, which feeds nothing; the
    single-tap methods read once; the cone method reads its cone image once per step. The one formula
    the groups, the numpy module and the UI report."""
    if method == "cone":
        return int(steps)
    if method == "maxmip":  # the traversal's atlas reads, then the tail's first read, layers and secant steps
        return int(steps) + 1 + MAX_MIP_TAIL_LAYERS + int(refine_steps)
    if method not in LAYERED:
        return 1
    if method == "steep":
        return int(steps)
    return int(steps) + 1 + (int(refine_steps) if method in REFINED else 0)


def total_reads(method, steps, refine_steps=0, shading_normal=False, curvature=False, shadow_steps=0):
    """Height reads per shading point of a whole group: the trace's (reads_per_point), the Normal
    output's, the curved steep's last plane (it feeds the shell mask) and the shadow's steps. The one
    count GroupSpec.reads and the panel (before a spec exists) report."""
    extra = NORMAL_READS if shading_normal else 0
    if curvature and method == "steep":
        extra += 1
    return reads_per_point(method, steps, refine_steps) + extra + int(shadow_steps)


def spec_from_json(text):
    d = json.loads(text)
    d["height"] = HeightSource(**d["height"])
    d.setdefault("units", "UV")  # groups saved before physical units existed
    return GroupSpec(**d)


def _one_of(name, value, allowed):
    if not isinstance(value, str) or value not in allowed:  # a list is no name (and unhashable)
        raise SpecError("{}={!r} is not supported; use one of {}".format(name, value, ", ".join(map(repr, allowed))))


def _count(name, value, lo, hi):
    if (
        isinstance(value, bool)
        or not isinstance(value, int)
        and not (isinstance(value, float) and math.isfinite(value) and value == int(value))
    ):
        raise SpecError("{} must be a whole number from {} to {}, got {!r}".format(name, lo, hi, value))
    if not lo <= value <= hi:
        raise SpecError("{}={} is out of range; use a whole number from {} to {}".format(name, value, lo, hi))
