"""Training data: equilibrium shapes for poses of the pose space, cached and resumable.

    python -m nimble_addon.build.physics.dataset [--model PATH] [--workers 2] [--worker K]
        [--random 200] [--seed 0]

Poses: every named preset of the model (fist, flat = full extension, spread, pinch/ok =
thumb opposition, thumb_adduction, ...) plus ``n_random`` θ ~ N(0, 1). Each pose is
simulated from a warm start — LBS, or LBS + interim correctives fitted on the poses solved
so far ("bootstrapped warm start", which cuts the Newton iterations) — and cached as one
.npz under ``nimble_addon/data/build_cache/physics/<model hash>/`` so a run resumes where it
stopped. Several workers split the poses (index modulo workers).
"""

import argparse
import hashlib
import json
import os
import time
from pathlib import Path

import numpy as np

from ...constants import N_POSE_PCA
from ..template import DEFAULT_CACHE_DIR

N_RANDOM = 180
#: Newton iterations: presets (hard, cold start) and random poses (bootstrapped warm start)
ITERS_PRESET = 7
ITERS_RANDOM = 4
REFIT_EVERY = 20
INTERIM_LAMBDA = 1e-2


#: bump when the physics changes (materials, contacts, iterations): a new cache folder
PHYSICS_VERSION = "3"


def model_hash(model):
    h = hashlib.sha1(PHYSICS_VERSION.encode())
    for a in (model.vert, model.all_sw, model.muscle_tets, model.skin_tets,
              model.muscle_attachments["vertex"]):
        h.update(np.ascontiguousarray(np.asarray(a, np.float32)).tobytes())
    return h.hexdigest()[:12]


def cache_dir(model, root=DEFAULT_CACHE_DIR):
    d = Path(root) / "physics" / model_hash(model)
    d.mkdir(parents=True, exist_ok=True)
    return d


def pose_list(model, n_random=N_RANDOM, seed=0):
    """(names list, pose_aa (N, 20, 3)): presets first (sorted), then random θ ~ N(0, 1)."""
    names = sorted(model.pose_presets)
    pres = np.stack([model.pose_presets[n] for n in names]) if names else np.zeros((0, 20, 3))
    rng = np.random.default_rng(seed + 4)
    theta = rng.standard_normal((n_random, N_POSE_PCA))
    rand = model.theta_to_pose_aa(theta)
    return names + [f"random_{i:03d}" for i in range(n_random)], np.concatenate([pres, rand])


def load_results(d, n_total):
    """Cached results: (indices, x (k, n, 3) float64, infos list)."""
    idx, xs, infos = [], [], []
    for i in range(n_total):
        f = d / f"pose_{i:04d}.npz"
        if f.exists():
            try:
                with np.load(f, allow_pickle=False) as z:
                    xs.append(z["x"].astype(np.float64))
                    infos.append(json.loads(str(z["info"][()])))
                idx.append(i)
            except (OSError, ValueError, KeyError):
                continue
    return np.array(idx, np.int64), (np.stack(xs) if xs else None), infos


def _interim(model, d, poses, vertex_ids):
    from . import learn

    idx, xs, _ = load_results(d, len(poses))
    if len(idx) < 8:
        return None, 0
    pbs, _, _ = learn.learn(model, poses[idx], xs, vertex_ids, INTERIM_LAMBDA)
    return pbs, len(idx)


def run_worker(model, worker=0, workers=1, n_random=N_RANDOM, seed=0, log=print,
               time_budget_s=None):
    from .hand import HandPhysics

    d = cache_dir(model)
    names, poses = pose_list(model, n_random, seed)
    (d / "poses.json").write_text(
        json.dumps({"names": names, "n_presets": len(model.pose_presets)})
    )
    np.save(d / "poses.npy", poses)
    if worker == 0 and not (d / "model.npz").exists():
        from ...formats.packaged import save_packaged

        save_packaged(model, d / "model.npz")  # the simulated model, for learning/transfer
    np.savez(d / "geometry.npz", vert=model.vert, all_sw=model.all_sw, jreg_bone=model.jreg_bone,
             bone_v_sep=int(model.bone_v_sep), skin_v_sep=int(model.skin_v_sep))
    (d / f"worker{worker}.pid").write_text(str(os.getpid()))
    hp = HandPhysics(model, log=None)
    nb = int(model.bone_v_sep)
    vertex_ids = np.arange(nb, model.n_vertices)
    n_presets = len(model.pose_presets)
    pbs, fitted_on = None, 0
    t_start = time.process_time()
    warm = model.all_pbs.copy()
    for i in range(worker, len(poses), workers):
        f = d / f"pose_{i:04d}.npz"
        if f.exists():
            continue
        if time_budget_s is not None and time.process_time() - t_start > time_budget_s:
            log(f"worker {worker}: CPU budget reached, stopping at pose {i}")
            break
        if i >= n_presets:
            n_done = len(list(d.glob("pose_*.npz")))
            if n_done - fitted_on >= REFIT_EVERY or (pbs is None and n_done >= 8):
                pbs, fitted_on = _interim(model, d, poses, vertex_ids)
        x_init = None
        if pbs is not None:
            model.all_pbs = pbs
            x_init = model.forward(dtype=np.float64, pose_aa=poses[i]).vertices[0, nb:]
            model.all_pbs = warm
        t0, c0 = time.time(), time.process_time()
        it = ITERS_PRESET if i < n_presets else ITERS_RANDOM
        x, lbs, info = hp.simulate(poses[i], x_init=x_init, max_iter=it)
        info.update(name=names[i], wall_s=time.time() - t0, cpu_s=time.process_time() - c0,
                    warm_start="lbs" if x_init is None else f"lbs+interim({fitted_on})",
                    max_move_mm=float(np.abs(x - lbs).max()))
        tmp = d / f"pose_{i:04d}.tmp.npz"
        np.savez(tmp, x=x.astype(np.float32), pose_aa=poses[i], info=np.array(json.dumps(info)))
        os.replace(tmp, f)
        log(f"[w{worker}] pose {i} {names[i]}: {info['iterations']} it, "
            f"|g| {info['grad_inf'][0]:.3g}->{info['grad_inf'][-1]:.3g}, "
            f"last step {info['step_mm'][-1] if info['step_mm'] else 0:.3f} mm, "
            f"{info['cpu_s']:.1f} s cpu / {info['wall_s']:.1f} s wall, {info['warm_start']}",
            flush=True)
    (d / f"worker{worker}.pid").unlink(missing_ok=True)
    return d


def workers_running(d):
    """Live worker pids recorded in cache dir d."""
    live = []
    for f in Path(d).glob("worker*.pid"):
        try:
            pid = int(f.read_text())
            os.kill(pid, 0)
            live.append(pid)
        except (ValueError, OSError):
            continue
    return live


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m nimble_addon.build.physics.dataset")
    ap.add_argument("--model", type=Path, default=None)
    ap.add_argument("--worker", type=int, default=0)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--random", type=int, default=N_RANDOM)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--cpu-budget", type=float, default=None, help="seconds per worker")
    a = ap.parse_args(argv)
    import nimble_addon as na

    model = na.load_packaged(a.model) if a.model else na.load_model()
    run_worker(model, a.worker, a.workers, a.random, a.seed, time_budget_s=a.cpu_budget)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
