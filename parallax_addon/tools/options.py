"""The command-line options that set parallax, shared by every pipeline command (batch, library export...).

One plain list, OPTIONS: (flag, api keyword, argparse settings). `add_parallax_arguments` adds them all;
`settings_from_args` returns the api keyword arguments of the options given, and only those, so that a
material that already has parallax keeps everything the command line does not mention. To add an option,
append a row (and handle its keyword in the api)."""

import argparse

import bpy

from .. import api
from .._deps import node_groups
from ..api import rays

_spec = node_groups.spec
RAY_MODES = rays.MODES

# Default None everywhere: "not given" must be told apart from "given the default".
OPTIONS = [
    ("--method", "method", dict(choices=_spec.METHODS, help="parallax method")),
    ("--layers", "layers", dict(type=int, help="fixed layer count (1-256)")),
    ("--min-layers", "min_layers", dict(type=int, help="adaptive layers: the count seen from above")),
    ("--max-layers", "max_layers", dict(type=int, help="adaptive layers: the count at grazing angles")),
    ("--refine-steps", "refine_steps", dict(type=int, help="relief / secant steps after the layer search")),
    (
        "--auto-layers",
        "auto_layers",
        dict(
            type=float,
            metavar="TEXELS",
            help="the fewest layers whose predicted p95 UV error for the file's cameras is within TEXELS",
        ),
    ),
    (
        "--units",
        "units",
        dict(
            choices=_spec.UNITS,
            help="what --scale means: UV depth, or a Displacement node's Scale in OBJECT / WORLD space",
        ),
    ),
    ("--scale", "scale", dict(type=float, help="relief depth in --units")),
    ("--midlevel", "midlevel", dict(type=float, help="the height that stays on the polygon (Displacement node)")),
    ("--channel", "channel", dict(choices=_spec.CHANNELS, help="height channel (L: luminance)")),
    ("--convention", "convention", dict(choices=_spec.CONVENTIONS, help="HEIGHT: 1 is the top; DEPTH: 0 is")),
    ("--invert", "invert", dict(action=argparse.BooleanOptionalAction, help="flip the heights")),
    ("--uv-map", "uv_map", dict(help="UV map of the relief (default: the active render map)")),
    ("--clip-edges", "clip_edges", dict(action=argparse.BooleanOptionalAction, help="transparent outside [0, 1]")),
    (
        "--reference",
        "reference",
        dict(type=float, help="UV units: depth of the polygon inside the relief (0: the polygon is the top)"),
    ),
    (
        "--shading-normal",
        "shading_normal",
        dict(
            action=argparse.BooleanOptionalAction,
            help="the relief's normal at the traced UV into every free shader Normal (4 more reads); default on "
            "where a Displacement node in Bump or Both mode shaded the relief, or a Bump of the height gives way",
        ),
    ),
    (
        "--curvature",
        "curvature",
        dict(action=argparse.BooleanOptionalAction, help="trace below the curved surface (physical units)"),
    ),
    (
        "--bumps",
        "bumps",
        dict(
            choices=("REPLACE", "KEEP"),
            help="Bump nodes fed by the height: REPLACE (default) gives way to the relief's normal; KEEP leaves them",
        ),
    ),
    (
        "--rays",
        "rays",
        dict(choices=RAY_MODES, help="which rays trace the relief (others see it flat)"),
    ),
    (
        "--lod-distance",
        "lod_distance",
        dict(type=float, metavar="METRES", help="beyond this distance from the camera the surface is flat (0: off)"),
    ),
    (
        "--loop",
        "loop",
        dict(
            choices=_spec.LOOPS,
            help="how the layer loops are built: ZONE (Blender 5.0+, the default there) or UNROLL (every version)",
        ),
    ),
    (
        "--engine-layers",
        "engine_layers",
        dict(
            choices=_spec.ENGINE_LAYERS,
            help="DYNAMIC: adaptive layers per engine, EEVEE's own Material Output running the per-pixel count "
            "(needs --loop ZONE, Blender 5.0 targets); SAME: both engines run max layers",
        ),
    ),
    (
        "--target-blender",
        "target_blender",
        dict(
            metavar="VERSION",
            help="the Blender the written files are for (4.5, 5.0...): below 5.0 every group is built or rebuilt "
            "unrolled (api.loop_for_target)",
        ),
    ),
    (
        "--shadow",
        "shadow",
        dict(
            choices=("OFF",) + _spec.SHADOWS,
            help="self-shadowing toward a Sun: HARD or SOFT (OFF takes it away); the file needs a Sun lamp",
        ),
    ),
    ("--shadow-steps", "shadow_steps", dict(type=int, help="with --shadow: height reads along the shadow ray")),
    ("--shadow-softness", "shadow_softness", dict(type=float, help="with --shadow SOFT: how dark the penumbra is")),
    (
        "--light",
        "light",
        dict(metavar="NAME", help="with --shadow: the Sun lamp object the shadow follows (default: the strongest)"),
    ),
    (
        "--height",
        "height",
        dict(
            metavar="NAME",
            help="an image (name in the file, or an image file) for materials where detection finds no height map",
        ),
    ),
    (
        "--max-cone-px",
        "max_cone_px",
        dict(
            type=int,
            metavar="PX",
            help="the cone method bakes height images up to PX a side (default 4096; minutes and GBs above)",
        ),
    ),
]

