"""rays= modes: the flat copy of the traced network behind a Light Path switch. The camera sees exactly
what ALL shows, glossy rays see the relief or the flat surface as the mode says, and remove() restores
the material exactly.

What it checks (the manual's test page is generated from these docstrings):

`rays=` modes: the camera's view bit-identical to `ALL` (a UV probe), a mirror's reflection of the surface
flat in `CAMERA` and traced in `CAMERA_GLOSSY` (= `ALL`, bit for bit); the copy is exactly the traced part
(same settings and values node for node, colour ramp included; not the nodes that do not read the UV), follows
a rebuilt group, survives clip edges, true displacement and updates, and `remove` restores the snapshot;
unknown modes and uncopyable (curve) nodes are refused before any change.
"""

import math

import bpy
import numpy as np
import pytest

from parallax_addon import api, render, scenes
from parallax_addon.api import rays as switch


def _material(name="Probe"):
    """An emission of an image read through a Mapping node (both rerouted to the traced UV), mixed with
    a noise texture that does not read the UV (it must stay shared, not copied)."""
    mat = bpy.data.materials.new(name)
    if bpy.app.version < (5, 0, 0):
        mat.use_nodes = True
    nt = mat.node_tree
    nt.nodes.clear()
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    emit = nt.nodes.new("ShaderNodeEmission")
    emit.name = "Emit"
    coords = nt.nodes.new("ShaderNodeTexCoord")
    mapping = nt.nodes.new("ShaderNodeMapping")
    mapping.inputs["Scale"].default_value = (2.0, 2.0, 1.0)
    tex = nt.nodes.new("ShaderNodeTexImage")
    tex.name = "Albedo"
    tex.interpolation = "Closest"
    tex.image = scenes.float_image("albedo", np.random.default_rng(3).random((32, 32)))
    ramp = nt.nodes.new("ShaderNodeValToRGB")
    ramp.color_ramp.elements[0].color = (0.2, 0.1, 0.0, 1.0)
    ramp.color_ramp.elements.new(0.4).color = (0.5, 0.9, 0.3, 1.0)
    noise = nt.nodes.new("ShaderNodeTexNoise")
    noise.name = "Noise"
    mix = nt.nodes.new("ShaderNodeMix")
    mix.data_type = "RGBA"
    mix.inputs["Factor"].default_value = 0.25
    nt.links.new(coords.outputs["UV"], mapping.inputs["Vector"])
    nt.links.new(mapping.outputs[0], tex.inputs["Vector"])
    nt.links.new(tex.outputs["Color"], ramp.inputs["Fac"])
    nt.links.new(ramp.outputs["Color"], next(s for s in mix.inputs if s.identifier == "A_Color"))
    nt.links.new(noise.outputs["Color"], next(s for s in mix.inputs if s.identifier == "B_Color"))
    nt.links.new(next(s for s in mix.outputs if s.identifier == "Result_Color"), emit.inputs["Color"])
    nt.links.new(emit.outputs[0], out.inputs["Surface"])
    mat["height"] = scenes.float_image("height", np.random.default_rng(4).random((32, 32))).name
    return mat


def _apply(mat, rays, **kw):
    return api.apply(mat, height=bpy.data.images[mat["height"]], method="pom", layers=8, scale=0.1, rays=rays, **kw)


@pytest.mark.parametrize("rays", ["CAMERA", "CAMERA_GLOSSY"])
def test_remove_restores_exactly_and_update_rebuilds_the_copy(fresh, rays):
    plane = scenes.plane()
    mat = _material()
    plane.data.materials.append(mat)
    before = api.snapshot(mat)
    _apply(mat, rays, clip_edges=True)
    assert api.settings(mat)["rays"] == rays
    api.update(mat, layers=16, clip_edges=False)
    flat = mat.node_tree.nodes[switch.PREFIX]
    assert flat.node_tree == api.parallax_node(mat).node_tree, "the flat copy follows the rebuilt group"
    assert not [n for n in mat.node_tree.nodes if n.name.startswith(switch.PREFIX + " Parallax Clip")]
    api.update(mat, rays="ALL")
    assert not [n for n in mat.node_tree.nodes if n.name.startswith(switch.PREFIX)]
    api.update(mat, rays=rays, clip_edges=True)
    api.remove(mat)
    assert api.snapshot(mat) == before
    assert not [g for g in bpy.data.node_groups if g.get("px_kind")], "unused groups are purged"


