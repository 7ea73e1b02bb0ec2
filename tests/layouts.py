"""Materials laid out exactly as artists' tools lay them out, for the real-materials check (issue 17).

Each builder adds, to the current (reset) file, a plane with a camera and a sun, image files on disk
(32-64 px; heights as float EXR from numpy, colour maps as PNG) and the material as the tool builds it,
and returns a `Layout` record: what it is, the source it follows, what the issue expects the batch to do
with it (`traced`, `refused`, `either` = traced or refused with the reason, `skipped` = no height), and
the names of the nodes a check needs. `build(name, folder)` resets the file and runs one builder.

Sources read for the layouts (no code copied):
- Node Wrangler, "Principled Texture Setup": blender/blender
  scripts/addons_core/node_wrangler/operators/add_principled_setup.py (NODE_OT_add_principled_setup,
  commit 14e3adcd7a6cf9427146a624082fb3e1809f0293) and preferences.py (the file-name tags).
- Poly Haven: the texture .blend files Poly Haven publishes (two of them, CC0, are in tests/data; read
  with Blender 5.0: Texture Coordinate UV > Mapping (Point, Scale 1 or 2) [> Reroute] > every texture,
  frames "Mapping"/"Tiling" and "Textures", the disp map straight into a Displacement node (Object,
  Midlevel 0.4-0.55, Scale 0.04-0.12), displacement_method DISPLACEMENT); the Poly Haven add-on
  (Poly-Haven/polyhavenassets operators/tex_scale_fix.py: tiling is the Mapping node's Scale;
  operators/tex_displacement_setup.py: the Displacement node's Height comes straight from an Image
  Texture); and the Poly Haven importer of blender-mcp (ahujasid/blender-mcp addon.py, set_texture,
  commit da4e16d2069ce5154eaa2535bf995e843caf5c73: Mapping in Texture mode, ARM through Separate Color,
  AO multiplied into the base colour, Displacement Scale 0.1).
- BlenderKit publishes no material generator (its add-on downloads artists' uploads as they are); the
  BlenderKit layout here is the one its common PBR uploads have: textures on a Mapping-scaled UV, the
  height image feeding both a Bump (into the Normal Map's normal) and a Displacement node, "Displacement
  and Bump" method.
- The other rows of the issue's table are built as a user builds them by hand (described per builder).
"""

import os
from dataclasses import dataclass, field

import bpy
import numpy as np

from parallax_addon import render, scenes

RES = 64  # texels of every generated map

NW_SOURCE = (
    "Node Wrangler Principled Texture Setup: blender/blender scripts/addons_core/node_wrangler/operators/"
    "add_principled_setup.py NODE_OT_add_principled_setup.execute @14e3adcd"
)
PH_SOURCE = (
    "Poly Haven texture .blend (tests/data/sand_01, CC0) + Poly-Haven/polyhavenassets operators/"
    "tex_scale_fix.py (Mapping Scale = tiling), tex_displacement_setup.py (image > Displacement)"
)
MCP_SOURCE = "ahujasid/blender-mcp addon.py set_texture (Poly Haven maps) @da4e16d2"
BK_SOURCE = "BlenderKit: no generator published; the common PBR upload layout (see module docstring)"
HAND = "built by hand as a user does (issue 17 table)"


@dataclass
class Layout:
    """What a builder made. `nodes` maps roles (albedo, height, displacement, bump, principled,
    vector) to node names; `refuse_words`: a refusal's reason must name one of them (lower case).
    The reference relief is the material's own Displacement node; without one there is no physical
    depth to measure against (only the lit check applies)."""

    name: str
    source: str
    expect: str
    material: str = "Material"
    obj: str = "Plane"
    nodes: dict = field(default_factory=dict)
    refuse_words: tuple = ()
    frame: int = 1
    note: str = ""


# --------------------------------------------------------------------------------------------------
# Maps: deterministic, small


def height_values(seed=0, res=RES):
    """Smooth random-phase bumps in [0.1, 0.9] (row 0 = v 0)."""
    y, x = (np.mgrid[0:res, 0:res] + 0.5) / res
    a, b, c = np.random.default_rng(seed).random(3) * 2 * np.pi
    h = 0.5 + 0.22 * np.sin(2 * np.pi * 2 * x + a) * np.cos(2 * np.pi * 3 * y + b)
    return np.clip(h + 0.15 * np.sin(2 * np.pi * (x + y) + c), 0.1, 0.9)


