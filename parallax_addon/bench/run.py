"""`python -m parallax_addon bench`: run time against error, parallax against true displacement.

For each scene and height map it renders the reference (Cycles true displacement, adaptive dicing at
0.5 px), then every configuration through the same material, switched with api.update and
api.use_true_displacement, and measures:
- UV error in texels against the reference (mean/p95/p99 over pixels both cover; pixels only one
  covers counted apart; p95 again over pixels where 0.5 px dicing resolves the map, 4 texels or less
  per micro-polygon; and p95 against the exact ray/height-field hit on the flat scenes, which no
  dicing limits),
- shaded error (RMSE, PSNR) of the lit material, noise-free at one sample (see setups.py); the
  configs labelled "N" light it with the group's Normal output instead of the matching normal map,
- render time (median of repeats, at `samples` samples), Cycles' peak memory (render stats),
- nodes after flattening, height reads per shading point, group build time, EEVEE compile time.
Writes bench.csv, bench.json, bench.md (the README's table), pareto.png and per-scene comparison
images; prints the targets.
"""

import os
import re
import statistics
import time

import bpy
import numpy as np

from .. import api, max_mip, render, scenes
from .. import numpy_parallax as npx
from .._deps import node_groups
from . import geometry, setups
from . import report as bench_report

FULL_CONFIGS = (
    [("parallax", 1, 0), ("offset_limited", 1, 0)]
    + [("steep", n, 0) for n in (8, 16, 32, 64)]
    + [("pom", n, 0) for n in (2, 3, 4, 6, 8, 12, 16, 24, 32, 64, 128)]
    + [("relief", 4, 3), ("relief", 8, 6), ("relief", 16, 6), ("relief", 32, 6)]
    # the cheapest layered configs: the close-up's fastest config within budget is among them
    + [("secant", 1, 1), ("secant", 1, 2), ("secant", 2, 1), ("secant", 2, 2), ("secant", 3, 1), ("secant", 3, 2)]
    + [("secant", 4, 2), ("secant", 6, 2)]
    + [("secant", n, 3) for n in (4, 8, 12, 16, 32)]
)
# Options as label suffixes: N lights the material with the group's Normal output instead of the
# matching normal map (GroupSpec.shading_normal); C traces below the curved surface (curvature).
NORMAL_CONFIGS = [("pom", 16, 0, "N"), ("relief", 8, 6, "N"), ("secant", 8, 3, "N")]
CURVED_CONFIGS = [("pom", n, 0, "C") for n in (8, 16, 32, 64)] + [
    ("relief", 8, 6, "C"),
    ("secant", 8, 3, "C"),
    ("secant", 16, 3, "C"),
]
# S<n>: the group's hard shadow toward the scene's sun, n steps (GroupSpec.shadow), scaling the lit
# surface; displacement shadows itself. The step series gives the cost per shadow step. "soft": SOFT
# with the default softness.
SHADOW_CONFIGS = (
    [("secant", 8, 3, f"S{n}") for n in (4, 8, 16, 32)]
    + [("secant", 8, 3, f"S{n} soft") for n in (8, 16, 32)]
    + [("secant", 8, 3, "N S16"), ("secant", 8, 3, "N S16 soft")]
)
# The shadow scenes (setups.SHADOW_SCENES) run these by default: the shadow series and its bases.
SHADOW_SCENE_CONFIGS = [("secant", 8, 3), ("secant", 8, 3, "N")] + SHADOW_CONFIGS
QUICK_SHADOW_CONFIGS = [("secant", 8, 3), ("secant", 8, 3, "S8"), ("secant", 8, 3, "S8 soft")]
# The cone method (one read of the baked cone image per step), at the read counts of bench --numpy's
# equal-reads table.
CONE_CONFIGS = [("cone", n, 0) for n in (12, 16, 24)]
# The max-mip method (traversal steps + its tail's secant steps: steps + 8 reads), run when asked by label.
MAX_MIP_CONFIGS = [("maxmip", n, 3) for n in (8, 16, 24)]
QUICK_CONFIGS = [("pom", 16, 0), ("secant", 8, 3), ("pom", 16, 0, "N")]
ALL_CONFIGS = FULL_CONFIGS + NORMAL_CONFIGS + CURVED_CONFIGS + SHADOW_CONFIGS + CONE_CONFIGS + MAX_MIP_CONFIGS
DICING = (1.0, 0.5)  # true-displacement rows, pixels; the last is the reference
RESOLVED_TEXELS = 4.0  # micro-polygon size (texels) up to which displacement resolves a map
COLUMNS = [
    "scene",
    "height",
    "config",
    "loop",
    "method",
    "layers",
    "refine_steps",
    "normal",
    "curvature",
    "shadow_steps",
    "dicing_px",
    "uv_mean",
    "uv_p95",
    "uv_p99",
    "uv_max",
    "uv_p95_resolved",
    "uv_p95_exact",
    "px_both",
    "px_only_test",
    "px_only_reference",
    "silhouette_px",
    "silhouette_agree",
    "shaded_rmse",
    "shaded_psnr_db",
    "shadow_bound_psnr_db",
    "shadow_matched",
    "shadow_wrong",
    "render_s",
    "render_cpu_s",
    "render_s_all",
    "cycles_mem_mb",
    "nodes",
    "reads",
    "build_s",
    "eevee_compile_s",
    "resolution",
    "samples",
]


