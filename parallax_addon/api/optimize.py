"""api.optimize: for every parallax material of a scene, the cheapest method and layer count whose
predicted error meets a texel budget from every camera over the frame range, and the distance switch.

The error comes from the numpy prediction (api/prediction.py: the material's own pixels as each camera
sees them, traced by numpy_parallax against the exact hit). The candidates are the cheapest of each
kind: plain parallax (one read), POM (n + 1 reads) and secant with 1, 2 or 3 steps (n + 2 to n + 4); the fewest
layers that meet the budget at every sampled frame are found for each, and the fewest reads win. With
physical units the distance switch (api.lod_distance) is set too, and a material whose every point
stays beyond it for every camera and frame is switched to flat entirely (parallax off: it never
shows at a size that matters). Identical settings already share one group.

Distance bands: where the budget allows, the points on one side of a band distance d1 (nearer than d1,
or from d1 up to the distance switch) get a cheaper config of their own (update(band=...): a hard
switch on View Distance). The error budget is in texels, so what decides is the view angle: on a floor
the near points are seen steeper and need fewer layers. d1 is tried at the quartiles of the sampled
points' distances, both sides; the band that saves the most reads over the sampled points wins, its
config found as above over its own points only.

Time saved: a cost model over the render camera's pixels of the material, each at its distance (the
config, the band's, or flat beyond the switch): a traced shading point costs TRACE_COST_S (the view,
the offset and one read) plus READ_COST_S per further read (a layer or refinement step), a flat one
nothing; times the scene's samples. Both constants were measured once (CPU seconds of Cycles).
"""

import math
from types import SimpleNamespace

import numpy as np

from .._deps import node_groups
from . import consumers, kinds, lod, prediction, record
from . import materials as materials_api  # the parameter is called materials
from .errors import ParallaxError, count, finite, flag

# (method, refine steps): secant with fewer steps than its default 3 is the cheapest on smooth maps
# and in far bands (the bench's close-up: secant 2+1 is within p95 0.06 texel on bricks).
CANDIDATES = (("parallax", 0), ("pom", 0), ("secant", 1), ("secant", 2), ("secant", 3))
BAND_QUANTILES = (0.25, 0.5, 0.75)  # where a band may start, among the sampled points' distances
# CPU seconds one height read (a POM layer: the read and its step's arithmetic) costs per million
# shading points (pixel-samples) in Cycles, measured with `.venv/bin/python scripts/layer_cost.py`
# (the close-up, POM 36 against POM 4 interleaved, CPU time of the render process: 23.2 ms per layer
# at 8 samples over 35943 pixels; Cycles CPU, AMD EPYC, 2 shared cores).
READ_COST_S = 0.0807
# CPU seconds of a traced shading point with one read (plain parallax against the trace compiled
# away, same command and run: 160 ms at 8 samples over 35943 pixels), per million shading points.
TRACE_COST_S = 0.557
FRAMES = 5  # frames sampled over the scene's range (first and last included)
MAX_FRAMES = 1000  # each sampled frame is a prediction per camera and candidate
_FAR_OFF = 1e-6  # lod_distance that makes every point flat: the switch's way of turning parallax off


def _frames(scene, count):
    start, end = scene.frame_start, scene.frame_end
    if end <= start or count <= 1:
        return [start]
    return sorted({round(start + (end - start) * k / (count - 1)) for k in range(count)})


def _reads(method, layers, refine):
    return node_groups.reads_per_point(method, layers if method in node_groups.LAYERED else 0, refine)


def _nearest(material, cameras):
    """The nearest distance from any camera to the bounding boxes of the objects using `material`."""
    from mathutils import Vector

    best = math.inf
    for obj in consumers.users(material):
        corners = [obj.matrix_world @ Vector(c) for c in obj.bound_box]
        lo = Vector([min(c[i] for c in corners) for i in range(3)])
        hi = Vector([max(c[i] for c in corners) for i in range(3)])
        for cam in cameras:
            p = cam.matrix_world.translation
            closest = Vector([min(max(p[i], lo[i]), hi[i]) for i in range(3)])
            best = min(best, (p - closest).length)
    return best


def _candidate(material, s, height, method, refine, budget, cameras, scene, frames, within=None):
    """(layers, worst p95) for `method` over the frames, or None if it cannot meet the budget; or the
    string reason when no camera sees the material at any frame. `within` = (lo, hi): over the points
    lo to hi (excluded) from their camera only."""
    trial = SimpleNamespace(**vars(s))
    trial.method, trial.adaptive = method, False
    trial.refine_steps = refine
    need, seen = 1, False
    for f in frames:
        scene.frame_set(f)
        if method in node_groups.LAYERED:
            n, p, met = prediction.smallest_layers(material, trial, height, budget, cameras, scene, within=within)
            if not p.ok:
                continue
            seen = True
            if not met:
                return None
            need = max(need, n)
        else:
            p = prediction.predict(material, trial, height, cameras, scene, within=within)
            if not p.ok:
                continue
            seen = True
            if not p.p95 <= budget:
                return None
    if not seen:
        return "no camera sees it"
    trial.layers = need
    worst = 0.0
    for f in frames:  # the chosen count at every frame (smallest_layers found each frame's own)
        scene.frame_set(f)
        p = prediction.predict(material, trial, height, cameras, scene, within=within)
        if p.ok:
            worst = max(worst, p.p95)
    return need, worst