def albedo_values(seed=0, res=RES):
    """A sharp coloured checker with a gradient: every shift of the UV shows in an emission render."""
    y, x = (np.mgrid[0:res, 0:res] + 0.5) / res
    checker = ((x * 8).astype(int) + (y * 8).astype(int)) % 2
    rgb = np.stack([0.2 + 0.6 * checker, 0.3 + 0.5 * x, 0.3 + 0.5 * y], axis=-1)
    return np.roll(rgb, seed, axis=1)


def write_image(folder, filename, rgb, colorspace="Non-Color", alpha=None):
    """Write (H, W) or (H, W, 3) values to folder/filename (EXR floats or 8-bit PNG) and load it as the
    tools do (bpy.data.images.load: the image is named after the file)."""
    path = os.path.join(str(folder), filename)
    if not os.path.exists(path):
        rgb = np.asarray(rgb, np.float32)
        if rgb.ndim == 2:
            rgb = np.repeat(rgb[..., None], 3, axis=-1)
        h, w = rgb.shape[:2]
        exr = filename.endswith(".exr")
        tmp = bpy.data.images.new("px_write", w, h, alpha=True, float_buffer=exr, is_data=True)
        tmp.colorspace_settings.name = "Non-Color"  # before the pixels: setting it after resets them
        rgba = np.ones((h, w, 4), np.float32)
        rgba[..., :3] = rgb
        if alpha is not None:
            rgba[..., 3] = alpha
        tmp.pixels.foreach_set(rgba.ravel())
        tmp.filepath_raw = path
        tmp.file_format = "OPEN_EXR" if exr else "PNG"
        tmp.save()
        bpy.data.images.remove(tmp)
    image = bpy.data.images.load(path, check_existing=True)
    image.colorspace_settings.name = colorspace
    return image


