"""Finding a material's height map, for commands that set up many materials unattended.

The rule, in order:
1. A Displacement node feeding the active Material Output wins: its Height texture, space, scale and
   midlevel are taken (apply(from_displacement=True)).
2. Else the one image, in Image Textures, that is Non-Color data and whose outputs feed no colour input
   (a colour input is a Base Color, an Emission Color, a Normal Map's Color...: albedo and normal maps
   are never heights). Two or more such textures are ambiguous: reported with their images, not guessed.
3. Else the caller's fallback image (a batch command's --height); the fallback also settles an
   ambiguous material when it is one of the candidates.
Reads only."""

import os
from dataclasses import dataclass, field

import bpy

from . import reading, record
from .errors import ParallaxError


@dataclass
class HeightFound:
    """What find_height found: `height` (an Image Texture node or an Image, None when nothing fits),
    `how` ("displacement", "image", "fallback", "none" or "ambiguous"), a `reason` when none or
    ambiguous, the `candidates` (image names) rule 2 considered, and `settings`: the api keyword
    arguments that apply the height ({"from_displacement": True} or {"height": ...})."""

    height: object = None
    how: str = "none"
    reason: str = ""
    candidates: list = field(default_factory=list)
    settings: dict = field(default_factory=dict)

    @property
    def ok(self):
        return self.height is not None


def find_height(material, fallback=None):
    """The height map of `material` by the module's rule; `fallback` is a bpy.types.Image (or None)."""
    tree = record.material_tree(material)
    displacement_error = ""
    if reading.has_displacement_node(tree):
        try:
            taken, _link = reading.from_displacement(tree)
        except ParallaxError as err:
            displacement_error = str(err)
        else:
            height = getattr(taken["height"], "image_node", taken["height"])  # a chain: the image it reads
            return HeightFound(height, "displacement", settings={"from_displacement": True})
    candidates = height_candidates(tree)
    # One image read by several nodes (a Bump's and an unlinked one, say) is one candidate.
    candidates = [n for i, n in enumerate(candidates) if n.image not in [c.image for c in candidates[:i]]]
    names = [node.image.name for node in candidates]
    if displacement_error:
        found = HeightFound(reason=displacement_error, candidates=names)
    elif len(candidates) == 1:
        return HeightFound(candidates[0], "image", candidates=names, settings={"height": candidates[0]})
    elif candidates:
        found = HeightFound(
            how="ambiguous",
            reason="{} Non-Color image textures could be the height map ({}); pass the one to use "
            "(--height NAME, or height= in the api)".format(len(candidates), ", ".join(map(repr, names))),
            candidates=names,
        )
    else:
        found = HeightFound(
            reason="no Displacement node and no Non-Color image texture outside colour inputs; "
            "pass a height image (--height NAME, or height= in the api)"
        )
    if fallback is not None and (found.how != "ambiguous" or fallback in [n.image for n in candidates]):
        return HeightFound(fallback, "fallback", candidates=names, settings={"height": fallback})
    return found


def height_candidates(tree):
    """Image Texture nodes with a Non-Color image that no node of the tree feeds into a colour input."""
    textures = [n for n in tree.nodes if n.bl_idname == "ShaderNodeTexImage" and n.image is not None]
    coloured = {n.image for n in textures if any(_feeds_colour(link) for out in n.outputs for link in out.links)}
    # is_data: Non-Color, or another data space of the colour configuration
    return [n for n in textures if n.image.colorspace_settings.is_data and n.image not in coloured]


def _feeds_colour(link, depth=0):
    """Whether the link ends at a colour input, following reroutes."""
    to = link.to_node
    if to.bl_idname == "NodeReroute" and depth < 32:
        return any(_feeds_colour(inner, depth + 1) for out in to.outputs for inner in out.links)
    return link.to_socket.type == "RGBA"


def resolve_image(name_or_path):
    """An image for a --height option: one of the file's images by name, else an image file loaded
    (an existing datablock of that file reused). ParallaxError when neither."""
    image = bpy.data.images.get(name_or_path)
    if image is not None:
        return image
    if os.path.isfile(name_or_path):
        image = bpy.data.images.load(os.path.abspath(name_or_path), check_existing=True)
        image.colorspace_settings.name = "Non-Color"
        return image
    raise ParallaxError(
        "--height {!r} is neither an image in the file nor an image file; give an image's name "
        "(as in the Image Editor) or a path".format(name_or_path)
    )
