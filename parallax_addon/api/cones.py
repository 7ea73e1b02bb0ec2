"""The baked cone step image of a height image (cone_maps): found by the height image's tag and the
channel settings, rebaked when a content hash of the height pixels no longer matches."""

import numpy as np

from .. import cone_maps, pixels
from .._deps import node_groups
from . import baked_images
from .errors import ParallaxError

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
    w, h = baked_images.check(height, channel, convention)
    if max(w, h) > _limits["max_size"]:
        raise ParallaxError(
            "height image {!r} is {}x{} px; the cone bake takes at most {} px a side (its time and memory grow "
            "with the pixels: minutes at 4096 px); scale the image down, use another method, or raise the "
            "limit (api.set_bake_limits(max_size=...), --max-cone-px)".format(height.name, w, h, _limits["max_size"])
        )
    values = pixels.image_channel(height, channel)
    key = "{}:{}:{}".format(channel, convention, bool(invert))
    salt = "{}|{}|{}|{}".format(w, cone_maps.MAX_RATIO, cone_maps.EXACT_RADIUS, BAKE_VERSION)
    baked = baked_images.Baked(height, values, key, salt, OF_PROP, HASH_PROP)
    if baked.current is not None:
        return baked.current
    report = _limits["progress"]
    try:
        depth, cone = cone_maps.bake(values, convention, invert, progress=report and (lambda f: report(height.name, f)))
    except cone_maps.Cancelled:
        stopped = "the cone bake of {!r} was stopped; the material is left as it was".format(height.name)
        raise ParallaxError(stopped) from None
    rgba = np.zeros((h, w, 4), np.float32)
    rgba[..., 0], rgba[..., 1], rgba[..., 3] = depth, cone, 1.0
    return baked.store(rgba, "Cone")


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
    """Remove those of `images` that are baked cone images with no user left; other images are left alone."""
    baked_images.purge_unused(images, OF_PROP)
