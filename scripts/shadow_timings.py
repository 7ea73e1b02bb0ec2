"""The cost of the shadow ray per step: Cycles render time of secant 8+3 with no shadow and with a hard
shadow of 4, 8, 16 and 32 steps, on the bench's low-sun scene (the close-up under a sun 20 degrees up
facing the camera, toybox, 256 px, 8 samples).

    .venv/bin/python scripts/shadow_timings.py

Each render is preceded by one that is not timed (sync and shader compile for the changed material);
the step counts are interleaved over 5 rounds and the median is printed: wall clock and this process's
CPU time (Cycles' threads included), and the cost per step from 4 to 32 steps.
"""

import os
import statistics
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import bpy

from parallax_addon import api
from parallax_addon.bench import setups

STEPS = (0, 4, 8, 16, 32)
ROUNDS = 5


def main():
    scene_def = setups.SCENES["lowsun"]
    scene, obj = setups.build(scene_def, scene_def.resolution)
    mat, _ = setups.asset_material("Bench", "toybox", scene_def)
    obj.data.materials.append(mat)
    scene.cycles.samples = 8
    times = {n: ([], []) for n in STEPS}
    for _ in range(ROUNDS):
        for n in STEPS:
            api.update(
                mat, method="secant", layers=8, refine_steps=3, shadow="HARD" if n else None, shadow_steps=n or None
            )
            bpy.ops.render.render(write_still=False)
            cpu, wall = time.process_time(), time.perf_counter()
            bpy.ops.render.render(write_still=False)
            times[n][0].append(time.process_time() - cpu)
            times[n][1].append(time.perf_counter() - wall)
    cpu = {n: statistics.median(times[n][0]) for n in STEPS}
    wall = {n: statistics.median(times[n][1]) for n in STEPS}
    for n in STEPS:
        print("shadow steps {:2d}: wall {:.3f} s, CPU {:.3f} s".format(n, wall[n], cpu[n]))
    span = STEPS[-1] - STEPS[1]
    per_wall, per_cpu = (wall[32] - wall[4]) / span, (cpu[32] - cpu[4]) / span
    print(
        "per shadow step (4 to 32): wall {:.4f} s ({:.1%} of no shadow), CPU {:.4f} s ({:.1%})".format(
            per_wall, per_wall / wall[0], per_cpu, per_cpu / cpu[0]
        )
    )


if __name__ == "__main__":
    main()
