"""The team's real-materials check (issue 17): every layout of tests/layouts.py and every material of
the real files in tests/data, run through the batch command with no hints, as a user would, then
measured against the file's own displacement.

    .venv/bin/python scripts/real_layouts.py [--quick] [--only NAME...] [--json PATH] [--keep DIR]

Per layout: the .blend is saved into a temp folder, `python -m parallax_addon batch IN.blend --out OUT`
runs in a subprocess (its exit status and each material's status and reason come from its report),
then tests/real_renders.measure renders, Cycles, 96 px, 1 sample (--quick: 64 px, and no renders for
layouts expected refused or skipped): the albedo as emission flat and with the batch's parallax
against the reference (the file's own Displacement as true displacement, adaptive dicing 1 px), and
the lit material flat and with parallax (and, for information, against the lit true displacement:
"lit error flat / parallax", where a Displacement's bump shading that the parallax dropped shows).

Pass criteria (issue 17): a traceable layout is applied, exits 0, its parallax error is at most half
the flat error (where the file has a Displacement) and its lit render changes where the relief is; a
refused one makes the batch exit non-zero, `failed`, with a reason naming the cause; `either` is
judged by what the batch did (applied: as traceable; failed: as refused); a material with no height is
`skipped`, exit 0. `expect` is what issue 17 asks for, not what this branch does (tests/
test_real_materials.py pins that): a layout waiting for another branch shows "NO". Exit status 1 if
any criterion fails. The table goes to stdout (Blender's own lines are dropped), progress to stderr;
about 2 minutes at 96 px on 2 cores.
"""

import argparse
import glob
import json
import os
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path[:0] = [ROOT, os.path.join(ROOT, "tests")]

import layouts  # noqa: E402
import real_renders  # noqa: E402

DATA = os.path.join(ROOT, "tests", "data")
RATIO = 0.5


def real_files():
    return sorted(glob.glob(os.path.join(DATA, "*", "*.blend")))


