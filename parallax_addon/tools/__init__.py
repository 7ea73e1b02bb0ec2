"""Pipeline commands that run on a user's .blend files (`python -m parallax_addon <command>`, or under a
Blender binary with `-P`). They ship with the extension."""
