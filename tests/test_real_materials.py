"""Real materials (issue 17): every layout of tests/layouts.py (Node Wrangler, Poly Haven, blender-mcp,
BlenderKit and the issue's variants) and every material with a Displacement node in the real Poly Haven
files of tests/data, through the batch command with no hints, in this process (so the file it applied
to stays open):

- the status, exit code and reason EXPECTED states per row (rows waiting for another branch say so);
  detection never offers another map (roughness, a checker) as the height;
- applied: every texture that read the shared vector reads the parallax's, the shading a Bump or a
  Bump-mode Displacement gave the surface comes from the parallax, true displacement switches on and
  off, and api.remove() restores the material exactly (a deep dump of nodes, links and values);
  failed or skipped: the material is exactly as it was;
- applied: 64 px, 1 sample renders (tests/real_renders.py). With a Displacement node, the albedo (as
  emission) flat and with the batch's parallax against the file's own Displacement as true
  displacement: the parallax error at most half the flat error. Always: the lit render with parallax
  differs from the flat one where the relief is (where the reference moves the albedo); switched to
  true displacement (api.use_true_displacement), the output renders the file's own Displacement.
- `--height` on a Node Wrangler file: the user's Displacement does not stay linked.
"""

import glob
import json
import os
import re

import bpy
import layouts
import numpy as np
import pytest
import real_renders

from parallax_addon import api
from parallax_addon.api import record
from parallax_addon.tools import batch as batch_tool

DATA = os.path.join(os.path.dirname(os.path.abspath(__file__)), "data")
REAL = sorted(glob.glob(os.path.join(DATA, "*", "*.blend")))
RES = 64
RATIO = 0.5

# What the batch does with each layout and real file on this branch: (status, a regex the reason must
# match, why). "applied" and "skipped" exit 0, "failed" exits 1 and leaves the material exactly as it
# was. Rows marked "flip" wait for another branch; when it lands, set them to what it does (the test
# fails until then, in either direction: no xfail hides a pass). Applied rows are rendered.
APPLIED = ("applied", None, "traced")
EXPECTED = {
    "control": APPLIED,
    "node_wrangler": APPLIED,
    "node_wrangler_bump_only": ("applied", None, "the Bump of the height gives way to the relief's normal"),
    "polyhaven": APPLIED,
    "polyhaven_reroute_rough": APPLIED,
    "polyhaven_mcp": APPLIED,
    "blenderkit": APPLIED,
    "identity_mapping": APPLIED,
    "mapping_rotated": APPLIED,
    "uv_map_node": APPLIED,
    "uv_map_node_mapping": APPLIED,
    "bump_and_displacement": APPLIED,
    "displacement_bump_mode": APPLIED,
    "displacement_both_mode": APPLIED,
    "udim": APPLIED,
    "generated_flat": ("applied", r"traced on Generated coordinates", "one planar trace (api/projection.py)"),
    "object_flat": ("applied", r"traced on Object coordinates", "one planar trace, with the relief's offset"),
    "box_projection": ("applied", r"in Box projection \(three traces\)", "three traces, Box-blended"),
    "sequence": ("applied", None, "traced at the scene's frame (2)"),
    "attribute_uv": ("failed", r"'Attribute' > Vector, and the add-on cannot follow an? Attribute node", "refused"),
    "attribute_example": (
        "failed",
        r"cannot follow an? Attribute node",
        "refused; the roughness checker is no candidate",
    ),
    "attribute_example_no_height": ("skipped", r"^no Displacement node", "no height: the checker feeds Roughness"),
    "window": ("failed", r"'Texture Coordinate' > Window, and screen coordinates move with the camera", "refused"),
    "reflection": ("failed", r"'Texture Coordinate' > Reflection, and a reflection direction changes", "refused"),
    "vector_math": ("failed", r"'Vector Math(\.\d+)?' > Vector, and its second operand is linked", "refused"),
    "no_height": ("skipped", r"^no Displacement node", "no height at all"),
    "height_ramp": ("applied", r"through Color Ramp$", "traced as a generated height group"),
    "height_math": ("applied", r"through Math$", "traced as a generated height group"),
    "height_map_range": ("applied", r"through Map Range$", "traced as a generated height group"),
    "height_invert": ("applied", r"through Invert Color$", "traced as a generated height group"),
    "height_clamp": ("applied", r"through Clamp$", "traced as a generated height group"),
    "height_procedural": ("failed", r"reads 'Noise Texture' \(Noise Texture\), a procedural texture", "refused"),
    "height_separate": ("applied", None, "a channel through Separate Color is read as the height"),
    "file:gray_rocks_1k": APPLIED,
    "file:sand_01_1k": APPLIED,
}


