"""Batch throughput and the pipeline's share beyond Cycles' own render time, at the dataset
preset.

    .venv/bin/python benchmarks/bench_batch.py [--samples 24] [--resolution 256] [--model PATH]
        [--device auto|cpu|optix|cuda|hip|oneapi|metal] [--cores N]

Runs ``nimble_render batch`` in this process on a fresh output folder and prints
- Cycles: the summed time of the render calls (``bpy.ops.render.render``: scene sync, BVH,
  path tracing, denoising) - Blender's own work;
- pipeline: everything else in the batch (sampling parameters, the forward pass, mesh and
  texture updates, world/light/camera, PNG/JSON writes, resume checks, manifests), per sample
  and with the one-off scene set-up (model load, meshes, materials) included;
the overhead as a percentage of Cycles' time, and the throughput: samples per hour, per
hour per core (``--cores``, default the machine's), and the share of the wall time outside
Cycles, with and without the one-off set-up (paid once per worker process).
Uses the packaged model when it exists, else a toy model built on the fly.
"""

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "rendering"))
sys.path.insert(0, str(ROOT / "tests"))


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--samples", type=int, default=24,
                    help="job size (the one-off set-up is amortized over it)")
    ap.add_argument("--resolution", type=int, default=None, help="default: the preset's")
    ap.add_argument("--model", default=None)
    ap.add_argument("--passes", nargs="*", default=[])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--cores", type=int, default=None, help="cores the job used (default: all)")
    a = ap.parse_args(argv)
    from run_cli import load_extension

    ext = load_extension()
    import importlib

    importlib.import_module(ext.__name__ + ".nimble_addon")
    tmp = Path(tempfile.mkdtemp(prefix="nimble_bench_"))
    model = a.model
    if model is None:
        if ext.nimble_addon.PACKAGED_MODEL_PATH.is_file():
            model = ""
        else:
            from toy_model import write_toy_official

            model = str(write_toy_official(tmp / "toy"))
            print("note: packaged model not built; using the toy model")
    job = {"samples": a.samples, "seed": 7, "preset": "dataset", "model": model,
           "passes": a.passes}
    if a.resolution:
        job["resolution"] = [a.resolution, a.resolution]
    (tmp / "job.json").write_text(json.dumps(job))
    t0 = time.perf_counter()
    rc = ext.cli_main(["batch", "--job", str(tmp / "job.json"), "--out", str(tmp / "out"),
                       "--device", a.device])
    wall = time.perf_counter() - t0
    if rc != 0:
        print(f"batch failed with exit code {rc}")
        return rc
    m = json.loads((tmp / "out" / "manifest.json").read_text())
    st = m["stats"]
    cycles = st["render_seconds"]
    per_sample = st["wall_seconds"] - st["setup_seconds"] - cycles
    total = wall - cycles
    res = m["job"]["resolution"] or "preset"
    print(f"dataset preset, {st['rendered']} samples at {res}, model "
          f"{'packaged' if model == '' else model}")
    print(
        f"Cycles render time:            {cycles:8.2f} s ({cycles / st['rendered']:.2f} s/sample)"
    )
    n = st["rendered"]
    print(
        f"pipeline work between renders: {per_sample:8.2f} s in all ({per_sample / n:.3f} s/sample)"
        f" = {100 * per_sample / cycles:5.1f} % of Cycles"
    )
    print(f"one-off set-up (model, meshes, materials): {st['setup_seconds']:.2f} s")
    print(f"overhead of this {n}-sample job, set-up included: {total:8.2f} s = "
          f"{100 * total / cycles:5.1f} % of Cycles")
    ok = 100 * total / cycles <= 15.0
    print(f"budget 15 % (this job, set-up included): {'met' if ok else 'NOT met'}")
    import os

    cores = a.cores or os.cpu_count() or 1
    steady = st["wall_seconds"] - st["setup_seconds"]
    with_setup = wall
    print(f"throughput on {st.get('device', a.device)}: {3600 * n / steady:.0f} samples/hour "
          f"(set-up excluded), {3600 * n / with_setup:.0f} with it; per core ({cores}): "
          f"{3600 * n / steady / cores:.1f} samples/hour/core")
    print(f"share of the wall time outside Cycles: {100 * (steady - cycles) / steady:.1f} % "
          f"per sample (set-up excluded), {100 * (with_setup - cycles) / with_setup:.1f} % of "
          f"this {n}-sample job with the set-up")
    print(f"wall time per sample: {steady / n:.2f} s (Cycles {cycles / n:.2f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
