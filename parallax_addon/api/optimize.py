"""api.optimize: for every parallax material of a scene, the cheapest method and layer count whose
predicted error meets a texel budget from every camera over the frame range, and the distance switch.

The error comes from the numpy prediction (api/prediction.py: the material's own pixels as each camera
sees them, traced by numpy_parallax against the exact hit). The candidates are the cheapest of each
kind: plain parallax (one read), POM (n + 1 reads) and secant with its 3 steps (n + 4); the fewest
layers that meet the budget at every sampled frame are found for each, and the fewest reads win. With
physical units the distance switch (api.lod_distance) is set too, and a material whose every point
stays beyond it for every camera and frame is switched to flat entirely (parallax off: it never
shows at a size that matters). Identical settings already share one group.
"""

import math
from types import SimpleNamespace

import bpy

from .._deps import node_groups
from . import consumers, lod, prediction, record
from . import materials as materials_api  # the parameter is called materials
from .errors import ParallaxError, finite

CANDIDATES = ("parallax", "pom", "secant")
FRAMES = 5  # frames sampled over the scene's range (first and last included)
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


def _candidate(material, s, height, method, budget, cameras, scene, frames):
    """(layers, worst p95) for `method` over the frames, or None if it cannot meet the budget; or the
    string reason when no camera sees the material at any frame."""
    trial = SimpleNamespace(**vars(s))
    trial.method, trial.adaptive = method, False
    trial.refine_steps = node_groups.DEFAULT_REFINE.get(method, 0)
    need, seen = 1, False
    for f in frames:
        scene.frame_set(f)
        if method in node_groups.LAYERED:
            n, p, met = prediction.smallest_layers(material, trial, height, budget, cameras, scene)
            if not p.ok:
                continue
            seen = True
            if not met:
                return None
            need = max(need, n)
        else:
            p = prediction.predict(material, trial, height, cameras, scene)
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
        p = prediction.predict(material, trial, height, cameras, scene)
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
    scene = scene or bpy.context.scene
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
    distance = off = None
    if s.units != "UV":  # first: a material that never comes near enough needs no prediction
        distance = lod.lod_distance(mat, budget_px, scene)
        off = min(_near_at(mat, cameras, scene, f) for f in frames) > distance
    if off:
        report.update(after=None, reads_after=0, lod_distance=_FAR_OFF, parallax_off=True, changed=True)
        report["reads_saved"] = report["reads_before"]
        if apply:
            materials_api.update(mat, lod_distance=_FAR_OFF)
        return report
    reason = prediction.quick_reason(height, cameras)
    if reason:
        return dict(report, reason=reason)
    best, unseen = None, False
    for method in CANDIDATES:
        if getattr(s, "curvature", False) and method not in node_groups.LAYERED:
            continue  # the curved trace needs layers: update() would refuse a single tap
        got = _candidate(mat, s, height, method, budget, cameras, scene, frames)
        if isinstance(got, str):
            unseen = True
            break
        if got is None:
            continue
        refine = node_groups.DEFAULT_REFINE.get(method, 0)
        reads = _reads(method, got[0], refine) + extra
        if best is None or reads < best["reads"]:
            best = {"method": method, "layers": got[0], "refine_steps": refine, "p95": got[1], "reads": reads}
    if unseen:  # the prediction leaves out points within 3 degrees of grazing too
        return dict(report, reason="no camera sees it, or only near grazing, at the sampled frames; left as it is")
    if best is None:
        return dict(report, reason="no candidate meets the budget; left as it is")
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
        parallax_off=False,
        changed=True,
    )
    report["reads_saved"] = report["reads_before"] - report["reads_after"]
    if apply:
        materials_api.update(
            mat,
            method=best["method"],
            layers=max(best["layers"], 1),
            refine_steps=best["refine_steps"],
            adaptive=False,
            lod_distance=report["lod_distance"],
            engine_layers="SAME",  # a fixed count: nothing per pixel for EEVEE to save
        )
    return report


def _near_at(mat, cameras, scene, frame):
    scene.frame_set(frame)
    return _nearest(mat, cameras)
