"""Headless renders with exact float readback (Cycles or EEVEE), shared by tests, demo and bench."""

import os
import tempfile
import time

import bpy
import numpy as np


def configure(scene, engine="CYCLES", resolution=(64, 64), samples=1, exact=True):
    """Render settings under which an Emission of a value comes back to float precision."""
    eevee = "BLENDER_EEVEE" if bpy.app.version >= (5, 0, 0) else "BLENDER_EEVEE_NEXT"
    scene.render.engine = "CYCLES" if engine == "CYCLES" else eevee
    scene.render.resolution_x, scene.render.resolution_y = resolution
    scene.render.resolution_percentage = 100
    scene.render.film_transparent = False
    scene.view_settings.view_transform = "Standard"
    scene.view_settings.look = "None"
    scene.view_settings.exposure = 0.0
    scene.view_settings.gamma = 1.0
    settings = scene.render.image_settings
    settings.file_format = "OPEN_EXR"
    settings.color_depth = "32"
    settings.exr_codec = "ZIP"
    settings.color_mode = "RGBA"
    if engine == "CYCLES":
        c = scene.cycles
        c.device = "CPU"
        c.samples = samples
        c.use_adaptive_sampling = False
        c.use_denoising = False
        c.seed = 0
        if exact:
            c.pixel_filter_type = "BOX"
            c.filter_width = 0.01
            c.max_bounces = 0
        c.use_auto_tile = False
    else:
        scene.eevee.taa_render_samples = samples
        scene.render.filter_size = 0.0 if exact else 1.5
    return scene


def render_array(scene, path=None, keep=False):
    """Render the scene's camera view; return (H, W, 4) float32 pixels (row 0 at the bottom), seconds."""
    own = path is None
    if own:
        fd, path = tempfile.mkstemp(suffix=".exr", prefix="px_render_")
        os.close(fd)
    scene.render.filepath = path
    t0 = time.perf_counter()
    bpy.ops.render.render(write_still=True, scene=scene.name)
    seconds = time.perf_counter() - t0
    pixels = read_exr(path)
    if own and not keep:
        os.remove(path)
    return pixels, seconds


def read_exr(path):
    image = bpy.data.images.load(path, check_existing=False)
    try:
        w, h = image.size
        buf = np.empty(w * h * 4, dtype=np.float32)
        image.pixels.foreach_get(buf)
        return buf.reshape(h, w, 4)
    finally:
        bpy.data.images.remove(image)


def save_png(path, rgba):
    """Write an (H, W, 4) float array (row 0 at the bottom, values clipped to [0, 1]) as an 8-bit PNG."""
    rgba = np.clip(np.asarray(rgba, np.float32), 0.0, 1.0)
    h, w = rgba.shape[:2]
    image = bpy.data.images.new("px_png", w, h, alpha=True)
    try:
        image.pixels.foreach_set(rgba.ravel())
        image.filepath_raw = path
        image.file_format = "PNG"
        image.save()
    finally:
        bpy.data.images.remove(image)
