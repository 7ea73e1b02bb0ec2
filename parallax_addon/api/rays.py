"""Which rays trace the relief: `rays="ALL"`, `"CAMERA"` or `"CAMERA_GLOSSY"`, and how far from the
camera (`lod_distance`: beyond it every ray sees the surface flat).

Cycles runs only one side of a Mix Shader whose factor is exactly 0 or 1 for a shading point, with the
nodes that feed only that side. So the part of the material that reads the traced UV (every node
between the parallax node and the Material Output's Surface) gets a flat twin that reads the UV of a
second instance of the same group with Parallax 0 (which Cycles compiles down to a pass-through: UV
unchanged, Depth 0, Mask 1), and a Mix Shader picks the traced side for the rays that should see the
relief (Light Path: camera rays; with CAMERA_GLOSSY also glossy and transmission rays; and, with a
lod_distance, only nearer than that: Camera Data > View Distance < lod_distance, which is 0 or 1 too,
so each shading point still runs one side only) and the flat side for the others (diffuse bounces,
shadow rays, the far surface). Nodes that do not depend on the traced UV stay shared. A distance
band (`band`: another config on one side of `band["distance"]`) adds a second traced twin, which
reads an instance of the band's group, behind a second switch on View Distance: on the band's side
its twin, on the other the original network, beyond lod_distance the flat one; each factor is 0 or
1, so each shading point runs one of the three. Everything added is recorded in the change record
under state["rays"], and taken out again before any other change to the material (update, remove),
so the twin never goes stale.
"""

import bpy

from . import record
from .errors import ParallaxError, finite
from .reading import output_node

MODE_INFO = {
    "ALL": ("All Rays", "Every ray traces the relief"),
    "CAMERA": ("Camera", "Only camera rays trace (Cycles); bounces, shadows and reflections see the surface flat"),
    "CAMERA_GLOSSY": (
        "Camera and Glossy",
        "Camera, glossy and transmission rays trace (Cycles); diffuse bounces and shadows see the surface flat",
    ),
}
MODES = tuple(MODE_INFO)
PREFIX = "Parallax Flat"
BAND_PREFIX = "Parallax Band"
BAND_KEYS = ("distance", "side", "method", "layers", "refine_steps")
BAND_SIDES = ("near", "far")  # the band's config nearer than its distance, or from it to lod_distance
_RAY_OUTPUTS = {
    "CAMERA": ("Is Camera Ray",),
    "CAMERA_GLOSSY": ("Is Camera Ray", "Is Glossy Ray", "Is Transmission Ray"),
}
# Node settings the twin must not copy: identity, layout and what Blender derives itself.
_SKIP = {"rna_type", "name", "label", "location", "width", "height", "dimensions", "parent", "select", "type"}
_UNCOPYABLE = ("ShaderNodeRGBCurve", "ShaderNodeVectorCurve", "ShaderNodeFloatCurve", "ShaderNodeScript")


def check_mode(rays):
    if rays not in MODES:
        raise ParallaxError("rays={!r} is not supported; use one of {}".format(rays, ", ".join(map(repr, MODES))))
    return rays


def mode(state):
    return (state.get("rays") or {}).get("mode", "ALL")


def lod(state):
    """The distance beyond which the surface is flat, or None."""
    return (state.get("rays") or {}).get("lod_distance")


def check_lod(lod_distance):
    """None or 0: no distance switch; else a finite distance above 0 (scene units)."""
    if lod_distance is None or lod_distance == 0:
        return None
    value = finite("lod_distance", lod_distance)
    if value < 0:
        raise ParallaxError("lod_distance must be 0 (off) or a distance above 0, got {}".format(value))
    return value


def band(state):
    """The distance band ({distance, side, method, layers, refine_steps}), or None."""
    return (state.get("rays") or {}).get("band")


