"""Side by side with the authors' torch ``NIMBLELayer``: agreement of the outputs and timings
in alternating blocks, on folders written by ``save_official`` from the packaged model.

    .venv/bin/python benchmarks/compare_authors.py --authors-python VENV/bin/python \\
        --layer-dir DIR [--work /tmp/nimble_authors] [--blocks 3] [--threads 2] \\
        [--before DIR]   # also time an older checkout of this project

DIR holds their NIMBLELayer.py and utils.py (from their repository; never part of this
one) plus stubs for trimesh and pytorch3d, which only their collision, smoothing and export
use (see benchmarks/authors_side.py). The exports (about 0.6 GB at 1024², 1.8 GB at 2048²)
are written under --work once. Asserts nothing.
"""

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import nimble_addon  # noqa: E402


def run_json(cmd, env):
    res = subprocess.run(cmd, capture_output=True, text=True, env=env, check=True)
    return json.loads(res.stdout.strip().splitlines()[-1])


def agreement(a, export, work):
    rng = np.random.default_rng(7)
    b = 4
    inputs = dict(theta=rng.random((b, 30)) * 2 - 1, beta=rng.random((b, 20)) * 2 - 1,
                  alpha=rng.random((b, 10)) - 0.5)
    np.savez(work / "inputs.npz", **inputs)
    ours = nimble_addon.load_model(export)
    rows = {}
    for dtype in ("float32", "float64"):
        out_path = work / f"authors_{dtype}.npz"
        subprocess.run([a.authors_python, str(ROOT / "benchmarks" / "authors_side.py"),
                        "--layer-dir", a.layer_dir, "--export", str(export), "--mode",
                        "outputs", "--dtype", dtype, "--inputs", str(work / "inputs.npz"),
                        "--out", str(out_path)], check=True)
        theirs = np.load(out_path)
        mine = ours.forward(theta=inputs["theta"], beta=inputs["beta"], dtype=np.dtype(dtype))
        maps = ours.textures(inputs["alpha"])
        tex = np.concatenate([maps[m][..., ::-1] for m in ("diffuse", "normal", "spec")], -1)
        rows[dtype] = {
            "skin mm": float(np.abs(theirs["skin"] - mine.skin_v).max()),
            "bones mm": float(np.abs(theirs["bone"] - mine.bone_v).max()),
            "muscles mm": float(np.abs(theirs["muscle"] - mine.muscle_v).max()),
            "joints mm": float(np.abs(theirs["joints"] - mine.joints).max()),
            "texels": float(np.abs(theirs["tex"] - tex).max()),
        }
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--authors-python", required=True)
    ap.add_argument("--layer-dir", required=True)
    ap.add_argument("--work", default="/tmp/nimble_authors")
    ap.add_argument("--blocks", type=int, default=3)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=9)
    ap.add_argument("--before", default=None)
    a = ap.parse_args(argv)
    work = Path(a.work)
    work.mkdir(parents=True, exist_ok=True)
    model = nimble_addon.load_model()
    exports = {1024: work / "export1024", 2048: work / "export2048"}
    for size, folder in exports.items():
        if not (folder / "NIMBLE_TEX_DICT.pkl").is_file():
            nimble_addon.save_official(model, folder,
                                       texture_size=None if size == 2048 else size)
    rows = agreement(a, exports[1024], work)
    print("agreement with their layer (4 hands, max abs difference):")
    for dtype, r in rows.items():
        print(f"  {dtype}: " + ", ".join(f"{k} {v:.2g}" for k, v in r.items()))

    env = dict(os.environ, OPENBLAS_NUM_THREADS=str(a.threads), OMP_NUM_THREADS=str(a.threads),
               MKL_NUM_THREADS=str(a.threads))
    sides = {
        "authors": lambda: {
            **run_json([a.authors_python, str(ROOT / "benchmarks" / "authors_side.py"),
                        "--layer-dir", a.layer_dir, "--export", str(exports[1024]),
                        "--threads", str(a.threads), "--repeat", str(a.repeat)], env),
            **run_json([a.authors_python, str(ROOT / "benchmarks" / "authors_side.py"),
                        "--layer-dir", a.layer_dir, "--export", str(exports[2048]),
                        "--threads", str(a.threads), "--repeat", str(a.repeat),
                        "--textures-only"], env)},
        "now": lambda: run_json([sys.executable, str(ROOT / "benchmarks" / "bench_core.py"),
                                 "--json", "--cases", "geometry,textures", "--repeat",
                                 str(a.repeat), "--official-1024", str(exports[1024]),
                                 "--threads", str(a.threads)], env),
    }
    if a.before:
        # an older checkout may not read the UV file's OBJ-line form: give it the rest only
        geometry_and_maps = work / "export1024_without_uv"
        geometry_and_maps.mkdir(exist_ok=True)
        for name in ("NIMBLE_DICT_9137.pkl", "NIMBLE_TEX_DICT.pkl"):
            link = geometry_and_maps / name
            if not link.exists():
                link.symlink_to((exports[1024] / name).resolve())
        sides["before"] = lambda: run_json(
            [sys.executable, str(ROOT / "benchmarks" / "bench_core.py"), "--json", "--cases",
             "geometry,textures", "--repeat", str(a.repeat), "--root", a.before,
             "--official-1024", str(geometry_and_maps), "--threads", str(a.threads)], env)
    blocks = {name: [] for name in sides}
    loads = []
    for _ in range(a.blocks):
        for name, fn in sides.items():
            loads.append(os.getloadavg()[0])
            blocks[name].append(fn())
    cases = ["geometry B=1", "geometry B=16", "geometry B=64", "textures 3 maps 2048²",
             "textures 3 maps 1024²"]
    names = list(sides)
    print(f"\ntimings, ms, median of {a.blocks} alternating blocks of {a.repeat} runs, "
          f"{a.threads} threads each, load average {min(loads):.1f}-{max(loads):.1f}:")
    print(f"  {'case':26s}" + "".join(f"{n:>10s}" for n in names) + f"{'now/authors':>13s}")
    for case in cases:
        med = {n: float(np.median([blk[case] for blk in blocks[n] if case in blk]))
               for n in names}
        print(f"  {case:26s}" + "".join(f"{med[n]:10.1f}" for n in names)
              + f"{med['now'] / med['authors']:13.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
