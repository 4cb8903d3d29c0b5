"""Pose correctives ``all_pbs`` learned from volumetric physics (docs/PHYSICS.md).

    python -m nimble_addon.build.correctives [--model nimble_addon/data/nimble_model.npz]
        [--simulate] [--workers 2] [--no-render]

loads the packaged model, learns ``all_pbs`` from the cached equilibrium shapes
(``nimble_addon.build.physics.dataset``; ``--simulate`` first runs the missing poses), and
re-saves the model with ``save_packaged``, merging its figures into ``build_report.json``
under ``pose_correctives``.

Build hooks: ``learn_correctives(model, seed) -> (all_pbs (V, 3, 171), report)`` and the
alias ``build_correctives`` that ``assemble.build_model`` looks for.
"""

import argparse
import io
import json
import time
from pathlib import Path

import numpy as np

from ..constants import N_POSE_PCA
from .physics import dataset, learn, metrics

LAMBDAS = (1e-4, 1e-3, 1e-2, 1e-1, 1.0)
#: blocks whose largest coefficient is below this (mm per unit of R − I) are dropped
PRUNE_MM = 0.01
HELD_OUT_FRACTION = 0.2
MIN_POSES = 30
#: the issue's named extremes -> preset names of the packaged pose space
EXTREMES = {"fist": "fist", "full_extension": "flat", "spread": "spread",
            "thumb_opposition": "pinch", "thumb_adduction": "thumb_adduction"}


def _find_cache(model):
    """The physics cache for this model, else the fullest one (simulated on another build of
    the model): (dir, same_topology bool) or (None, False)."""
    d = dataset.cache_dir(model)
    if (d / "poses.npy").exists() and list(d.glob("pose_*.npz")):
        return d, True
    best = None
    for cand in sorted(d.parent.glob("*/model.npz")):
        n = len(list(cand.parent.glob("pose_*.npz")))
        if best is None or n > best[1]:
            best = (cand.parent, n)
    if best is None:
        return None, False
    with np.load(best[0] / "geometry.npz") as z:
        same = z["vert"].shape == model.vert.shape and int(z["bone_v_sep"]) == model.bone_v_sep
    return best[0], bool(same)


def _sim_model(model, d):
    """The model the cached poses were simulated on (all_pbs zero)."""
    from ..formats.packaged import load_packaged

    if (d / "model.npz").exists():
        m = load_packaged(d / "model.npz")
    else:  # a cache without model.npz: this model's arrays with the simulated geometry
        import copy

        m = copy.copy(model)
        with np.load(d / "geometry.npz") as z:
            m.vert = z["vert"].astype(np.float64)
            m.all_sw = z["all_sw"].astype(np.float64)
            m.jreg_bone = z["jreg_bone"].astype(np.float64)
    m.all_pbs = np.zeros_like(m.all_pbs)
    return m


def transfer(pbs_src, src, dst):
    """Correctives of model ``src`` copied to model ``dst`` of another topology: each muscle /
    skin vertex of dst takes the blocks of the nearest rest vertex of the same tissue of src
    (bones get none)."""
    from scipy.spatial import cKDTree

    out = np.zeros_like(dst.all_pbs)
    for tissue in ("muscle", "skin"):
        s_sl, d_sl = src.tissue_slices[tissue], dst.tissue_slices[tissue]
        _, nn = cKDTree(src.vert[s_sl]).query(dst.vert[d_sl])
        out[d_sl] = pbs_src[s_sl][nn]
    return out


def _posed(model, pose_aa, pbs=None):
    keep = model.all_pbs
    try:
        if pbs is not None:
            model.all_pbs = pbs
        return model.forward(dtype=np.float64, pose_aa=pose_aa).vertices
    finally:
        model.all_pbs = keep


def _blocks_size(pbs):
    """(number of (vertex, bone) blocks, compressed bytes of pbs_index + pbs_blocks)."""
    from ..formats.packaged import pbs_to_blocks

    index, blocks = pbs_to_blocks(pbs)
    buf = io.BytesIO()
    np.savez_compressed(buf, pbs_index=index, pbs_blocks=blocks)
    return int(len(index)), int(buf.getbuffer().nbytes)


