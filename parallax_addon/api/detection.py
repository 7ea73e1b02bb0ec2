"""Finding a material's height map: the one rule the panel, the operators, batch and library share.

The rule, in order:
1. A Displacement node feeding the active Material Output wins: its Height texture, space, scale and
   midlevel are taken (apply(from_displacement=True)). When the add-on cannot read it (a procedural
   height, coordinates it cannot trace...), the material has a height all the same: `how` is "refused"
   with the reason, and commands report it failed, never skipped.
2. Else the one image whose texture feeds a Bump node's Height (through Reroutes and scalar nodes: a
   chain the add-on can follow is the height, api/height_chain.py).
3. Else the one Non-Color image, in Image Textures, whose outputs feed nothing, or only Bump and
   Displacement heights. A texture that feeds a shader or a Normal Map (albedo, roughness, metallic,
   AO, normal...) is never a height, nor is an unlinked one named like those maps. Two or more such
   images are ambiguous unless exactly one is named like a height (height, disp, bump, depth...):
   reported with their names, not guessed.
   Failing that, a Non-Color image named like a height and like no other map, whatever it feeds.
4. Else the caller's fallback image (a batch command's --height); the fallback also settles an
   ambiguous or refused material when it is one of the candidates or the caller insists.
`skipped` is for materials none of these finds a height in. Reads only."""

import os
import re
from dataclasses import dataclass, field

import bpy

from . import height_chain, reading, record
from .errors import ParallaxError

# Words of image names that say what a map is (split at anything not a letter or digit, and at case changes).
HEIGHT_WORDS = {"height", "heights", "disp", "displace", "displacement", "depth", "bump", "parallax", "hgt"}
OTHER_WORDS = {
    "rough", "roughness", "gloss", "glossiness", "metal", "metallic", "metalness", "ao", "ambient",
    "occlusion", "normal", "normals", "nor", "nrm", "nml", "norm", "spec", "specular", "opacity", "alpha",
    "mask", "arm", "orm", "rma", "mra", "emission", "emissive", "transmission", "albedo", "diff", "diffuse",
    "col", "color", "colour", "basecolor", "base", "cavity", "curvature", "translucency", "sss",
}  # fmt: skip
_HEIGHT_USES = {("ShaderNodeBump", "Height"), ("ShaderNodeDisplacement", "Height")}
_PASS = ("NodeReroute", "ShaderNodeSeparateColor", "ShaderNodeSeparateRGB", "ShaderNodeSeparateXYZ",
         "ShaderNodeMath", "ShaderNodeMapRange", "ShaderNodeValToRGB", "ShaderNodeInvert", "ShaderNodeClamp",
         "ShaderNodeFloatCurve", "ShaderNodeRGBToBW", "ShaderNodeGamma", "ShaderNodeBrightContrast")  # fmt: skip


@dataclass
class HeightFound:
    """What find_height found: `height` (an Image Texture node or an Image, None when nothing fits),
    `how` ("displacement", "bump", "image", "fallback", "none", "refused" or "ambiguous"), a `reason`
    when none, refused or ambiguous, the `candidates` (image names) rules 2-3 considered, and
    `settings`: the api keyword arguments that apply the height ({"from_displacement": True} or
    {"height": ...}). `through`: for a height read through scalar nodes (ColorRamp, Math...: api/height_chain.py)
    by the Displacement or Bump node, their names; the image alone is then not the height, `settings`
    (from_displacement, or height= the chain) is."""

    height: object = None
    how: str = "none"
    reason: str = ""
    candidates: list = field(default_factory=list)
    settings: dict = field(default_factory=dict)
    through: list = field(default_factory=list)

    @property
    def ok(self):
        return self.height is not None

    @property
    def has_height(self):
        """The material has a height the add-on did not take (refused, ambiguous): a failure to report,
        not a material to skip."""
        return self.how in ("refused", "ambiguous")