# The Blender versions --target-blender names in the UI's list (the export operator): the manifest's
# minimum (4.2) and later; the option itself takes any version api.loop_for_target reads.
TARGET_VERSIONS = ("4.2", "4.5", "5.0")

# Keywords that are not api settings: the command resolves them itself.
NOT_SETTINGS = ("auto_layers", "height", "target_blender", "max_cone_px")


def bake_limits(args, command):
    """In the process that applies (a command's child): the cone bake's size limit from --max-cone-px,
    its progress on stderr every 10 %, and a stop (SIGINT / SIGTERM) honoured between its tiles."""
    import sys

    from .. import api
    from . import isolate

    shown = {}

    def progress(name, fraction):
        tenth = int(fraction * 10)
        if tenth > shown.get(name, 0):
            shown[name] = tenth
            print("{}: cone bake of {}: {}%".format(command, name, tenth * 10), file=sys.stderr, flush=True)
        return isolate.stop_requested() is not None

    api.set_bake_limits(getattr(args, "max_cone_px", None), progress)


def cone_limit_problem(args):
    """Why --max-cone-px cannot be taken (a usage error), or ""."""
    value = getattr(args, "max_cone_px", None)
    if value is not None and not 16 <= value <= 1 << 16:
        return "--max-cone-px {}: give a size from 16 to 65536 px, e.g. 8192".format(value)
    return ""


def add_parallax_arguments(parser):
    """Add every parallax option to an argparse parser (as an argument group)."""
    group = parser.add_argument_group("parallax settings (only those given are set)")
    for flag, dest, kwargs in OPTIONS:
        group.add_argument(flag, dest=dest, default=None, **kwargs)
    return group


def settings_from_args(args):
    """The api keyword arguments (apply / update / apply_or_update) of the parallax options given.
    --min-layers / --max-layers turn on adaptive layers, --layers alone turns them off; --height and
    --auto-layers are left to the command (they are read through their own names on `args`)."""
    out = {}
    for _flag, dest, _kwargs in OPTIONS:
        value = getattr(args, dest, None)
        if value is not None and dest not in NOT_SETTINGS:
            out[dest] = value
    if out.get("shadow") == "OFF":
        out["shadow"] = ""  # api: off
    if "min_layers" in out or "max_layers" in out:
        out["adaptive"] = True
    elif "layers" in out:
        out["adaptive"] = False  # a fixed count, also on a material that had adaptive layers
    return out