def real_key(path):
    return "file:" + os.path.splitext(os.path.basename(path))[0]


def test_the_table_covers_every_layout_and_file():
    assert sorted(EXPECTED) == sorted(layouts.NAMES + [real_key(p) for p in REAL])


# --------------------------------------------------------------------------------------------------
# A deep dump of a material: what remove() must give back


_SKIP = {"rna_type", "select", "is_active_output", "dimensions", "internal_links", "bl_rna"}


def _plain(value, depth):
    if isinstance(value, (bool, int, float, str)) or value is None:
        return value
    if isinstance(value, bpy.types.ID):
        return "ID:" + value.name
    if isinstance(value, (bpy.types.Node, bpy.types.NodeSocket)):
        return "node:" + value.name
    if isinstance(value, bpy.types.bpy_struct):  # a ColorRamp, an ImageUser, a mapping: every setting
        return _struct(value, depth - 1) if depth > 0 else type(value).__name__
    try:
        return [_plain(v, depth) for v in value]
    except TypeError:
        return repr(value)


def _struct(struct, depth=3):
    out = {}
    for prop in struct.bl_rna.properties:
        if prop.identifier in _SKIP:
            continue
        value = getattr(struct, prop.identifier)
        if prop.type == "COLLECTION":
            if prop.identifier in ("inputs", "outputs"):
                value = [
                    (s.identifier, s.is_linked, s.hide, _plain(getattr(s, "default_value", None), 0)) for s in value
                ]
            else:
                value = [_plain(v, depth) for v in value] if depth > 0 else len(value)
        else:
            value = _plain(value, depth)
        out[prop.identifier] = value
    return out


def dump(material):
    """Every node's settings (nested ones too: ramp elements, image users), sockets, links, the
    material's displacement method and custom properties."""
    tree = material.node_tree
    links = sorted(
        (k.from_node.name, k.from_socket.identifier, k.to_node.name, k.to_socket.identifier, k.is_muted)
        for k in tree.links
    )
    return {
        "nodes": {n.name: _struct(n) for n in tree.nodes},
        "links": links,
        "displacement_method": material.displacement_method,
        "props": sorted(material.keys()),
    }


# --------------------------------------------------------------------------------------------------
# Checks


def run_batch(path, out, *hints):
    """The batch command on one file (no hints unless given); (exit status, the file's report entry)."""
    code = batch_tool.main([str(path), "--out", str(out), "--quiet", *hints])
    with open(os.path.join(str(out), "report.json")) as f:
        entry = json.load(f)["files"][0]
    # batch works on each file in a child process: what it did is in the saved output, read it back
    if entry.get("saved"):
        bpy.ops.wm.open_mainfile(filepath=entry["output"], load_ui=False, use_scripts=False)
    return code, entry


def upstream(socket, seen=None):
    """Names of every node whose output reaches `socket` (through any chain of links)."""
    seen = set() if seen is None else seen
    for link in socket.links:
        node = link.from_node
        if node.name not in seen:
            seen.add(node.name)
            for inner in node.inputs:
                upstream(inner, seen)
    return seen


def reads_parallax(material, socket):
    node = api.parallax_node(material)
    return node is not None and node.name in upstream(socket)


