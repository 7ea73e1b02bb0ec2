"""What the cone image (cones.py) and the max-mip atlas (pyramids.py) share: a float RGBA image baked
from one channel of a height image, found by the height image's tag and the channel settings (the
`of` property), rebaked only when a hash of the height pixels and the bake's settings (the `hash`
property) no longer matches, packed into the file, and removed when no group reads it any more."""

import hashlib

import bpy
import numpy as np

from .._deps import node_groups
from .errors import ParallaxError
from .image_uids import new_image_uid


def check(height, channel, convention):
    """(width, height) of `height` after the checks every bake needs (an image, with pixels, a known
    channel and convention), before its pixels are read."""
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
    return w, h


class Baked:
    """The baked image of one height image and channel settings: `current` is the stored image when its
    hash matches (nothing to bake), else None; store() writes a new bake into the stored image or a new one."""

    def __init__(self, height, values, key, salt, of_prop, hash_prop):
        digest = hashlib.sha1(values.tobytes())
        digest.update("{}|{}".format(key, salt).encode())
        self.height, self.key, self.of_prop, self.hash_prop = height, key, of_prop, hash_prop
        self.digest = digest.hexdigest()[:16]
        uid = height.get(node_groups.IMAGE_UID_PROP) or ""
        found = [i for i in bpy.data.images if uid and i.get(of_prop) == "{}:{}".format(uid, key)]
        self.image = found[0] if found else None
        self.current = self.image if self.image is not None and self.image.get(hash_prop) == self.digest else None

    def store(self, rgba, suffix, alpha_mode=None):
        """`rgba` (H, W, 4 float32) as the baked image named '<height> <suffix>': Non-Color, full float,
        packed, tagged with the height image's tag (given one if it has none) and the hash."""
        height = self.height
        uid = height.get(node_groups.IMAGE_UID_PROP) or ""
        if not uid:
            uid = height[node_groups.IMAGE_UID_PROP] = new_image_uid(height)
        h, w = rgba.shape[:2]
        image = self.image
        if image is None:
            image = bpy.data.images.new(
                "{} {}".format(height.name, suffix), w, h, alpha=True, float_buffer=True, is_data=True
            )
        elif tuple(image.size) != (w, h):
            image.scale(w, h)
        image.colorspace_settings.name = "Non-Color"  # before the pixels: setting it after resets them
        image.use_half_precision = False  # on by default: EEVEE would read the baked values as half floats
        if alpha_mode is not None:
            image.alpha_mode = alpha_mode
        image.pixels.foreach_set(np.ascontiguousarray(rgba, np.float32).ravel())
        image.pack()
        image[self.of_prop] = "{}:{}".format(uid, self.key)
        image[self.hash_prop] = self.digest
        return image


def purge_unused(images, of_prop):
    """Remove those of `images` that are baked images of this kind (`of_prop`) and have no user left
    (the add-on made them for groups that a change removed); other images are left alone."""
    for image in images:
        if image.get(of_prop) is not None and image.users == 0:
            bpy.data.images.remove(image)
