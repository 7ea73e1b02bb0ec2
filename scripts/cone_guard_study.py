"""Can a cheap guard stop relaxed cones from skipping thin features? A numpy study against the exact
first hit (max_mip.exact_hit), 20 degrees, 0.08 UV of relief, 2048 seeded rays per map, at 24 and 32 reads.

Methods (one read = one texture fetch):
- relaxed: the cone method as it ships (cone_maps.cone_trace on the relaxed map).
- strict: the same trace on the conservative cone map (cone_maps.relaxed_cone_map(strict=True)).
- pyramid S: relaxed steps, each followed by one Closest read of the max-mip level of S-texel cells at the
  landing point (2 reads per step): where the ray may have reached that cell's shallowest depth m before
  landing, it is pulled back to max(entry into the cell, m, the strict step from the last point).
- safe S (the one that ships, cone_maps.cone_trace on field_of(heights, guard=True)): conservative steps
  with one fetch (depth, strict cone, cell minimum): the longer of the strict cone step and the max-mip
  skip inside the point's own S-cell (to the cell exit if the ray leaves above the cell minimum, else
  down to it). About 16 more node operations a step, no more reads.
- capped k: relaxed cones capped at k times the strict cone (0 extra reads or ops).
- lazy S: the pyramid bound with no extra read: the cone texture's 4th channel holds each texel's cell minimum
  (min-filtered over 3x3 texels so bilinear filtering never raises it), read by the next fetch anyway; a
  flagged fetch is wasted and the ray pulled back.

Measured (this script, 2048 rays, seed 7; mean/p95/p99 texels; reads = fetches, all at equal reads):
| map (256 px unless said) | reads | relaxed | strict | safe 4 | pyramid 4 | lazy 4 |
|---|---|---|---|---|---|---|
| thin_ridges | 24 | 9.65/34.2/39.9 | 0.34/0.11/11.2 | 0.33/0.11/9.9 | 3.73/28.5/49.8 | 2.53/23.4/48.1 |
| thin_ridges | 32 | 9.60/33.9/38.6 | 0.11/0.001/0.89 | 0.11/0.001/0.89 | 1.98/15.8/46.0 | 1.48/4.61/39.6 |
| boxes | 24 | 0.80/0.00/28.7 | 1.17/9.09/23.0 | 0.45/1.80/12.4 | 1.05/4.36/32.0 | 0.74/1.27/26.6 |
| boxes | 32 | 0.80/0.00/28.6 | 0.59/2.43/16.3 | 0.16/0.05/4.33 | 0.82/1.96/29.4 | 0.63/0.54/25.6 |
| fbm6 | 24 | 0.20/0.31/5.65 | 0.23/0.45/7.18 | 0.20/0.28/6.54 | 0.87/5.18/14.0 | 0.41/1.69/10.2 |
| fbm6 | 32 | 0.10/0.02/2.88 | 0.12/0.03/4.05 | 0.11/0.02/3.87 | 0.51/2.71/11.3 | 0.26/0.43/7.89 |
| fbm6 512 | 32 | 0.15/0.08/4.71 | 0.15/0.10/4.92 | 0.14/0.08/3.89 | 0.66/3.26/14.5 | 0.20/0.18/6.71 |
| bricks | 24 | 0.10/0.00/0.05 | 0.28/0.10/8.06 | 0.23/0.07/5.54 | 0.65/0.75/22.8 | 0.43/0.30/16.5 |
| ridges | 24 | 0.20/0.01/0.73 | 0.37/0.07/8.84 | 0.25/0.04/4.12 | 0.88/1.40/40.5 | 0.61/0.37/26.6 |
| block_bricks | 24 | 0.29/0.07/9.88 | 1.00/9.25/19.1 | 0.55/2.39/14.9 | 3.22/22.4/31.1 | 1.76/14.7/25.6 |
| sine | 32 | 0.10/0.00/0.18 | 0.27/0.01/12.4 | 0.27/0.01/12.4 | 0.89/8.44/18.1 | 0.75/5.82/17.3 |
(fbm8 follows fbm6; capped 2 equals relaxed except on boxes, p99 28.6 -> 3.4 at 32, and does not help
thin_ridges.) What it found:
- Relaxed cones step over one-texel ridges (thin_ridges; two-texel ridges are fine, p95 0.000): the rays
  that fail start beside a ridge and hit it at t 0.02-0.14; a ridge texel is the first contact of the
  bake's segment, never hidden, so it never narrows the cone, and one step enters and leaves the ridge.
  Taking the chain's 3x3 minimum in the hidden test, or baking at 2x, does not fix it (measured). The
  bundled bricks read as ridges are not thin enough to show it in numpy (p95 0.005 at 24 reads).
- Bounding the relaxed step by the pyramid (pyramid, lazy) is the worst of both: every pull-back spends
  a read and lands where a strict step would, so it converges slower than strict cones alone.
- Safe = strict cone step or the in-cell max-mip skip, whichever is longer: conservative (no step
  passes the first hit: tests/test_cone_guard.py), same reads, about 16 more node operations a step
  (the cell exit: 2 x (multiply-add, floor, add, subtract, divide), then min, min, max, subtract, max,
  and a dot product to pick the channel; the cell constants once per pixel) and one more
  channel in the cone image. It fixes thin ridges and boxes' tail and matches relaxed on fBm, but loses
  where relaxed cones were right (bricks p99 0.05 -> 5.5 at 24, sine 0.18 -> 12.4 at 32): an option for
  maps with thin features, not a new default. Cell sizes 2, 4, 8 are within 0.03 texel mean.
- The strict bake is quicker than the relaxed one (0.1-0.4 s vs 0.1-1.3 s at 256 px, 4.3 vs 7.7 s at 512).
Usage: PYTHONPATH=. python scripts/cone_guard_study.py [--quick] [--sizes 4,8,16]
"""

