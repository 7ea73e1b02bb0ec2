"""The identity tag of a height image (node_groups.IMAGE_UID_PROP), which groups and baked images are
keyed by: groups.tagged gives an image its tag, the cone bake one it lacks."""

import hashlib
import os

import bpy

from .._deps import node_groups


def new_image_uid(image):
    """A tag for an image that has none (or shares one with its copy): derived from what the image is
    (its name, library, path and the bytes of its file or packed data, or a generated image's
    settings), so exporting or applying on the same unchanged file twice gives the same tag and so
    the same group names; a tag another image already has is never reused."""
    h = hashlib.sha1()
    h.update(
        "{}\0{}\0{}\0".format(image.name, image.library.filepath if image.library else "", image.filepath).encode()
    )
    if image.packed_file is not None:
        h.update(image.packed_file.data)
    elif image.source == "GENERATED":
        h.update("{}:{}:{}".format(tuple(image.size), image.generated_type, tuple(image.generated_color)).encode())
    else:
        path = bpy.path.abspath(image.filepath, library=image.library)
        if os.path.isfile(path):
            with open(path, "rb") as f:
                for block in iter(lambda: f.read(1 << 20), b""):
                    h.update(block)
    taken = {i.get(node_groups.IMAGE_UID_PROP) for i in bpy.data.images if i != image}
    uid, n = h.hexdigest()[:16], 1
    while uid in taken:
        n += 1
        uid = hashlib.sha1("{}:{}".format(h.hexdigest(), n).encode()).hexdigest()[:16]
    return uid