def optimize(scene=None, budget_texels=0.5, budget_px=0.5, frames=FRAMES, apply=True, materials=None):
    """Choose, for every parallax material used in `scene`, the cheapest method and layers whose
    predicted p95 error is within `budget_texels` from every camera at `frames` frames over the frame
    range, set the distance switch (physical units: where the relief is under `budget_px` on screen)
    and switch parallax off where no point comes nearer than that. Returns one report dict per
    material (what it had, what it gets, the predicted error, reads saved per shading point); with
    apply=False it only reports. `materials`: only these (default: every one the scene's objects use).
    Materials no camera sees, or whose height cannot be predicted (a node group), are reported and left
    as they are."""
    scene, materials = kinds.scene_of(scene), kinds.materials_of(materials)
    frames, apply = count("frames", frames, 1, MAX_FRAMES), flag("apply", apply)
    if apply is None:
        raise ParallaxError("apply must be True or False, got None")
    budget = finite("budget_texels", budget_texels)
    if budget <= 0:
        raise ParallaxError("budget_texels must be above 0, got {}; 0.5 is usual".format(budget))
    if finite("budget_px", budget_px) <= 0:
        raise ParallaxError("budget_px must be above 0 pixels, got {}; 0.5 is usual".format(budget_px))
    cameras = [o for o in scene.objects if o.type == "CAMERA"]
    if not cameras:
        raise ParallaxError("scene {!r} has no camera to optimize for; add one".format(scene.name))
    found = []
    for obj in scene.objects:
        for slot in getattr(obj, "material_slots", []):
            m = slot.material
            if m is not None and m not in found and record.has_record(m) and materials_api.parallax_node(m):
                found.append(m)
    if materials is not None:
        found = [m for m in found if m in materials]
    sampled = _frames(scene, frames)
    current = scene.frame_current
    reports = []
    try:
        for mat in found:
            reports.append(_one(mat, scene, cameras, sampled, budget, budget_px, apply))
    finally:
        scene.frame_set(current)
    return reports


def _one(mat, scene, cameras, frames, budget, budget_px, apply):
    s, height = prediction.applied(mat)
    before_layers = s.max_layers if s.adaptive else s.layers
    # the Normal output's and the shadow's reads, which every candidate keeps
    extra = prediction.reads(s) - _reads(s.method, before_layers, s.refine_steps)
    report = {
        "material": mat.name,
        "before": {"method": s.method, "layers": before_layers, "refine_steps": s.refine_steps},
        "reads_before": prediction.reads(s),
        "changed": False,
    }
    before = _before(s, report["reads_before"], extra)
    distance = off = None
    if s.units != "UV":  # first: a material that never comes near enough needs no prediction
        distance = lod.lod_distance(mat, budget_px, scene)
        off = min(_near_at(mat, cameras, scene, f) for f in frames) > distance
    if off:
        return _parallax_off(mat, scene, s, frames, report, before, apply)
    reason = prediction.quick_reason(height, cameras)
    if reason:
        return dict(report, reason=reason)
    best = _cheapest(mat, s, height, budget, cameras, scene, frames, extra=extra)
    if best == "unseen":  # the prediction leaves out points within 3 degrees of grazing too
        return dict(report, reason="no camera sees it, or only near grazing, at the sampled frames; left as it is")
    if best is None:
        return dict(report, reason="no candidate meets the budget; left as it is")
    band = _band(mat, s, height, best, budget, cameras, scene, frames, distance, extra) if distance else None
    report.update(
        # as settings() gives them: 0 layers for the single-tap methods
        after=dict(
            method=best["method"],
            layers=best["layers"] if best["method"] in node_groups.LAYERED else 0,
            refine_steps=best["refine_steps"],
        ),
        p95=best["p95"],
        reads_after=best["reads"],
        lod_distance=distance,
        band=band and {k: band[k] for k in ("distance", "side", "method", "layers", "refine_steps")},
        band_p95=band["p95"] if band else None,
        band_reads=band["reads"] if band else None,
        parallax_off=False,
        changed=True,
    )
    report["reads_saved"] = report["reads_before"] - report["reads_after"]
    after = dict(report["band"] and {"band_reads": band["reads"]} or {}, reads=best["reads"], band=report["band"])
    after["lod_distance"] = distance
    report["seconds_saved"] = predicted_seconds(mat, scene, before, s, frames) - predicted_seconds(
        mat, scene, after, s, frames
    )
    if apply:
        _apply_best(mat, best, report)
    return report


def _before(s, reads, extra):
    """What the material costs now, for predicted_seconds."""
    band = getattr(s, "band", None)
    band_reads = _reads(band["method"], band["layers"], band["refine_steps"]) + extra if band else None
    return {"reads": reads, "lod_distance": s.lod_distance, "band": band, "band_reads": band_reads}


