"""Rig benchmark: prints the rig's speed figures.

    .venv/bin/python benchmarks/bench_rig.py [--model PATH] [--repeats N]

--model: a packaged .npz or the authors' folder; default: the packaged model if it is
built, else a toy model written to a temporary folder (the output says which).
Figures: add_hand with all tissues (cold = including the model load, warm = model cached);
θ change -> depsgraph update, median (collision off); β change including the joint update,
median. Runs in a fresh Blender user folder (the extension is built and installed from zip).
"""

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
os.environ["BLENDER_USER_RESOURCES"] = tempfile.mkdtemp(prefix="nimble_bench_")
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))


def synthetic_full_size(folder):
    """A random model with the paper's sizes (3345 / 5635 / 5990 vertices, dense pose
    correctives): for timing only, before the packaged model exists."""
    import numpy as np

    import nimble_addon
    from toy_model import toy_official_dict

    rng = np.random.default_rng(0)
    toy = nimble_addon.load_model(write_toy(folder / "toy"))
    sizes = {"bone": 3345, "muscle": 5635, "skin": 5990}
    faces = {"bone": 6610, "muscle": 10512, "skin": 9984}
    parts, f_all = [], {}
    sl = toy.tissue_slices
    for t, n in sizes.items():
        src = toy.vert[sl[t]]
        pick = rng.integers(0, len(src), n)
        parts.append(src[pick] + rng.normal(size=(n, 3)))
        f_all[t] = rng.integers(0, n, size=(faces[t], 3))
    vert = np.concatenate(parts)
    v = len(vert)
    w_src = np.concatenate([toy.all_sw[sl[t]][rng.integers(0, sl[t].stop - sl[t].start, n)]
                            for t, n in sizes.items()])
    jreg = np.zeros((25, sizes["bone"]))
    jreg[:, :160] = toy.jreg_bone
    vert[:160] = toy.vert[:160]
    model = nimble_addon.NimbleModel(
        vert=vert, bone_v_sep=sizes["bone"], skin_v_sep=sizes["bone"] + sizes["muscle"],
        bone_f=f_all["bone"], muscle_f=f_all["muscle"], skin_f=f_all["skin"], all_sw=w_src,
        all_pbs=rng.normal(size=(v, 3, 171)) * 0.1, jreg_bone=jreg,
        shape_basis=rng.normal(size=(20, 3 * v)) * 0.1, shape_pm_mean=toy.shape_pm_mean,
        shape_pm_std=toy.shape_pm_std, pose_basis=toy.pose_basis, pose_mean=toy.pose_mean,
        pose_pm_mean=toy.pose_pm_mean, pose_pm_std=toy.pose_pm_std,
        skin_v_surface_mask=np.ones(sizes["skin"], dtype=bool))
    del toy_official_dict
    return str(nimble_addon.save_packaged(model, folder / "synthetic_full.npz"))


def write_toy(folder):
    from toy_model import write_toy_official

    return write_toy_official(folder)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default=None)
    ap.add_argument("--repeats", type=int, default=30)
    ap.add_argument("--synthetic", action="store_true",
                    help="time a random model of the full size instead of the toy when the "
                    "packaged model is not built")
    args = ap.parse_args(argv)

    import numpy as np

    from blender_helpers import build_zip, install_and_enable

    import nimble_addon

    tmp = Path(tempfile.mkdtemp(prefix="nimble_bench_data_"))
    import atexit
    import shutil

    atexit.register(shutil.rmtree, str(tmp), True)
    if args.model:
        path, label = args.model, f"model at {args.model}"
    elif nimble_addon.PACKAGED_MODEL_PATH.is_file():
        path, label = "", "packaged model"
    elif args.synthetic:
        path, label = synthetic_full_size(tmp), "SYNTHETIC full-size model (random data)"
    else:
        from toy_model import write_toy_official

        path, label = str(write_toy_official(tmp / "toy")), "TOY model (packaged model not built)"
    addon = install_and_enable(build_zip(tmp))

    import importlib

    import bpy

    util = importlib.import_module(addon.__name__ + ".rig.util")
    models = importlib.import_module(addon.__name__ + ".rig.models")

    models.RIG_DATA.clear()
    t0 = time.perf_counter()
    assert bpy.ops.nimble.add_hand(model_path=path) == {"FINISHED"}
    bpy.context.view_layer.update()
    cold = time.perf_counter() - t0
    t0 = time.perf_counter()
    assert bpy.ops.nimble.add_hand(model_path=path) == {"FINISHED"}
    bpy.context.view_layer.update()
    warm = time.perf_counter() - t0
    arm = bpy.context.view_layer.objects.active
    # one hand in the scene for the slider figures
    for other in util.find_hands(bpy.context.scene):
        if other != arm:
            for child in list(other.children):
                bpy.data.objects.remove(child)
            bpy.data.objects.remove(other)
    counts = {t: (len(o.data.vertices), len(o.data.shape_keys.key_blocks) - 1)
              for t, o in util.hand_meshes(arm).items()}
    rng = np.random.default_rng(0)
    vl = bpy.context.view_layer

    cpu = {}

    def timed(prop, n):
        times, cpus = [], []
        for _ in range(args.repeats):
            value = rng.normal(size=n).tolist()
            t0, c0 = time.perf_counter(), time.process_time()
            setattr(arm.nimble, prop, value)  # the slider: runs the update callback
            vl.update()
            times.append(time.perf_counter() - t0)
            cpus.append(time.process_time() - c0)
        cpu[prop] = 1000 * statistics.median(cpus)
        return times

    vl.update()
    theta_t = timed("theta", 30)
    beta_t = timed("beta", 20)
    print(f"NIMBLE rig benchmark on the {label}; bpy {bpy.app.version_string}, "
          f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f}")
    print("tissues (vertices, shape keys): " + ", ".join(f"{t} {v} / {k}"
                                                         for t, (v, k) in counts.items()))
    print(f"add_hand, all tissues:            cold {cold:.2f} s (incl. model load), "
          f"warm {warm:.2f} s   [target <= 3 s]")
    print(f"theta change -> depsgraph update: median {1000 * statistics.median(theta_t):.1f} ms"
          f" (min {1000 * min(theta_t):.1f}; CPU {cpu['theta']:.1f})   [target <= 20 ms]")
    print(f"beta change incl. joint update:   median {1000 * statistics.median(beta_t):.1f} ms"
          f" (min {1000 * min(beta_t):.1f}; CPU {cpu['beta']:.1f})   [target <= 150 ms]")


if __name__ == "__main__":
    import atexit
    import shutil

    atexit.register(shutil.rmtree, os.environ["BLENDER_USER_RESOURCES"], True)
    main()