class Stats:
    """Collects Cycles' render-stats strings ("Mem: 43M | ..." or "... Peak: 51.2M")."""

    _mem = re.compile(r"(?:Mem|Peak)[: ]+([0-9.]+)([KMG])")

    def __init__(self):
        self.peak_mb = 0.0

    def __call__(self, text, *_):
        for value, unit in self._mem.findall(str(text)):
            mb = float(value) * {"K": 1 / 1024, "M": 1.0, "G": 1024.0}[unit]
            self.peak_mb = max(self.peak_mb, mb)


def _render_exact(scene, material, obj):
    """One exact render of `obj` wearing `material`; its own material list is put back after, since
    api.use_true_displacement finds the objects to dice by their materials."""
    before = list(obj.data.materials)
    obj.data.materials.clear()
    obj.data.materials.append(material)
    try:
        px, _ = render.render_array(scene)
    finally:
        obj.data.materials.clear()
        for m in before:
            obj.data.materials.append(m)
    return px


def _timed(scene, material, obj, samples, repeats, cpu=None):
    """Median wall time of full renders (sync, tessellation, BVH and shading) and Cycles' peak memory.
    `cpu`: a list that gets the median CPU time of this process (Cycles' threads included), which
    load from other jobs on a shared machine disturbs less than the wall clock."""
    obj.data.materials.clear()
    obj.data.materials.append(material)
    scene.cycles.samples = samples
    stats = Stats()
    bpy.app.handlers.render_stats.append(stats)
    times, cpu_times = [], []
    try:
        for _ in range(repeats):
            t0, c0 = time.perf_counter(), time.process_time()
            bpy.ops.render.render(write_still=False, scene=scene.name)
            times.append(time.perf_counter() - t0)
            cpu_times.append(time.process_time() - c0)
    finally:
        bpy.app.handlers.render_stats.remove(stats)
        scene.cycles.samples = 1
    if cpu is not None:
        cpu.append(statistics.median(cpu_times))
    return statistics.median(times), times, stats.peak_mb


def _eevee_compile(scene, material, obj, after=3):
    """EEVEE shader compile time: the first (64 px) render of a changed material minus the median of
    `after` more. EEVEE final renders wait for their shaders, so the first carries the compile; below
    about 0.3 s it is within the spread of EEVEE's own render time on this software GL."""
    size = (scene.render.resolution_x, scene.render.resolution_y)
    render.configure(scene, engine="EEVEE", resolution=(64, 64))
    before = list(obj.data.materials)
    obj.data.materials.clear()
    obj.data.materials.append(material)
    times = []
    try:
        if not _eevee_compile.warm:  # the first EEVEE render of a process compiles the engine's shaders
            node = material.node_tree.nodes[api.NODE_NAME]
            node.inputs["Parallax"].default_value = 0.0
            bpy.ops.render.render(write_still=False, scene=scene.name)
            node.inputs["Parallax"].default_value = 1.0
            _eevee_compile.warm = True
        for _ in range(1 + after):
            t0 = time.perf_counter()
            bpy.ops.render.render(write_still=False, scene=scene.name)
            times.append(time.perf_counter() - t0)
    finally:
        render.configure(scene, engine="CYCLES", resolution=size)
        scene.render.film_transparent = True
        obj.data.materials.clear()
        for m in before:
            obj.data.materials.append(m)
    return max(times[0] - statistics.median(times[1:]), 0.0)


