"""Time the run-time collision handling: ``model.forward(..., handle_collision=True)``.

    .venv/bin/python benchmarks/bench_collision.py [model.npz] [--repeat 10]

Prints, per pose, the skin surface vertices found inside a muscle, and the median wall and
CPU time of the collision step alone and of the whole forward pass, for one hand. (CPU time
is the fairer number on a shared machine.)
"""

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import nimble_addon as na
from nimble_addon import collision


def timed(fn, repeat):
    walls, cpus = [], []
    for _ in range(repeat):
        w, c = time.perf_counter(), time.process_time()
        fn()
        walls.append(time.perf_counter() - w)
        cpus.append(time.process_time() - c)
    return 1e3 * float(np.median(walls)), 1e3 * float(np.median(cpus))


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("model", nargs="?", default=None)
    ap.add_argument("--repeat", type=int, default=10)
    a = ap.parse_args(argv)
    model = na.load_packaged(a.model) if a.model else na.load_model()
    rng = np.random.default_rng(0)
    poses = {n: model.pose_presets[n] for n in ("fist", "thumb_adduction", "spread", "pinch")
             if n in model.pose_presets}
    for i, aa in enumerate(model.theta_to_pose_aa(rng.standard_normal((3, 30)))):
        poses[f"random_{i}"] = aa
    model.forward(pose_aa=poses[next(iter(poses))], handle_collision=True)  # warm the cache
    print(f"{'pose':18s} {'inside':>6s} {'collision ms wall/cpu':>22s} "
          f"{'forward ms':>11s} {'forward+collision ms wall/cpu':>30s}")
    worst = 0.0
    for name, aa in poses.items():
        out = model.forward(pose_aa=aa)
        s, m = out.skin_v[0], out.muscle_v[0]
        _, info = collision.resolve_skin_muscle(s, m, model)
        cw, cc = timed(lambda: collision.resolve_skin_muscle(s, m, model), a.repeat)
        fw, _ = timed(lambda: model.forward(pose_aa=aa), a.repeat)
        tw, tc = timed(lambda: model.forward(pose_aa=aa, handle_collision=True), a.repeat)
        worst = max(worst, cc)
        print(f"{name:18s} {info['n_inside']:6d} {cw:10.1f} / {cc:9.1f} {fw:11.1f} "
              f"{tw:14.1f} / {tc:13.1f}")
    print(f"worst collision step (CPU): {worst:.1f} ms (bound: 50 ms)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
