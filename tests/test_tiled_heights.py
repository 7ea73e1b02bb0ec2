"""UDIM (tiled) and image-sequence heights: the group reads what the render's Image Texture reads, no
read lands in a missing tile (magenta), numpy reads the same tiles and frame files, and what cannot
follow (the cone bake, a movie, tiles with holes) is refused naming the fix."""

import bpy
import numpy as np
import pytest
from harness import Rig, smooth_field, steep_field

from parallax_addon import api, render, scenes
from parallax_addon import numpy_parallax as npx
from parallax_addon.api import prediction
from parallax_addon.tools import previews

RES = 64  # texels per tile / frame
SCALE = 0.1


def write_exr(path, values):
    """A float EXR file holding `values` (H, W) in R, G and B (row 0 at v = 0)."""
    h, w = values.shape
    image = bpy.data.images.new("px_write", w, h, float_buffer=True, is_data=True)
    rgba = np.ones((h, w, 4), np.float32)
    rgba[..., :3] = np.asarray(values, np.float32)[..., None]
    image.pixels.foreach_set(rgba.ravel())
    image.filepath_raw = str(path)
    image.file_format = "OPEN_EXR"
    image.save()
    bpy.data.images.remove(image)


def udim(tmp_path, tiles, name="h", pack=True):
    """A Non-Color UDIM image from {tile number: values}, written as name.<tile>.exr; packed unless
    pack=False (then numpy reads each tile's file, scenes.tile_channels)."""
    for number, values in tiles.items():
        write_exr(tmp_path / "{}.{}.exr".format(name, number), values)
    image = bpy.data.images.load(str(tmp_path / "{}.{}.exr".format(name, min(tiles))))
    image.source = "TILED"  # finds the other tiles; the path becomes name.<UDIM>.exr
    image.colorspace_settings.name = "Non-Color"
    if pack:
        image.pack()
    return image


def two_tiles():
    return {1001: smooth_field(RES), 1002: steep_field(RES)}


def test_udim_group_matches_numpy_across_the_tile_edge(fresh, tmp_path):
    """A plane whose UVs span u 0..2 over tiles 1001 and 1002, seen across the tile edge and its far
    edge (v = 1, where no tile 1011 exists): Cycles' traced UV equals numpy's TiledHeightField trace,
    rays that cross u = 1 read the neighbouring tile and rays past v = 1 stay in the tiles."""
    rig = Rig(elevation=30.0, azimuth=45.0, uv_corners=[(0, 0), (2, 0), (2, 1), (0, 1)], scale=(1.0, 0.5, 1.0))
    rig.camera.location.y += 0.3
    rig.uv, rig.cover = rig.uv0()
    rig.v = rig.view()
    image = udim(tmp_path, two_tiles())
    group = api.build_group(method="pom", layers=16, height=image)
    uv, depth = rig.group_output(group, SCALE)
    c = rig.cover
    field = prediction.height_field(image)
    assert isinstance(field, npx.TiledHeightField)
    want = rig.trace("pom", field, SCALE, layers=16)
    stats = npx.error_summary(npx.texel_error(uv[c], want.uv, (RES, RES)))
    assert stats["p99"] <= 0.01, stats
    assert np.percentile(np.abs(depth[c] - want.depth), 99) <= 1e-3
    start = np.floor(rig.uv[c, 0])
    crossed = np.floor(want.uv[:, 0]) != start
    assert crossed.sum() >= 5, "some rays must cross the tile edge u = 1"
    assert (uv[c, 1] > 1.0 - 1e-3).sum() >= 5, "some rays must reach the far edge v = 1 and stop there"
    assert np.all(uv[c] <= np.array([2.0, 1.0])) and np.all(uv[c] >= 0.0)