def run_batch(path, out):
    """`python -m parallax_addon batch PATH --out OUT --quiet` from the repository root: exit status,
    the file's report entry (None if no report), stderr."""
    proc = subprocess.run(
        [sys.executable, "-m", "parallax_addon", "batch", path, "--out", out, "--quiet"],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    report_path = os.path.join(out, "report.json")
    entry = None
    if os.path.exists(report_path):
        with open(report_path) as f:
            entry = json.load(f)["files"][0]
    return proc.returncode, entry, proc.stderr


def judge(expect, row, refuse_words=()):
    """The issue's criteria for one material; returns (ok, why)."""
    status, code, reason = row["status"], row["exit"], (row["reason"] or "").lower()
    if expect == "either":
        expect = "traced" if status in ("applied", "updated") else "refused"
    if expect == "skipped":
        return status == "skipped" and code == 0, "expected skipped, exit 0"
    if expect == "refused":
        named = not refuse_words or any(w in reason for w in refuse_words)
        ok = status == "failed" and code != 0 and named
        return ok, "expected failed, exit != 0, reason naming {}".format("/".join(refuse_words) or "the cause")
    why = []
    if status not in ("applied", "updated") or code != 0:
        why.append("expected applied, exit 0")
    if row.get("ratio") is not None and row["ratio"] > RATIO:
        why.append("parallax error over {} x flat".format(RATIO))
    if row.get("flat_error") is not None and row.get("ratio") is None and status in ("applied", "updated"):
        why.append("no ratio")
    if row.get("lit_change") is not None and row["lit_change"] <= real_renders.LIT_CHANGED:
        why.append("lit render unchanged")
    return not why, "; ".join(why) or "ok"


def check_file(path, out, expect, refuse_words, args, frame=None, material=None):
    """Batch one file, then measure each of its materials (or `material`); rows for the table."""
    code, entry, stderr = run_batch(path, out)
    rows = []
    materials = entry["materials"] if entry else []
    if material is not None:
        materials = [m for m in materials if m["material"] == material] or [
            {"material": material, "status": "missing", "reason": (entry or {}).get("error") or stderr[-300:]}
        ]
    for m in materials:
        row = {
            "material": m["material"],
            "status": m["status"],
            "exit": code,
            "reason": m.get("reason", ""),
            "flat_error": None,
            "parallax_error": None,
            "ratio": None,
            "lit_change": None,
        }
        saved = entry is not None and entry.get("saved") and m["status"] != "missing"
        if saved and not (args.quick and expect in ("refused", "skipped")):
            try:
                row.update(
                    real_renders.measure(
                        path,
                        entry["output"],
                        m["material"],
                        resolution=args.resolution,
                        samples=args.samples,
                        frame=frame,
                    )
                )
            except LookupError as err:  # e.g. nothing feeds Base Color: no albedo to compare
                row["render_note"] = str(err)
        row["ok"], row["criterion"] = judge(expect, row, refuse_words)
        rows.append(row)
    return rows


def main(argv):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="64 px; no renders for refused/skipped layouts")
    parser.add_argument("--only", nargs="+", metavar="NAME", help="these layouts (and real file stems) only")
    parser.add_argument("--json", metavar="PATH", help="write the rows here (default <tmp>/real_layouts.json)")
    parser.add_argument("--keep", metavar="DIR", help="work in DIR (kept) instead of a temp folder")
    parser.add_argument("--samples", type=int, default=1)
    args = parser.parse_args(argv)
    args.resolution = 64 if args.quick else 96
    table = _own_stdout()
    work = os.path.abspath(args.keep) if args.keep else tempfile.mkdtemp(prefix="px_real_")
    os.makedirs(work, exist_ok=True)
    t0 = time.perf_counter()
    rows = []
    names = [n for n in layouts.NAMES if not args.only or n in args.only]
    for name in names:
        layout = layouts.build(name, os.path.join(work, "maps"))
        path = layouts.save(os.path.join(work, "in", name + ".blend"))
        out = os.path.join(work, "out", name)
        for row in check_file(path, out, layout.expect, layout.refuse_words, args, layout.frame, layout.material):
            rows.append(dict(row, layout=name, expect=layout.expect, source=layout.source))
            _print_progress(rows[-1], t0)
    for path in real_files():
        stem = os.path.splitext(os.path.basename(path))[0]
        if args.only and stem not in args.only:
            continue
        out = os.path.join(work, "out", stem)
        for row in check_file(path, out, "traced", (), args):
            rows.append(dict(row, layout="file:" + stem, expect="traced", source=os.path.relpath(path, ROOT)))
            _print_progress(rows[-1], t0)
    seconds = time.perf_counter() - t0
    _table(rows, table)
    failed = [r for r in rows if not r["ok"]]
    print(
        "\n{} of {} pass ({:.0f} s, {} px, {} sample(s)); work folder {}".format(
            len(rows) - len(failed), len(rows), seconds, args.resolution, args.samples, work
        ),
        file=table,
    )
    path = args.json or os.path.join(work, "real_layouts.json")
    with open(path, "w") as f:
        json.dump({"seconds": round(seconds, 1), "resolution": args.resolution, "rows": rows}, f, indent=1)
    print("json:", path, file=table, flush=True)
    return 1 if failed else 0


def _own_stdout():
    """The table goes to stdout; Blender's own lines (file loads, saves, renders), which it writes to
    file descriptor 1, go to /dev/null."""
    sys.stdout.flush()
    table = os.fdopen(os.dup(1), "w")
    null = os.open(os.devnull, os.O_WRONLY)
    os.dup2(null, 1)
    os.close(null)
    return table


def _fmt(value, digits=4):
    return "-" if value is None else "{:.{}f}".format(value, digits)


def _print_progress(row, t0):
    print(
        "[{:5.0f}s] {} {}: {} exit {} ({})".format(
            time.perf_counter() - t0, row["layout"], row["material"], row["status"], row["exit"], row["reason"][:160]
        ),
        file=sys.stderr,
        flush=True,
    )


def _table(rows, out):
    head = (
        "| layout | expect | status | exit | flat error | parallax error | ratio | lit change "
        "| lit error flat / parallax | pass | reason |"
    )
    print(head, file=out)
    print("|" + "---|" * 11, file=out)
    for r in rows:
        print(
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} / {} | {} | {} |".format(
                r["layout"] if not r["layout"].startswith("file:") else "{} ({})".format(r["layout"], r["material"]),
                r["expect"],
                r["status"],
                r["exit"],
                _fmt(r["flat_error"]),
                _fmt(r["parallax_error"]),
                _fmt(r["ratio"], 2),
                _fmt(r["lit_change"], 4),
                _fmt(r.get("lit_flat_error")),
                _fmt(r.get("lit_parallax_error")),
                "yes" if r["ok"] else "NO: " + r["criterion"],
                (r["reason"] or "").replace("|", "/")[:140],
            ),
            file=out,
        )


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
