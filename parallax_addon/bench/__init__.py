"""The demo and the benchmark: `python -m parallax_addon demo|bench|bench-build` from a source checkout.

They load the repository's assets/ and write plots with matplotlib, so they are not part of the
installed extension (blender_manifest.toml excludes this folder)."""
