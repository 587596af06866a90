"""A fixed demo scene for the renderer's tests and its speed benchmark (`python -m socialwm.sim.demo`)."""
from __future__ import annotations

import time

import numpy as np

from socialwm.sim.render import EgoRenderer


def demo_scene(n_humans=6):
    """A two-room flat with a doorway, corridor and furniture boxes (~40 wall segments).
    Returns walls (S,2,2), wall_texture (S,), wall_rgb (S,3), humans_xy (n,2), human_rgb (n,3)."""
    segs = []

    def box(x0, y0, x1, y1):
        segs.extend([((x0, y0), (x1, y0)), ((x1, y0), (x1, y1)),
                     ((x1, y1), (x0, y1)), ((x0, y1), (x0, y0))])

    # outer walls 12 x 8, split into 2 m pieces as a generator would
    for xs in range(0, 12, 2):
        segs.append(((xs, 0), (xs + 2, 0)))
        segs.append(((xs + 2, 8), (xs, 8)))
    for ys in range(0, 8, 2):
        segs.append(((0, ys + 2), (0, ys)))
        segs.append(((12, ys), (12, ys + 2)))
    # interior wall at x = 6 with a 1 m doorway at y in [3.5, 4.5]
    segs += [((6, 0), (6, 3.5)), ((6, 4.5), (6, 8))]
    segs += [((6, 3.5), (6.1, 3.5)), ((6, 4.5), (6.1, 4.5))]
    segs += [((6.1, 0), (6.1, 3.5)), ((6.1, 4.5), (6.1, 8))]
    box(2.0, 6.2, 3.6, 7.2)      # cupboard
    box(9.0, 1.0, 10.0, 1.8)     # table
    box(8.5, 5.5, 9.3, 6.3)      # shelf
    box(3.5, 1.0, 4.1, 1.6)      # column
    walls = np.array(segs, np.float64)
    S = len(walls)
    wall_texture = (np.arange(S) // 4) % 8
    palette = np.array([[200, 190, 170], [170, 80, 60], [150, 160, 175], [190, 200, 160],
                        [210, 180, 140], [140, 110, 80], [180, 200, 210], [205, 195, 185]],
                       np.uint8)
    wall_rgb = palette[wall_texture]
    humans = np.array([[4.0, 4.2], [8.2, 3.6], [3.0, 2.6], [9.5, 6.8], [7.5, 2.0],
                       [10.5, 4.5]])[:n_humans]
    human_rgb = np.array([[200, 40, 40], [40, 110, 200], [230, 180, 40], [60, 150, 70],
                          [150, 60, 160], [240, 240, 235]], np.uint8)[:n_humans]
    return walls, wall_texture, wall_rgb, humans, human_rgb


def bench_render(width, height, n_frames=500):
    """Time EgoRenderer.render on the demo scene (42 walls, 6 humans) in this process, with
    BLAS / OpenMP / cv2 pools limited to one thread. The robot walks and turns so the image
    changes every frame; styles alternate. Returns {'width', 'height', 'n_frames', 'n_walls',
    'n_humans', 'frames_per_s' (wall clock, perf_counter), 'cpu_frames_per_s' (process CPU
    time: robust to other jobs on a shared machine), 'ms_per_frame'}."""
    from threadpoolctl import threadpool_limits

    from socialwm.sim.config import CameraConfig

    limit = threadpool_limits(1)
    ren = EgoRenderer(CameraConfig(width=int(width), height=int(height)))
    cv2 = ren._cv2
    cv2_threads = cv2.getNumThreads() if cv2 is not None else None
    if cv2 is not None:
        cv2.setNumThreads(1)
    try:
        with limit:
            walls, tex, rgb, humans, hrgb = demo_scene(6)
            i = np.arange(n_frames)
            poses = np.stack([1.5 + (0.004 * i) % 3.0, 4.0 + 0.5 * np.sin(0.01 * i), 0.013 * i],
                             axis=1)
            for j in range(min(20, n_frames)):
                ren.render(walls, tex, rgb, poses[j], humans, hrgb)
            t0, c0 = time.perf_counter(), time.process_time()
            for j in range(n_frames):
                ren.render(walls, tex, rgb, poses[j], humans, hrgb,
                           style="home" if j % 2 else "transfer")
            dt, dc = time.perf_counter() - t0, time.process_time() - c0
    finally:
        if cv2 is not None:
            cv2.setNumThreads(cv2_threads)
    return {"width": int(width), "height": int(height), "n_frames": int(n_frames),
            "n_walls": int(len(walls)), "n_humans": int(len(humans)),
            "frames_per_s": n_frames / dt, "cpu_frames_per_s": n_frames / max(dc, 1e-9),
            "ms_per_frame": 1000.0 * dt / n_frames}


if __name__ == "__main__":
    for wh in (128, 224):
        print(bench_render(wh, wh))
