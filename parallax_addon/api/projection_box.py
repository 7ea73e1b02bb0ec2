"""Box projection for api/projection.py: one planar trace per axis, each Box texture rebuilt as three
Flat reads of the traced coordinates blended by Cycles' Box weights (node_groups/projection.py), the
relief's normal blended from the traces' for those weights, and use_true_displacement (the traces off,
the height texture's consumers given back their Box texture). Everything added is recorded as
projection.apply records it."""

import importlib

from .._deps import node_groups
from . import projection, record
from .errors import ParallaxError
from .reading import output_node

# node_groups.projection builds nodes (bpy): imported here, not by _deps, which the numpy modules share
projection_groups = importlib.import_module(node_groups.__name__ + ".projection")


def build(tree, layout, group, location, scale, reference, added, rewired):
    """The three traces (the first is the record's node), the Box textures rebuilt on them and the
    relief's normal: (first trace, trace names, relief normal socket in world space)."""
    ng = projection_groups
    x, y = location
    traced, traces_of = {}, {}
    first = None
    names = []
    for k, axis in enumerate(ng.AXES):
        ax = projection._new(tree, "ShaderNodeGroup", (x - 220, y - 260 * k), "Parallax Box {}".format(axis), added)
        ax.node_tree = ng.box_axis(axis)
        tree.links.new(layout.vector, ax.inputs["Vector"])
        name = "Parallax" if k == 0 else "Parallax {}".format(axis)
        node = projection._trace(tree, group, ax.outputs["UV"], (x, y - 260 * k), name, scale, reference, added)
        node[record.NODE_TAG] = "parallax" if k == 0 else "box"
        traced[axis] = node.outputs["UV"]
        traces_of[axis] = node
        names.append(node.name)
        first = first or node
    relief, relief_object = _relief_normal(tree, layout, traces_of, (x + 240, y + 520), added)
    weights = {}
    for tex in layout.textures:
        if tex.projection != "BOX":
            continue  # a Flat texture on the box vector keeps reading it
        blend = round(float(tex.projection_blend), 6)
        if blend not in weights:
            wn = projection._new(tree, "ShaderNodeGroup", (x + 240, y + 200 + 160 * len(weights)), None, added)
            wn.node_tree = ng.box_weights(blend)
            tree.links.new(relief_object, wn.inputs["Normal"])
            wn.label = "Box Weights {:g}".format(blend)
            weights[blend] = wn
        mix = projection._new(tree, "ShaderNodeGroup", (tex.location.x + 300, tex.location.y), None, added)
        mix.node_tree = ng.box_blend()
        mix.label = "{} (Box)".format(tex.label or tex.name)
        for axis in ng.AXES:
            tree.links.new(weights[blend].outputs[axis], mix.inputs[axis])
        for k, axis in enumerate(ng.AXES):
            copy = projection._new(
                tree, "ShaderNodeTexImage", (tex.location.x, tex.location.y - 60 * (k + 1)), None, added
            )
            copy.label = "{} {}".format(tex.label or tex.name, axis)
            copy.hide = True
            for prop in ("image", "interpolation", "extension"):
                setattr(copy, prop, getattr(tex, prop))
            copy.projection = "FLAT"
            tree.links.new(traced[axis], copy.inputs["Vector"])
            tree.links.new(copy.outputs["Color"], mix.inputs["Color {}".format(axis)])
            tree.links.new(copy.outputs["Alpha"], mix.inputs["Alpha {}".format(axis)])
        for out_name in ("Color", "Alpha"):
            for link in list(tex.outputs[out_name].links):
                projection._rewire(tree, link.to_socket, mix.outputs[out_name], rewired)
    return first, names, relief