def check_band(value, lod_distance=None):
    """None, False or {}: no band; else a dict: distance (scene units, above 0 and nearer than
    lod_distance), side ("near": the band's config nearer than distance; "far", the default: from
    distance on), method, layers, refine_steps. Returns it complete."""
    if not value:
        return None
    if not isinstance(value, dict) or "distance" not in value or "method" not in value:
        raise ParallaxError(
            "band must be None or a dict with distance, method, layers and refine_steps, got {!r}".format(value)
        )
    unknown = sorted(set(value) - set(BAND_KEYS))
    if unknown:
        raise ParallaxError("band has no setting {}; use {}".format(", ".join(unknown), ", ".join(BAND_KEYS)))
    distance = finite("band distance", value["distance"])
    if distance <= 0:
        raise ParallaxError("the band's distance must be above 0 (scene units), got {}".format(distance))
    if lod_distance is not None and distance >= lod_distance:
        raise ParallaxError(
            "the band starts at {} but the surface is flat from lod_distance {} on; start it nearer".format(
                distance, lod_distance
            )
        )
    side = value.get("side", "far")
    if side not in BAND_SIDES:
        raise ParallaxError("the band's side must be 'near' or 'far', got {!r}".format(side))
    return {
        "distance": distance,
        "side": side,
        "method": value["method"],
        "layers": int(value.get("layers") or 1),
        "refine_steps": int(value.get("refine_steps") or 0),
    }


def band_groups(tree, state):
    """The group the band's traced twin reads (a list, for groups.purge), or []."""
    wired = state.get("rays") or {}
    name = wired.get("band_node")
    node = tree.nodes.get(name) if name else None
    return [node.node_tree] if node is not None and node.node_tree is not None else []


def check_can_twin(tree, readers, rays, lod_distance=None, band=None):
    """Everything that would be twinned (`readers`, the nodes that read the traced UV, and what they
    feed on the way to the Surface) can be copied, and there is a surface to switch."""
    if rays == "ALL" and lod_distance is None and band is None:
        return
    what, instead = ("rays={!r}".format(rays), "rays='ALL'") if band is None else ("band", "band=None")
    check_copyable(tree, readers, what, instead, "a copy")


def check_copyable(tree, readers, what, instead, copy="a copy"):
    """twin() can copy the traced network of `readers`: there is a Surface shader and no curve or
    script node reads the traced UV. `what` is the setting that asks for the copy, `instead` the one
    that needs none (for the message)."""
    out = output_node(tree)
    if not out.inputs["Surface"].is_linked:
        raise ParallaxError("{} needs a shader on the Material Output's Surface; connect one first".format(what))
    stuck = sorted(n.name for n in _traced_part(tree, readers, out) if n.bl_idname in _UNCOPYABLE)
    if stuck:
        raise ParallaxError(
            "{} cannot make {} of {} (curve or script nodes read the traced UV); "
            "use {} or take them off the UV path".format(what, copy, ", ".join(map(repr, stuck)), instead)
        )


def add(tree, node, state, rays, lod_distance=None, band=None, band_group=None):
    """Build the flat twin and the switch for `rays` and `lod_distance` (nothing for ALL and no
    distance), and with `band` (check_band) the band's twin reading `band_group`; record it in state."""
    state.pop("rays", None)
    if rays == "ALL" and lod_distance is None and band is None:
        return
    out = output_node(tree)
    surface = out.inputs["Surface"]
    shader = surface.links[0].from_socket
    added = []
    traced, band_node = shader, None
    if band is not None:
        traced, band_node = _band_switch(tree, node, out, shader, band, band_group, added)
    if rays == "ALL" and lod_distance is None:
        link = record.link_record(surface, shader)
        tree.links.new(traced, surface)
        state["rays"] = {"mode": rays, "lod_distance": None, "nodes": added, "link": link}
        state["rays"].update(band=band, band_node=band_node.name)
        return
    new = node_maker(tree, PREFIX, added)
    # Parallax 0: Cycles folds the trace away (UV through, Depth 0, Mask 1)
    _, flat_shader = twin(tree, node, out, new, parallax=0.0, dy=-600)
    switch = new("ShaderNodeMixShader", "Switch", (out.location.x - 200, out.location.y + 200))
    tree.links.new(_traced_factor(tree, out, new, rays, lod_distance), switch.inputs["Fac"])
    tree.links.new(flat_shader, switch.inputs[1])  # factor 0: the flat twin
    tree.links.new(traced, switch.inputs[2])  # factor 1: the traced network (or the band's switch)
    link = record.link_record(surface, shader)
    tree.links.new(switch.outputs[0], surface)
    state["rays"] = {"mode": rays, "lod_distance": lod_distance, "nodes": added, "link": link}
    if band is not None:
        state["rays"].update(band=band, band_node=band_node.name)