def _split_poses(idx, n_presets):
    """Simulated poses ``idx`` -> (is_random, test, train, val, fit): the held-out test set is
    the last HELD_OUT_FRACTION of the random poses; λ is validated on the last 10 % of the
    training random poses (``val``) after fitting on the rest of the training set (``fit``)."""
    is_random = idx >= n_presets
    rand_idx = np.flatnonzero(is_random)
    n_test = max(1, int(round(HELD_OUT_FRACTION * len(rand_idx))))
    test = rand_idx[-n_test:]
    train = np.setdiff1d(np.arange(len(idx)), test)
    tr_rand = np.intersect1d(train, rand_idx)
    val = tr_rand[-max(1, len(tr_rand) // 10):]
    return is_random, test, train, val, np.setdiff1d(train, val)


def _choose_lambda(feats, res_all, sets, fit, val, n_vertices):
    """(λ of LAMBDAS with the least validation error, {λ: mean rest-frame error mm})."""
    val_err = {}
    for lam in LAMBDAS:
        blocks = learn.fit(feats[fit], res_all[fit], sets, lam)
        pred = learn.predict(feats[val], blocks, n_vertices)
        val_err[lam] = float(np.linalg.norm(pred - res_all[val], axis=-1).mean())
    return min(val_err, key=val_err.get), val_err


def _held_out_figures(sim, P, X, fitted, train, test, vid, lam):
    """Figures on the held-out poses: LBS, LBS + correctives (trained without them), physics.
    ``fitted`` = (features, rest-frame residuals, bone sets) of every simulated pose."""
    feats, res_all, sets = fitted
    nb = int(sim.bone_v_sep)
    blocks_tr = learn.fit(feats[train], res_all[train], sets, lam)
    pbs_tr = learn.to_dense(blocks_tr, vid, sim.n_vertices)
    Pt = P[test]
    lbs = _posed(sim, Pt)
    cor = _posed(sim, Pt, pbs_tr)
    phys = lbs.copy()
    phys[:, nb:] = X[test]
    return {"poses": int(len(test)),
            "lbs": metrics.evaluate(sim, lbs, X[test]),
            "lbs_correctives": metrics.evaluate(sim, cor, X[test]),
            "physics": metrics.evaluate(sim, phys, None)}


def _pruned(blocks, vid, n_vertices):
    """Dense all_pbs of ``blocks`` without the bone blocks whose largest entry is below
    PRUNE_MM, and the (blocks, bytes) before pruning."""
    n_blocks_full, bytes_full = _blocks_size(learn.to_dense(blocks, vid, n_vertices))
    pruned = {}
    for k, (s_, W) in blocks.items():
        keep = [j for j in range(len(s_)) if np.abs(W[:, 9 * j: 9 * j + 9]).max() >= PRUNE_MM]
        if keep:
            pruned[k] = (tuple(s_[j] for j in keep),
                         np.concatenate([W[:, 9 * j: 9 * j + 9] for j in keep], axis=1))
    return learn.to_dense(pruned, vid, n_vertices), n_blocks_full, bytes_full


def _extreme_figures(sim, pbs, names, idx, X):
    """Per extreme preset (in training): how far the correctives move vertices, and the muscle
    volume change under physics, LBS and LBS + correctives."""
    nb, ns = int(sim.bone_v_sep), int(sim.skin_v_sep)
    extremes = {}
    for label, name in EXTREMES.items():
        if name not in sim.pose_presets:
            continue
        pa = sim.pose_presets[name][None]
        off = np.linalg.norm(_posed(sim, pa, pbs) - _posed(sim, pa), axis=-1)[0]
        ex = {"preset": name, "max_corrective_mm": float(off.max())}
        if name in names and names.index(name) in idx:
            k = int(np.flatnonzero(idx == names.index(name))[0])
            ph = _posed(sim, pa)
            ph[0, nb:] = X[k]
            ex["physics_volume_change_percent"] = metrics.volume_change_percent(
                sim, ph[0, nb:ns]).round(2)
        ex["lbs_volume_change_percent"] = metrics.volume_change_percent(
            sim, _posed(sim, pa)[0, nb:ns]).round(2)
        ex["lbs_correctives_volume_change_percent"] = metrics.volume_change_percent(
            sim, _posed(sim, pa, pbs)[0, nb:ns]).round(2)
        extremes[label] = ex
    return extremes


def _volume_check(sim, pbs, seed):
    """Mean |muscle volume change| (%) over 50 random θ ~ N(0, 1) and the presets, without
    and with the correctives."""
    rng = np.random.default_rng(seed + 1234)
    pa = np.concatenate([sim.theta_to_pose_aa(rng.standard_normal((50, N_POSE_PCA))),
                         np.stack([sim.pose_presets[n] for n in sorted(sim.pose_presets)])])
    nb, ns = int(sim.bone_v_sep), int(sim.skin_v_sep)
    v_l = np.abs(metrics.volume_change_percent(sim, _posed(sim, pa)[:, nb:ns])).mean()
    v_c = np.abs(metrics.volume_change_percent(sim, _posed(sim, pa, pbs)[:, nb:ns])).mean()
    return {"mean_abs_muscle_volume_change_percent_lbs": float(v_l),
            "mean_abs_muscle_volume_change_percent_lbs_correctives": float(v_c)}


def _simulation_figures(infos):
    """Newton iterations, convergence, last step and CPU time of the simulated poses."""
    cpu = [i.get("cpu_s", 0.0) for i in infos]
    return {
        "newton_iterations_mean": float(np.mean([i["iterations"] for i in infos])),
        "converged_fraction": float(np.mean([bool(i["converged"]) for i in infos])),
        "last_step_mm_median": float(np.median([i["step_mm"][-1] if i["step_mm"] else 0
                                                for i in infos])),
        "cpu_s_total": float(np.sum(cpu)), "cpu_s_per_pose_mean": float(np.mean(cpu)),
    }


def learn_correctives(model, seed=0, log=print, simulate=False, workers=1):
    """Learn all_pbs (V, 3, 171) for ``model`` from the physics cache. Returns (pbs, report).

    With ``simulate`` the missing poses are simulated first (resumable). Without data, the
    model's all_pbs is returned unchanged with a report saying so.
    """
    t0 = time.time()
    if isinstance(model, dict):
        raise TypeError("learn_correctives needs the assembled NimbleModel (its pose space and "
                        "presets), not the template dict: call it from assemble.build_model")
    if simulate:
        dataset.run_worker(model, 0, 1, seed=seed, log=log)
    d, same = _find_cache(model)
    if d is None:
        return model.all_pbs, {"status": "no physics cache: run python -m "
                                         "nimble_addon.build.correctives --simulate"}
    poses = np.load(d / "poses.npy")
    meta = json.loads((d / "poses.json").read_text())
    names, n_presets = meta["names"], int(meta.get("n_presets", len(model.pose_presets)))
    idx, X, infos = dataset.load_results(d, len(poses))
    running = dataset.workers_running(d)
    if len(idx) < MIN_POSES:
        return model.all_pbs, {"status": f"only {len(idx)} poses simulated (< {MIN_POSES}); "
                                         f"workers running: {running}"}
    sim = _sim_model(model, d)
    vid = np.arange(int(sim.bone_v_sep), sim.n_vertices)
    P = poses[idx]
    is_random, test, train, val, fit_tr = _split_poses(idx, n_presets)
    res_all = learn.unskin(sim, P, X, vid)
    feats = learn.pose_features(P)
    sets = learn.bone_sets(sim, vid)
    lam, val_err = _choose_lambda(feats, res_all, sets, fit_tr, val, len(vid))
    log(f"correctives: {len(idx)} poses ({len(test)} held out), λ = {lam} "
        f"(validation rest-frame error {val_err[lam]:.3f} mm)")
    held = _held_out_figures(sim, P, X, (feats, res_all, sets), train, test, vid, lam)
    # training fit on everything (the shipped correctives)
    pbs, n_blocks_full, bytes_full = _pruned(learn.fit(feats, res_all, sets, lam), vid,
                                             sim.n_vertices)
    n_blocks, nbytes = _blocks_size(pbs)
    report = {
        "status": "learned from physics",
        "method": "quasi-static stable Neo-Hookean (muscle ν=0.49, skin ν=0.45), rigid bones, "
                  "embedding-spring coupling, penalty contacts; local ridge regression "
                  "(Frobenius penalty) on rest-frame residuals; see docs/PHYSICS.md",
        "physics_cache": str(d.name),
        "same_topology_as_simulated": bool(same),
        "same_geometry_as_simulated": bool(same and np.allclose(sim.vert, model.vert)),
        "poses_simulated": int(len(idx)),
        "poses_presets": int((~is_random).sum()),
        "poses_random": int(is_random.sum()),
        "poses_expected": int(len(poses)),
        "workers_still_running": running,
        "held_out_random_poses": int(len(test)),
        "lambda": lam,
        "validation_rest_frame_error_mm": val_err,
        "held_out": held,
        "extremes": _extreme_figures(sim, pbs, names, idx, X),
        "check_50_random_plus_presets": _volume_check(sim, pbs, seed),
        "storage": {"blocks": n_blocks, "blocks_possible": int(len(vid) * 19),
                    "compressed_bytes": nbytes, "prune_below_mm": PRUNE_MM,
                    "blocks_before_pruning": n_blocks_full,
                    "compressed_bytes_before_pruning": bytes_full},
        "simulation": _simulation_figures(infos),
        "learn_time_s": time.time() - t0,
    }
    if not same:
        pbs = transfer(pbs, sim, model)
        report["transferred"] = ("simulated on another build of the model (different "
                                 "topology); correctives copied by nearest rest vertex per "
                                 "tissue: re-run the physics for exact figures")
    report["collision_handling"] = _collision_figures(model, pbs, check_poses(model, seed))
    return pbs, report


def check_poses(model, seed):
    """pose_aa (50 + presets, 20, 3) for the report's collision figures: 50 θ ~ N(0, 1) and
    every named preset."""
    rng = np.random.default_rng(seed + 1234)
    return np.concatenate([model.theta_to_pose_aa(rng.standard_normal((50, N_POSE_PCA))),
                           np.stack([model.pose_presets[n] for n in sorted(model.pose_presets)])])


def _collision_figures(model, pbs, pa):
    """handle_collision=True on the check poses: vertices found inside, left inside, CPU ms."""
    from .. import collision

    keep = model.all_pbs
    model.all_pbs = pbs
    try:
        out = model.forward(dtype=np.float64, pose_aa=pa)
        collision.resolve_skin_muscle(out.skin_v[0], out.muscle_v[0], model)  # warm the cache
        ms, n_in, n_after = [], 0, 0
        for b in range(len(pa)):
            c = time.process_time()
            _, info = collision.resolve_skin_muscle(out.skin_v[b], out.muscle_v[b], model)
            ms.append(1e3 * (time.process_time() - c))
            n_in += info["n_inside"]
            n_after += info["n_inside_after"]
    finally:
        model.all_pbs = keep
    return {"poses": int(len(pa)), "skin_vertices_inside_before": int(n_in),
            "skin_vertices_inside_after": int(n_after),
            "cpu_ms_per_hand_median": float(np.median(ms)), "cpu_ms_per_hand_max": float(max(ms))}


def build_correctives(model, seed=0):
    """The hook ``assemble.build_model`` calls: learns from the cache (never simulates: run
    ``python -m nimble_addon.build.correctives --simulate`` for that)."""
    return learn_correctives(model, seed)


def main(argv=None):
    from .. import load_packaged, save_packaged
    from ..loading import PACKAGED_MODEL_PATH
    from . import report as report_mod

    ap = argparse.ArgumentParser(prog="python -m nimble_addon.build.correctives")
    ap.add_argument("--model", type=Path, default=PACKAGED_MODEL_PATH)
    ap.add_argument("--out", type=Path, default=None, help="default: overwrite --model")
    ap.add_argument("--report", type=Path, default=None)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--simulate", action="store_true", help="simulate missing poses first")
    ap.add_argument("--no-render", action="store_true")
    a = ap.parse_args(argv)
    model = load_packaged(a.model)
    model.info = {k: v for k, v in model.info.items() if k not in ("source", "path")}
    pbs, rep = learn_correctives(model, a.seed, simulate=a.simulate)
    if rep.get("status") != "learned from physics":
        print(rep["status"])
        return 1
    model.all_pbs = pbs
    model.info["pose_correctives"] = (f"learned from {rep['poses_simulated']} physics poses "
                                      f"(nimble_addon.build.correctives)")
    out = save_packaged(model, a.out or a.model)
    rep["packaged_file_mb"] = out.stat().st_size / 1e6
    if not a.no_render:
        try:
            from .physics import render

            rep["figures"] = render.render_comparisons(out)
        except Exception as exc:  # noqa: BLE001 - a render failure must not lose the learned model
            rep["figures"] = f"render failed: {exc}"
    report_path = a.report or out.parent / "build_report.json"
    full = json.loads(report_path.read_text()) if report_path.exists() else {}
    full["pose_correctives"] = rep
    if isinstance(full.get("packaged_file"), dict):
        full["packaged_file"]["size_mb"] = rep["packaged_file_mb"]
    report_mod.write_report(report_path, full)
    print(f"wrote {out} ({rep['packaged_file_mb']:.2f} MB) and {report_path}")
    print(json.dumps(report_mod.jsonable(rep["held_out"]), indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
