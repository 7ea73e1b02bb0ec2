"""Node group builders for parallax mapping. Each builder is get-or-create and rebuilds in place."""

from .spec import GROUP_VERSION, METHODS, GroupSpec, HeightSource, SpecError, spec_from_json

__all__ = ["GROUP_VERSION", "METHODS", "GroupSpec", "HeightSource", "SpecError", "spec_from_json", "build", "find"]


def build(spec, group=None):
    """Get or build the parallax group for a GroupSpec (imports bpy on first use)."""
    from . import methods

    return methods.build(spec, group=group)


def find(spec):
    """The existing parallax group built from `spec`, or None."""
    from . import methods, trees

    return trees.find_group(methods.KIND, trees.settings_key(methods.KIND, spec.canonical()))
