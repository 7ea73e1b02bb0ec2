"""The baked cone step image of a height image (cone_maps): found by the height image's tag and the
channel settings, rebaked when a content hash of the height pixels no longer matches."""

import hashlib

import bpy
import numpy as np

from .. import cone_maps, pixels
from .._deps import node_groups
from .errors import ParallaxError
from .image_uids import new_image_uid

HASH_PROP = "px_cone_hash"  # on the cone image: the hash of what it was baked from
OF_PROP = node_groups.CONE_OF_PROP  # on the cone image: the height image's tag and the channel settings
BAKE_VERSION = 2  # bump when the bake changes, so stored cone images are rebaked (2: bounded beyond 32 rings)
# The bake's time and memory grow with the pixels (2048 px: about a minute and 0.3 GB; 8192 px: 16 times
# that): larger heights are refused unless the limit is raised (set_bake_limits, batch/library --max-cone-px).
MAX_SIZE = 4096
_limits = {"max_size": MAX_SIZE, "progress": None}


def set_bake_limits(max_size=None, progress=None):
    """The longest side (px) of a height image the cone bake takes, and progress(name, fraction), called
    as the bake goes (a true return stops it: the apply fails with the reason, the material left as it was). None
    keeps the limit as it is; returns the limits before, to restore them."""
    from .errors import count

    before = dict(_limits)
    if max_size is not None:
        _limits["max_size"] = count("max_size", max_size, 16, 1 << 16)
    _limits["progress"] = progress
    return before


def cone_image(height, channel="R", convention="HEIGHT", invert=False):
    """The packed float image (R: depth, G: cone ratio in UV per unit depth, Non-Color) baked from
    `height`, made or rebaked if the height pixels or the settings changed since; otherwise returned
    as it is (no bake, no write)."""
    if not isinstance(height, bpy.types.Image):
        raise ParallaxError("height must be an image (bpy.types.Image), got {!r}".format(type(height).__name__))
    w, h = height.size
    if w == 0 or h == 0 or not height.has_data and not height.pixels:
        raise ParallaxError("height image {!r} has no pixels; load or pack its file first".format(height.name))
    for name, value, allowed in (
        ("channel", channel, node_groups.spec.CHANNELS),
        ("convention", convention, node_groups.spec.CONVENTIONS),
    ):
        if value not in allowed:
            raise ParallaxError("{}={!r} is not supported; use one of {}".format(name, value, ", ".join(allowed)))
    if max(w, h) > _limits["max_size"]:
        raise ParallaxError(
            "height image {!r} is {}x{} px; the cone bake takes at most {} px a side (its time and memory grow "
            "with the pixels: minutes at 4096 px); scale the image down, use another method, or raise the "
            "limit (api.set_bake_limits(max_size=...), --max-cone-px)".format(height.name, w, h, _limits["max_size"])
        )
    values = pixels.image_channel(height, channel)
    key = "{}:{}:{}".format(channel, convention, bool(invert))
    digest = hashlib.sha1(values.tobytes())
    digest.update("{}|{}|{}|{}|{}".format(key, w, cone_maps.MAX_RATIO, cone_maps.EXACT_RADIUS, BAKE_VERSION).encode())
    digest = digest.hexdigest()[:16]
    uid = height.get(node_groups.IMAGE_UID_PROP) or ""
    found = [i for i in bpy.data.images if uid and i.get(OF_PROP) == "{}:{}".format(uid, key)]
    if found and found[0].get(HASH_PROP) == digest:
        return found[0]
    report = _limits["progress"]
    try:
        depth, cone = cone_maps.bake(values, convention, invert, progress=report and (lambda f: report(height.name, f)))
    except cone_maps.Cancelled:
        stopped = "the cone bake of {!r} was stopped; the material is left as it was".format(height.name)
        raise ParallaxError(stopped) from None
    if not uid:
        uid = height[node_groups.IMAGE_UID_PROP] = new_image_uid(height)
    image = found[0] if found else None
    if image is None:
        image = bpy.data.images.new("{} Cone".format(height.name), w, h, alpha=True, float_buffer=True, is_data=True)
    elif tuple(image.size) != (w, h):
        image.scale(w, h)
    image.colorspace_settings.name = "Non-Color"  # before the pixels: setting it after resets them
    image.use_half_precision = False  # on by default: EEVEE would read depths and cones as half floats
    rgba = np.zeros((h, w, 4), np.float32)
    rgba[..., 0], rgba[..., 1], rgba[..., 3] = depth, cone, 1.0
    image.pixels.foreach_set(rgba.ravel())
    image.pack()
    image[OF_PROP] = "{}:{}".format(uid, key)
    image[HASH_PROP] = digest
    return image


def ensure_for(spec):
    """Bake (or rebake, if its height pixels changed) the cone image a cone-method GroupSpec reads,
    before its group is built or reused: a write, for the changing phase of apply / update. Other
    methods: nothing."""
    if spec.method != "cone":
        return None
    image = node_groups.image_of(spec.height)
    if image is None:
        raise ParallaxError("height image {!r} is not in this file; load it or pick another".format(spec.height.image))
    h = spec.height
    return cone_image(image, h.channel, h.convention, h.invert)


def purge_unused(images):
    """Remove those of `images` that are baked cone images and no longer have any user (the add-on made
    them for groups that a change removed); other images are left alone."""
    for image in images:
        if image.get(OF_PROP) is not None and image.users == 0:
            bpy.data.images.remove(image)
