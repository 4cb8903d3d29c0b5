"""Costs of the dataset checks, bpy-free:

    .venv/bin/python benchmarks/bench_reliability.py

- a root rotation draw (inverted angle distribution) for cone ranges from 180 deg to 1e-6 deg,
  and, for comparison, the draws per accepted angle a rejection loop would need (its
  expected count, analytic);
- ``draw_sample`` for a whole sample;
- the job validator (``parse_job``) and a completeness check (``sample_state``) per sample.
"""

import json
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from nimble_addon import dataset as ds


def per_call(fn, n):
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n


def main():
    rng = np.random.default_rng(0)
    print("root rotation draw (ms) | rejection loop: expected tries per angle")
    for deg in (180.0, 30.0, 1.0, 0.1, 1e-6):
        t = per_call(lambda: ds.random_rotation_aa(rng, deg), 2000)
        a = math.radians(deg)
        # The loop accepted u ~ U(0, A) with probability (1 - cos u) / 2: mean over u.
        accept = (1 - math.sin(a) / a) / 2 if a > 1e-4 else a * a / 12
        print(f"  {deg:>8g} deg: {t * 1e3:.3f} ms | {1 / accept:.3g} tries")
    job = ds.parse_job({"samples": 1000, "root_rotation_deg": 1e-6})
    t = per_call(lambda: ds.draw_sample(job, 7, ["a", "b"]), 500)
    print(f"draw_sample: {t * 1e3:.3f} ms")
    data = {"samples": 10, "seed": 3, "passes": ["depth", "amodal"], "margin": [0.1, 0.2]}
    t = per_call(lambda: ds.parse_job(data, presets=["dataset"], hdris=["a"]), 2000)
    print(f"parse_job: {t * 1e3:.3f} ms")
    with tempfile.TemporaryDirectory() as d:
        (Path(d) / "000000.png").write_bytes(b"x" * 1000)
        ann = {"files": {"000000.png": {"size": 1000}}, "job_digest": job.digest(),
               "joints_3d": np.zeros((25, 3)).tolist()}
        (Path(d) / "000000.json").write_text(json.dumps(ann))
        t = per_call(lambda: ds.sample_state(d, "000000", job.digest()), 2000)
        print(f"sample_state: {t * 1e3:.3f} ms")


if __name__ == "__main__":
    main()