def normal_values(height):
    """A tangent-space normal map (OpenGL, 0-1 encoded) of a height field, as baked maps are."""
    gy, gx = np.gradient(height * 4.0)
    n = np.stack([-gx, -gy, np.ones_like(height)], axis=-1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    return n * 0.5 + 0.5


def pbr_set(folder, stem, seed=0, ext_height=".exr"):
    """The usual set of files, named with the suffixes the tools match (NW tags, Poly Haven's names)."""
    h = height_values(seed)
    rough = 0.3 + 0.4 * height_values(seed + 7)
    return {
        "diff": (folder, "{}_diff_1k.png".format(stem), albedo_values(seed), "sRGB"),
        "disp": (folder, "{}_disp_1k{}".format(stem, ext_height), h, "Non-Color"),
        "rough": (folder, "{}_rough_1k.png".format(stem), rough, "Non-Color"),
        "nor_gl": (folder, "{}_nor_gl_1k.png".format(stem), normal_values(h), "Non-Color"),
        "ao": (folder, "{}_ao_1k.png".format(stem), 0.8 + 0.2 * h, "Non-Color"),
        "arm": (folder, "{}_arm_1k.png".format(stem), np.stack([0.8 + 0.2 * h, rough, 0 * h], -1), "Non-Color"),
        "bump": (folder, "{}_bump_1k{}".format(stem, ext_height), h, "Non-Color"),
    }


def load(entry):
    folder, filename, values, colorspace = entry
    return write_image(folder, filename, values, colorspace)


# --------------------------------------------------------------------------------------------------
# Scene pieces


def rig(depth, size=None, resolution=96):
    """A plane (UV 0-1) `size` wide, sized so that a relief `depth` deep (object units) is about 3% of
    it, a camera 40 degrees above it filling the frame, a hard sun; exact Cycles settings."""
    size = size or depth * 25.0
    scene = bpy.context.scene
    render.configure(scene, resolution=(resolution, resolution))
    plane = scenes.plane(size=size)
    scenes.camera(elevation=40.0, azimuth=15.0, distance=1.05 * size, lens=50)
    scenes.sun(elevation=35.0, azimuth=60.0, energy=3.0)
    return plane


def new_material(plane, name="Material"):
    mat = bpy.data.materials.new(name)
    if bpy.app.version < (5, 0, 0):
        mat.use_nodes = True
    plane.data.materials.append(mat)
    return mat, mat.node_tree


def principled(tree):
    return tree.nodes["Principled BSDF"]


def output(tree):
    return tree.nodes["Material Output"]


def displacement_node(tree, height_socket, midlevel=0.5, scale=0.1, space="OBJECT"):
    disp = tree.nodes.new("ShaderNodeDisplacement")
    disp.space = space
    disp.inputs["Midlevel"].default_value = midlevel
    disp.inputs["Scale"].default_value = scale
    tree.links.new(height_socket, disp.inputs["Height"])
    tree.links.new(disp.outputs["Displacement"], output(tree).inputs["Displacement"])
    return disp


def texture(tree, image, label=None, vector=None):
    node = tree.nodes.new("ShaderNodeTexImage")
    node.image = image
    if label:
        node.label = label
    if vector is not None:
        tree.links.new(vector, node.inputs["Vector"])
    return node


def nodes_of(**named):
    return {role: node.name for role, node in named.items() if node is not None}


# --------------------------------------------------------------------------------------------------
# Node Wrangler


def node_wrangler(folder, bump=False, displacement=True):
    """Node Wrangler's Principled Texture Setup on a default material, files {stem}_diff/_rough/_nor_gl/
    _ao/_disp (and _bump) as its tags match them: every image an Image Texture; diff sRGB, the rest
    Non-Color (is_data); rough > Roughness, nor > Normal Map > Normal, ao unlinked, disp > a new
    Displacement node (defaults: Object, Midlevel 0.5, Scale 0.01 in 5.0) > Output Displacement, bump >
    Bump (Height, the 4th input) > Principled Normal, the Normal Map then into the Bump's Normal;
    Texture Coordinate UV > Mapping (Point, identity) > Reroute > every texture's Vector; frames
    "Mapping" (Texture Coordinate, Mapping) and "Textures" (textures, Reroute). The material keeps
    displacement_method BUMP (the operator leaves "true displacement" as a TODO)."""
    depth = 0.01 if displacement else 0.05
    plane = rig(depth)
    mat, tree = new_material(plane)
    files = pbr_set(folder, "nw_bricks")
    bsdf = principled(tree)
    textures = []
    disp = bump_node = None
    height = None
    if displacement:
        height = texture(tree, load(files["disp"]), "Displacement")
        disp = tree.nodes.new("ShaderNodeDisplacement")
        tree.links.new(height.outputs[0], disp.inputs[0])
        tree.links.new(disp.outputs[0], output(tree).inputs[2])
    albedo = texture(tree, load(files["diff"]), "Base Color")
    tree.links.new(albedo.outputs[0], bsdf.inputs["Base Color"])
    rough = texture(tree, load(files["rough"]), "Roughness")
    tree.links.new(rough.outputs[0], bsdf.inputs["Roughness"])
    bump_tex = None
    if bump:
        bump_tex = texture(tree, load(files["bump"]), "Bump")
        bump_node = tree.nodes.new("ShaderNodeBump")
        tree.links.new(bump_tex.outputs[0], bump_node.inputs[3])
        tree.links.new(bump_node.outputs[0], bsdf.inputs["Normal"])
    normal_tex = texture(tree, load(files["nor_gl"]), "Normal")
    normal_map = tree.nodes.new("ShaderNodeNormalMap")
    tree.links.new(normal_tex.outputs[0], normal_map.inputs[1])
    if bump_node is None:
        tree.links.new(normal_map.outputs[0], bsdf.inputs["Normal"])
    else:
        tree.links.new(normal_map.outputs[0], bump_node.inputs["Normal"])
    ao = texture(tree, load(files["ao"]), "Ambient Occlusion")
    textures = [ao, albedo, rough] + [n for n in (height, bump_tex, normal_tex) if n is not None]
    mapping = tree.nodes.new("ShaderNodeMapping")
    reroute = tree.nodes.new("NodeReroute")
    for node in textures:
        tree.links.new(reroute.outputs[0], node.inputs[0])
    tree.links.new(mapping.outputs[0], reroute.inputs[0])
    coords = tree.nodes.new("ShaderNodeTexCoord")
    tree.links.new(coords.outputs[2], mapping.inputs[0])
    frame = tree.nodes.new("NodeFrame")
    frame.label = "Mapping"
    mapping.parent = coords.parent = frame
    frame = tree.nodes.new("NodeFrame")
    frame.label = "Textures"
    for node in textures + [reroute]:
        node.parent = frame
    return Layout(
        name="",
        source=NW_SOURCE,
        expect="traced",
        nodes=nodes_of(
            albedo=albedo, height=height or bump_tex, displacement=disp, bump=bump_node, principled=bsdf, vector=reroute
        ),
        note="" if displacement else "no Displacement node: no physical depth to measure against; lit check only",
    )


# --------------------------------------------------------------------------------------------------
# Poly Haven


def polyhaven(folder, scale=2.0, arm=True, reroute=False):
    """A Poly Haven texture .blend as published (tests/data/sand_01: Texture Coordinate UV > Mapping,
    Point, Scale 2 > every texture; frames "Tiling" and "Textures"; diff sRGB > Base Color; nor_gl >
    Normal Map > Normal; disp > Displacement, Object; displacement_method DISPLACEMENT), with the ARM map
    Poly Haven also ships (AO/Rough/Metal) through Separate Color (G > Roughness, B > Metallic) in place
    of the separate rough map, and Displacement Midlevel 0.5 / Scale 0.1 (the blender-mcp importer's
    values; the published files use 0.4-0.55 / 0.04-0.12)."""
    plane = rig(0.1)
    mat, tree = new_material(plane, "ph_rocks")
    files = pbr_set(folder, "ph_rocks", seed=1)
    bsdf = principled(tree)
    coords = tree.nodes.new("ShaderNodeTexCoord")
    mapping = tree.nodes.new("ShaderNodeMapping")
    mapping.inputs["Scale"].default_value = (scale, scale, scale)
    tree.links.new(coords.outputs["UV"], mapping.inputs["Vector"])
    vector = mapping.outputs["Vector"]
    hub = None
    if reroute:
        hub = tree.nodes.new("NodeReroute")
        tree.links.new(vector, hub.inputs[0])
        vector = hub.outputs[0]
    albedo = texture(tree, load(files["diff"]), vector=vector)
    tree.links.new(albedo.outputs["Color"], bsdf.inputs["Base Color"])
    normal_tex = texture(tree, load(files["nor_gl"]), vector=vector)
    normal_map = tree.nodes.new("ShaderNodeNormalMap")
    tree.links.new(normal_tex.outputs["Color"], normal_map.inputs["Color"])
    tree.links.new(normal_map.outputs["Normal"], bsdf.inputs["Normal"])
    if arm:
        packed = texture(tree, load(files["arm"]), vector=vector)
        sep = tree.nodes.new("ShaderNodeSeparateColor")
        tree.links.new(packed.outputs["Color"], sep.inputs["Color"])
        tree.links.new(sep.outputs["Green"], bsdf.inputs["Roughness"])
        tree.links.new(sep.outputs["Blue"], bsdf.inputs["Metallic"])
    else:
        rough = texture(tree, load(files["rough"]), vector=vector)
        tree.links.new(rough.outputs["Color"], bsdf.inputs["Roughness"])
    height = texture(tree, load(files["disp"]), vector=vector)
    disp = displacement_node(tree, height.outputs["Color"], midlevel=0.5, scale=0.1)
    mat.displacement_method = "DISPLACEMENT"
    tiling = tree.nodes.new("NodeFrame")
    tiling.label = "Tiling"
    coords.parent = mapping.parent = tiling
    frame = tree.nodes.new("NodeFrame")
    frame.name = frame.label = "Textures"
    for node in tree.nodes:
        if node.bl_idname in ("ShaderNodeTexImage", "ShaderNodeNormalMap", "ShaderNodeSeparateColor"):
            node.parent = frame
    return Layout(
        name="",
        source=PH_SOURCE,
        expect="traced",
        material=mat.name,
        nodes=nodes_of(albedo=albedo, height=height, displacement=disp, principled=bsdf, vector=hub or mapping),
    )


def polyhaven_mcp(folder):
    """blender-mcp's Poly Haven import (set_texture): every node cleared, Output + Principled; Texture
    Coordinate UV > Mapping (Texture mode, identity) > every texture; diff sRGB, others Non-Color; ARM >
    Separate Color (G > Roughness, B > Metallic, R > a Mix (MixRGB, Multiply, Fac 0.8) with the diff
    into Base Color); nor_gl > Normal Map; disp > Displacement (Scale 0.1, Midlevel default 0.5) >
    Output. displacement_method left at its default (BUMP)."""
    plane = rig(0.1)
    mat, tree = new_material(plane, "ph_mcp")
    tree.nodes.clear()
    files = pbr_set(folder, "ph_mcp", seed=2)
    out = tree.nodes.new("ShaderNodeOutputMaterial")
    bsdf = tree.nodes.new("ShaderNodeBsdfPrincipled")
    tree.links.new(bsdf.outputs[0], out.inputs[0])
    coords = tree.nodes.new("ShaderNodeTexCoord")
    mapping = tree.nodes.new("ShaderNodeMapping")
    mapping.vector_type = "TEXTURE"
    tree.links.new(coords.outputs["UV"], mapping.inputs["Vector"])
    made = {}
    for key in ("diff", "arm", "nor_gl", "disp"):
        made[key] = texture(tree, load(files[key]), vector=mapping.outputs["Vector"])
    normal_map = tree.nodes.new("ShaderNodeNormalMap")
    tree.links.new(made["nor_gl"].outputs["Color"], normal_map.inputs["Color"])
    tree.links.new(normal_map.outputs["Normal"], bsdf.inputs["Normal"])
    disp = tree.nodes.new("ShaderNodeDisplacement")
    disp.inputs["Scale"].default_value = 0.1
    tree.links.new(made["disp"].outputs["Color"], disp.inputs["Height"])
    tree.links.new(disp.outputs["Displacement"], out.inputs["Displacement"])
    sep = tree.nodes.new("ShaderNodeSeparateColor")
    tree.links.new(made["arm"].outputs["Color"], sep.inputs["Color"])
    tree.links.new(sep.outputs["Green"], bsdf.inputs["Roughness"])
    tree.links.new(sep.outputs["Blue"], bsdf.inputs["Metallic"])
    mix = tree.nodes.new("ShaderNodeMixRGB")
    mix.blend_type = "MULTIPLY"
    mix.inputs["Fac"].default_value = 0.8
    tree.links.new(made["diff"].outputs["Color"], mix.inputs[1])
    tree.links.new(sep.outputs["Red"], mix.inputs[2])
    tree.links.new(mix.outputs["Color"], bsdf.inputs["Base Color"])
    return Layout(
        name="",
        source=MCP_SOURCE,
        expect="traced",
        material=mat.name,
        nodes=nodes_of(albedo=made["diff"], height=made["disp"], displacement=disp, principled=bsdf, vector=mapping),
        note="albedo reaches Base Color through an AO multiply",
    )


# --------------------------------------------------------------------------------------------------
# BlenderKit


def blenderkit(folder):
    """The common BlenderKit PBR upload: Texture Coordinate UV > Mapping (Scale 3) > every texture;
    one height image feeding both a Bump (Strength 0.5, Distance 0.02, its Normal from the Normal Map)
    into the Principled Normal and a Displacement node (Midlevel 0.5, Scale 0.1) on the output;
    displacement_method BOTH ("Displacement and Bump")."""
    plane = rig(0.1)
    mat, tree = new_material(plane, "bk_tiles")
    files = pbr_set(folder, "bk_tiles", seed=3)
    bsdf = principled(tree)
    coords = tree.nodes.new("ShaderNodeTexCoord")
    mapping = tree.nodes.new("ShaderNodeMapping")
    mapping.inputs["Scale"].default_value = (3.0, 3.0, 3.0)
    tree.links.new(coords.outputs["UV"], mapping.inputs["Vector"])
    vec = mapping.outputs["Vector"]
    albedo = texture(tree, load(files["diff"]), vector=vec)
    tree.links.new(albedo.outputs["Color"], bsdf.inputs["Base Color"])
    rough = texture(tree, load(files["rough"]), vector=vec)
    tree.links.new(rough.outputs["Color"], bsdf.inputs["Roughness"])
    normal_tex = texture(tree, load(files["nor_gl"]), vector=vec)
    normal_map = tree.nodes.new("ShaderNodeNormalMap")
    tree.links.new(normal_tex.outputs["Color"], normal_map.inputs["Color"])
    height = texture(tree, load(files["disp"]), vector=vec)
    bump = tree.nodes.new("ShaderNodeBump")
    bump.inputs["Strength"].default_value = 0.5
    bump.inputs["Distance"].default_value = 0.02
    tree.links.new(height.outputs["Color"], bump.inputs["Height"])
    tree.links.new(normal_map.outputs["Normal"], bump.inputs["Normal"])
    tree.links.new(bump.outputs["Normal"], bsdf.inputs["Normal"])
    disp = displacement_node(tree, height.outputs["Color"], 0.5, 0.1)
    mat.displacement_method = "BOTH"
    return Layout(
        name="",
        source=BK_SOURCE,
        expect="traced",
        material=mat.name,
        nodes=nodes_of(albedo=albedo, height=height, displacement=disp, bump=bump, principled=bsdf, vector=mapping),
    )


# --------------------------------------------------------------------------------------------------
# Variants of the table


def simple(folder, vector=None, method="BUMP", stem="ctl", depth=0.1, chain=None, bump=False, mapping=None):
    """Albedo + height Image Textures on one vector (None: the implicit UV), the height (optionally
    through `chain(tree, socket) -> (socket, node)`) into a Displacement node. `vector(tree, plane)`
    returns the socket every texture reads; `mapping` a Mapping node put after it."""
    plane = rig(depth)
    mat, tree = new_material(plane)
    files = pbr_set(folder, stem)
    bsdf = principled(tree)
    vec = vector(tree, plane) if vector else None
    hub = None
    if mapping is not None:
        hub = tree.nodes.new("ShaderNodeMapping")
        for key, value in mapping.items():
            hub.inputs[key].default_value = value
        if vec is not None:
            tree.links.new(vec, hub.inputs["Vector"])
        else:
            tree.links.new(tree.nodes.new("ShaderNodeTexCoord").outputs["UV"], hub.inputs["Vector"])
        vec = hub.outputs["Vector"]
    albedo = texture(tree, load(files["diff"]), vector=vec)
    tree.links.new(albedo.outputs["Color"], bsdf.inputs["Base Color"])
    height = texture(tree, load(files["disp"]), vector=vec)
    sock, step = height.outputs["Color"], None
    if chain is not None:
        sock, step = chain(tree, sock)
    disp = displacement_node(tree, sock, 0.5, depth)
    bump_node = None
    if bump:
        bump_node = tree.nodes.new("ShaderNodeBump")
        bump_node.inputs["Distance"].default_value = 0.02
        tree.links.new(sock, bump_node.inputs["Height"])
        tree.links.new(bump_node.outputs["Normal"], bsdf.inputs["Normal"])
    mat.displacement_method = method
    vector_node = vec.node if vec is not None else None
    return Layout(
        name="",
        source=HAND,
        expect="traced",
        nodes=nodes_of(
            albedo=albedo,
            height=height,
            displacement=disp,
            principled=bsdf,
            chain=step,
            bump=bump_node,
            vector=vector_node,
        ),
    )


def _coords(output_name):
    def vector(tree, plane):
        return tree.nodes.new("ShaderNodeTexCoord").outputs[output_name]

    return vector


def second_uv(tree, plane):
    """A second UV map, "Detail" (rotated a quarter turn and tiled 1.5x), read by a UV Map node; the
    active map stays UVMap."""
    mesh = plane.data
    layer = mesh.uv_layers.new(name="Detail")
    base = mesh.uv_layers["UVMap"]
    for i, loop in enumerate(base.data):
        u, v = loop.uv
        layer.data[i].uv = (1.5 * v, 1.5 * (1.0 - u))
    mesh.uv_layers.active = base
    base.active_render = True
    node = tree.nodes.new("ShaderNodeUVMap")
    node.uv_map = "Detail"
    return node.outputs["UV"]


def attribute_uv(tree, plane):
    """UVs read through an Attribute node (Geometry, the UV map's name): a UV the add-on cannot tell."""
    node = tree.nodes.new("ShaderNodeAttribute")
    node.attribute_type = "GEOMETRY"
    node.attribute_name = "UVMap"
    return node.outputs["Vector"]


def distorted_uv(tree, plane):
    """UV + 0.03 x a Noise Texture's colour, by Vector Math nodes: no fixed frame to trace."""
    coords = tree.nodes.new("ShaderNodeTexCoord")
    noise = tree.nodes.new("ShaderNodeTexNoise")
    noise.inputs["Scale"].default_value = 4.0
    scaled = tree.nodes.new("ShaderNodeVectorMath")
    scaled.operation = "SCALE"
    scaled.inputs["Scale"].default_value = 0.03
    tree.links.new(noise.outputs["Color"], scaled.inputs[0])
    add = tree.nodes.new("ShaderNodeVectorMath")
    add.operation = "ADD"
    tree.links.new(coords.outputs["UV"], add.inputs[0])
    tree.links.new(scaled.outputs["Vector"], add.inputs[1])
    return add.outputs["Vector"]


def _chain(kind):
    """A scalar node between the height image and the Displacement node, as users add them."""

    def chain(tree, sock):
        if kind == "ramp":
            node = tree.nodes.new("ShaderNodeValToRGB")
            node.color_ramp.elements[0].position = 0.2
            node.color_ramp.elements[1].position = 0.8
            tree.links.new(sock, node.inputs["Fac"])
            return node.outputs["Color"], node
        if kind == "math":
            node = tree.nodes.new("ShaderNodeMath")
            node.operation = "POWER"
            node.inputs[1].default_value = 2.0
        elif kind == "map_range":
            node = tree.nodes.new("ShaderNodeMapRange")
            node.inputs["From Min"].default_value = 0.2
            node.inputs["From Max"].default_value = 0.8
        elif kind == "invert":
            node = tree.nodes.new("ShaderNodeInvert")
            tree.links.new(sock, node.inputs["Color"])
            return node.outputs["Color"], node
        elif kind == "procedural":  # detail noise added onto the map: no height image holds it
            node = tree.nodes.new("ShaderNodeMath")
            node.operation = "ADD"
            noise = tree.nodes.new("ShaderNodeTexNoise")
            tree.links.new(noise.outputs["Fac"], node.inputs[1])
        elif kind == "separate":  # a packed map's channel (Poly Haven's ARM, a height in R)
            node = tree.nodes.new("ShaderNodeSeparateColor")
            tree.links.new(sock, node.inputs["Color"])
            return node.outputs["Red"], node
        elif kind == "clamp":
            node = tree.nodes.new("ShaderNodeClamp")
            node.inputs["Min"].default_value = 0.3
            node.inputs["Max"].default_value = 0.7
        tree.links.new(sock, node.inputs[0])
        return node.outputs[0], node

    return chain


def attribute_example(folder, displacement=True):
    """The issue's public example: every texture on UVs read by an Attribute node (Geometry, "UVMap"),
    a Non-Color checker named like no map ("uv_checker") into Roughness, and (displacement=True) the
    height image > Displacement. The checker feeds a shader, so it is never a height: with the
    Displacement the material fails (Attribute UVs cannot be traced); without one it has no height."""
    plane = rig(0.1)
    mat, tree = new_material(plane)
    files = pbr_set(folder, "attr", seed=8)
    bsdf = principled(tree)
    vec = attribute_uv(tree, plane)
    albedo = texture(tree, load(files["diff"]), vector=vec)
    tree.links.new(albedo.outputs["Color"], bsdf.inputs["Base Color"])
    checker = ((np.mgrid[0:RES, 0:RES] // 8).sum(axis=0) % 2) * 0.6 + 0.2
    rough = texture(tree, write_image(folder, "uv_checker.png", checker), vector=vec)
    tree.links.new(rough.outputs["Color"], bsdf.inputs["Roughness"])
    height = disp = None
    if displacement:
        height = texture(tree, load(files["disp"]), vector=vec)
        disp = displacement_node(tree, height.outputs["Color"], 0.5, 0.1)
    return Layout(
        name="",
        source="the issue's Attribute-UV example file, rebuilt by hand (issue 17 table)",
        expect="refused" if displacement else "skipped",
        refuse_words=("attribute",) if displacement else (),
        nodes=nodes_of(albedo=albedo, height=height, displacement=disp, principled=bsdf, rough=rough),
    )


def box_projection(folder):
    """Image Textures in Box projection (blend 0.2) on Object coordinates, as used on props without
    UVs; the height through a Displacement node."""
    layout = simple(folder, vector=_coords("Object"), stem="box")
    tree = bpy.data.materials[layout.material].node_tree
    for name in (layout.nodes["albedo"], layout.nodes["height"]):
        tree.nodes[name].projection = "BOX"
        tree.nodes[name].projection_blend = 0.2
    return layout


def udim(folder):
    """A two-tile UDIM height (h.1001.exr, h.1002.exr, source TILED) on a plane whose UVs span u 0-2;
    the albedo a plain image (Repeat)."""
    plane = rig(0.1)
    uv = plane.data.uv_layers["UVMap"]
    for loop in uv.data:
        loop.uv = (loop.uv[0] * 2.0, loop.uv[1])
    mat, tree = new_material(plane)
    albedo = texture(tree, write_image(folder, "udim_diff.png", albedo_values(4), "sRGB"))
    tree.links.new(albedo.outputs["Color"], principled(tree).inputs["Base Color"])
    for tile in (1001, 1002):
        write_image(folder, "udim_disp.{}.exr".format(tile), height_values(tile))
    image = bpy.data.images.load(os.path.join(str(folder), "udim_disp.1001.exr"), check_existing=True)
    image.source = "TILED"
    image.colorspace_settings.name = "Non-Color"
    height = texture(tree, image)
    disp = displacement_node(tree, height.outputs["Color"], 0.5, 0.1)
    return Layout(
        name="",
        source=HAND,
        expect="traced",
        nodes=nodes_of(albedo=albedo, height=height, displacement=disp, principled=principled(tree)),
    )


def sequence(folder):
    """An image-sequence height (seq_disp_0001-0003.exr, source SEQUENCE, 3 frames, auto refresh) at
    scene frame 2."""
    plane = rig(0.1)
    mat, tree = new_material(plane)
    albedo = texture(tree, write_image(folder, "seq_diff.png", albedo_values(5), "sRGB"))
    tree.links.new(albedo.outputs["Color"], principled(tree).inputs["Base Color"])
    for frame in (1, 2, 3):
        write_image(folder, "seq_disp_{:04d}.exr".format(frame), height_values(20 + frame))
    image = bpy.data.images.load(os.path.join(str(folder), "seq_disp_0001.exr"), check_existing=True)
    image.source = "SEQUENCE"
    image.colorspace_settings.name = "Non-Color"
    height = texture(tree, image)
    height.image_user.frame_duration = 3
    height.image_user.frame_start = 1
    height.image_user.use_auto_refresh = True
    disp = displacement_node(tree, height.outputs["Color"], 0.5, 0.1)
    bpy.context.scene.frame_set(2)
    return Layout(
        name="",
        source=HAND,
        expect="either",
        refuse_words=("sequence",),
        frame=2,
        nodes=nodes_of(albedo=albedo, height=height, displacement=disp, principled=principled(tree)),
    )


def no_height(folder):
    """Albedo (sRGB) and a Non-Color roughness map into Roughness, nothing else: no height at all."""
    plane = rig(0.1)
    mat, tree = new_material(plane)
    files = pbr_set(folder, "plain", seed=6)
    albedo = texture(tree, load(files["diff"]))
    tree.links.new(albedo.outputs["Color"], principled(tree).inputs["Base Color"])
    rough = texture(tree, load(files["rough"]))
    tree.links.new(rough.outputs["Color"], principled(tree).inputs["Roughness"])
    return Layout(
        name="",
        source=HAND,
        expect="skipped",
        nodes=nodes_of(albedo=albedo, principled=principled(tree)),
    )


def _variant(expect, refuse_words=(), **kwargs):
    def builder(folder):
        layout = simple(folder, **kwargs)
        layout.expect = expect
        layout.refuse_words = refuse_words
        return layout

    return builder


CHAIN_WORDS = {
    "ramp": ("ramp", "valtorgb"),
    "math": ("math",),
    "map_range": ("map range", "maprange"),
    "invert": ("invert",),
    "clamp": ("clamp",),
    "separate": ("separate",),
    "procedural": ("noise",),
}

BUILDERS = {
    "control": _variant("traced"),
    "node_wrangler": lambda f: node_wrangler(f),
    "node_wrangler_bump_only": lambda f: node_wrangler(f, bump=True, displacement=False),
    "polyhaven": lambda f: polyhaven(f),
    "polyhaven_reroute_rough": lambda f: polyhaven(f, scale=1.0, arm=False, reroute=True),
    "polyhaven_mcp": polyhaven_mcp,
    "blenderkit": blenderkit,
    "identity_mapping": _variant("traced", mapping={}),
    "mapping_rotated": _variant(
        "traced", mapping={"Location": (0.1, 0.2, 0.0), "Rotation": (0.0, 0.0, 0.5), "Scale": (1.5, 2.0, 1.0)}
    ),
    "uv_map_node": _variant("traced", vector=second_uv),
    "uv_map_node_mapping": _variant("traced", vector=second_uv, mapping={"Scale": (2.0, 2.0, 1.0)}),
    "bump_and_displacement": _variant("traced", bump=True),
    "displacement_bump_mode": _variant("traced", method="BUMP"),
    "displacement_both_mode": _variant("traced", method="BOTH"),
    "generated_flat": _variant("traced", vector=_coords("Generated")),
    "object_flat": _variant("traced", vector=_coords("Object")),
    "box_projection": box_projection,
    "udim": udim,
    "sequence": sequence,
    "attribute_uv": _variant("refused", ("attribute",), vector=attribute_uv),
    "attribute_example": attribute_example,
    "attribute_example_no_height": lambda f: attribute_example(f, displacement=False),
    "window": _variant("refused", ("window",), vector=_coords("Window")),
    "reflection": _variant("refused", ("reflection",), vector=_coords("Reflection")),
    "vector_math": _variant("refused", ("vector math", "vect_math", "noise"), vector=distorted_uv),
    "no_height": no_height,
}
for _kind, _words in CHAIN_WORDS.items():
    BUILDERS["height_" + _kind] = _variant("either", _words, chain=_chain(_kind))

NAMES = list(BUILDERS)
KEY = ("control", "node_wrangler", "polyhaven")  # the layouts the tests also render


def build(name, folder, resolution=96):
    """Reset the file and build layout `name` with its maps in `folder`; returns its Layout."""
    scenes.reset()
    os.makedirs(str(folder), exist_ok=True)
    layout = BUILDERS[name](folder)
    layout.name = name
    if resolution != 96:
        render.configure(bpy.context.scene, resolution=(resolution, resolution))
    bpy.context.scene.frame_set(layout.frame)
    return layout


def save(path):
    os.makedirs(os.path.dirname(os.path.abspath(str(path))), exist_ok=True)
    bpy.ops.wm.save_as_mainfile(filepath=str(path), check_existing=False)
    return str(path)