@pytest.mark.parametrize("pack", (False, True), ids=("files", "packed"))
def test_udim_material_render_matches_numpy_at_tile_edges(fresh, tmp_path, pack):
    """A UDIM material (2 tiles of 64 px, the emission of the height read at the group's UV) rendered
    at 64 px against numpy: the colour TiledHeightField gives at the traced UV, within float noise
    everywhere, the tile edges u = 1 (crossed) and v = 1 (reached, where tile 1011 is missing and an
    unclamped read is magenta: a difference near 1) included."""
    rig = Rig(elevation=30.0, azimuth=45.0, uv_corners=[(0, 0), (2, 0), (2, 1), (0, 1)], scale=(1.0, 0.5, 1.0))
    rig.camera.location.y += 0.3
    rig.uv, rig.cover = rig.uv0()
    rig.v = rig.view()
    tiles = two_tiles()
    image = udim(tmp_path, tiles, pack=pack)
    group = api.build_group(method="pom", layers=16, height=image)

    def material(tree):
        node = tree.nodes.new("ShaderNodeGroup")
        node.node_tree = group
        node.inputs["Scale"].default_value = SCALE
        tree.links.new(tree.nodes.new("ShaderNodeTexCoord").outputs["UV"], node.inputs["UV"])
        tex = tree.nodes.new("ShaderNodeTexImage")
        tex.image = image
        tree.links.new(node.outputs["UV"], tex.inputs["Vector"])
        return tex.outputs["Color"]

    px, _ = rig.show(material)
    c = rig.cover
    want = rig.trace("pom", prediction.height_field(image), SCALE, layers=16)
    colour = npx.TiledHeightField({(0, 0): tiles[1001], (1, 0): tiles[1002]}, (0, 0, 2, 1), convention="DEPTH")
    diff = np.abs(px[c] - colour.unclamped(want.uv)[:, None]).max(axis=1)
    near = 1.5 / RES
    u, v = want.uv[:, 0], want.uv[:, 1]
    edges = (np.abs(u - 1.0) < near) | (v > 1.0 - near) | (u < near) | (v < near) | (u > 2.0 - near)
    assert edges.sum() >= 50, "the view must reach the tile edges"
    assert diff[edges].max() <= 1e-4, diff[edges].max()
    assert np.percentile(diff, 99) <= 1e-4
    assert _magenta(px[c][None]) == 0


def _magenta(px):
    rgb = px[..., :3]
    return int(np.sum((rgb[..., 0] > 0.99) & (rgb[..., 1] < 0.01) & (rgb[..., 2] > 0.99)))


def emit_material(image):
    mat = bpy.data.materials.new("udim")
    nt = mat.node_tree
    nt.nodes.clear()
    tex = nt.nodes.new("ShaderNodeTexImage")
    tex.image = image
    emit = nt.nodes.new("ShaderNodeEmission")
    nt.links.new(tex.outputs["Color"], emit.inputs["Color"])
    nt.links.new(emit.outputs[0], nt.nodes.new("ShaderNodeOutputMaterial").inputs["Surface"])
    return mat, tex


def test_udim_material_renders_no_magenta(fresh, tmp_path):
    """The reported case: a UDIM texture read at the traced UV showed a magenta line along the plane's
    far edge (rays past v = 1 read tile 1011, which does not exist). Now none, and no NaN."""
    scene = fresh
    render.configure(scene, resolution=(64, 64))
    image = udim(tmp_path, {1001: 0.5 + 0.4 * smooth_field(RES) - 0.2, 1002: 0.3 + 0.5 * steep_field(RES)})
    plane = scenes.plane(uv_corners=[(0, 0), (2, 0), (2, 1), (0, 1)], scale=(2.0, 1.0, 1.0))
    scenes.camera(elevation=35.0, distance=5.0)
    mat, tex = emit_material(image)
    plane.data.materials.append(mat)
    flat, _ = render.render_array(scene)
    assert _magenta(flat) == 0
    api.apply(mat, height=tex, method="pom", layers=16, scale=SCALE)
    px, _ = render.render_array(scene)
    assert _magenta(px) == 0
    assert np.isfinite(px).all()
    assert np.abs(px - flat).max() > 0.05, "the parallax must change the render"


def test_udim_library_preview_has_no_magenta(fresh, tmp_path):
    """The preview plane shows the UDIM's tiles (a square centred on the edge of 1001 and 1002), not
    the UVs -1..2 where tiles 1000-1013 are missing, before and after parallax."""
    image = udim(tmp_path, two_tiles())
    mat, tex = emit_material(image)
    assert previews.uv_square(mat) == ((0.5, 0.0), 1.0)
    for parallax in (False, True):
        if parallax:
            api.apply(mat, height=tex, method="pom", layers=8, scale=SCALE)
        pixels = previews.render_preview(mat, "plane", size=48, samples=1)
        assert pixels.shape == (48, 48, 4)
        assert _magenta(pixels) == 0, parallax
        assert np.isfinite(pixels).all()


def test_udim_refusals(fresh, tmp_path):
    holes = udim(tmp_path, {1001: smooth_field(8), 1002: smooth_field(8), 1011: smooth_field(8)}, name="l")
    with pytest.raises(api.ParallaxError, match="1012 missing.*Fill Tile"):
        api.build_group(method="pom", layers=8, height=holes)
    image = udim(tmp_path, two_tiles())
    with pytest.raises(api.ParallaxError, match="cone.*UDIM.*pom, relief or secant"):
        api.build_group(method="cone", layers=8, height=image)
    movie = bpy.data.images.load(str(tmp_path / "h.1001.exr"), check_existing=False)
    movie.source = "MOVIE"
    with pytest.raises(api.ParallaxError, match="movie.*image sequence"):
        api.build_group(method="pom", layers=8, height=movie)