def test_true_displacement_with_rays_and_back(fresh):
    plane = scenes.plane()
    mat = _material()
    plane.data.materials.append(mat)
    before = api.snapshot(mat)
    api.apply(
        mat, height=bpy.data.images[mat["height"]], method="pom", layers=8, units="OBJECT", scale=0.05, rays="CAMERA"
    )
    api.use_true_displacement(mat, True)
    api.update(mat, scale=0.08)
    assert api.settings(mat)["true_displacement"] and api.settings(mat)["rays"] == "CAMERA"
    api.remove(mat)
    assert api.snapshot(mat) == before


def test_the_copy_is_the_traced_network_read_flat(fresh):
    mat = _material()
    node = _apply(mat, "CAMERA_GLOSSY", clip_edges=True)
    nt = mat.node_tree
    flat = nt.nodes[switch.PREFIX]
    assert flat.node_tree == node.node_tree and flat.inputs["Parallax"].default_value == 0.0
    twins = {n.name[len(switch.PREFIX) + 1 :]: n for n in nt.nodes if n.name.startswith(switch.PREFIX + " ")}
    twins = {k: v for k, v in twins.items() if k in nt.nodes}
    # everything between the traced UV and the Surface, and nothing else: not the noise, not the texture
    # coordinates, not the clip's Transparent BSDF (none of them reads the traced UV)
    assert set(twins) == {"Mapping", "Albedo", "Color Ramp", "Mix", "Emit", "Parallax Clip"}
    snap = api.snapshot(mat)["nodes"]
    for name, twin in twins.items():
        a, b = dict(snap[name]), dict(snap[twin.name])
        for key in ("name", "label", "location", "location_absolute"):
            a.pop(key, None), b.pop(key, None)
        assert a == b, name
    ramp = twins["Color Ramp"].color_ramp
    assert [tuple(e.color) for e in ramp.elements] == [
        tuple(e.color) for e in nt.nodes["Color Ramp"].color_ramp.elements
    ]
    for twin in twins.values():  # the copy never reads the traced group
        assert all(link.from_node != node for sock in twin.inputs for link in sock.links)
    surface = nt.nodes["Material Output"].inputs["Surface"].links[0].from_node
    assert surface.name == switch.PREFIX + " Switch"


def _mirror_rig():
    """An orthographic camera looks at a 45-degree mirror that shows an emitting plane tilted above it:
    the emitter is seen only by glossy rays (and, at the top, by no camera ray)."""
    scene = scenes.reset()
    render.configure(scene, resolution=(48, 48))
    scene.cycles.max_bounces = 2
    scene.cycles.glossy_bounces = 2
    scene.cycles.diffuse_bounces = 0
    mirror = scenes.plane("Mirror", size=2.0, rotation=(math.radians(45), 0, 0))
    glossy = bpy.data.materials.new("Mirror")
    if bpy.app.version < (5, 0, 0):
        glossy.use_nodes = True
    gnt = glossy.node_tree
    gnt.nodes.clear()
    bsdf = gnt.nodes.new("ShaderNodeBsdfGlossy")
    bsdf.inputs["Roughness"].default_value = 0.0
    gnt.links.new(bsdf.outputs[0], gnt.nodes.new("ShaderNodeOutputMaterial").inputs["Surface"])
    mirror.data.materials.append(glossy)
    emitter = scenes.plane("Emitter", size=6.0, location=(0, 0, 2.5), rotation=(math.radians(150), 0, 0))
    mat = _material()
    emitter.data.materials.append(mat)
    data = bpy.data.cameras.new("Camera")
    data.type, data.ortho_scale = "ORTHO", 1.2
    cam = bpy.data.objects.new("Camera", data)
    scene.collection.objects.link(cam)
    cam.location, cam.rotation_euler = (0, -5, 0), (math.radians(90), 0, 0)  # looks along +Y
    scene.camera = cam
    return scene, mat


def _show(scene):
    return render.render_array(scene)[0][..., :3]


