"""Core speed and memory on the packaged model: geometry at B = 1, 16, 64 (float32, the
default, and float64), the three texture maps at 2048² and 1024², the collision step, and
the memory per hand. Prints the thread count it ran with.

    .venv/bin/python benchmarks/bench_core.py [--threads N] [--repeat 9] [--json]
        [--root DIR]   # time another checkout's nimble_addon (e.g. an older commit)

--threads sets OPENBLAS_NUM_THREADS / OMP_NUM_THREADS / MKL_NUM_THREADS before numpy loads.
The 1024² maps are the packaged maps resampled by ``save_official`` (the authors' size) and
loaded back, i.e. full-resolution components as the authors' files hold them. Asserts
nothing; compare figures measured in alternating blocks (benchmarks/compare_authors.py).
"""

import argparse
import json
import os
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path


def parse(argv):
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--repeat", type=int, default=9)
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--root", default=str(Path(__file__).resolve().parents[1]))
    ap.add_argument("--cases", default="geometry,textures,collision,memory")
    ap.add_argument("--official-1024", default=None,
                    help="a save_official folder at 1024² (made in a temporary folder if absent)")
    return ap.parse_args(argv)


ARGS = parse(sys.argv[1:]) if __name__ == "__main__" else None
if ARGS is not None and ARGS.threads:
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = str(ARGS.threads)

import numpy as np  # noqa: E402


def timed(fn, repeat):
    fn()  # warm-up (caches, compiled arrays, lazily read maps)
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(times))


def thread_count():
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        if os.environ.get(var):
            return int(os.environ[var])
    return os.cpu_count()


def geometry_cases(na, model, repeat):
    rng = np.random.default_rng(0)
    out = {}
    for b in (1, 16, 64):
        args = dict(theta=rng.normal(size=(b, 30)), beta=rng.normal(size=(b, 20)))
        out[f"geometry B={b}"] = timed(lambda: model.forward(**args), repeat)
        try:
            out[f"geometry B={b} float64"] = timed(
                lambda: model.forward(**args, dtype=np.float64), repeat)
        except ValueError:  # a checkout without the dtype option
            pass
    return out


def texture_cases(na, model, repeat, official_1024):
    rng = np.random.default_rng(1)
    alpha = rng.normal(size=(1, 10)) * 0.5
    out = {}
    h, _ = model.textures_space["diffuse"].size
    out[f"textures 3 maps {h}²"] = timed(lambda: model.textures(alpha), max(3, repeat // 3))
    if official_1024 is not None:
        small = na.load_model(official_1024)
        side, _ = small.textures_space["diffuse"].size
        out[f"textures 3 maps {side}²"] = timed(lambda: small.textures(alpha),
                                                max(3, repeat // 3))
    return out


def collision_case(na, model, repeat):
    from nimble_addon import collision

    best = None
    rng = np.random.default_rng(2)
    candidates = [model.pose_presets[n] for n in ("fist", "thumb_adduction", "pinch", "grasp")
                  if n in (model.pose_presets or {})]
    candidates += list(model.theta_to_pose_aa(rng.standard_normal((6, 30))))
    for aa in candidates:  # the pose with the most skin vertices inside a muscle
        o = model.forward(pose_aa=aa)
        _, info = collision.resolve_skin_muscle(o.skin_v[0], o.muscle_v[0], model)
        if best is None or info["n_inside"] > best[1]:
            best = (aa, info["n_inside"])
    aa, n_inside = best
    t_plain = timed(lambda: model.forward(pose_aa=aa), repeat)
    t_coll = timed(lambda: model.forward(pose_aa=aa, handle_collision=True), repeat)
    return {f"collision step ({n_inside} skin vertices inside)": t_coll - t_plain}


def memory_cases(na, model):
    rng = np.random.default_rng(3)
    out = {}
    for b in (16, 256):
        theta = rng.normal(size=(b, 30))
        model.forward(theta=theta[:1])
        tracemalloc.start()
        res = model.forward(theta=theta)
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        output = sum(a.nbytes for a in (res.vertices, res.joints, res.rest_joints, res.pose_aa))
        out[f"forward B={b}: output MB per hand"] = output / b / 1e6
        out[f"forward B={b}: working MB (peak - output)"] = (peak - output) / 1e6
    alpha = rng.normal(size=(4, 10))
    model.textures(alpha[:1])
    tracemalloc.start()
    maps = model.textures(alpha)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    output = sum(m.nbytes for m in maps.values())
    out["textures B=4: output MB per hand"] = output / 4 / 1e6
    out["textures B=4: working MB (peak - output)"] = (peak - output) / 1e6
    return out


def main(args):
    sys.path.insert(0, args.root)
    import nimble_addon as na

    model = na.load_model()
    cases = set(args.cases.split(","))
    result = {"threads": thread_count(), "root": args.root,
              "load average": os.getloadavg()[0]}
    if "geometry" in cases:
        result.update(geometry_cases(na, model, args.repeat))
    if "textures" in cases:
        official = args.official_1024
        tmp = None
        if official is None and hasattr(na.formats.official, "AUTHORS_TEXTURE_SIZE"):
            tmp = tempfile.TemporaryDirectory(prefix="nimble_bench_")
            official = na.save_official(model, tmp.name, geodesics=False)
        result.update(texture_cases(na, model, args.repeat, official))
        if tmp is not None:
            tmp.cleanup()
    if "collision" in cases:
        result.update(collision_case(na, model, args.repeat))
    if "memory" in cases:
        result.update(memory_cases(na, model))
    if args.json:
        print(json.dumps(result))
        return 0
    print(f"threads: {result.pop('threads')}   load average: {result.pop('load average'):.1f}"
          f"   code: {result.pop('root')}")
    for name, value in result.items():
        unit = "" if "MB" in name else " ms"
        print(f"  {name:48s} {value:9.2f}{unit}")
    return 0


if __name__ == "__main__":
    sys.exit(main(ARGS))