FRAMES = {1: smooth_field(RES), 2: steep_field(RES), 3: 1.0 - smooth_field(RES)}
START, OFFSET = 10, 1  # scene frame 10 shows file 2, frame 11 file 3 (Blender's frame mapping)


def sequence(tmp_path):
    for number, values in FRAMES.items():
        write_exr(tmp_path / "s_{:04d}.exr".format(number), values)
    image = bpy.data.images.load(str(tmp_path / "s_0001.exr"))
    image.source = "SEQUENCE"
    image.colorspace_settings.name = "Non-Color"
    return image


def sequence_texture(mat, image):
    tex = mat.node_tree.nodes.new("ShaderNodeTexImage")
    tex.image = image
    user = tex.image_user
    user.frame_duration, user.frame_start, user.frame_offset = len(FRAMES), START, OFFSET
    return tex


def test_sequence_traces_the_frame_the_render_shows(fresh, tmp_path):
    """The group's own Image Textures follow the user's frame mapping: at two frames Cycles' traced UV
    equals numpy's on the file that frame shows (sequence_frame), which the old group (always file 1)
    and a 'has no pixels' refusal both missed."""
    rig = Rig(elevation=35.0)
    rig.uv, rig.cover = rig.uv0()
    rig.v = rig.view()
    image = sequence(tmp_path)
    tex = sequence_texture(bpy.data.materials.new("seq"), image)
    group = api.build_group(method="pom", layers=16, height=tex)
    c = rig.cover
    for frame, number in ((START, 2), (START + 1, 3)):
        rig.scene.frame_set(frame)
        assert prediction.sequence_frame(image, rig.scene) == number
        uv, _ = rig.group_output(group, SCALE)
        field = prediction.height_field(image, frame=number)
        np.testing.assert_array_equal(field.values, np.asarray(FRAMES[number], np.float32))
        want = rig.trace("pom", field, SCALE, layers=16)
        stats = npx.error_summary(npx.texel_error(uv[c], want.uv, (RES, RES)))
        assert stats["p99"] <= 0.01, (frame, stats)
        other = rig.trace("pom", npx.HeightField(FRAMES[1]), SCALE, layers=16)
        assert npx.error_summary(npx.texel_error(uv[c], other.uv, (RES, RES)))["mean"] > 0.05


def test_sequence_refusals(fresh, tmp_path):
    image = sequence(tmp_path)
    mat = bpy.data.materials.new("seq")
    with pytest.raises(api.ParallaxError, match="no Image Texture shows.*Image Texture node"):
        api.build_group(method="pom", layers=8, height=image)  # a bare image: no frame mapping to follow
    tex = sequence_texture(mat, image)
    assert api.build_group(method="pom", layers=8, height=image) is not None  # the one texture's mapping
    with pytest.raises(api.ParallaxError, match="cone.*sequence.*pom, relief or secant"):
        api.build_group(method="cone", layers=8, height=tex)
    tex.image_user.frame_offset = 10  # the first frame now reads s_0011.exr
    with pytest.raises(api.ParallaxError, match="s_0011.exr.*does not exist.*Offset"):
        api.build_group(method="pom", layers=8, height=tex)


@pytest.mark.parametrize("cyclic", (False, True), ids=("clamped", "cyclic"))
def test_frame_mapping_matches_blender(fresh, tmp_path, cyclic):
    """image_files.frame_number picks the file Cycles renders, in range, before and after it."""
    for number in range(1, 7):
        write_exr(tmp_path / "c_{:04d}.exr".format(number), np.full((2, 2), number / 8.0))
    image = bpy.data.images.load(str(tmp_path / "c_0001.exr"))
    image.source = "SEQUENCE"
    image.colorspace_settings.name = "Non-Color"
    render.configure(fresh, resolution=(4, 4))
    plane = scenes.plane()
    scenes.camera(elevation=90.0, distance=2.0, ortho_scale=1.0)
    mat, tex = emit_material(image)
    plane.data.materials.append(mat)
    user = tex.image_user
    user.frame_duration, user.frame_start, user.frame_offset, user.use_cyclic = 3, 10, 1, cyclic
    for frame in (8, 9, 10, 12, 13, 15):
        fresh.frame_set(frame)
        px, _ = render.render_array(fresh)
        shown = round(float(px[2, 2, 0]) * 8.0)
        assert prediction.sequence_frame(image, fresh) == shown, frame