def test_camera_sees_the_same_and_glossy_rays_see_what_the_mode_says(fresh):
    scene, mat = _mirror_rig()
    node = _apply(mat, "ALL")
    traced = _show(scene)
    node.inputs["Parallax"].default_value = 0.0
    flat = _show(scene)
    node.inputs["Parallax"].default_value = 1.0
    assert np.abs(traced - flat).max() > 0.1, "the reflection should show the relief"
    api.update(mat, rays="CAMERA_GLOSSY")
    np.testing.assert_array_equal(_show(scene), traced)
    api.update(mat, rays="CAMERA")
    np.testing.assert_allclose(_show(scene), flat, atol=1e-6)


@pytest.mark.parametrize("rays", ["CAMERA", "CAMERA_GLOSSY"])
def test_primary_visibility_is_identical(fresh, rays):
    """A UV probe (the material emits the colour its textures read) from the camera: equal to ALL."""
    scene = scenes.reset()
    render.configure(scene, resolution=(48, 48))
    plane = scenes.plane()
    scenes.camera(elevation=30, azimuth=20, distance=2.5)
    mat = _material()
    plane.data.materials.append(mat)
    _apply(mat, "ALL")
    want = _show(scene)
    api.update(mat, rays=rays)
    np.testing.assert_array_equal(_show(scene), want)


def test_bad_modes_and_uncopyable_nodes_are_refused_before_any_change(fresh):
    mat = _material()
    before = api.snapshot(mat)
    with pytest.raises(api.ParallaxError, match="rays='SOME'"):
        _apply(mat, "SOME")
    nt = mat.node_tree
    curve = nt.nodes.new("ShaderNodeRGBCurve")
    curve.name = "Curves"
    nt.links.new(nt.nodes["Albedo"].outputs["Color"], curve.inputs["Color"])
    nt.links.new(curve.outputs[0], nt.nodes["Emit"].inputs["Strength"])
    before = api.snapshot(mat)
    with pytest.raises(api.ParallaxError, match="'Curves'"):
        _apply(mat, "CAMERA")
    assert api.snapshot(mat) == before and not api.has_record(mat)
    _apply(mat, "ALL")
    with pytest.raises(api.ParallaxError, match="'Curves'"):
        api.update(mat, rays="CAMERA")
    assert api.settings(mat)["rays"] == "ALL"


def test_rays_with_the_normal_output(fresh):
    """The copy of a shader lit by the group's Normal output reads the flat instance's (the shading
    normal at Parallax 0); remove() restores the snapshot."""
    mat = bpy.data.materials.new("Lit")
    if bpy.app.version < (5, 0, 0):
        mat.use_nodes = True
    scenes.plane().data.materials.append(mat)
    height = scenes.float_image("height", np.random.default_rng(8).random((16, 16)))
    before = api.snapshot(mat)
    api.apply(mat, height=height, method="pom", layers=8, scale=0.05, shading_normal=True, rays="CAMERA")
    nt = mat.node_tree
    twin = nt.nodes[switch.PREFIX + " Principled BSDF"]
    assert twin.inputs["Normal"].links[0].from_node.name == switch.PREFIX
    assert nt.nodes["Principled BSDF"].inputs["Normal"].links[0].from_node.name == api.NODE_NAME
    api.remove(mat)
    assert api.snapshot(mat) == before


def test_a_renamed_material_output_keeps_its_surface(fresh):
    """The Material Output renamed by hand after apply (a user's edit): update rebuilds the switch on it
    and remove links its Surface back to the shader it had, as an output that kept its name."""
    plane = scenes.plane()
    mat = _material()
    plane.data.materials.append(mat)
    before = api.snapshot(mat)
    _apply(mat, "CAMERA", clip_edges=True)
    out = next(n for n in mat.node_tree.nodes if n.bl_idname == "ShaderNodeOutputMaterial")
    out.name = "Hand Named Output"
    api.update(mat, layers=16)
    surface = out.inputs["Surface"]
    assert surface.is_linked and surface.links[0].from_node.name.startswith(switch.PREFIX), "the switch feeds it"
    api.remove(mat)
    assert surface.is_linked and surface.links[0].from_node.name == "Emit"
    out.name = "Material Output"
    assert api.snapshot(mat) == before