_eevee_compile.warm = False


def _shaded_error(a, b):
    """RMSE over RGB of the pixels both cover (those only one covers are counted in the px_only
    columns), and PSNR for a peak of 1."""
    cover = (a[..., 3] > 0.5) & (b[..., 3] > 0.5)
    diff = (a[..., :3] - b[..., :3])[cover]
    rmse = float(np.sqrt(np.mean(diff * diff))) if diff.size else float("nan")
    psnr = float(20 * np.log10(1.0 / rmse)) if rmse > 0 else float("inf")
    return rmse, psnr


def _shadow_masks(row, images, ref):
    """For a shadow row: the fraction of the reference's shadowed pixels (report.shadow_masks) that the row
    also darkens so, and the count it darkens that the reference does not."""
    base = shadow_base(row["config"])
    if not shadow_steps_of(row["config"]) or base not in images:
        return {}
    dark_ref, dark = bench_report.shadow_masks(images[row["config"]][0], images[base][0], ref)
    n = int(dark_ref.sum())
    return {
        "shadow_of": base,
        "shadow_matched": float((dark & dark_ref).sum() / n) if n else float("nan"),
        "shadow_wrong": int((dark & ~dark_ref).sum()),
    }


def _shadow_bound(row, images, ref):
    """For a shadow row (S<n>): the PSNR its config without the shadow would have with the reference's
    own shadowed pixels (below half the unshadowed brightness) pasted in, i.e. with a perfect shadow:
    how much PSNR shadows can give at all. NaN for other rows or when that config did not run."""
    base = shadow_base(row["config"])
    if not shadow_steps_of(row["config"]) or base not in images:
        return float("nan")
    plain = images[base][0].copy()
    lum = lambda a: a[..., :3].mean(axis=-1)
    dark = (lum(ref) < 0.5 * lum(plain)) & (ref[..., 3] > 0.5)
    plain[dark, :3] = ref[dark, :3]
    return _shaded_error(plain, ref)[1]


def _silhouette(shaded, ref, band=2):
    """Silhouette agreement: of the pixels within `band` pixels of the reference's coverage edge
    (inside or out), the fraction the test covers exactly where the reference does."""
    a, b = shaded[..., 3] > 0.5, ref[..., 3] > 0.5
    grown, shrunk = b.copy(), b.copy()
    for axis in (0, 1):
        for shift in range(1, band + 1):
            for sign in (1, -1):
                moved = np.roll(b, sign * shift, axis=axis)
                grown |= moved
                shrunk &= moved
    edge = grown & ~shrunk
    n = int(edge.sum())
    return {"silhouette_px": n, "silhouette_agree": float((a == b)[edge].mean()) if n else float("nan")}


def _uv_errors(uv, ref, size, resolved):
    a, b = uv[..., 3] > 0.5, ref[..., 3] > 0.5
    both = a & b
    err = npx.texel_error(uv[..., :2], ref[..., :2], size)
    s = npx.error_summary(err[both])
    r = npx.error_summary(err[both & resolved])
    return {
        "uv_mean": s["mean"],
        "uv_p95": s["p95"],
        "uv_p99": s["p99"],
        "uv_max": s["max"],
        "uv_p95_resolved": r["p95"],
        "px_both": int(both.sum()),
        "px_only_test": int((a & ~b).sum()),
        "px_only_reference": int((b & ~a).sum()),
    }


