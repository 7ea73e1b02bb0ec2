"""Checks of the engine files with the engines' own tools: the Khronos glTF validator (npm, installed
under .node/ by `make test`, or on first use) and a Godot resource parser (godot-parser, requirements.txt). Shared by
test_engines.py and test_library.py. godot_parser is imported where it is used: the LTS smoke runs (bpy,
numpy and pytest only) collect these modules too."""

import fcntl
import json
import shutil
import struct
import subprocess
import warnings
import zlib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
GLTF_VALIDATOR = "gltf-validator@2.0.0-dev.3.10"  # pinned: its report format is what the tests read
NODE_DIR = ROOT / ".node"  # ignored by git; tests/gltf_validate.js loads the validator from here
NODE_STAMP = NODE_DIR / (".installed-" + GLTF_VALIDATOR)


def install_validator():
    """Install the pinned validator under .node/ with npm unless the stamp says it is there (the stamp
    names the version, so later runs need no network and a new pin reinstalls). Returns node's path;
    raises RuntimeError naming what is missing. `make test` runs it first, so CI cannot skip."""
    node, npm = shutil.which("node"), shutil.which("npm")
    if node is None or (npm is None and not NODE_STAMP.is_file()):
        raise RuntimeError(
            "{} is missing: install node and npm (the Khronos glTF validator, {}, runs on node)".format(
                "node" if node is None else "npm", GLTF_VALIDATOR
            )
        )
    if NODE_STAMP.is_file():
        return node
    NODE_DIR.mkdir(exist_ok=True)
    with open(NODE_DIR / ".lock", "w") as lock:  # two processes on one checkout install once
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not NODE_STAMP.is_file():
            cmd = [npm, "install", "--prefix", str(NODE_DIR), "--no-audit", "--no-fund", "--save-exact", GLTF_VALIDATOR]
            run = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
            if run.returncode != 0:
                raise RuntimeError("{} failed:\n{}".format(" ".join(cmd), run.stderr[-3000:]))
            NODE_STAMP.touch()
    return node


def ensure_validator():
    """node's path, the validator installed (`make test` does it first; a bare `pytest` installs it here).
    Skips, with the reason (pytest -ra prints it), only where node is absent; a failed install fails."""
    if shutil.which("node") is None:
        pytest.skip("node is not installed: the Khronos glTF validator ({}) runs on node".format(GLTF_VALIDATOR))
    try:
        return install_validator()
    except RuntimeError as error:
        pytest.fail(str(error))


def png(path, size=4):
    """A small grey PNG (8-bit greyscale), written without dependencies."""

    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    rows = b"".join(b"\x00" + bytes(range(0, 256, 256 // size))[:size] for _ in range(size))
    head = struct.pack(">IIBBBBB", size, size, 8, 0, 0, 0, 0)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(
        b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", head) + chunk(b"IDAT", zlib.compress(rows)) + chunk(b"IEND", b"")
    )


def gltf_report(document, where):
    """The Khronos validator's report on a document written at `where` (its images resolve from there)."""
    node = ensure_validator()
    where.parent.mkdir(parents=True, exist_ok=True)
    where.write_text(json.dumps(document, indent=2))
    run = subprocess.run(
        [node, str(ROOT / "tests" / "gltf_validate.js"), str(where)], capture_output=True, text=True, timeout=120
    )
    assert run.returncode == 0, run.stderr
    return json.loads(run.stdout)


def check_texture_info(info, document):
    """The draft's heightTexture is a textureInfo (glTF 2.0 textureInfo.schema.json): `index` (required,
    an integer into textures) and an optional `texCoord` >= 0. The validator cannot look inside a draft
    extension (UNSUPPORTED_EXTENSION, information), so this part is checked here."""
    assert set(info) <= {"index", "texCoord", "extensions", "extras"}
    assert isinstance(info["index"], int) and 0 <= info["index"] < len(document["textures"])
    assert isinstance(info.get("texCoord", 0), int) and info.get("texCoord", 0) >= 0


# StandardMaterial3D's Height group as BaseMaterial3D::_bind_methods declares it (material.cpp).
GODOT_HEIGHT_GROUP = {
    "heightmap_enabled": bool,
    "heightmap_scale": float,
    "heightmap_deep_parallax": bool,
    "heightmap_min_layers": int,
    "heightmap_max_layers": int,
    "heightmap_flip_tangent": bool,
    "heightmap_flip_binormal": bool,
    "heightmap_texture": "ExtResource",  # godot_parser.ExtResource
    "heightmap_flip_texture": bool,
}


def import_godot_parser():
    """godot_parser, imported here: the LTS smoke venvs collect these modules without it. Its calls to
    pyparsing's old names warn on every parse (godot-parser 0.1.7); those warnings are not ours."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        import godot_parser
    return godot_parser


def parse_tres(text):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        return import_godot_parser().parse(text)


def check_tres(text):
    """Parse a .tres with godot_parser and check it is a StandardMaterial3D whose every property is a
    Height-group property (or the resource's name) of the right type, its texture the ext_resource."""
    godot_parser = import_godot_parser()
    types = dict(GODOT_HEIGHT_GROUP, heightmap_texture=godot_parser.ExtResource)
    resource = parse_tres(text)
    sections = resource.get_sections()
    assert sections[0].header.name == "gd_resource"
    assert sections[0].header["type"] == "StandardMaterial3D" and sections[0].header["format"] == 3
    ext = {s.header["id"]: s.header for s in sections if s.header.name == "ext_resource"}
    (body,) = [s for s in sections if s.header.name == "resource"]
    for key, value in body.properties.items():
        assert key in GODOT_HEIGHT_GROUP or key == "resource_name", key
        if key in types:
            want = types[key]
            assert isinstance(value, want) and (want is not int or not isinstance(value, bool)), (key, value)
    texture = ext[body.properties["heightmap_texture"].id]
    assert texture["type"] == "Texture2D"
    return body.properties, texture["path"]


if __name__ == "__main__":  # `make test`: python tests/engine_checks.py install-validator
    import sys

    if sys.argv[1:] != ["install-validator"]:
        sys.exit("usage: python tests/engine_checks.py install-validator")
    try:
        print("glTF validator:", GLTF_VALIDATOR, "under", NODE_DIR, "(node", install_validator() + ")", file=sys.stderr)
    except RuntimeError as error:
        sys.exit("make test: " + str(error))
