"""The layer march and the refinement as Blender 5.0 Repeat Zones instead of unrolled chunks.

A zone holds one step's nodes (parts.step_nodes, parts.refine_nodes: the same functions the unrolled
step groups are made of), so a group has about the same number of nodes at 1 and 256 layers. Cycles
unrolls the zone itself when it compiles the shader; EEVEE keeps it as a real loop, which is what
keeps its compile time flat. Blender 4.2-4.5 have no repeat zones in shader trees: nothing here may
run there (SUPPORTED), and the API refuses loop="ZONE" before it builds anything.

Cycles needs an iteration count it can fold to a constant: any per-pixel term in the count makes it
run 0 iterations (measured on 5.0.1), so the count is a plain number on the zone's input, except in the
dynamic groups (GroupSpec.dynamic), which only an EEVEE-target Material Output reads.
"""

import bpy

from . import parts
from .spec import ZONE_MIN_VERSION, SpecError

SUPPORTED = bpy.app.version >= ZONE_MIN_VERSION


def repeat(t, count, items, initial, body):
    """Add a repeat zone of `count` iterations (an int, or a socket for EEVEE only: see the module
    note) to the tree `t` writes,
    from its current column. `items` are (name, "VECTOR"|"FLOAT") state items, `initial` their values
    going in; body(t, sockets) adds the nodes of one iteration and returns the new state. Returns the
    zone's output sockets, one per item."""
    if not SUPPORTED:
        raise SpecError("loop='ZONE' needs Blender 5.0 or later (shader repeat zones); use loop='UNROLL'")
    col = t.col
    zone_in = t.add("GeometryNodeRepeatInput")
    t.at(col + 5, 0)  # the body's columns lie between the two zone nodes
    zone_out = t.add("GeometryNodeRepeatOutput")
    zone_in.pair_with_output(zone_out)
    for name, kind in items:
        zone_out.repeat_items.new(kind, name)
    if isinstance(count, int):
        zone_in.inputs["Iterations"].default_value = count
    else:
        t.set(zone_in.inputs["Iterations"], count)
    for (name, _), value in zip(items, initial):
        t.set(zone_in.inputs[name], value)
    t.at(col + 1, 0)
    state = body(t, [zone_in.outputs[name] for name, _ in items])
    for (name, _), socket in zip(items, state):
        t.set(zone_out.inputs[name], socket)
    t.at(col + 6, 0)
    return [zone_out.outputs[name] for name, _ in items]


def march(t, sampler, state, count, ld, neg_delta):
    """`count` layer steps from `state` (UV, T, D, Prev) as one zone; returns the state after them."""
    items = [(name, kind) for name, kind, _ in parts.STEP_STATE]
    return repeat(t, count, items, state, lambda t, s: parts.step_nodes(t, sampler, s, ld, neg_delta))


def refine(t, sampler, kind, bracket, count, start, neg_p):
    """`count` relief or secant steps on `bracket` (Ta, Ga, Tb, Gb) as one zone."""
    items = [(name, k) for name, k, _ in parts.BRACKET]
    return repeat(t, count, items, bracket, lambda t, b: parts.refine_nodes(t, sampler, kind, b, start, neg_p))


def refine_chain(t, col, sampler, kind, bracket, count, start, neg_p, refiner=None, label="Refine"):
    """`count` relief or secant steps on `bracket` from column `col`: one repeat zone when `refiner` is
    None, else `refiner` group nodes in a row, labelled '<label> k'. Returns (bracket, next column)."""
    if not count:
        return bracket, col
    if refiner is None:
        bracket = refine(t.at(col, 0), sampler, kind, bracket, count, start, neg_p)
        return bracket, t.col
    for k in range(count):
        t.at(col, 0)
        node = t.group(refiner, *bracket, Start=start, NegP=neg_p)
        node.label = f"{label} {k + 1}"
        bracket = list(node.outputs)
        col += 1
    return bracket, col
