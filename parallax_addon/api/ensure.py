"""Idempotent set-up for commands that run over many files: apply parallax where there is none,
update it where it differs, leave it alone where it already matches. Running it twice changes nothing
the second time (no second group, no second node)."""

import dataclasses
import math

from .._deps import node_groups
from . import height_chain, materials, record
from .errors import ParallaxError

# Settings that are values on the group node (or clip nodes, the material's outputs, or the shadow's
# record), not part of the group.
_VALUES = (
    "scale",
    "reference",
    "midlevel",
    "clip_edges",
    "uv_map",
    "engine_layers",
    "shadow_softness",
    "light",
    "rays",
    "lod_distance",
)
# What apply(from_displacement=True) reads from the Displacement node; given explicitly, they win.
_FROM_NODE = ("channel", "units", "scale", "midlevel")


def apply_or_update(material, **settings):
    """(status, reason): "applied" (apply(material, **settings)), "updated" (update() with the settings
    that differ) or "skipped" (everything already as asked). Bad input raises ParallaxError before
    anything changes, as apply and update do. With from_displacement=True, the channel, units, scale
    and midlevel given win over the Displacement node's. On a material that has parallax, height and
    from_displacement are left as applied unless `height` names another source."""
    record.editable_tree(material)
    if not record.has_record(material):
        later = {}
        if settings.get("from_displacement"):
            later = {k: settings.pop(k) for k in _FROM_NODE if settings.get(k) is not None}
        node = materials.apply(material, **settings)
        if later:
            try:
                materials.update(material, **later)
            except ParallaxError:
                materials.remove(material)  # back exactly to before: a refused call changes nothing
                raise
        spec = node_groups.spec_of(node.node_tree)
        source = spec.height.image or spec.height.group
        how = "its Displacement node" if settings.get("from_displacement") else repr(source)
        reason = "{}, height from {}{}".format(node.node_tree.name, how, height_chain.through(spec.height.group))
        if later:
            reason += "; {} as given, not the node's".format(", ".join(sorted(later)))
        return "applied", reason
    settings.pop("from_displacement", None)
    settings.pop("bumps", None)  # what apply does with the Bumps it finds; an update finds none to take
    changed = differences(material, settings)
    if not changed:
        return "skipped", "parallax already has these settings"
    materials.update(material, **changed)
    return "updated", "changed {}".format(", ".join(sorted(changed)))


def differences(material, settings):
    """The part of `settings` that update() would change on `material` (which has parallax). Reads only."""
    node = materials.parallax_node(material)
    if node is None or node_groups.spec_of(node.node_tree) is None:
        return dict(settings)  # update() reports the broken node
    state = record.load(material)
    current = materials.settings(material)
    changed = {}
    for key in _VALUES:
        if key not in settings or settings[key] is None:
            continue
        have, want = current[key], settings[key]
        if key == "light":  # a Sun object; the record keeps its name ("" follows the strongest)
            want = getattr(want, "name", want)
        if isinstance(have, float):
            try:
                same = math.isclose(float(want), have, rel_tol=1e-6, abs_tol=1e-7)
            except (TypeError, ValueError):
                same = False  # update() reports the bad value
        else:
            same = want == have
        if not same:
            changed[key] = settings[key]
    spec_keys = {k: v for k, v in settings.items() if k not in _VALUES and v is not None}
    if spec_keys and _same(materials.merged_spec(node, state, spec_keys)[0]) != _same(
        node_groups.spec_of(node.node_tree)
    ):
        changed.update(spec_keys)
    return changed


def _same(spec):
    """What makes two specs the same group: a tagged image by its tag, not its name (a rename is no change)."""
    if spec.height.image_uid:
        return dataclasses.replace(spec, height=dataclasses.replace(spec.height, image=""))
    return spec