def _parallax_off(mat, scene, s, frames, report, before, apply):
    """The report (and with `apply` the change) for a material no camera comes near enough to see relief on."""
    report.update(after=None, reads_after=0, lod_distance=_FAR_OFF, parallax_off=True, changed=True)
    report["reads_saved"] = report["reads_before"]
    report["seconds_saved"] = predicted_seconds(mat, scene, before, s, frames)
    if apply:
        materials_api.update(mat, lod_distance=_FAR_OFF)
    return report


def _apply_best(mat, best, report):
    materials_api.update(
        mat,
        method=best["method"],
        layers=max(best["layers"], 1),
        refine_steps=best["refine_steps"],
        adaptive=False,
        lod_distance=report["lod_distance"],
        engine_layers="SAME",  # a fixed count: nothing per pixel for EEVEE to save
        band=report["band"],
    )


def _cheapest(mat, s, height, budget, cameras, scene, frames, within=None, extra=0):
    """The candidate with the fewest reads that meets the budget ({method, layers, refine_steps, p95,
    reads}), None if none does, "unseen" if no camera sees the points (`within`: as _candidate's).
    `extra`: the Normal output's and the shadow's reads, which every candidate keeps."""
    best = None
    for method, refine in CANDIDATES:
        if getattr(s, "curvature", False) and method not in node_groups.LAYERED:
            continue  # the curved trace needs layers: update() would refuse a single tap
        got = _candidate(mat, s, height, method, refine, budget, cameras, scene, frames, within)
        if isinstance(got, str):
            return "unseen"
        if got is None:
            continue
        reads = _reads(method, got[0], refine) + extra
        if best is None or reads < best["reads"]:
            best = {"method": method, "layers": got[0], "refine_steps": refine, "p95": got[1], "reads": reads}
    return best


def _band(mat, s, height, best, budget, cameras, scene, frames, lod_distance, extra=0):
    """The distance band that saves the most reads over the sampled points: {distance, side, method,
    layers, refine_steps, p95, reads} (side "near": the band's config nearer than distance, as on a
    floor, whose near points are seen steeper; "far": from distance to lod_distance), or None where no
    cheaper config meets the budget on either side of any quartile. `extra`: as _cheapest's."""
    dist = []
    for f in frames:
        scene.frame_set(f)
        for cam in cameras:
            dist.append(prediction.coverage(mat, cam, scene, s.uv_map, s.units)[1])
    dist = np.concatenate(dist) if dist else np.zeros(0)
    dist = dist[dist < lod_distance]
    if best["reads"] - extra <= 1 or len(dist) < 8:  # one read: nothing is cheaper
        return None
    chosen, saved = None, 0.0
    for d1 in sorted({float(np.quantile(dist, q)) for q in BAND_QUANTILES}):
        for side, within, share in (
            ("near", (0.0, d1), np.mean(dist < d1)),
            ("far", (d1, lod_distance), np.mean(dist >= d1)),
        ):
            cheap = _cheapest(mat, s, height, budget, cameras, scene, frames, within, extra)
            if not isinstance(cheap, dict) or cheap["reads"] >= best["reads"]:
                continue
            gain = (best["reads"] - cheap["reads"]) * float(share)
            if gain > saved:
                chosen, saved = dict(cheap, distance=d1, side=side), gain
    if chosen is not None:
        chosen["layers"] = max(chosen["layers"], 1)
    return chosen


def cost_at(config, distances):
    """Predicted CPU seconds per million shading points at each of `distances` for a report's settings
    (`config`: reads, lod_distance, band and band_reads as optimize reports them): 0 where flat."""
    reads = np.full(len(distances), float(config["reads"]))
    band = config.get("band")
    if band:
        near = distances < band["distance"]
        reads[near if band.get("side") == "near" else ~near] = config["band_reads"]
    cost = TRACE_COST_S + (reads - 1.0) * READ_COST_S
    if config.get("lod_distance"):
        cost[distances >= config["lod_distance"]] = 0.0
    return np.where(reads > 0, cost, 0.0)


def predicted_seconds(material, scene, config, s=None, frames=None):
    """Predicted Cycles CPU seconds per rendered frame that the trace of `config` costs on `material`
    (cost_at over the render camera's pixels of it, times the scene's samples), averaged over the
    frames (default: the current one). `s`: the material's settings as prediction.applied gives them
    (default: read them). 0 without an active camera."""
    cam = scene.camera
    if cam is None:
        return 0.0
    if s is None:
        s, _ = prediction.applied(material)
    samples = scene.cycles.samples if hasattr(scene, "cycles") else 1
    current = scene.frame_current
    total = []
    try:
        for f in frames or [current]:
            scene.frame_set(f)
            pixels, dist = prediction.coverage(material, cam, scene, s.uv_map, s.units)
            mean_cost = float(np.mean(cost_at(config, dist))) if len(dist) else 0.0
            total.append(pixels * samples * mean_cost / 1e6)
    finally:
        scene.frame_set(current)
    return float(np.mean(total))


def _near_at(mat, cameras, scene, frame):
    scene.frame_set(frame)
    return _nearest(mat, cameras)
