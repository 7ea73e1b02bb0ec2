"""Checks of the Blender datablocks the API takes (a scene, cameras, materials): one rule each, the
same in every entry point, a ParallaxError naming what to pass instead of a raw TypeError later."""

import bpy

from .errors import ParallaxError


def scene_of(scene):
    """The scene to work in: `scene`, or the context's when None."""
    if scene is None:
        return bpy.context.scene
    if not isinstance(scene, bpy.types.Scene):
        raise ParallaxError("scene must be a bpy.types.Scene (or None: the current one), got {!r}".format(scene))
    return scene


def cameras_of(cameras):
    """A list of camera objects from `cameras` (None passes through: the caller's default)."""
    if cameras is None:
        return None
    if isinstance(cameras, bpy.types.Object):
        cameras = [cameras]
    try:
        cameras = list(cameras)
    except TypeError:
        raise ParallaxError("cameras must be a list of camera objects, got {!r}".format(cameras)) from None
    bad = [c for c in cameras if not isinstance(c, bpy.types.Object) or c.type != "CAMERA"]
    if bad:
        raise ParallaxError("cameras must be camera objects; {!r} is not one (pass e.g. [scene.camera])".format(bad[0]))
    return cameras


def materials_of(materials):
    """A list of materials from `materials` (None passes through: every one)."""
    if materials is None:
        return None
    if isinstance(materials, bpy.types.Material):
        materials = [materials]
    try:
        materials = list(materials)
    except TypeError:
        raise ParallaxError("materials must be a list of materials, got {!r}".format(materials)) from None
    bad = [m for m in materials if not isinstance(m, bpy.types.Material)]
    if bad:
        raise ParallaxError(
            "materials must be bpy.types.Material; {!r} is not one (pass e.g. [bpy.data.materials['Bricks']])".format(
                bad[0]
            )
        )
    return materials