def _relief_normal(tree, layout, traces_of, location, added):
    """The relief's object-space normal, which true displacement shades (and so picks Box axes) with:
    the traces' Normal outputs blended by the height texture's own Box weights (those the Displacement
    node's height is blended with, from the undisplaced normal). Returns (world, object) sockets."""
    ng = projection_groups
    x, y = location
    coords = projection._new(tree, "ShaderNodeTexCoord", (x - 200, y), None, added)
    hw = projection._new(tree, "ShaderNodeGroup", (x, y), None, added)
    hw.node_tree = ng.box_weights(round(float(layout.height.projection_blend), 6))
    hw.label = "Height Box Weights"
    tree.links.new(coords.outputs["Normal"], hw.inputs["Normal"])
    mix = projection._new(tree, "ShaderNodeGroup", (x + 200, y), None, added)
    mix.node_tree = ng.box_blend()
    mix.label = "Relief Normal"
    for axis in ng.AXES:
        tree.links.new(traces_of[axis].outputs["Normal"], mix.inputs["Color {}".format(axis)])
        tree.links.new(hw.outputs[axis], mix.inputs[axis])
    to_obj = projection._new(tree, "ShaderNodeVectorTransform", (x + 400, y), None, added)
    to_obj.vector_type, to_obj.convert_from, to_obj.convert_to = "NORMAL", "WORLD", "OBJECT"
    tree.links.new(mix.outputs["Color"], to_obj.inputs[0])
    return mix.outputs["Color"], to_obj.outputs[0]


def is_box(state):
    return (state.get("projection") or {}).get("kind") == "BOX"


def true_displacement(material, tree, node, state, enabled, dicing_rate):
    """use_true_displacement on a Box projection: every trace passes its coordinates through (Parallax
    0) and whatever read the height texture before apply() reads it again, so a new Displacement node
    (the traces' Scale and Reference, their units) displaces by the Box texture's own blend of the
    untraced heights, as the material did. The Box weights of the other textures read the relief normal,
    which at Parallax 0 is the displaced surface's shading normal, as Cycles' Box mapping does. Off:
    all of it undone (recorded in state["displacement"], which api.remove() also undoes)."""
    from . import displacement

    if enabled:
        displacement.check_can_switch_on(material, tree, node.node_tree)
        height = state["projection"].get("height")
        if height not in tree.nodes:
            raise ParallaxError(
                "Box projection: the height texture {!r} is gone or renamed since apply; api.remove() and "
                "apply again".format(height)
            )
        if state.get("displacement"):
            _box_off(material, tree, state)
        back = []
        for rec in state["links"]:  # the consumers of the height texture read the traced blend: give it back
            if rec[2] == height and rec[0] in tree.nodes:
                sock = next(s for s in tree.nodes[rec[0]].inputs if s.identifier == rec[1])
                back.append(record.link_record(sock, sock.links[0].from_socket if sock.is_linked else None))
                record.restore_link(tree, rec)
        own = tree.nodes.get(state["projection"].get("displacement", ""))
        source = (
            own.inputs["Height"].links[0].from_socket if own is not None and own.inputs["Height"].is_linked else None
        )
        if source is None:
            source = tree.nodes[height].outputs["Color"]
        disp = tree.nodes.new("ShaderNodeDisplacement")
        disp.name = disp.label = "Parallax Displacement"
        disp.location = (node.location.x + 620, node.location.y - 320)
        disp.space = node_groups.spec_of(node.node_tree).units
        disp.inputs["Midlevel"].default_value = 1.0 - node.inputs["Reference"].default_value
        disp.inputs["Scale"].default_value = node.inputs["Scale"].default_value
        tree.links.new(source, disp.inputs["Height"])
        sock = output_node(tree).inputs["Displacement"]
        link = record.link_record(sock, sock.links[0].from_socket if sock.is_linked else None)
        tree.links.new(disp.outputs[0], sock)
        for trace in projection.traces(material, tree, state):
            trace.inputs["Parallax"].default_value = 0.0
        modifiers, legacy = displacement._add_dicing(material, dicing_rate) if dicing_rate is not None else ([], None)
        state["displacement"] = {
            "nodes": [disp.name],
            "link": link,
            "method": material.displacement_method,
            "modifiers": modifiers,
            "dicing_rate": dicing_rate,
            "legacy": legacy,
            "box_links": back,
        }
        material.displacement_method = "DISPLACEMENT"
    elif state.get("displacement"):
        _box_off(material, tree, state)
    record.save(material, state)
    projection.sync(material, state)
    return node


def _box_off(material, tree, state):
    from . import displacement

    for rec in state["displacement"].get("box_links", []):
        record.restore_link(tree, rec)
    displacement.switch_off(material, tree, state)
    for trace in projection.traces(material, tree, state):
        trace.inputs["Parallax"].default_value = 1.0