import argparse
import sys
import time

import numpy as np

from parallax_addon import cone_maps, max_mip, ray_math, relief_maps
from parallax_addon import numpy_parallax as npx

F32 = np.float32
SCALE, ELEVATION, RAYS, SEED = 0.08, 20.0, 2048, 7
READS = (24, 32)
CAPS = (2,)  # capped k: each relaxed cone at most k times the strict one
MAPS = [(name, 256) for name in relief_maps.MAPS] + [("fbm6", 512)]


def rays(count, elevation, seed):
    rng = np.random.default_rng(seed)
    e, az = np.radians(elevation), rng.uniform(0, 2 * np.pi, count)
    view = np.stack([np.cos(e) * np.cos(az), np.cos(e) * np.sin(az), np.full(count, np.sin(e))], 1)
    return rng.uniform(0, 1, (count, 2)).astype(F32), view.astype(F32)


def cell_min(depth, size):
    """(H/S, W/S): the shallowest depth of the bilinear surface over each S-texel cell of patches (its
    (S + 1)^2 corner samples), as max_mip.bake's level of that size."""
    corner = np.minimum(
        np.minimum(depth, np.roll(depth, -1, 1)), np.minimum(np.roll(depth, -1, 0), np.roll(depth, (-1, -1), (0, 1)))
    )
    level, s = corner, 1
    while s < size:
        level = np.minimum(
            np.minimum(level[0::2, 0::2], level[0::2, 1::2]), np.minimum(level[1::2, 0::2], level[1::2, 1::2])
        )
        s *= 2
    return level


def cell_channel(depth, size):
    """Per texel, the minimum of the cell minima its bilinear footprint can touch: texel i's value is read
    by points x in (i - 1, i + 1) (x = u W - 0.5), so the texel's cell minimum, 3x3 min-filtered."""
    h, w = depth.shape
    level = cell_min(depth, size)
    per_texel = np.repeat(np.repeat(level, size, 0), size, 1)[:h, :w]
    return cone_maps.guard_min(per_texel)


