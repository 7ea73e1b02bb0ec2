"""One version: pyproject.toml's and blender_manifest.toml's (the extension's) agree, so the zip
`make package` names and the package metadata never drift apart."""

import os
import tomllib

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _toml(name):
    with open(os.path.join(ROOT, name), "rb") as f:
        return tomllib.load(f)


def test_pyproject_and_manifest_versions_agree():
    project = _toml("pyproject.toml")["project"]["version"]
    manifest = _toml("blender_manifest.toml")["version"]
    assert project == manifest, (
        "pyproject.toml says {} and blender_manifest.toml says {}: set both to the release's version".format(
            project, manifest
        )
    )
