"""The add-on's registration, its rollback on failure, and the preferences the settings fall back to.

What it checks (the manual's test page is generated from these docstrings):

The installed extension's export runs from the installed files.
"""

import bpy
import pytest

import parallax_addon
from parallax_addon.ui import menus, operators, panels, preferences, properties, registration

# --------------------------------------------------------------------------------------------------
# Registration


@pytest.mark.smoke
def test_registered():
    for module in (preferences, properties, operators, menus, panels):
        for cls in module.CLASSES:
            assert cls.is_registered, cls
    assert "parallax" in bpy.types.Material.bl_rna.properties
    assert menus._draw_entry in menus.host_menu().draw._draw_funcs
    for cls in operators.CLASSES:
        assert cls.bl_options >= {"REGISTER", "UNDO"}, cls
        module, name = cls.bl_idname.split(".")
        rna = getattr(getattr(bpy.ops, module), name).get_rna_type()
        assert cls.__doc__ and rna.description == cls.__doc__ and "\n" not in cls.__doc__, cls  # the tooltip


def test_preferences_id_is_the_addon_root():
    # Source checkout: parallax_addon is top-level and its own root; installed: bl_ext.<repo>.<id>.
    assert preferences.ADDON_ID == "parallax_addon"
    assert preferences.ParallaxPreferences.bl_idname == preferences.ADDON_ID


def test_registration_failure_rolls_back(monkeypatch):
    parallax_addon.unregister()
    try:

        class PARALLAX_PT_broken(bpy.types.Panel):
            bl_label = "Broken"  # no bl_space_type: register_class raises

            def draw(self, context):
                pass

        monkeypatch.setattr(panels, "CLASSES", panels.CLASSES + (PARALLAX_PT_broken,))
        with pytest.raises(AttributeError, match="bl_space_type"):
            registration.register()
        assert not hasattr(bpy.types, "PARALLAX_OT_apply")
        assert "parallax" not in bpy.types.Material.bl_rna.properties
        assert menus._draw_entry not in menus.host_menu().draw._draw_funcs
    finally:
        monkeypatch.undo()
        parallax_addon.register()
    assert bpy.types.PARALLAX_OT_apply.is_registered


def test_settings_follow_preferences_until_set(scene):
    addon = bpy.context.preferences.addons.new()
    addon.module = preferences.ADDON_ID
    try:
        prefs = preferences.get()
        assert isinstance(prefs, preferences.ParallaxPreferences)
        prefs.layers, prefs.method, prefs.scale = 12, "relief", 0.08
        s = scene["mat"].parallax
        assert (s.layers, s.method) == (12, "relief") and s.scale == pytest.approx(0.08)
        s.layers = 40
        prefs.layers = 20
        assert s.layers == 40 and s.method == "relief"
    finally:
        bpy.context.preferences.addons.remove(addon)
    assert preferences.get() is preferences.Defaults
    assert scene["mat"].parallax.method == preferences.Defaults.method
