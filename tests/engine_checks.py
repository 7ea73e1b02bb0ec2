"""Checks of the engine files with the engines' own tools: the Khronos glTF validator (npm, installed
under .node/ on first use) and a Godot resource parser (godot-parser, requirements.txt). Shared by
test_engines.py and test_library.py. godot_parser is imported where it is used: the LTS smoke runs (bpy,
numpy and pytest only) collect these modules too."""

import fcntl
import json
import shutil
import struct
import subprocess
import zlib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
GLTF_VALIDATOR = "gltf-validator@2.0.0-dev.3.10"  # pinned: its report format is what the tests read
NODE_DIR = ROOT / ".node"  # ignored by git; tests/gltf_validate.js loads the validator from here
NODE_STAMP = NODE_DIR / (".installed-" + GLTF_VALIDATOR)


def ensure_validator():
    """The path of node, with the pinned validator installed under .node/. Installs it with npm on first
    use (then cached: the stamp names the version, so later runs need no network and a new pin
    reinstalls). Skips, with the reason, only where node is absent; a failed install fails the test."""
    node = shutil.which("node")
    if node is None:
        pytest.skip("node is not installed: the Khronos glTF validator ({}) runs on node".format(GLTF_VALIDATOR))
    if NODE_STAMP.is_file():
        return node
    npm = shutil.which("npm")
    assert npm, "node is installed but npm is not: install npm to fetch {}".format(GLTF_VALIDATOR)
    NODE_DIR.mkdir(exist_ok=True)
    with open(NODE_DIR / ".lock", "w") as lock:  # two pytest processes on one checkout install once
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not NODE_STAMP.is_file():
            cmd = [npm, "install", "--prefix", str(NODE_DIR), "--no-audit", "--no-fund", GLTF_VALIDATOR]
            run = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
            assert run.returncode == 0, "{} failed:\n{}".format(" ".join(cmd), run.stderr[-3000:])
            NODE_STAMP.touch()
    return node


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


def check_tres(text):
    """Parse a .tres with godot_parser and check it is a StandardMaterial3D whose every property is a
    Height-group property (or the resource's name) of the right type, its texture the ext_resource."""
    import godot_parser

    types = dict(GODOT_HEIGHT_GROUP, heightmap_texture=godot_parser.ExtResource)
    resource = godot_parser.parse(text)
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