def _exact_hits(scene, mat, obj, height, scene_def):
    """The exact first hit per pixel on a flat surface (numpy, float64, from the geometry alone), or
    None for curved ones. Independent of dicing, so it says whether parallax or displacement is off."""
    if scene_def.name in setups.CURVED_SCENES:
        return None
    probe = scenes.uv_probe(mat)
    probe.node_tree.nodes[api.NODE_NAME].inputs["Parallax"].default_value = 0.0
    flat = _render_exact(scene, probe, obj)
    bpy.data.materials.remove(probe)
    cover = flat[..., 3] > 0.5
    uv0 = flat[..., :2][cover]
    view = geometry.plane_surface_view(obj, scene.camera, uv0, "OBJECT")
    field = npx.HeightField(scenes.image_channel(height))
    hit, _ = npx.exact_hit(uv0, view, field, scene_def.depth, reference=0.0)
    out = np.full(flat.shape[:2] + (2,), np.nan)
    out[cover] = hit
    return out


def _material_nodes(material):
    total = 0
    for node in material.node_tree.nodes:
        if node.bl_idname == "ShaderNodeGroup" and node.node_tree:
            total += node_groups.node_counts(node.node_tree)[1]
        elif node.bl_idname != "NodeFrame":
            total += 1
    return total


def config_label(method, layers, refine, flags=""):
    """The config's name in the tables: 'pom 16', 'secant 8+3', 'pom 16 N' (lit by the Normal output),
    'pom 16 C' (curvature), 'secant 8+3 S8' (hard shadow, 8 steps)."""
    label = (
        method if method in ("parallax", "offset_limited") else f"{method} {layers}" + (f"+{refine}" if refine else "")
    )
    return f"{label} {flags}" if flags else label


def shadow_base(label):
    """The label of a shadow config without its shadow: 'secant 8+3 N S16 soft' -> 'secant 8+3 N'."""
    return re.sub(r" ?S\d+( soft)?", "", label)


def shadow_mode_of(flags):
    """HARD for an S<n> flag, SOFT with 'soft' after it, None without one."""
    return ("SOFT" if "soft" in flags else "HARD") if shadow_steps_of(flags) else None


def shadow_steps_of(flags):
    """The n of an S<n> flag (the shadow's steps), 0 without one."""
    found = re.search(r"S(\d+)", flags)
    return int(found.group(1)) if found else 0


