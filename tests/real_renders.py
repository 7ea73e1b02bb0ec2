"""Renders that measure parallax on a saved file against the file's own displacement (issue 17).

On the object that carries a material, seen by one fixed camera with one hard sun and a black world:
- `albedo`: the material's base colour (whatever feeds the Principled BSDF's Base Color) as emission,
  displacement_method BUMP: only where the texture lands counts. On the input file that is the flat
  render; on the batch's output it is the parallax render.
- `reference`: the same on the input file with its own Displacement node as true displacement
  (displacement_method DISPLACEMENT, adaptive dicing at 1 px).
- `lit`: the material's own shading, displacement_method BUMP (no true displacement); `lit_reference`:
  the same with its Displacement as true displacement (how the relief should look lit).
Every render uses the same dicing, so only the displacement differs. Error = mean absolute RGB
difference over the frame."""

import bpy
import numpy as np

from parallax_addon import api, render, scenes

DICING_PX = 1.0
RELIEF = 0.01  # a pixel whose reference differs from flat by more than this shows the relief
LIT_CHANGED = 1e-3  # mean lit difference over the relief pixels that counts as a change


def open_file(path):
    bpy.ops.wm.open_mainfile(filepath=str(path), load_ui=False, use_scripts=False)


def target_object(material_name):
    """The mesh object that shows the material: 'Plane' if it uses it, else the first user."""
    users = [o for o in bpy.data.objects if o.type == "MESH" and material_name in o.material_slots.keys()]
    if not users:
        raise LookupError("no mesh object uses material {!r}".format(material_name))
    return next((o for o in users if o.name == "Plane"), users[0])


def stage(obj, resolution, samples=1, frame=None):
    """Only `obj` renders; a camera 40 degrees up filling the frame with it, a hard sun, no world."""
    scene = bpy.context.scene
    render.configure(scene, resolution=(resolution, resolution), samples=samples)
    scene.world = None
    for other in scene.objects:
        if other is not obj and other.type != "CAMERA":
            other.hide_render = True
    obj.hide_render = False  # sand_01 keeps its Plane hidden from renders (it shows the Sphere)
    size = max(obj.dimensions.x, obj.dimensions.y)
    centre = obj.matrix_world.translation
    scenes.camera(elevation=40.0, azimuth=15.0, distance=1.05 * size, target=tuple(centre), lens=50)
    scenes.sun(elevation=35.0, azimuth=60.0, energy=3.0)
    dice(obj)
    if frame is not None:
        scene.frame_set(frame)


def dice(obj):
    """Adaptive dicing at DICING_PX: the object's own adaptive Subdivision (last modifier) if it has
    one, else a new one (simple)."""
    mods = list(obj.modifiers)
    if mods and mods[-1].type == "SUBSURF" and getattr(mods[-1], "use_adaptive_subdivision", False):
        mods[-1].adaptive_space = "PIXEL"
        mods[-1].adaptive_pixel_size = DICING_PX
        return
    api.adaptive_subdivision(obj, DICING_PX, "Reference dicing")


def base_colour_socket(tree):
    """The output socket that feeds the active Principled BSDF's Base Color (None if unlinked)."""
    bsdfs = [n for n in tree.nodes if n.bl_idname == "ShaderNodeBsdfPrincipled"]
    for bsdf in bsdfs:
        sock = bsdf.inputs["Base Color"]
        if sock.is_linked:
            return sock.links[0].from_socket
    return None


def show_albedo(material):
    """Surface = Emission of the base colour on every Material Output."""
    tree = material.node_tree
    source = base_colour_socket(tree)
    if source is None:
        raise LookupError("material {!r}: nothing feeds Base Color".format(material.name))
    emit = tree.nodes.new("ShaderNodeEmission")
    tree.links.new(source, emit.inputs["Color"])
    for out in [n for n in tree.nodes if n.bl_idname == "ShaderNodeOutputMaterial"]:
        tree.links.new(emit.outputs[0], out.inputs["Surface"])


def render_file(path, material_name, kind, resolution, samples=1, frame=None):
    """One render of `path` (see the module docstring for the kinds); (H, W, 3) float32."""
    open_file(path)
    material = bpy.data.materials[material_name]
    obj = target_object(material_name)
    stage(obj, resolution, samples, frame)
    if kind in ("albedo", "reference"):
        show_albedo(material)
    material.displacement_method = "DISPLACEMENT" if kind in ("reference", "lit_reference") else "BUMP"
    pixels, _ = render.render_array(bpy.context.scene)
    return pixels[..., :3].copy()


def has_reference(path, material_name):
    """Whether the material's active output takes a Displacement node (the relief to measure against)."""
    open_file(path)
    return api.has_displacement_node(bpy.data.materials[material_name])


def error(a, b):
    return float(np.mean(np.abs(a - b)))


def lit_change(flat, traced, relief_mask=None):
    """Mean lit difference over the relief pixels (all pixels without a mask)."""
    diff = np.abs(flat - traced).mean(axis=-1)
    if relief_mask is not None and relief_mask.any():
        diff = diff[relief_mask]
    return float(diff.mean())


def measure(
    input_path,
    output_path,
    material_name,
    resolution=96,
    samples=1,
    frame=None,
    lit=True,
    lit_reference=True,
    keep=None,
):
    """Flat, parallax and reference albedo renders and the lit pair (`lit`; and the lit true displacement,
    `lit_reference`): errors, ratio, lit change. `keep` (a dict) receives the renders by kind."""
    out = {"flat_error": None, "parallax_error": None, "ratio": None, "lit_change": None}
    out.update(lit_flat_error=None, lit_parallax_error=None)
    flat = render_file(input_path, material_name, "albedo", resolution, samples, frame)
    traced = render_file(output_path, material_name, "albedo", resolution, samples, frame)
    mask = None
    reference = has_reference(input_path, material_name)
    if reference:
        ref = render_file(input_path, material_name, "reference", resolution, samples, frame)
        out["flat_error"], out["parallax_error"] = error(flat, ref), error(traced, ref)
        out["ratio"] = out["parallax_error"] / out["flat_error"] if out["flat_error"] > 0 else None
        mask = np.abs(ref - flat).mean(axis=-1) > RELIEF
        if keep is not None:
            keep["reference"] = ref
    if keep is not None:
        keep.update(albedo=flat, parallax=traced)
    out["albedo_moved"] = error(flat, traced)
    if lit:
        lit_flat = render_file(input_path, material_name, "lit", resolution, samples, frame)
        lit_traced = render_file(output_path, material_name, "lit", resolution, samples, frame)
        out["lit_change"] = lit_change(lit_flat, lit_traced, mask)
        if reference and lit_reference:  # informational: the look against the lit true displacement
            lit_ref = render_file(input_path, material_name, "lit_reference", resolution, samples, frame)
            out["lit_flat_error"], out["lit_parallax_error"] = error(lit_flat, lit_ref), error(lit_traced, lit_ref)
    return out
