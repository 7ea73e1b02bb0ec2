"""The baked max-mip atlas of a height image (parallax_addon.max_mip): found by the height image's tag
and the channel settings, rebaked when a content hash of the height pixels no longer matches."""

import hashlib
import uuid

import bpy
import numpy as np

from .. import max_mip, pixels
from .._deps import node_groups
from .errors import ParallaxError

HASH_PROP = "px_max_mip_hash"  # on the atlas: the hash of what it was baked from
OF_PROP = node_groups.MAX_MIP_OF_PROP  # on the atlas: the height image's tag and the channel settings
BAKE_VERSION = 2  # bump when the bake changes, so stored atlases are rebaked


def max_mip_image(height, channel="R", convention="HEIGHT", invert=False):
    """The packed float atlas (1.5 W x H, RGBA, Non-Color, read with Closest: max_mip.bake) of `height`,
    made or rebaked if the height pixels or the settings changed since; otherwise returned as it is."""
    if not isinstance(height, bpy.types.Image):
        raise ParallaxError("height must be an image (bpy.types.Image), got {!r}".format(type(height).__name__))
    w, h = height.size
    if w == 0 or h == 0 or not height.has_data and not height.pixels:
        raise ParallaxError("height image {!r} has no pixels; load or pack its file first".format(height.name))
    problem = max_mip.check_size(w, h)
    if problem:
        raise ParallaxError(
            "method 'maxmip' needs a power-of-two height image, but in {!r} {}; scale the image to a power "
            "of two (Image > Resize) or use another method".format(height.name, problem)
        )
    for name, value, allowed in (
        ("channel", channel, node_groups.spec.CHANNELS),
        ("convention", convention, node_groups.spec.CONVENTIONS),
    ):
        if value not in allowed:
            raise ParallaxError("{}={!r} is not supported; use one of {}".format(name, value, ", ".join(allowed)))
    values = pixels.image_channel(height, channel)
    key = "{}:{}:{}".format(channel, convention, bool(invert))
    digest = hashlib.sha1(values.tobytes())
    digest.update("{}|{}|{}|{}|{}".format(key, w, h, max_mip.TOP_SIZE, BAKE_VERSION).encode())
    digest = digest.hexdigest()[:16]
    uid = height.get(node_groups.IMAGE_UID_PROP) or ""
    found = [i for i in bpy.data.images if uid and i.get(OF_PROP) == "{}:{}".format(uid, key)]
    if found and found[0].get(HASH_PROP) == digest:
        return found[0]
    if not uid:
        uid = height[node_groups.IMAGE_UID_PROP] = uuid.uuid4().hex[:16]
    atlas = max_mip.bake(max_mip.depth_of(values, convention, invert))
    ah, aw = atlas.shape[:2]
    image = found[0] if found else None
    if image is None:
        image = bpy.data.images.new(
            "{} Max Mip".format(height.name), aw, ah, alpha=True, float_buffer=True, is_data=True
        )
    elif tuple(image.size) != (aw, ah):
        image.scale(aw, ah)
    image.colorspace_settings.name = "Non-Color"  # before the pixels: setting it after resets them
    image.use_half_precision = False  # EEVEE would read the depths as half floats
    image.alpha_mode = "CHANNEL_PACKED"  # A is a depth: EEVEE premultiplies a straight alpha (A = 0 zeroes RGB)
    image.pixels.foreach_set(np.ascontiguousarray(atlas, np.float32).ravel())
    image.pack()
    image[OF_PROP] = "{}:{}".format(uid, key)
    image[HASH_PROP] = digest
    return image


def ensure_for(spec):
    """Bake (or rebake) the atlas a max-mip GroupSpec reads, before its group is built or reused (a
    write). Other methods: nothing."""
    if spec.method != "maxmip":
        return None
    image = node_groups.image_of(spec.height)
    if image is None:
        raise ParallaxError("height image {!r} is not in this file; load it or pick another".format(spec.height.image))
    h = spec.height
    return max_mip_image(image, h.channel, h.convention, h.invert)


def purge_unused(images):
    """Remove those of `images` that are baked atlases and no longer have any user."""
    for image in images:
        if image.get(OF_PROP) is not None and image.users == 0:
            bpy.data.images.remove(image)