def _band_switch(tree, node, out, shader, band, band_group, added):
    """The band's twin (reading `band_group`) and the View Distance switch between it and `shader`: the
    band's side reads the twin, the other side the original network. Returns (switch output, twin node)."""
    new_band = node_maker(tree, BAND_PREFIX, added)
    band_node, band_shader = twin(tree, node, out, new_band, group=band_group, dy=-1200)
    camera = new_band("ShaderNodeCameraData", "Camera", (out.location.x - 600, out.location.y + 900))
    near = new_band("ShaderNodeMath", "Near", (out.location.x - 400, out.location.y + 900))
    near.operation = "LESS_THAN"
    tree.links.new(camera.outputs["View Distance"], near.inputs[0])
    near.inputs[1].default_value = band["distance"]
    inner = new_band("ShaderNodeMixShader", "Switch", (out.location.x - 350, out.location.y + 200))
    tree.links.new(near.outputs[0], inner.inputs["Fac"])
    nearer, farther = (band_shader, shader) if band["side"] == "near" else (shader, band_shader)
    tree.links.new(farther, inner.inputs[1])  # factor 0: from the band's distance on
    tree.links.new(nearer, inner.inputs[2])  # factor 1: nearer than it
    return inner.outputs[0], band_node


def _traced_factor(tree, out, new, rays, lod_distance):
    """The socket that is 1 where the traced network shows: the rays' Light Path flags (or-ed), and
    nearer than lod_distance (and-ed)."""
    factor = None
    if rays != "ALL":
        path = new("ShaderNodeLightPath", "Light Path", (out.location.x - 600, out.location.y + 400))
        factor = path.outputs[_RAY_OUTPUTS[rays][0]]
        for k, name in enumerate(_RAY_OUTPUTS[rays][1:]):  # flags are 0 or 1: their maximum is their "or"
            either = new(
                "ShaderNodeMath", "Rays {}".format(k + 1), (out.location.x - 400, out.location.y + 400 - 80 * k)
            )
            either.operation = "MAXIMUM"
            tree.links.new(factor, either.inputs[0])
            tree.links.new(path.outputs[name], either.inputs[1])
            factor = either.outputs[0]
    if lod_distance is None:
        return factor
    camera = new("ShaderNodeCameraData", "Camera", (out.location.x - 600, out.location.y + 600))
    near = new("ShaderNodeMath", "Near", (out.location.x - 400, out.location.y + 600))
    near.operation = "LESS_THAN"
    tree.links.new(camera.outputs["View Distance"], near.inputs[0])
    near.inputs[1].default_value = lod_distance
    if factor is None:
        return near.outputs[0]
    both = new("ShaderNodeMath", "Rays and Near", (out.location.x - 300, out.location.y + 500))  # 0/1: min is "and"
    both.operation = "MINIMUM"
    tree.links.new(factor, both.inputs[0])
    tree.links.new(near.outputs[0], both.inputs[1])
    return both.outputs[0]


