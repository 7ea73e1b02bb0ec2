"""Pixels of height images as (H, W) float32, exactly as Blender holds them: the one place pixels are
read as heights (the API's bakes and prediction, the bench and the tests). UDIM tiles and sequence
frames are read from their packed data or files as a render reads them."""

import os
import tempfile

import bpy
import numpy as np

from ._deps import node_groups
from .ray_math import LUMINANCE

# Rec.709 luminance, Blender's colour-to-float in its default (linear Rec.709) working space.


def image_channel(image, channel="R"):
    """One channel of an image as (H, W) float32, exactly as Blender holds it (the one place pixels are
    read as heights: tests, bench and the UI's prediction). L is luminance, Blender's colour-to-float."""
    w, h = image.size
    buf = np.empty(w * h * image.channels, dtype=np.float32)
    image.pixels.foreach_get(buf)
    px = buf.reshape(h, w, image.channels)
    if channel == "L":
        if image.channels < 3:
            return px[..., 0].copy()
        return (px[..., :3] @ np.asarray(LUMINANCE, np.float32)).astype(np.float32)
    return px[..., min("RGBA".index(channel), image.channels - 1)].copy()


def tile_channels(image, channel="R"):
    """{(tile u, tile v): (H, W) float32} of a UDIM image's tiles (tile 1001 is (0, 0)), each read from
    its packed data or its file as Blender loads it (Image.pixels holds the first tile only)."""
    packed = {p.tile_number: p for p in image.packed_files}
    out = {}
    for tile in image.tiles:
        key = ((tile.number - 1001) % 10, (tile.number - 1001) // 10)
        if tile.number in packed:
            out[key] = _packed_channel(packed[tile.number], image, channel)
        else:
            path = node_groups.image_files.tile_path(image, tile.number)
            if not os.path.isfile(path):
                raise FileNotFoundError(
                    "UDIM tile {} of {!r}: file {!r} does not exist (save or pack the tiles)".format(
                        tile.number, image.name, path
                    )
                )
            out[key] = file_channel(path, image, channel)
    return out


def frame_channel(image, number, channel="R"):
    """(H, W) float32 of frame file `number` of a sequence image (the file a render at that frame reads)."""
    path = node_groups.image_files.sequence_path(image, number)
    if not os.path.isfile(path):
        raise FileNotFoundError("frame {} of sequence {!r}: file {!r} does not exist".format(number, image.name, path))
    return file_channel(path, image, channel)


def file_channel(path, like, channel="R"):
    """One channel of the image file at `path`, read with the colour space and alpha mode of the image
    `like` (so its pixels are what `like` would hold), through a temporary datablock removed after."""
    probe = bpy.data.images.load(path, check_existing=False)
    try:
        probe.colorspace_settings.name = like.colorspace_settings.name
        probe.alpha_mode = like.alpha_mode
        return image_channel(probe, channel)
    finally:
        bpy.data.images.remove(probe)


def _packed_channel(packed, like, channel):
    suffix = os.path.splitext(packed.filepath)[1] or ".png"
    fd, path = tempfile.mkstemp(suffix=suffix, prefix="px_tile_")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(packed.packed_file.data)
        return file_channel(path, like, channel)
    finally:
        os.remove(path)
