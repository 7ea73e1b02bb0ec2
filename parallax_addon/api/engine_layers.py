"""Adaptive layers per engine in one material: `engine_layers="SAME"` or `"DYNAMIC"`.

Cycles runs a repeat zone only when its count folds to a constant (a per-pixel count gives 0
iterations); EEVEE keeps the zone as a loop and runs a per-pixel count. With DYNAMIC the material's
Material Output targets Cycles (it keeps the group with the constant max_layers count), and a second
Material Output targeting EEVEE shows a copy of the nodes between the group and the Surface
(rays.twin, the builder the flat copy uses) that reads a second group node with the dynamic group
(GroupSpec.dynamic: min(ceil(n) + 1, max_layers) steps per pixel). Its other inputs (Volume,
Displacement, ...) read what the first output's read. Everything added is recorded under
state["engine_layers"] and taken out again before any other change to the material (update, remove,
true displacement), so the copy never goes stale.
"""

import dataclasses

import bpy

from .._deps import node_groups
from . import groups, record
from . import rays as twins
from .errors import ParallaxError
from .reading import output_node

MODES = node_groups.spec.ENGINE_LAYERS
PREFIX = "Parallax EEVEE"


def check_mode(value):
    if value not in MODES:
        raise ParallaxError(
            "engine_layers={!r} is not supported; use one of {}".format(value, ", ".join(map(repr, MODES)))
        )
    return value


def mode(state):
    return (state.get("engine_layers") or {}).get("mode", "SAME")


def check(tree, spec, value, readers, state=None):
    """DYNAMIC is possible for `spec` in this material (nothing is changed); SAME always is. `state`:
    the material's change record, whose own EEVEE output (if any) update() takes out first."""
    if check_mode(value) == "SAME":
        return
    what = "engine_layers='DYNAMIC'"
    if not groups.zones_supported():
        raise ParallaxError(
            "{} needs Blender 5.0 or later (a per-pixel Repeat Zone count); this is Blender {}: "
            "use engine_layers='SAME'".format(what, bpy.app.version_string)
        )
    problem = node_groups.spec.dynamic_problem(spec, what, "or use engine_layers='SAME'")
    if problem:
        raise ParallaxError(problem)
    own = (state or {}).get("engine_layers") or {}
    out = output_node(tree)
    target = own["target"] if own and out == _first_output(tree, own) else out.target
    if target != "ALL":
        raise ParallaxError(
            "{} splits a Material Output that targets All into Cycles and EEVEE; {!r} targets {}: "
            "set its target to All or use engine_layers='SAME'".format(what, out.name, target.title())
        )
    mine = set(own.get("nodes", ()))
    others = [
        n.name
        for n in tree.nodes
        if n.bl_idname == "ShaderNodeOutputMaterial" and n.target == "EEVEE" and n.name not in mine
    ]
    if others:
        raise ParallaxError(
            "{} adds the EEVEE Material Output, and {} already targets EEVEE; delete it or use "
            "engine_layers='SAME'".format(what, ", ".join(map(repr, others)))
        )
    twins.check_copyable(tree, readers, what, "engine_layers='SAME'")


def add(tree, node, state, value):
    """Build the EEVEE output, its copy of the surface and its dynamic group for DYNAMIC (nothing for
    SAME); record it in state. check() has passed."""
    state.pop("engine_layers", None)
    if value == "SAME":
        return
    out = output_node(tree)
    spec = node_groups.spec_of(node.node_tree)
    dynamic = node.node_tree  # a 5.0 file in 4.x (groups rebuilt unrolled): EEVEE runs the max count too
    if groups.zones_supported() and not node_groups.spec.dynamic_problem(spec, ""):
        dynamic = groups.build(dataclasses.replace(spec, dynamic=True))
    added = []
    new = twins.node_maker(tree, PREFIX, added)
    second, shader = twins.twin(tree, node, out, new, group=dynamic, dy=-900)
    second[record.NODE_TAG] = record.COPY_TAG  # shadow.write_light keeps its Light current
    eevee = new("ShaderNodeOutputMaterial", "Output", (out.location.x, out.location.y - 900))
    eevee.target = "EEVEE"
    tree.links.new(shader, eevee.inputs["Surface"])
    for sock in out.inputs:  # Volume, Displacement...: what the first output reads, shared
        if sock.identifier != "Surface" and sock.is_linked:
            tree.links.new(sock.links[0].from_socket, eevee.inputs[sock.identifier])
    state["engine_layers"] = {
        "mode": value,
        "nodes": added,
        "output": out.name,
        "target": out.target,
        "active": bool(out.is_active_output),
    }
    out.target = "CYCLES"
    out.is_active_output = True  # the add-on, and the user, keep working on the first output


def take_out(tree, state):
    """Remove the EEVEE output, its copy and the dynamic group (if nothing else uses it) and give the
    first output its target back; returns the mode it had (add() puts it back)."""
    wired = state.pop("engine_layers", None)
    if not wired:
        return "SAME"
    second = tree.nodes.get(wired["nodes"][0])  # twin() makes the group node first
    dropped = groups.used_groups([second.node_tree] if second is not None and second.node_tree else [])
    record.remove_nodes(tree, wired["nodes"])
    out = _first_output(tree, wired)
    if out is not None:
        out.target = wired["target"]
        out.is_active_output = wired["active"]
    groups.purge(dropped)
    return wired["mode"]


def _first_output(tree, wired):
    """The Material Output add() retargeted to Cycles: by its recorded name, else (renamed by hand) the
    output that targets Cycles and is not the add-on's."""
    named = tree.nodes.get(wired["output"])
    if named is not None and named.bl_idname == "ShaderNodeOutputMaterial":
        return named
    mine = set(wired.get("nodes", ()))
    return next(
        (
            n
            for n in tree.nodes
            if n.bl_idname == "ShaderNodeOutputMaterial" and n.target == "CYCLES" and n.name not in mine
        ),
        None,
    )
