"""The baked max-mip atlas of a height image (parallax_addon.max_mip): found by the height image's tag
and the channel settings, rebaked when a content hash of the height pixels no longer matches."""

from .. import max_mip, pixels
from .._deps import node_groups
from . import baked_images
from .errors import ParallaxError

HASH_PROP = "px_max_mip_hash"  # on the atlas: the hash of what it was baked from
OF_PROP = node_groups.MAX_MIP_OF_PROP  # on the atlas: the height image's tag and the channel settings
BAKE_VERSION = 2  # bump when the bake changes, so stored atlases are rebaked


def max_mip_image(height, channel="R", convention="HEIGHT", invert=False):
    """The packed float atlas (1.5 W x H, RGBA, Non-Color, read with Closest: max_mip.bake) of `height`,
    made or rebaked if the height pixels or the settings changed since; otherwise returned as it is."""
    w, h = baked_images.check(height, channel, convention)
    problem = max_mip.check_size(w, h)
    if problem:
        raise ParallaxError(
            "method 'maxmip' needs a power-of-two height image, but in {!r} {}; scale the image to a power "
            "of two (Image > Resize) or use another method".format(height.name, problem)
        )
    values = pixels.image_channel(height, channel)
    key = "{}:{}:{}".format(channel, convention, bool(invert))
    salt = "{}|{}|{}|{}".format(w, h, max_mip.TOP_SIZE, BAKE_VERSION)
    baked = baked_images.Baked(height, values, key, salt, OF_PROP, HASH_PROP)
    if baked.current is not None:
        return baked.current
    atlas = max_mip.bake(max_mip.depth_of(values, convention, invert))
    # A is a depth: EEVEE premultiplies a straight alpha (A = 0 would zero RGB)
    return baked.store(atlas, "Max Mip", alpha_mode="CHANNEL_PACKED")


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
    """Remove those of `images` that are baked atlases with no user left; other images are left alone."""
    baked_images.purge_unused(images, OF_PROP)
