"""The Blender UI: registration, operators, panels, the Add menu, per-material settings, preferences and
the camera-view error prediction. Every operator calls the scripting API (parallax_addon.api)."""