def check_status(expected, code, row):
    status, pattern, why = expected
    assert (row["status"], code) == (status, 0 if status != "failed" else 1), "expected {} ({}): {}".format(
        status, why, row
    )
    if pattern is not None:
        assert re.search(pattern, row.get("reason", "")), "the reason should match {!r}: {!r}".format(
            pattern, row.get("reason")
        )


def check_candidates(row, height):
    """Detection never offers another map (roughness, AO, a checker...) as the height."""
    assert set(row.get("candidates", [])) <= ({height} if height else set()), row


def check_applied(material, roles):
    """What an applied material must show (the shared vector, the shading, true displacement)."""
    tree = material.node_tree
    assert api.has_record(material) and api.parallax_node(material) is not None
    albedo = tree.nodes[roles["albedo"]]
    if api.settings(material)["projection"] == "BOX":  # its reads go to three Flat copies on the traces
        readers = [link.to_socket for out in albedo.outputs for link in out.links]
        assert not readers, "a Box albedo's readers read the blend of its traced copies: {}".format(readers)
        bsdf_color = tree.nodes[roles["principled"]].inputs["Base Color"]
        assert reads_parallax(material, bsdf_color), "the albedo's blend does not read the traces"
    else:
        assert reads_parallax(material, albedo.inputs["Vector"]), "the albedo texture still reads the flat vector"
    bsdf = tree.nodes[roles["principled"]]
    shaded = "bump" in roles or ("displacement" in roles and material.displacement_method in ("BUMP", "BOTH"))
    if shaded:  # the relief shaded the surface: the parallax must shade it now
        assert reads_parallax(material, bsdf.inputs["Normal"]), "the shading normal ignores the parallax"
    if "displacement" in roles:
        api.use_true_displacement(material, True)
        assert material.displacement_method in ("DISPLACEMENT", "BOTH")
        api.use_true_displacement(material, False)


def check_removed(material, before):
    api.remove(material)
    assert not api.has_record(material)
    assert dump(material) == before


def check_renders(path, output, material, frame=None):
    """Albedo against the file's own true displacement (when it has a Displacement node); the lit
    render, which must show the relief. Returns the measures and (in "keep") the renders."""
    keep = {}
    got = real_renders.measure(path, output, material, resolution=RES, frame=frame, lit_reference=False, keep=keep)
    if got["flat_error"] is not None:
        assert got["flat_error"] > 0.002, "the relief should move the albedo visibly: {}".format(got)
        assert got["parallax_error"] <= RATIO * got["flat_error"], got
    assert got["lit_change"] > real_renders.LIT_CHANGED, "the lit render hides the parallax: {}".format(got)
    return dict(got, keep=keep)


def check_true_displacement(output, material, folder, renders, frame=None, tile_edges=False):
    """The batch's output with api.use_true_displacement on renders the file's own Displacement (the
    `renders` check_renders kept): the add-on's Displacement samples the height where the user's did
    (the mapped, tiled UV). `tile_edges` (a UDIM): the add-on clamps its reads into the tiles' rectangle,
    where the user's Displacement (Repeat) wraps, so they may differ in a band along the rectangle's
    border (measured: the plane's near edge, rows 48-54 of 64, 0.8% of the frame), nowhere else."""
    real_renders.open_file(output)
    api.use_true_displacement(bpy.data.materials[material], True)
    switched = os.path.join(str(folder), "true_displacement.blend")
    bpy.ops.wm.save_as_mainfile(filepath=switched, check_existing=False)
    true = real_renders.render_file(switched, material, "reference", RES, frame=frame)
    ref, flat = renders["reference"], renders["albedo"]
    if tile_edges:
        differs = np.abs(true - ref).mean(axis=-1) > real_renders.RELIEF
        assert differs.mean() <= 0.02, "true displacement differs beyond the tile edges: {}".format(differs.mean())
        band = differs.any(axis=1)  # the rows the border crosses
        true, ref, flat = true[~band], ref[~band], flat[~band]
    assert real_renders.error(true, ref) <= 0.05 * real_renders.error(flat, ref)


