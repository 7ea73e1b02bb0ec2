"""True displacement of the same relief: a Displacement node fed by the group's height source drives the
Material Output, the group passes its UV through, and (optionally) the objects get adaptive dicing.
On Blender 4.2-4.5 adaptive dicing is scene- and object-wide, so the settings it overrides are kept
to be put back."""

import bpy

from .._deps import node_groups
from . import consumers, groups, record
from .errors import ParallaxError, finite
from .reading import output_node

DICING_MODIFIER = "Parallax Dicing"


def check_dicing_rate(dicing_rate):
    if dicing_rate is None:
        return None
    dicing_rate = finite("dicing_rate", dicing_rate)
    if dicing_rate <= 0:
        raise ParallaxError("dicing_rate must be above 0 pixels, got {}; 1 or 0.5 are usual".format(dicing_rate))
    return dicing_rate


def check_can_switch_on(material, tree, group):
    spec = node_groups.spec_of(group)
    if spec.units == "UV":
        raise ParallaxError(
            "material {!r} uses UV units, which have no size on the mesh; "
            "switch to physical depth first: api.update(material, units='OBJECT', scale=...)".format(material.name)
        )
    output_node(tree)  # fails early if there is nowhere to plug displacement
    check_height_exists(material, group)


def check_height_exists(material, group):
    """The Displacement path reads the group's height source: it must still be in the file (checked
    before update() switches the path off to put it back)."""
    source = node_groups.spec_of(group).height
    if groups.current_height(group) is None:
        raise ParallaxError(
            "the height {!r} of {!r} is gone from the file, so true displacement cannot be rebuilt; "
            "pass height= another source to api.update()".format(source.image or source.group, material.name)
        )


def switch_on(material, tree, node, state, dicing_rate):
    """Add the Displacement path for the group `node`; record it in state["displacement"]."""
    spec = node_groups.spec_of(node.node_tree)
    x, y = node.location.x, node.location.y - 320
    uv = node.inputs["UV"].links[0].from_socket if node.inputs["UV"].is_linked else None
    height, added = node_groups.read_height(tree, spec.height, uv, top=1.0, origin=(x, y))
    disp = tree.nodes.new("ShaderNodeDisplacement")
    disp.space = spec.units
    disp.location = (x + 620, y)
    added.append(disp)
    for n in added:
        n.name = n.label = "Parallax Displacement" if n == disp else "Parallax Displacement " + n.bl_label
    tree.links.new(height, disp.inputs["Height"])
    disp.inputs["Midlevel"].default_value = 1.0 - node.inputs["Reference"].default_value
    disp.inputs["Scale"].default_value = node.inputs["Scale"].default_value
    sock = output_node(tree).inputs["Displacement"]
    link = record.link_record(sock, sock.links[0].from_socket if sock.is_linked else None)
    tree.links.new(disp.outputs[0], sock)
    node.inputs["Parallax"].default_value = 0.0
    modifiers, legacy = [], None
    if dicing_rate is not None:
        modifiers, legacy = _add_dicing(material, dicing_rate)
    state["displacement"] = {
        "nodes": [n.name for n in added],
        "link": link,
        "method": material.displacement_method,
        "modifiers": modifiers,
        "dicing_rate": dicing_rate,
        "legacy": legacy,
    }
    material.displacement_method = "DISPLACEMENT"


def switch_off(material, tree, state):
    """Undo switch_on: nodes, link, displacement method, dicing modifiers and the 4.x settings."""
    d = state.pop("displacement")
    record.remove_nodes(tree, d["nodes"])
    record.restore_link(tree, d["link"])
    material.displacement_method = d["method"]
    for obj_name in d["modifiers"]:
        obj = bpy.data.objects.get(obj_name)
        mod = obj.modifiers.get(DICING_MODIFIER) if obj is not None else None
        if mod is not None:
            obj.modifiers.remove(mod)
    if d.get("legacy"):  # 4.2-4.5 keep these on the scene and objects: put back what was there
        scene = bpy.data.scenes.get(d["legacy"]["scene"])
        if scene is not None:
            scene.cycles.feature_set = d["legacy"]["feature_set"]
            scene.cycles.dicing_rate = d["legacy"]["dicing_rate"]
        for obj_name, was in d["legacy"]["objects"].items():
            obj = bpy.data.objects.get(obj_name)
            if obj is not None:
                obj.cycles.use_adaptive_subdivision = was
    node = record.find_node(tree, state)
    if node is not None:
        node.inputs["Parallax"].default_value = 1.0


def _add_dicing(material, pixel_size):
    """Adaptive subdivision (Cycles) as the last modifier of each mesh using `material`. Returns the
    objects changed and, on 4.x, the scene and object settings it overrode (to restore them)."""
    names = []
    legacy = None
    if bpy.app.version < (5, 0, 0):
        scene = bpy.context.scene
        legacy = {
            "scene": scene.name,
            "feature_set": scene.cycles.feature_set,
            "dicing_rate": scene.cycles.dicing_rate,
            "objects": {},
        }
    for obj in consumers.users(material):
        if obj.modifiers.get(DICING_MODIFIER) is not None:
            continue
        if legacy is not None:
            legacy["objects"][obj.name] = obj.cycles.use_adaptive_subdivision
        adaptive_subdivision(obj, pixel_size, DICING_MODIFIER)
        names.append(obj.name)
    return names, legacy


def adaptive_subdivision(obj, pixel_size=0.5, name="Adaptive"):
    """Cycles adaptive dicing of `obj` to `pixel_size` pixels: on 5.0 a last Subdivision modifier;
    on 4.2-4.5 also the experimental feature set and the object and scene settings it needs."""
    mod = obj.modifiers.new(name, "SUBSURF")
    mod.subdivision_type = "SIMPLE"
    if bpy.app.version >= (5, 0, 0):
        mod.use_adaptive_subdivision = True
        mod.adaptive_space = "PIXEL"
        mod.adaptive_pixel_size = pixel_size
    else:
        bpy.context.scene.cycles.feature_set = "EXPERIMENTAL"
        obj.cycles.use_adaptive_subdivision = True
        bpy.context.scene.cycles.dicing_rate = pixel_size
    return mod