def run_scene(scene_def, height_name, quick, samples, repeats, eevee, log, configs=None, loops=("UNROLL",)):
    resolution = tuple(max(32, r // 4) for r in scene_def.resolution) if quick else scene_def.resolution
    scene, obj = setups.build(scene_def, resolution)
    mat, height = setups.asset_material("Bench", height_name, scene_def)
    name = setups.asset_name(height_name)
    obj.data.materials.append(mat)
    size = tuple(height.size)
    rows, images = [], {}
    exact = _exact_hits(scene, mat, obj, height, scene_def)

    def exact_p95(uv):
        if exact is None:
            return float("nan")
        ok = (uv[..., 3] > 0.5) & np.isfinite(exact[..., 0])
        return npx.error_summary(npx.texel_error(uv[..., :2][ok], exact[ok], size))["p95"]

    def measure(label, method, layers, refine, dicing, build_s, eevee_s, normal="map", loop="-"):
        shaded = _render_exact(scene, mat, obj)
        probe = scenes.uv_probe(mat)
        uv = _render_exact(scene, probe, obj)
        bpy.data.materials.remove(probe)
        cpu = []
        t, times, mem = _timed(scene, mat, obj, samples, repeats, cpu)
        spec = None if dicing else api.group_spec(api.parallax_node(mat).node_tree)
        return (
            dict(
                scene=scene_def.name,
                height=name,
                config=label,
                loop=loop,
                method=method,
                layers=layers,
                refine_steps=refine,
                normal=normal,
                curvature=False,
                shadow_steps=0,
                dicing_px=dicing,
                render_s=t,
                render_cpu_s=cpu[0],
                render_s_all=";".join(f"{x:.3f}" for x in times),
                cycles_mem_mb=mem,
                nodes=_material_nodes(mat),
                reads=0 if dicing else spec.reads,
                build_s=build_s,
                eevee_compile_s=eevee_s,
                resolution=f"{resolution[0]}x{resolution[1]}",
                samples=samples,
            ),
            shaded,
            uv,
        )

    def finish(row, shaded, uv):
        """Errors against the reference (and the exact hit), then record and report the row."""
        uv[..., 3] = np.minimum(uv[..., 3], shaded[..., 3])  # pixels a clip made transparent are not covered
        row.update(_uv_errors(uv, reference[1], size, resolved), uv_p95_exact=exact_p95(uv))
        row.update(_silhouette(shaded, reference[0]))
        row["shaded_rmse"], row["shaded_psnr_db"] = _shaded_error(shaded, reference[0])
        row["shadow_bound_psnr_db"] = _shadow_bound(row, images, reference[0])
        rows.append(row)
        images[row["config"]] = (shaded, uv)
        row.update(_shadow_masks(row, images, reference[0]))
        log(row)

    # Reference and the coarser true-displacement row.
    reference = resolved = None
    for dicing in sorted(DICING):  # 0.5 first: it is the reference
        api.use_true_displacement(mat, True, dicing_rate=dicing)
        setups.set_normal_map(mat, False)
        row, shaded, uv = measure(
            f"displacement {dicing:g}px", "displacement", 0, 0, dicing, float("nan"), float("nan")
        )
        api.use_true_displacement(mat, False)
        setups.set_normal_map(mat, True)
        if reference is None:
            reference = (shaded, uv)
            footprint = npx.texel_footprint(uv[..., :2], size)
            resolved = np.nan_to_num(footprint, nan=np.inf) * min(DICING) <= RESOLVED_TEXELS
        finish(row, shaded, uv)

    runs = [
        (config, loop)
        for config in configs or _default_configs(scene_def, quick)
        # the single-tap methods have no loop, and the curved trace is built unrolled only
        for loop in (loops if config[0] in node_groups.spec.STEPPED and "C" not in "".join(config[3:]) else loops[:1])
    ]
    for (method, layers, refine, *flags), loop in runs:
        flags = flags[0] if flags else ""
        normal = "N" in flags
        shadow_steps = shadow_steps_of(flags)
        label = config_label(method, layers, refine, flags)
        if len(loops) > 1 and method in node_groups.spec.STEPPED and "C" not in flags:
            label += " " + loop.lower()  # a run of both loops: 'pom 16 zone', 'pom 16 unroll'
        if method == "maxmip" and max_mip.check_size(*size):  # its pyramid needs a power-of-two map
            print(f"  {scene_def.name}  {name}  {label}: skipped, {max_mip.check_size(*size)}", flush=True)
            continue
        setups.use_group_normal(mat, normal)
        t0 = time.perf_counter()
        api.update(
            mat,
            method=method,
            layers=layers,
            refine_steps=refine if method in node_groups.spec.REFINE_COUNTED else None,
            curvature="C" in flags,
            shadow=shadow_mode_of(flags),
            shadow_steps=shadow_steps or None,
            loop=loop,
        )
        build_s = time.perf_counter() - t0
        setups.use_shell_clip(mat, "C" in flags)
        eevee_s = _eevee_compile(scene, mat, obj) if eevee(label) else float("nan")
        normal_kind = "group" if normal else "map"
        row, shaded, uv = measure(
            label, method, layers, refine, 0.0, build_s, eevee_s, normal_kind, api.settings(mat)["loop"]
        )
        row["curvature"] = "C" in flags
        row["shadow_steps"] = shadow_steps
        finish(row, shaded, uv)
        setups.use_shell_clip(mat, False)
        setups.use_group_normal(mat, False)
    return rows, images, reference, size


def _default_configs(scene_def, quick):
    """The configs a scene runs without --config: the shadow series on the shadow scenes."""
    if scene_def.name in setups.SHADOW_SCENES:
        return QUICK_SHADOW_CONFIGS if quick else SHADOW_SCENE_CONFIGS
    return QUICK_CONFIGS if quick else ALL_CONFIGS


def select_configs(labels):
    """The configs (ALL_CONFIGS) with these table labels; ValueError names the unknown."""
    if not labels:
        return None
    known = {config_label(*c): c for c in ALL_CONFIGS}
    unknown = [label for label in labels if label not in known]
    if unknown:
        raise ValueError(
            "unknown bench config {}; use labels such as {}".format(
                ", ".join(map(repr, unknown)), ", ".join(repr(k) for k in list(known)[:4] + ["pom 16 N", "pom 16 C"])
            )
        )
    return [known[label] for label in labels]


def run(
    out="out/bench",
    quick=False,
    heights=None,
    scene_names=None,
    samples=None,
    repeats=None,
    eevee="auto",
    configs=None,
    loops=None,
):
    """Run the benchmark; returns the rows. See the module docstring. `configs`: table labels of the
    parallax configs to run (default: all); the displacement rows always run. `loops`: the loops to
    run each layered config with (default: api.default_loop() alone); with two, each config runs
    both ways and its label says which ('pom 16 zone', 'pom 16 unroll')."""
    configs = select_configs(configs)
    loops = tuple(api.check_loop(loop) for loop in (loops or (None,)))
    os.makedirs(out, exist_ok=True)
    # Driver shader caches on disk (Mesa here, NVIDIA's too) would hide EEVEE compile times on every
    # run after the first; the GL context is made at the first EEVEE render, after this.
    os.environ.setdefault("MESA_SHADER_CACHE_DISABLE", "true")
    os.environ.setdefault("__GL_SHADER_DISK_CACHE", "0")
    heights = heights or (["bricks"] if quick else ["bricks", "toybox"])
    scene_names = scene_names or (["closeup", "floor"] if quick else list(setups.SCENES))
    for height in heights:  # fail before the first render, not after an hour
        setups.height_path(height)
    samples = samples or (1 if quick else 8)
    repeats = repeats or (1 if quick else 3)
    measured_eevee = set()

    def want_eevee(label):
        # EEVEE compile time depends on the shader, not the scene: measure each config once.
        if eevee == "off" or label in measured_eevee or (quick and not label.startswith("pom 16")):
            return False
        measured_eevee.add(label)
        return True

    t_start = time.perf_counter()
    rows = []
    print(
        f"bench: scenes {', '.join(scene_names)}; heights {', '.join(heights)}; "
        f"{'quick' if quick else 'full'} run, {samples} samples x {repeats} repeats, loop {' and '.join(loops)} "
        f"(Blender {bpy.app.version_string})"
    )

    def log(row):
        print(
            f"  [{time.perf_counter() - t_start:6.1f} s] {row['scene']:8} {row['height']:7} {row['config']:18} "
            f"uv p95 {row['uv_p95']:7.3f} tx  render {row['render_s']:6.3f} s  mem {row['cycles_mem_mb']:7.1f} MB  "
            f"psnr {row['shaded_psnr_db']:5.1f} dB",
            flush=True,
        )

    for scene_name in scene_names:
        for height in heights:
            scene_rows, images, reference, size = run_scene(
                setups.SCENES[scene_name], height, quick, samples, repeats, want_eevee, log, configs, loops
            )
            rows += scene_rows
            bench_report.images(out, scene_rows, images, reference, size)
            bench_report.shadow_images(out, scene_rows, images, reference)
    # EEVEE compile times were measured once per config; copy them to that config's other rows.
    compile_s = {r["config"]: r["eevee_compile_s"] for r in rows if np.isfinite(r["eevee_compile_s"])}
    for r in rows:
        r["eevee_compile_s"] = compile_s.get(r["config"], float("nan"))
    targets = bench_report.targets(rows)
    machine = bench_report.machine()
    bench_report.write(out, rows, COLUMNS, targets, machine=machine)
    bench_report.markdown(out, rows, targets, machine)
    bench_report.pareto(out, rows)
    bench_report.print_targets(targets)
    print(
        f"bench: {len(rows)} rows in {time.perf_counter() - t_start:.1f} s; "
        f"wrote {out}/bench.csv, bench.json, pareto.png"
    )
    return rows