class Ray:
    """The ray in texel coordinates of the bilinear patches, for cell geometry."""

    def __init__(self, start, p, w, h):
        self.s0 = (start * (w, h) - 0.5).astype(np.float64)
        self.d = (-p * (w, h)).astype(np.float64)

    def cell(self, t, size):
        return np.floor((self.s0 + self.d * t[:, None]) / size)

    def exit(self, t, size):
        """The depth at which the ray leaves the S-cell holding its point at t."""
        c = self.cell(t, size)
        plane = (c + (self.d > 0)) * size
        with np.errstate(divide="ignore", invalid="ignore"):
            ta = np.where(np.abs(self.d) > 1e-9, (plane - self.s0) / self.d, np.inf)
        return ta.min(axis=1)

    def entry(self, t, size):
        """The depth at which the ray entered the S-cell holding its point at t."""
        c = self.cell(t, size)
        plane = (c + (self.d < 0)) * size
        with np.errstate(divide="ignore", invalid="ignore"):
            ta = np.where(np.abs(self.d) > 1e-9, (plane - self.s0) / self.d, -np.inf)
        return ta.max(axis=1)


def guarded_trace(uv, view, depth, relaxed, strict, scale, reads, size, lazy, guard_inside=True):
    """Relaxed cone steps bounded by the max-mip level of `size`-texel cells (see the module docstring).
    Returns (uv, t, reads, pulls): pulls the mean number of pull-backs per ray."""
    uv, view = ray_math.as_inputs(uv, view)
    h, w = depth.shape
    p = npx.offset_vector(view, scale)
    neg_p = (-p).astype(F32)
    plen = np.sqrt((p[:, 0] ** 2 + p[:, 1] ** 2).astype(F32)).astype(F32)
    start = uv.astype(F32)
    ray = Ray(start, p, w, h)
    level = cell_min(depth, size)
    channel = cell_channel(depth, size) if lazy else None
    n = uv.shape[0]
    zero = np.zeros(n, F32)
    t, t_a, g_a, t_b, g_b, found, d = (zero.copy() for _ in range(7))
    t_prev, safe_prev = zero.copy(), zero.copy()  # the last accepted point and its strict step's depth
    fresh = np.ones(n, bool)  # this point needs no check (the start, or a pulled-back point)
    pulls = np.zeros(n)
    loops = reads if lazy else reads // 2

    def sample(a, at):
        return npx.sample_image(a, (neg_p * at[:, None] + start).astype(F32), "Linear", "REPEAT")

    def exact_min(at):
        c = ray.cell(at, size).astype(np.int64)
        return level[c[:, 1] % level.shape[0], c[:, 0] % level.shape[1]]

    def pull(at, m, inside):
        """The pulled-back depth where the ray may have reached the cell's shallowest depth, else at."""
        back = np.minimum(at, np.maximum(np.maximum(ray.entry(at, size), m), safe_prev)).astype(F32)
        flag = (~fresh) & (found == 0) & (at >= m) & (back < at)
        if not guard_inside:
            flag &= ~inside
        return flag, back

    for _ in range(loops):
        d, c = sample(depth, t), sample(relaxed, t)
        cs = sample(strict, t)
        if lazy:  # check this fetch's point by its own cell-minimum channel; a flagged fetch is wasted
            flag, back = pull(t, sample(channel, t), t >= d)
            pulls += flag
            fresh = flag.copy()
            keep = ~flag
        else:
            keep = np.ones(n, bool)
        g = (t - d).astype(F32)
        above = (g < 0).astype(F32)
        upd = keep & (found == 0)
        new_found = np.where(keep, np.maximum(found, 1 - above), found)
        t_a = np.where(keep & (above > 0), t, t_a)
        g_a = np.where(keep & (above > 0), g, g_a)
        t_b = np.where(keep & (above == 0), t, t_b)
        g_b = np.where(keep & (above == 0), g, g_b)
        step = (ray_math.safe_div(c, (plen + c).astype(F32)) * (d - t)).astype(F32)
        sstep = (ray_math.safe_div(cs, (plen + cs).astype(F32)) * (d - t)).astype(F32)
        safe_prev = np.where(upd, t + np.maximum(sstep, 0), safe_prev).astype(F32)
        t_prev = np.where(upd, t, t_prev)
        found = new_found
        nxt = np.where(found > 0, (t_a + t_b) * F32(0.5), t + step).astype(F32)
        if lazy:
            nxt = np.where(keep, nxt, back).astype(F32)
        else:  # the extra read: the landing point's cell minimum, exact (Closest)
            fresh = np.zeros(n, bool)
            flag, back = pull(nxt, exact_min(nxt), nxt >= sample(depth, nxt))
            pulls += flag
            nxt = np.where(flag, back, nxt).astype(F32)
        t = nxt
    wgt = np.clip(ray_math.safe_div(g_a, (g_a - g_b).astype(F32)), 0.0, 1.0).astype(F32)
    t_f = np.where(found > 0, (t_b - t_a) * wgt + t_a, np.maximum(d, t_a)).astype(F32)
    return (neg_p * t_f[:, None] + start).astype(F32), t_f, loops * (1 if lazy else 2), pulls.mean()