def target_problem(args):
    """Why --loop / --target-blender cannot be honoured (a usage error, before any work), or ""."""
    target = getattr(args, "target_blender", None)
    loop = getattr(args, "loop", None)
    dynamic = getattr(args, "engine_layers", None) == "DYNAMIC"
    if (loop == "ZONE" or dynamic) and not api.zones_supported():
        return "{} needs Blender 5.0 or later; this is Blender {}: {}".format(
            "--loop ZONE" if loop == "ZONE" else "--engine-layers DYNAMIC",
            bpy.app.version_string,
            "use --loop UNROLL" if loop == "ZONE" else "drop it",
        )
    if dynamic and loop == "UNROLL":
        return "--engine-layers DYNAMIC needs --loop ZONE (an unrolled group runs every step); drop one of them"
    if target is None:
        return ""
    try:
        wanted = api.loop_for_target(target)
    except api.ParallaxError as err:
        return "--target-blender: {}".format(err)
    if loop == "ZONE" and wanted == "UNROLL":
        return "--loop ZONE cannot run in Blender {} (--target-blender); drop --loop or use UNROLL".format(target)
    if dynamic and wanted == "UNROLL":
        message = "--engine-layers DYNAMIC cannot run in Blender {} (--target-blender): it needs repeat zones; drop it"
        return message.format(target)
    if bpy.app.version >= (5, 0, 0) and _version(target)[:2] < (4, 5):
        return (
            "Blender {} cannot open files written by Blender 5.0 or later (a new file header; 4.5 can): "
            "run this command under Blender 4.2-4.5 for that target".format(target)
        )
    return ""


def target_blender_problem(target):
    """target_problem() for --target-blender alone (the export operator's check), or ""."""
    return target_problem(argparse.Namespace(target_blender=target, loop=None, engine_layers=None))


def shadow_problem(args):
    """Why the shadow options cannot be used as given (a usage error, before any work), or "": the
    API's own checks (steps 1-48, softness not negative), and the options that need a shadow need
    --shadow HARD or SOFT (--light is checked per file, where its Sun is)."""
    from ..api import errors

    shadow = getattr(args, "shadow", None)
    given = [
        flag
        for flag, dest in (
            ("--shadow-steps", "shadow_steps"),
            ("--shadow-softness", "shadow_softness"),
            ("--light", "light"),
        )
        if getattr(args, dest, None) is not None
    ]
    if given and shadow in (None, "OFF"):
        return "{} needs --shadow HARD or SOFT{}".format(", ".join(given), "" if shadow is None else ", not OFF")
    try:
        errors.softness(getattr(args, "shadow_softness", None))
        steps = getattr(args, "shadow_steps", None)
        if steps is not None:
            node_groups.GroupSpec(
                shadow=shadow, shadow_steps=steps, height=node_groups.HeightSource(image="check")
            ).validate()
    except (errors.ParallaxError, node_groups.SpecError) as err:
        return "--shadow-steps / --shadow-softness: {}".format(err)
    return ""


def resolve_light(settings):
    """`settings` with --light's object name replaced by that object of the open file; ParallaxError
    naming the fix when the file has none of that name (api.apply checks that it is a Sun)."""
    name = settings.get("light")
    if name is None:
        return settings
    obj = bpy.data.objects.get(name)
    if obj is None:
        raise api.ParallaxError(
            "--light {!r}: this file has no object of that name; give the name of one of its Sun lamps "
            "or leave --light out (the scene's strongest Sun)".format(name)
        )
    return dict(settings, light=obj)


def prepare_for_target(args):
    """Before a command saves a file: rebuild its zone groups unrolled when --target-blender needs it
    (api.rebuild_for_target); returns the rebuilt groups' names."""
    target = getattr(args, "target_blender", None)
    return api.rebuild_for_target(target) if target is not None else []


def _version(text):
    return tuple(int(p) for p in str(text).split(".")) + (0, 0, 0)
