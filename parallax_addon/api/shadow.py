"""The Shadow output's wiring and its light.

Wiring: a Mix Shader ("Parallax Shadow") between the surface shader and the Material Output (inside
the clip-edges mix, if any), its factor the group's Shadow and its other shader input left empty, so
the surface's closures are scaled by Shadow. Renderers let a material only modulate its BSDF, not
the light reaching it, so this is exact for the direct light of the shadowing sun when that sun is
the surface's only light (a lit point's radiance is the closure weight times that light), and
approximate otherwise: other lamps, the world and bounced light are darkened by the same factor.

Light: the group's Light input holds the direction toward the chosen Sun (or the scene's strongest),
written as a plain value: no scripted driver (untrusted files never run scripts). update_light()
keeps it current; the add-on calls it from a depsgraph and a frame-change handler (ui/handlers.py),
so moving or animating the sun updates the material, and a file opened without the add-on renders
with the direction last written."""

import bpy
from mathutils import Vector

from . import record
from .errors import ParallaxError

MIX_NAME = "Parallax Shadow"
CLIP_MIX = "Parallax Clip"  # clip.NODES[1]: the clip stays outermost, so clipped pixels stay transparent


def check_light(light):
    """`light` must be None (the scene's strongest Sun) or a Sun lamp object; returns its name or ""."""
    if light is None:
        return ""
    if not isinstance(light, bpy.types.Object) or light.type != "LIGHT" or light.data.type != "SUN":
        raise ParallaxError(
            "light must be a Sun lamp object (or None: the scene's strongest Sun), got {!r}; "
            "pick a Sun (a parallax shadow follows one direction)".format(getattr(light, "name", light))
        )
    return light.name


def strongest_sun(scene):
    """The scene's Sun lamp with the most strength that renders, or None."""
    suns = [
        o
        for o in scene.objects
        if o.type == "LIGHT" and o.data.type == "SUN" and not o.hide_render and o.data.energy > 0.0
    ]
    return max(suns, key=lambda o: (o.data.energy, o.name), default=None)


def sun_of(name, scene):
    """The Sun a shadow follows: the named object, else the scene's strongest; None if there is none."""
    if name:
        obj = bpy.data.objects.get(name)
        return obj if obj is not None and obj.type == "LIGHT" and obj.data.type == "SUN" else None
    return strongest_sun(scene)


def direction(sun):
    """World direction toward the light of a Sun lamp (its local +Z; it shines along -Z)."""
    return (sun.matrix_world.to_3x3() @ Vector((0.0, 0.0, 1.0))).normalized()


def require_sun(name, scene, material):
    """sun_of() or a ParallaxError naming the fix (before anything changes)."""
    sun = sun_of(name, scene)
    if sun is None:
        raise ParallaxError(
            "material {!r}: shadow needs a Sun lamp, and {}; add a Sun to the scene or pass light=".format(
                material.name,
                "object {!r} is not one".format(name) if name else "scene {!r} has none".format(scene.name),
            )
        )
    return sun


def write_light(node, sun, evaluate=True):
    """Set the group's Light input to `sun`'s direction; True if it changed (writes only then, so a
    depsgraph handler calling this settles). evaluate: bring matrix_world up to date first (a script's
    change of rotation_euler reaches it only through a depsgraph update; handlers run after one)."""
    if evaluate:
        bpy.context.view_layer.update()
    new = direction(sun)
    sockets = [n.inputs["Light"] for n in [node, *record.copies(node)] if "Light" in n.inputs]
    if all((Vector(s.default_value) - new).length <= 1e-6 for s in sockets):
        return False
    for socket in sockets:
        socket.default_value = new
    return True


def wire(tree, node, links):
    """Insert the shadow mix in front of the surface; its link record is appended to `links`.
    Returns the added node names."""
    target = _target(tree)
    shader = target.links[0].from_socket
    mix = tree.nodes.new("ShaderNodeMixShader")
    mix.name = mix.label = MIX_NAME
    mix.location = (shader.node.location.x + 200, shader.node.location.y + 200)
    links.append(record.link_record(target, shader))
    tree.links.new(node.outputs["Shadow"], mix.inputs["Fac"])
    tree.links.new(shader, mix.inputs[2])
    tree.links.new(mix.outputs[0], target)
    return [mix.name]


def unwire(tree, state):
    """Take the shadow mix out again: what it fed reads its shader, and the records that named the mix
    (a clip added after it) name that shader instead."""
    info = state.pop("shadow")
    mix = tree.nodes.get(info["nodes"][0])
    own = info["link"]
    if own in state["links"]:
        state["links"].remove(own)
    if mix is not None:
        shader = mix.inputs[2].links[0].from_socket if mix.inputs[2].is_linked else None
        for link in list(mix.outputs[0].links):
            to = link.to_socket
            tree.links.remove(link)
            if shader is not None:
                tree.links.new(shader, to)
        tree.nodes.remove(mix)
    _redirect(state["links"], info)
    state["nodes"] = [n for n in state["nodes"] if n not in info["nodes"]]


def redirect(state):
    """Make the records that name the shadow mix as what they replaced (a clip added after the shadow)
    name the shader the mix read, so restoring the records in order leaves no link to the gone mix."""
    _redirect(state["links"], state["shadow"])


def _redirect(links, info):
    own = info["link"]
    for rec in links:
        if rec is not own and rec[2] == info["nodes"][0]:
            rec[2], rec[3] = own[2], own[3]


def check_surface(tree):
    """The socket the mix goes in front of must have a shader."""
    _target(tree)


def _target(tree):
    from .reading import output_node

    out = output_node(tree)
    surface = out.inputs["Surface"]
    if not surface.is_linked:
        raise ParallaxError("shadow needs a Material Output with a linked Surface; connect a shader first")
    feeder = surface.links[0].from_node
    if feeder.name == CLIP_MIX and feeder.inputs[2].is_linked:
        return feeder.inputs[2]
    return surface


def update_all(scene):
    """Keep every shadowed material's Light input on its Sun (the handlers' call). Returns the names of
    the materials changed. Materials whose Sun is gone keep the direction last written."""
    changed = []
    for material in bpy.data.materials:
        if material.library is not None or '"shadow"' not in material.get(record.STATE_PROP, ""):
            continue
        state = record.load(material)
        node = record.find_node(material.node_tree, state) if material.node_tree else None
        sun = sun_of(state["shadow"].get("light", ""), scene)
        if node is not None and sun is not None and "Light" in node.inputs and write_light(node, sun, evaluate=False):
            changed.append(material.name)
    return changed
