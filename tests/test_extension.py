"""The built extension: `make package`'s zip installs into a local repository with bpy, enables as
bl_ext.<repo>.parallax_mapping, and its operators apply and remove parallax on a material exactly.

What it checks (the manual's test page is generated from these docstrings):

The installed extension's export runs from the installed files.

`tests/ui/` (registration, panels, operators, prediction, reads) and `test_extension.py`: reads on a file
saved by an older group version change no ID, and its load handler upgrades such groups; the panels' controls
are bound to real properties; the operators through `bpy.ops`; Apply then Remove restores the snapshot; the
packaged zip installs and works, and holds exactly what this README says it ships.
"""

import importlib.util
import os
import shutil
import sys
import tempfile

import bpy
import numpy as np
import pytest

from parallax_addon import scenes, snapshot

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
REPO = "px_ext_test"
PKG = "parallax_mapping"
MODULE = f"bl_ext.{REPO}.{PKG}"


def _package_script():
    spec = importlib.util.spec_from_file_location("px_package", os.path.join(ROOT, "scripts", "package.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def installed():
    import addon_utils  # importable once bpy is: Blender's script modules

    assert not hasattr(bpy.types, "PARALLAX_OT_apply"), "the source add-on is still registered"
    scenes.reset()
    tmp = tempfile.mkdtemp(prefix="px_ext_")
    repo = None
    try:
        zip_path = _package_script().build(os.path.join(tmp, "dist"))
        repo = bpy.context.preferences.extensions.repos.new(
            name="Parallax test", module=REPO, custom_directory=os.path.join(tmp, "repo"), source="USER"
        )
        # Returns FINISHED even when it failed: check the add-on itself.
        bpy.ops.extensions.package_install_files(repo=REPO, filepath=zip_path, enable_on_install=True)
        yield zip_path
    finally:
        if addon_utils.check(MODULE)[1]:
            addon_utils.disable(MODULE, default_set=True)
        if repo is not None:
            bpy.context.preferences.extensions.repos.remove(repo)
        for name in [n for n in sys.modules if n == f"bl_ext.{REPO}" or n.startswith(f"bl_ext.{REPO}.")]:
            del sys.modules[name]
        shutil.rmtree(tmp, ignore_errors=True)
    assert not hasattr(bpy.types, "PARALLAX_OT_apply")
    assert "parallax" not in bpy.types.Material.bl_rna.properties


@pytest.mark.smoke
def test_zip_layout(installed):
    import zipfile

    names = zipfile.ZipFile(installed).namelist()
    for required in (
        "__init__.py",
        "blender_manifest.toml",
        "parallax_addon/api/__init__.py",
        "node_groups/methods.py",
    ):
        assert required in names
    assert not [n for n in names if n.startswith(("tests/", "scripts/", ".venv/", ".git/")) or "__pycache__" in n]
    package = _package_script()
    assert {n for n in names if not n.endswith("/")} == package.expected_files()
    assert not [n for n in names if n.startswith("parallax_addon/bench/")], "the demo and bench stay in the checkout"
    # The manual's install page says what the zip ships, in the words of scripts/package.py.
    with open(os.path.join(ROOT, "docs", "guide", "install.md")) as fh:
        readme = fh.read()
    shipped = ", ".join(f"`{p}`" for p in package.SHIPPED)
    assert f"The zip ships {shipped}, less {', '.join(f'`{p}`' for p in package.SHIPPED_EXCEPT)}" in readme


@pytest.mark.smoke
def test_installed_extension_applies_and_removes(installed):
    import addon_utils

    assert addon_utils.check(MODULE) == (True, True), f"{MODULE} did not install or enable"
    assert bpy.types.PARALLAX_OT_apply.__module__.startswith(MODULE + ".parallax_addon")
    prefs = bpy.context.preferences.addons[MODULE].preferences
    assert type(prefs).bl_idname == MODULE and prefs.layers == 32 and prefs.units == "UV"
    assert bpy.types.PARALLAX_OT_true_displacement.__module__.startswith(MODULE + ".parallax_addon")

    obj = scenes.plane()
    yy, xx = np.mgrid[0:32, 0:32] / 32
    image = scenes.float_image("ext_height", (0.5 + 0.4 * np.sin(xx * 12.0) * np.cos(yy * 9.0)).astype(np.float32))
    mat = bpy.data.materials.new("ExtMat")
    if bpy.app.version < (5, 0, 0):
        mat.use_nodes = True
    tex = mat.node_tree.nodes.new("ShaderNodeTexImage")
    tex.image = image
    mat.node_tree.links.new(tex.outputs["Color"], mat.node_tree.nodes["Principled BSDF"].inputs["Base Color"])
    obj.data.materials.append(mat)
    scenes.camera()
    before = snapshot.snapshot(mat)

    with bpy.context.temp_override(object=obj, active_object=obj, selected_objects=[obj], material=mat):
        mat.parallax.layers = 16
        assert bpy.ops.parallax.apply() == {"FINISHED"}
        group = mat.node_tree.nodes["Parallax"].node_tree
        assert group["px_kind"] == "parallax" and '"layers": 16' in group["px_settings"]
        assert bpy.ops.parallax.remove() == {"FINISHED"}
    assert snapshot.snapshot(mat) == before
    assert not [g for g in bpy.data.node_groups if g.get("px_kind")]


def test_installed_extension_exports_a_library(installed, tmp_path):
    """The export operator of the installed extension runs the library command from the installed
    files (imported by their folder in a second process), not from the source checkout."""
    obj = scenes.plane()
    image = scenes.float_image("ext_height", np.full((8, 8), 0.5, np.float32))
    mat = bpy.data.materials.new("ExtLib")
    tex = mat.node_tree.nodes.new("ShaderNodeTexImage")
    tex.image = image
    mat.node_tree.links.new(tex.outputs["Color"], mat.node_tree.nodes["Principled BSDF"].inputs["Base Color"])
    obj.data.materials.append(mat)
    with bpy.context.temp_override(object=obj, active_object=obj, selected_objects=[obj], material=mat):
        assert bpy.ops.parallax.apply() == {"FINISHED"}
        exporter = sys.modules[bpy.types.PARALLAX_OT_export_library.__module__]
        assert exporter.library_export._command([])[-1].count("parallax_mapping.parallax_addon.__main__") == 1
        out = tmp_path / "lib"
        assert bpy.ops.parallax.export_library(directory=str(out), preview="none") == {"FINISHED"}
    with bpy.data.libraries.load(str(out / "untitled.blend"), assets_only=True) as (src, _dst):
        assert list(src.materials) == ["ExtLib"]