def methods(sizes):
    out = [("relaxed", None), ("strict", None)]
    out += [("pyramid {}".format(s), ("pyramid", s)) for s in sizes]
    out += [("lazy {}".format(s), ("lazy", s)) for s in sizes]
    out += [("safe {}".format(s), ("safe", s)) for s in sizes]
    out += [("capped {}".format(k), ("capped", k)) for k in CAPS]
    return out


def measure(name, n, sizes, log):
    values = relief_maps.MAPS[name](n)
    depth = max_mip.depth_of(values)
    t0 = time.perf_counter()
    relaxed = cone_maps.relaxed_cone_map(depth, exact_radius=cone_maps.EXACT_RADIUS)
    t1 = time.perf_counter()
    strict = cone_maps.relaxed_cone_map(depth, exact_radius=cone_maps.EXACT_RADIUS, strict=True)
    t2 = time.perf_counter()
    log("{} {} px: relaxed bake {:.1f} s, strict bake {:.1f} s".format(name, n, t1 - t0, t2 - t1))
    uv, view = rays(RAYS, ELEVATION, SEED)
    exact, _ = max_mip.exact_hit(uv, view, depth, SCALE)
    rows = []
    for reads in READS:
        for label, how in methods(sizes):
            pulls = 0.0
            if how is None:
                field = cone_maps.ConeField(depth, relaxed if label == "relaxed" else strict)
                r = cone_maps.cone_trace(uv, view, field, SCALE, reads)
                got, used = r.uv, r.reads
            elif how[0] == "capped":
                field = cone_maps.ConeField(depth, np.minimum(relaxed, strict * F32(how[1])))
                r = cone_maps.cone_trace(uv, view, field, SCALE, reads)
                got, used = r.uv, r.reads
            elif how[0] == "safe":  # as shipped: cone_maps.cone_trace on field_of(guard=True)'s field
                field = cone_maps.ConeField(depth, strict, cell=cone_maps.cell_channel(depth, how[1]), cell_size=how[1])
                r = cone_maps.cone_trace(uv, view, field, SCALE, reads)
                got, used = r.uv, r.reads
            else:
                lazy = how[0] == "lazy"
                got, _, used, pulls = guarded_trace(uv, view, depth, relaxed, strict, SCALE, reads, how[1], lazy)
            s = npx.error_summary(npx.texel_error(got, exact, (n, n)))
            rows.append((reads, label, used, s, pulls))
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="thin_ridges and fbm6 at 256 px only")
    ap.add_argument("--sizes", default="4", help="pyramid cell sizes in texels (comma separated)")
    args = ap.parse_args(argv)
    sizes = [int(s) for s in args.sizes.split(",") if s]
    maps = [("thin_ridges", 256), ("fbm6", 256)] if args.quick else MAPS
    log = lambda m: print(m, file=sys.stderr, flush=True)
    print("| map | reads | method | reads used | mean | p95 | p99 | max | pull-backs / ray |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name, n in maps:
        for reads, label, used, s, pulls in measure(name, n, sizes, log):
            print(
                "| {} {} | {} | {} | {} | {:.3f} | {:.3f} | {:.3f} | {:.1f} | {:.2f} |".format(
                    name, n, reads, label, used, s["mean"], s["p95"], s["p99"], s["max"], pulls
                ),
                flush=True,
            )


if __name__ == "__main__":
    main()