# --------------------------------------------------------------------------------------------------
# The layouts and the real files


@pytest.mark.parametrize("name", layouts.NAMES)
def test_layout_through_batch(name, fresh, tmp_path):
    layout = layouts.build(name, tmp_path / "maps", resolution=RES)
    path = layouts.save(tmp_path / (name + ".blend"))
    before = dump(bpy.data.materials[layout.material])
    code, entry = run_batch(path, tmp_path / "out")
    row = next(m for m in entry["materials"] if m["material"] == layout.material)
    check_status(EXPECTED[name], code, row)
    material = bpy.data.materials[layout.material]
    height = layout.nodes.get("height")
    check_candidates(row, height and material.node_tree.nodes[height].image.name)
    if row["status"] != "applied":  # refused or skipped: nothing changed
        assert not record.has_record(material)
        assert dump(material) == before
        return
    check_applied(material, layout.nodes)
    check_removed(material, before)
    got = check_renders(path, entry["output"], layout.material, layout.frame)
    if "displacement" in layout.nodes:
        tiled = any(i.source == "TILED" for i in bpy.data.images)
        check_true_displacement(entry["output"], layout.material, tmp_path, got["keep"], layout.frame, tiled)


@pytest.mark.parametrize("path", REAL, ids=[real_key(p) for p in REAL])
def test_real_file_through_batch(path, fresh, tmp_path):
    real_renders.open_file(path)
    names = [m.name for m in bpy.data.materials if m.node_tree is not None and api.has_displacement_node(m)]
    assert names, "the real file should have a material with a Displacement node"
    before = {name: dump(bpy.data.materials[name]) for name in names}
    code, entry = run_batch(path, tmp_path / "out")
    rows = {m["material"]: m for m in entry["materials"]}
    for name in names:
        check_status(EXPECTED[real_key(path)], code, rows[name])
    for name in names:
        material = bpy.data.materials[name]
        tree = material.node_tree
        roles = {"albedo": real_renders.base_colour_socket(tree).node.name, "displacement": "Displacement"}
        roles["principled"] = next(n.name for n in tree.nodes if n.bl_idname == "ShaderNodeBsdfPrincipled")
        check_applied(material, roles)
        check_removed(material, before[name])
    for name in names:
        got = check_renders(path, entry["output"], name)
        check_true_displacement(entry["output"], name, tmp_path, got["keep"])


@pytest.mark.parametrize(
    "name, image",
    [
        ("node_wrangler", "nw_bricks_disp_1k.exr"),
        ("node_wrangler", "nw_bricks_ao_1k.png"),
        ("height_ramp", "ctl_disp_1k.exr"),  # the "--height ignores the ramp"
    ],
)
def test_height_option_leaves_no_displacement_linked(name, image, fresh, tmp_path):
    """`--height` is for materials detection finds no height in: on a Node Wrangler file (or a height
    through a Color Ramp) the Displacement node's height wins (also over an image that is no height),
    and the Displacement is unlinked in Bump mode, as without the option (linked, its bump would shade
    the flat UV's relief)."""
    layout = layouts.build(name, tmp_path / "maps", resolution=RES)
    path = layouts.save(tmp_path / (name + ".blend"))
    code, entry = run_batch(path, tmp_path / "out", "--height", image)
    row = entry["materials"][0]
    assert (code, row["status"], row["height_found"]) == (0, "applied", "displacement"), row
    if name == "node_wrangler":
        assert row["settings"]["height"] == "nw_bricks_disp_1k.exr"
    real_renders.open_file(entry["output"])
    material = bpy.data.materials[layout.material]
    assert material.displacement_method == "BUMP"
    output = material.node_tree.nodes["Material Output"]
    assert not output.inputs["Displacement"].is_linked, "the user's Displacement stayed linked"
    assert reads_parallax(material, material.node_tree.nodes[layout.nodes["principled"]].inputs["Normal"])