def find_height(material, fallback=None):
    """The height map of `material` by the module's rule; `fallback` is a bpy.types.Image (or None)."""
    tree = record.material_tree(material)
    refused = ""
    if reading.has_displacement_node(tree):
        try:
            taken, _link = reading.from_displacement(tree)
        except ParallaxError as err:
            refused = "its Displacement node has a height the add-on cannot take: {}".format(err)
        else:
            chain = taken["height"] if hasattr(taken["height"], "image_node") else None  # through nodes
            height = chain.image_node if chain is not None else taken["height"]
            through = chain.names if chain is not None else []
            return HeightFound(height, "displacement", settings={"from_displacement": True}, through=through)
    bumped = _unique([n for n in height_candidates(tree) if _uses(n) and _uses(n) <= {"ShaderNodeBump"}])
    candidates = bumped or _unique(height_candidates(tree)) or _unique(_named_heights(tree))
    names = [node.image.name for node in candidates]
    named = [n for n in candidates if _words(n.image.name) & HEIGHT_WORDS]
    if len(candidates) > 1 and len(named) == 1:
        candidates = named
    if fallback is not None and (not candidates or fallback in [n.image for n in candidates] or refused):
        return HeightFound(fallback, "fallback", candidates=names, settings={"height": fallback})
    if refused:
        return HeightFound(how="refused", reason=refused, candidates=names)
    if len(candidates) == 1:
        how = "bump" if bumped else "image"
        chain = _bump_chain(tree, candidates[0]) if bumped else None
        if chain is not None:  # the Bump shows the image through a ColorRamp, Math...: trace that
            return HeightFound(candidates[0], how, candidates=names, settings={"height": chain}, through=chain.names)
        return HeightFound(candidates[0], how, candidates=names, settings={"height": candidates[0]})
    if candidates:
        return HeightFound(
            how="ambiguous",
            reason="{} images could be the height map ({}); pass the one to use "
            "(--height NAME, or height= in the api)".format(len(candidates), ", ".join(map(repr, names))),
            candidates=names,
        )
    return HeightFound(
        reason="no Displacement node, no Bump of an image and no Non-Color image texture that only a height "
        "could be; pass a height image (--height NAME, or height= in the api)"
    )


def _bump_chain(tree, texture):
    """The height chain (api/height_chain.py) through which the first Bump (by name) that reads
    `texture` reads it, or None: read directly or through a Separate Color, or through nodes the chain
    cannot follow (a noise mixed in...), the image alone is the height, as before chains were read."""
    bumps = sorted(
        (n for n in tree.nodes if n.bl_idname == "ShaderNodeBump" and not n.mute and n.inputs["Height"].is_linked),
        key=lambda n: n.name,
    )
    for bump in bumps:
        try:
            node, _channel, chain = height_chain.read_height(bump, "")
        except ParallaxError:
            continue
        if node == texture:
            return chain
    return None


def height_candidates(tree):
    """Image Texture nodes with a Non-Color image whose outputs feed nothing, or only Bump and
    Displacement heights (through Reroutes and scalar nodes); unlinked ones named like another kind of
    map (roughness, normal, AO...) are left out."""
    found = []
    textures = _textures(tree)
    used = {n.image for n in textures if _uses(n) is None}  # an image some texture shows is no height anywhere
    for node in textures:
        uses = _uses(node)
        if node.image in used or not node.image.colorspace_settings.is_data:  # is_data: Non-Color or another data space
            continue
        if not uses and _words(node.image.name) & OTHER_WORDS and not _words(node.image.name) & HEIGHT_WORDS:
            continue
        found.append(node)
    return found


def _named_heights(tree):
    """Non-Color images named like a height and like no other map, whatever they feed (a height
    shown as a colour for a look at it): the last rule, when no texture feeds heights only."""
    return [
        n
        for n in _textures(tree)
        if n.image.colorspace_settings.is_data
        and _words(n.image.name) & HEIGHT_WORDS
        and not _words(n.image.name) & OTHER_WORDS
    ]


def _textures(tree):
    return [n for n in tree.nodes if n.bl_idname == "ShaderNodeTexImage" and n.image is not None]


def _unique(nodes):
    """One image read by several nodes (a Bump's and an unlinked one, say) is one candidate."""
    return [n for i, n in enumerate(nodes) if n.image not in [c.image for c in nodes[:i]]]


def _uses(texture):
    """The node types whose height inputs the texture feeds ({} when it feeds nothing), or None when it
    feeds anything else (a shader, a Normal Map, a mix into a colour): then it is no height."""
    uses, todo, seen = set(), [texture], set()
    while todo:
        node = todo.pop()
        for out in node.outputs:
            for link in out.links:
                to = link.to_node
                if (to.bl_idname, link.to_socket.name) in _HEIGHT_USES:
                    uses.add(to.bl_idname)
                elif to.bl_idname in _PASS and to.name not in seen and len(seen) < 64:
                    seen.add(to.name)
                    todo.append(to)
                else:
                    return None
    return uses


def _words(name):
    spaced = re.sub(r"([a-z])([A-Z])", r"\1 \2", os.path.splitext(name)[0])
    return {w for w in re.split(r"[^a-z0-9]+", spaced.lower()) if w}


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
