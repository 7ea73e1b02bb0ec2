"""The sibling node_groups package: `bl_ext.<repo>.<id>.node_groups` once installed as an extension,
top-level `node_groups` in a source checkout (tests, CLI)."""

try:
    from .. import node_groups  # installed extension
    from ..node_groups import projection as projection_groups
except ImportError:  # source checkout: parallax_addon is a top-level package
    import node_groups  # noqa: F401
    from node_groups import projection as projection_groups  # noqa: F401
