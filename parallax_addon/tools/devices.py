"""`--device`: the Cycles device of every render a batch does (plain, --shard or --scheduler tasks).

GPU kinds are set in the session's Cycles preferences (not saved in the .blend) and the scene renders on
GPU with every device of that kind; a kind this machine lacks fails the frame with the reason instead of
falling back to the CPU unseen. One worker per GPU: CUDA_VISIBLE_DEVICES (or HIP_VISIBLE_DEVICES,
ONEAPI_DEVICE_SELECTOR) per worker process limits what it sees."""

DEVICES = ("CPU", "CUDA", "OPTIX", "HIP", "ONEAPI", "METAL")


def add_argument(parser):
    parser.add_argument(
        "--device",
        choices=DEVICES,
        type=str.upper,
        help="with --render: Cycles renders on this device (GPU kinds use every device of the kind the process sees)",
    )


class Unavailable(Exception):
    """The --device this machine's Cycles cannot use (the frame fails with this reason)."""


def use(device, scene):
    """Point `scene`'s Cycles render at `device`; returns the device names used. Raises Unavailable."""
    import bpy

    if device is None:
        return None
    if scene.render.engine != "CYCLES":
        raise Unavailable(
            "--device {} applies to Cycles; this scene renders with {}".format(device, scene.render.engine)
        )
    if device == "CPU":
        scene.cycles.device = "CPU"
        return ["CPU"]
    prefs = bpy.context.preferences.addons["cycles"].preferences
    kinds = [k[0] for k in prefs.get_device_types(bpy.context)]
    if device not in kinds:
        raise Unavailable(
            "--device {}: this Blender build's Cycles has no {} backend (it has {})".format(
                device, device, ", ".join(k for k in kinds if k != "NONE") or "none"
            )
        )
    prefs.compute_device_type = device
    prefs.refresh_devices()
    found = [d for d in prefs.devices if d.type == device]
    if not found:
        seen = ", ".join(sorted({"{} ({})".format(d.name, d.type) for d in prefs.devices})) or "nothing"
        raise Unavailable(
            "--device {}: no {} device on this machine (Cycles sees {}); render with --device CPU "
            "or on a worker with that GPU".format(device, device, seen)
        )
    for d in prefs.devices:
        d.use = d.type == device
    scene.cycles.device = "GPU"
    return [d.name for d in found]
