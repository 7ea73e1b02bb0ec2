"""Node group builders for parallax mapping. Each builder is get-or-create and rebuilds in place.

Callers read a group's stored identity only through these functions (spec_of, is_current, ...), never
through its ID property keys, which belong to trees.py."""

import json

from . import image_files  # no bpy at import: tiles, frames and frame files of height images
from .image_files import IMAGE_UID_PROP, image_of
from .spec import (
    DEFAULT_REFINE,
    GROUP_VERSION,
    LAYERED,
    LOOPS,
    METHODS,
    REFINED,
    GroupSpec,
    HeightSource,
    SpecError,
    reads_per_point,
    spec_from_json,
)

__all__ = [
    "DEFAULT_REFINE",
    "GROUP_VERSION",
    "LAYERED",
    "LOOPS",
    "METHODS",
    "REFINED",
    "GroupSpec",
    "HeightSource",
    "SpecError",
    "reads_per_point",
    "spec_from_json",
    "build",
    "find",
    "spec_of",
    "is_current",
    "is_generated",
    "is_intact",
    "sampler_source",
    "node_counts",
    "read_height",
    "image_of",
    "sampled_image",
    "IMAGE_UID_PROP",
    "CONE_OF_PROP",
    "cone_key",
    "cone_image_of",
    "MAX_MIP_OF_PROP",
    "max_mip_key",
    "max_mip_image_of",
    "image_files",
]

CONE_OF_PROP = "px_cone_of"  # on a baked cone image: cone_key of the height source it was baked from
MAX_MIP_OF_PROP = "px_max_mip_of"  # on a baked max-mip atlas: max_mip_key of its height source


def cone_key(height):
    """The tag a HeightSource's cone image carries in CONE_OF_PROP: the height image's identity and the
    settings that shape the bake (channel, convention, invert)."""
    return "{}:{}:{}:{}".format(height.image_uid, height.channel, height.convention, bool(height.invert))


def cone_image_of(height):
    """The baked cone image of a HeightSource, or None (not baked yet, or its image has no tag)."""
    import bpy

    if not height.image_uid:
        return None
    key = cone_key(height)
    return next((i for i in bpy.data.images if i.get(CONE_OF_PROP) == key), None)


def max_mip_key(height):
    """The tag a HeightSource's max-mip atlas carries in MAX_MIP_OF_PROP (the bake's inputs, as cone_key)."""
    return cone_key(height)


def max_mip_image_of(height):
    """The baked max-mip atlas of a HeightSource, or None (not baked yet, or its image has no tag)."""
    import bpy

    if not height.image_uid:
        return None
    key = max_mip_key(height)
    return next((i for i in bpy.data.images if i.get(MAX_MIP_OF_PROP) == key), None)


def build(spec, group=None):
    """Get or build the parallax group for a GroupSpec (imports bpy on first use)."""
    from . import methods

    return methods.build(spec, group=group)


def find(spec):
    """The existing parallax group built from `spec`, or None."""
    from . import methods, trees

    return trees.find_group(methods.KIND, trees.settings_key(methods.KIND, spec.canonical()))


def is_generated(tree):
    """Whether this add-on generated the node tree (a user-facing parallax group or an internal part)."""
    from . import trees

    return tree is not None and tree.get(trees.KIND_PROP) is not None


def spec_of(group):
    """The GroupSpec a user-facing parallax group was built from, or None for any other tree."""
    from . import methods, trees

    if group is None or group.get(trees.KIND_PROP) != methods.KIND or trees.SETTINGS_PROP not in group:
        return None
    return spec_from_json(group[trees.SETTINGS_PROP])


def sampler_source(group):
    """The HeightSource an internal height-sampler group was built for, or None for any other tree."""
    from . import trees

    if group is None or group.get(trees.KIND_PROP) != "height_sampler" or trees.SETTINGS_PROP not in group:
        return None
    settings = json.loads(group[trees.SETTINGS_PROP])  # the march's sampler has a "clamp" too
    return HeightSource(**{k: v for k, v in settings.items() if k in HeightSource.__dataclass_fields__})


def is_current(group):
    """Whether the group was built by this version of the builders (else it is rebuilt on the next write)."""
    from . import trees

    return group.get(trees.VERSION_PROP) == GROUP_VERSION


def is_intact(group):
    """Whether none of the internal groups it uses was deleted (else it is rebuilt on the next write)."""
    from . import trees

    if not trees.intact(group) or not all(_reads_an_image(g) for g in _internal(group, "cone_reader")):
        return False
    from . import max_mip

    readers = _internal(group, "max_mip_reader")  # an atlas rebaked at another size: the steps' constants
    return all(_reads_an_image(g) and max_mip.reader_size(g)[0] == max_mip.reader_size(g)[1] for g in readers)


def _internal(group, kind):
    """The internal groups of `kind` that `group` uses, at any depth."""
    from . import trees

    seen, todo, out = set(), [group], []
    while todo:
        tree = todo.pop()
        if tree is None or tree.name_full in seen:
            continue
        seen.add(tree.name_full)
        if tree.get(trees.KIND_PROP) == kind:
            out.append(tree)
        todo += [n.node_tree for n in tree.nodes if n.bl_idname == "ShaderNodeGroup"]
    return out


def _reads_an_image(group):
    """Whether every Image Texture node in `group` still has its image (a deleted cone image leaves none)."""
    return all(n.image is not None for n in group.nodes if n.bl_idname == "ShaderNodeTexImage")


def node_counts(group):
    """(nodes in the distinct trees it uses, nodes once every group node is expanded as Cycles flattens
    it, not counting group inputs/outputs and frames)."""
    from . import trees

    return trees.node_counts(group)


def sampled_image(group):
    """The Image the height sampler inside a parallax group actually reads (the node's pointer, which
    renames and appends keep), or None (a node-group height, or a broken group)."""
    from . import trees

    seen, todo = set(), [group]
    while todo:
        tree = todo.pop()
        if tree is None or tree.name_full in seen:
            continue
        seen.add(tree.name_full)
        if tree.get(trees.KIND_PROP) == "height_sampler":
            return next((n.image for n in tree.nodes if n.bl_idname == "ShaderNodeTexImage" and n.image), None)
        todo += [n.node_tree for n in tree.nodes if n.bl_idname == "ShaderNodeGroup"]
    return None


def read_height(tree, height, uv, top=1.0, origin=(0.0, 0.0)):
    """Add to any shader tree (a material's too) the nodes that read `height` (a HeightSource) at the
    socket `uv`, as parts.read_height does inside the groups; returns (output socket, nodes added).
    top=1.0: the height a Displacement node takes; 0.0: the depth the trace uses."""
    from . import parts, trees

    writer = trees.Tree(tree, origin=origin)
    writer.at(0, 0)
    socket = parts.read_height(writer, height, uv, top=top)
    return socket, writer.added
