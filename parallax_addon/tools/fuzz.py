"""Fuzz batch and library with damaged .blend files: a valid file with a parallax-ready material is
mutated (truncated, its header's version, pointer size or endianness changed, bytes of its ID names and
of its body flipped), then `batch` and `library` run on every mutant as a farm would run them. Each run
must end with exit 0 or 1 and a report that lists every input, no traceback, and nothing changed outside
its --out (the inputs included). A mutant that crashes Blender must be that input's failure alone
("crash contained"); anything else is an escape. Ends with "fuzz: N files, K crashes contained, E
escapes"; exit 0 when E is 0."""

import hashlib
import json
import os
import random
import subprocess
import sys
import tempfile

HELP = "mutate a valid .blend (truncations, bit flips in header and names) and run batch and library on each"
ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def add_arguments(parser):
    parser.add_argument("--files", type=int, default=12, metavar="N", help="mutants to make (default 12)")
    parser.add_argument("--seed", type=int, default=1, help="of the mutations (the same seed, the same files)")
    parser.add_argument("--out", metavar="DIR", help="work folder (default: a temporary one, removed after)")


def run(args):
    if not 1 <= args.files <= 500:
        print("error: --files {}: give 1 to 500".format(args.files), file=sys.stderr)
        return 2
    if args.out and os.path.exists(args.out) and os.listdir(args.out):
        print("error: --out {} is not empty; give a new folder".format(args.out), file=sys.stderr)
        return 2
    work = os.path.abspath(args.out) if args.out else tempfile.mkdtemp(prefix="px_fuzz_")
    inputs = os.path.join(work, "in")
    os.makedirs(inputs, exist_ok=True)
    valid = _valid_file(inputs)
    mutants = [_write(inputs, i, data) for i, data in enumerate(mutations(open(valid, "rb").read(), args))]
    os.unlink(valid)
    print("fuzz: {} mutants in {}".format(len(mutants), inputs), file=sys.stderr)
    escapes, crashes = [], 0
    for command, extra in (("batch", ["--layers", "4"]), ("library", ["--preview", "none", "--method", "pom"])):
        out = os.path.join(work, command)
        before = tree_state(work)
        code, report, err = _run(command, mutants, out, extra)
        after = {p: d for p, d in tree_state(work).items() if not _under(p, out)}
        changed = sorted(p for p in set(before) | set(after) if before.get(p) != after.get(p))
        escapes += ["{}: wrote or changed {}".format(command, p) for p in changed]
        if code not in (0, 1):
            escapes.append("{}: exit {}: {}".format(command, code, err.strip().splitlines()[-1:] or ""))
        if "Traceback" in err:
            escapes.append("{}: a traceback on stderr".format(command))
        listed = [e.get("input") or e.get("file") for e in _entries(report, command)]
        if sorted(listed) != sorted(mutants):
            escapes.append("{}: the report lists {} of {} inputs".format(command, len(listed), len(mutants)))
        crashes += sum("crashed with signal" in (e.get("error") or "") for e in _entries(report, command))
    for line in escapes:
        print("fuzz: escape: {}".format(line), file=sys.stderr)
    print("fuzz: {} files, {} crashes contained, {} escapes".format(len(mutants), crashes, len(escapes)))
    if not args.out:
        import shutil

        shutil.rmtree(work, ignore_errors=True)
    return 0 if not escapes else 1


def mutations(data, args):
    """`args.files` damaged copies of `data` (an uncompressed .blend): the kinds in turn, each from the seed."""
    rng = random.Random(args.seed)
    names = [i for i in (data.find(b"MAFuzz"), data.find(b"IMfuzz_h")) if i > 0]
    kinds = [
        lambda d: d[: rng.randrange(12, len(d))],  # truncated anywhere
        _old_version,  # Blender 5.0 segfaults in its versioning code on some of these
        lambda d: _flip(d, rng.randrange(7, 12), rng),  # pointer size, endianness, version digits
        lambda d: _flip(d, rng.choice(names) + rng.randrange(2, 6), rng) if names else d,  # an ID name
        lambda d: _flips(d, rng, 8),  # a few bytes of the body
        lambda d: d[: len(d) // 2] + bytes(rng.randrange(256) for _ in range(64)) + d[len(d) // 2 + 64 :],
    ]
    return [kinds[i % len(kinds)](data) for i in range(args.files)]


def _old_version(data):
    """The header's file version patched to 2.50 (the 17-byte header of 5.0, or the 12-byte one)."""
    at = 13 if data[:12] == b"BLENDER17-01" else 9
    return data[:at] + b"0250" + data[at + 4 :] if at == 13 else data[:at] + b"250" + data[at + 3 :]


def _flip(data, at, rng):
    b = bytearray(data)
    b[at] ^= 1 << rng.randrange(8)
    return bytes(b)


def _flips(data, rng, n):
    for _ in range(n):
        data = _flip(data, rng.randrange(64, len(data)), rng)
    return data


def _write(folder, i, data):
    path = os.path.join(folder, "m{:03d}.blend".format(i))
    with open(path, "wb") as f:
        f.write(data)
    return path


def _valid_file(folder):
    """folder/valid.blend, uncompressed (its names are plain bytes to flip): a camera, a plane and a
    material with an unlinked Non-Color height image beside it (batch and library apply parallax)."""
    import bpy
    import numpy as np

    from .. import scenes

    scenes.reset()
    bpy.ops.object.camera_add(location=(0, -2, 2), rotation=(0.8, 0, 0))
    bpy.context.scene.camera = bpy.context.object
    plane = scenes.plane("Plane")
    image = bpy.data.images.new("fuzz_h", 16, 16, float_buffer=True)
    field = np.indices((16, 16)).sum(axis=0) % 4 / 3.0
    image.pixels.foreach_set(np.repeat(field.ravel(), 4).astype(np.float32))
    image.filepath_raw = os.path.join(folder, "fuzz_h.exr")
    image.file_format = "OPEN_EXR"
    image.save()
    image.colorspace_settings.name = "Non-Color"
    mat = bpy.data.materials.new("Fuzz")
    mat.use_nodes = True
    mat.node_tree.nodes.new("ShaderNodeTexImage").image = image
    plane.data.materials.append(mat)
    path = os.path.join(folder, "valid.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path, compress=False)
    return path


def _run(command, files, out, extra):
    proc = subprocess.run(
        [sys.executable, "-m", "parallax_addon", command, *files, "--out", out, *extra],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60 + 60 * len(files),
    )
    sys.stderr.write("".join("  " + line + "\n" for line in proc.stderr.splitlines()[-3:]))
    if command == "batch":
        path = os.path.join(out, "report.json")
        report = json.load(open(path, encoding="utf-8")) if os.path.isfile(path) else None
    else:
        report = json.loads(proc.stdout) if proc.stdout.strip() else None
    return proc.returncode, report, proc.stderr


def _entries(report, command):
    return (report or {}).get("files" if command == "batch" else "inputs", [])


def _under(path, folder):
    return os.path.commonpath([path, folder]) == folder


def tree_state(top):
    """{path: sha256, or 'folder'} of everything under `top`: compared before and after a run."""
    state = {}
    for root, dirs, files in os.walk(top):
        for name in dirs:
            state[os.path.join(root, name)] = "folder"
        for name in files:
            path = os.path.join(root, name)
            with open(path, "rb") as f:
                state[path] = "link" if os.path.islink(path) else hashlib.sha256(f.read()).hexdigest()
    return state