def twin(tree, node, out, new, group=None, parallax=None, dy=-600):
    """Copy the nodes between the group node `node` and `out`'s Surface (what reads the traced UV on
    its way there) so that the copies read a second group node instead: its inputs linked and set as
    `node`'s, with `group` (default: the same group) and `parallax` (default: the same) on its Parallax
    input. new(bl_idname, name, location) makes each node (see node_maker). Nodes that do not depend on
    the traced UV stay shared. Returns (the second group node, the Surface shader's copy, or the
    shader itself when it does not read the traced UV)."""
    shader = out.inputs["Surface"].links[0].from_socket
    part = _traced_part(tree, [node], out, with_sources=False)
    second = new("ShaderNodeGroup", "", (node.location.x, node.location.y - 260))
    second.node_tree = group or node.node_tree
    second.width = node.width
    for sock in node.inputs:
        if sock.is_linked:
            tree.links.new(sock.links[0].from_socket, second.inputs[sock.identifier])
        else:
            second.inputs[sock.identifier].default_value = sock.default_value
    if parallax is not None:
        second.inputs["Parallax"].default_value = parallax
    twins = {node.name: second}
    for original in part:
        copy = new(original.bl_idname, original.name, (original.location.x, original.location.y + dy))
        _copy_settings(original, copy)
        twins[original.name] = copy
    for original in part:
        copy = twins[original.name]
        for sock in original.inputs:
            for link in sock.links:
                src = twins.get(link.from_node.name)
                from_socket = link.from_socket if src is None else _by_id(src.outputs, link.from_socket.identifier)
                tree.links.new(from_socket, _by_id(copy.inputs, sock.identifier))
    copied = twins[shader.node.name].outputs[shader.identifier] if shader.node.name in twins else shader
    return second, copied


def node_maker(tree, prefix, added):
    """new(bl_idname, name, location) for twin(): nodes named and labelled `prefix name` (the group
    node: `prefix`), their names appended to `added` (the change record)."""

    def new(bl_idname, name, location):
        made = tree.nodes.new(bl_idname)
        made.name = made.label = "{} {}".format(prefix, name) if name else prefix
        made.location = location
        added.append(made.name)
        return made

    return new


def take_out(tree, state):
    """Remove the twin and the switch and give the Material Output its shader back; returns the mode
    it had (add() puts it back)."""
    wired = state.pop("rays", None)
    if not wired:
        return "ALL"
    record.restore_link(tree, wired["link"])
    record.remove_nodes(tree, wired["nodes"])
    return wired["mode"]


def _traced_part(tree, sources, out, with_sources=True):
    """The nodes downstream of `sources` that the Surface shader depends on, in tree order; the
    sources count too unless with_sources is False (the parallax node itself is not twinned)."""
    downstream = {n.name for n in sources} if with_sources else set()
    todo = list(sources)
    while todo:
        for sock in todo.pop().outputs:
            for link in sock.links:
                if link.to_node.name not in downstream and link.to_node != out:
                    downstream.add(link.to_node.name)
                    todo.append(link.to_node)
    upstream, todo = set(), [out.inputs["Surface"].links[0].from_node]
    while todo:
        n = todo.pop()
        if n.name in upstream:
            continue
        upstream.add(n.name)
        todo += [link.from_node for sock in n.inputs for link in sock.links]
    return [n for n in tree.nodes if n.name in downstream and n.name in upstream]


def _copy_settings(src, dst):
    """Copy a node's settings (enums, flags, ID pointers such as image or node tree, a colour ramp,
    an image user) and its unlinked input values onto a new node of the same type."""
    for prop in src.bl_rna.properties:
        key = prop.identifier
        if key in _SKIP or key.startswith("bl_") or prop.type == "COLLECTION":
            continue
        value = getattr(src, key)
        if prop.type == "POINTER" and prop.is_readonly:
            if value is not None and not isinstance(value, bpy.types.ID):
                _copy_struct(value, getattr(dst, key))
        elif not prop.is_readonly:
            setattr(dst, key, value)
    for sockets, targets in ((src.inputs, dst.inputs), (src.outputs, dst.outputs)):
        for sock in sockets:
            twin = _by_id(targets, sock.identifier)
            if hasattr(sock, "default_value") and not sock.is_output:
                twin.default_value = sock.default_value
            twin.hide = sock.hide


def _copy_struct(src, dst):
    """Writable values of a nested struct (ImageUser, ColorRamp and its elements)."""
    if isinstance(src, bpy.types.ColorRamp):
        while len(dst.elements) < len(src.elements):
            dst.elements.new(0.0)
        for a, b in zip(src.elements, dst.elements):
            b.position, b.color, b.alpha = a.position, a.color[:], a.alpha
    for prop in src.bl_rna.properties:
        if not prop.is_readonly and prop.type != "COLLECTION" and prop.identifier != "rna_type":
            setattr(dst, prop.identifier, getattr(src, prop.identifier))


def _by_id(sockets, identifier):
    return next(s for s in sockets if s.identifier == identifier)
