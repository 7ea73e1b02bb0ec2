"""Height images: which Image a HeightSource reads (image_of), and for tiled (UDIM) and sequence
images which tiles there are, which file a frame reads, and their pixel size. The frame arithmetic is
Blender's (BKE_image_user_frame_get), so the numpy reference reads the file the render reads."""

import os
import re

from .spec import SpecError

IMAGE_UID_PROP = "px_image_uid"  # on an Image: its identity in HeightSource.image_uid
_DIGITS = re.compile(r"(\d+)(?!.*\d)")  # the last run of digits in a file name: the frame number


def tile_rect(image):
    """ "u0 v0 u1 v1" of a UDIM image's tiles (tile 1001 + u + 10 v covers [u, u+1] x [v, v+1]), checked
    to fill that rectangle: a read is clamped into it, so a hole would read a missing tile (magenta)."""
    cells = {((t.number - 1001) % 10, (t.number - 1001) // 10) for t in image.tiles}
    us, vs = [c[0] for c in cells], [c[1] for c in cells]
    u0, v0, u1, v1 = min(us), min(vs), max(us) + 1, max(vs) + 1
    missing = [1001 + u + 10 * v for v in range(v0, v1) for u in range(u0, u1) if (u, v) not in cells]
    if missing:
        raise SpecError(
            "the UDIM tiles of height image {!r} ({}) do not fill a rectangle: {} missing; a ray would "
            "read a missing tile there (magenta). Add the missing tiles (Image > Fill Tile) or use a "
            "single image".format(
                image.name,
                ", ".join(str(t.number) for t in image.tiles),
                ", ".join(map(str, missing)),
            )
        )
    return "{} {} {} {}".format(u0, v0, u1, v1)


def frame_number(scene_frame, frames, start, offset, cyclic):
    """The file number an Image Texture with this frame mapping reads at `scene_frame` (Blender's
    BKE_image_user_frame_get; 0 frames: no sequence, number 0)."""
    if frames == 0:
        return 0
    f = scene_frame - start + 1
    if cyclic:
        f %= frames
        if f == 0:
            f = frames
    f = min(max(f, 0), frames)
    return f + offset


def sequence_path(image, number):
    """The absolute path of frame file `number` of a sequence image: its file name's last digits
    replaced by the number, zero-padded to as many digits (Blender's sequence numbering)."""
    import bpy

    path = bpy.path.abspath(image.filepath, library=image.library)
    head, name = os.path.split(path)
    match = _DIGITS.search(name)
    if match is None:
        raise SpecError(
            "sequence image {!r}: its file name {!r} has no frame number; name the frames like height_0001.png".format(
                image.name, name
            )
        )
    digits = str(number).zfill(len(match.group(1)))
    return os.path.join(head, name[: match.start()] + digits + name[match.end() :])


def tile_path(image, number):
    """The absolute path of UDIM tile `number` (the <UDIM> token, or the tile number in the name)."""
    import bpy

    path = bpy.path.abspath(image.filepath, library=image.library)
    if "<UDIM>" in path:
        return path.replace("<UDIM>", str(number))
    if "<UVTILE>" in path:
        u, v = (number - 1001) % 10, (number - 1001) // 10
        return path.replace("<UVTILE>", "u{}_v{}".format(u + 1, v + 1))
    return re.sub(r"1\d{3}(?!.*1\d{3})", str(number), path)


def first_frame_path(image, source):
    """The file a sequence height reads at its first frame (HeightSource frame mapping)."""
    return sequence_path(
        image, frame_number(source.frame_start, source.frames, source.frame_start, source.frame_offset, source.cyclic)
    )


def image_size(image, source=None):
    """(width, height) of a height image; for a sequence, which holds no pixels until a render loads a
    frame, the size of its first frame's file (read by loading it, then removing it)."""
    import bpy

    w, h = image.size
    if (w and h) or image.source != "SEQUENCE" or source is None or not source.frames:
        return w, h
    path = first_frame_path(image, source)
    if not os.path.isfile(path):
        raise SpecError("sequence image {!r}: frame file {!r} does not exist".format(image.name, path))
    probe = bpy.data.images.load(path, check_existing=False)
    try:
        return tuple(probe.size)
    finally:
        bpy.data.images.remove(probe)


def image_of(source):
    """The Image a HeightSource reads: the one carrying its identity tag (kept by renames and appends),
    else the image of that name (sources saved before tags existed); None when there is none."""
    import bpy

    if source.image_uid:
        tagged = [i for i in bpy.data.images if i.get(IMAGE_UID_PROP) == source.image_uid]
        if tagged:
            return next((i for i in tagged if i.name == source.image), tagged[0])
    return bpy.data.images.get(source.image) if source.image else None
