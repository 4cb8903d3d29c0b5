"""Assembly: template -> shape space -> pose space -> (appearance) -> packaged model + report.

``build_model(template, seed)`` is the pure part (arrays in, NimbleModel and report out);
``main()`` (``python -m nimble_addon.build``) loads the template, writes
``nimble_addon/data/nimble_model.npz`` and ``build_report.json`` and renders the doc figure.

Hooks: the appearance space comes from ``nimble_addon.build.appearance.build_appearance(template,
seed) -> ({map: TextureSpace}, report)`` when that module exists (else the model is geometry
only); the pose correctives from ``nimble_addon.build.correctives.build_correctives(model, seed)
-> (all_pbs (V, 3, 171), report)`` when that module exists (else ``all_pbs`` is zeros).
"""

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np

from ..constants import N_POSE_FEATURES, N_POSE_PCA, N_SHAPE_PCA
from ..formats.packaged import load_packaged, save_packaged
from ..loading import PACKAGED_MODEL_PATH
from ..model import NimbleModel
from . import anthropometry as anth
from . import pose_space, report as report_mod, shape_space
from .appearance import build_appearance
from .correctives import build_correctives

BUILDER_VERSION = "1"
ROOT = Path(__file__).resolve().parents[2]
REPORT_PATH = PACKAGED_MODEL_PATH.parent / "build_report.json"
FIGURE_PATH = ROOT / "docs" / "images" / "template_rest.png"


def build_model(template, seed=0, n_subjects=shape_space.N_SUBJECTS,
                n_poses=pose_space.N_POSES_TARGET, textures=True, correctives=True,
                simulate_workers=0, pose_radii=None, log=print):
    """Build the NimbleModel from a template dict (see ``nimble_addon/build/template.py``).

    pose_radii (20,) mm: the bones' soft-tissue radii for the pose corpus's interpenetration
    test (default: measured from the skin). Returns (model, report dict, extras dict with the
    shape/pose results for checks).
    """
    t_start = time.time()
    timings = {}
    nb, ns = int(template["bone_v_sep"]), int(template["skin_v_sep"])

    t = time.time()
    shape = shape_space.build_shape_space(template, n_subjects=n_subjects, seed=seed)
    timings["shape_space_s"] = time.time() - t
    log(f"shape space: {n_subjects} subjects, explained@20 "
        f"{shape['report']['explained_variance'][20]:.3f} ({timings['shape_space_s']:.1f} s)")
    vert = shape["vert"]
    jreg = np.asarray(template["jreg_bone"], dtype=np.float64)
    rest_joints = jreg @ vert[:nb]

    t = time.time()
    surface = np.asarray(template["skin_v_surface_mask"], dtype=bool)
    radii = pose_space.soft_radii(rest_joints, vert[ns:], np.asarray(template["all_sw"])[ns:],
                                  surface) if pose_radii is None else np.asarray(pose_radii, float)
    pose = pose_space.build_pose_space(rest_joints, radii, seed=seed, n_target=n_poses)
    timings["pose_space_s"] = time.time() - t
    log(f"pose space: {pose['report']['poses']} poses, explained@30 "
        f"{pose['report']['explained_variance'][30]:.3f} ({timings['pose_space_s']:.1f} s)")

    info = _model_info(seed, n_subjects, shape, pose)
    model = _new_model(template, shape, pose, surface, info)

    if textures:
        t = time.time()
        space, appearance_report = build_appearance(template, seed)
        model.textures_space = space
        model.validate()
        timings["appearance_s"] = time.time() - t
        log(f"appearance: {sorted(space)} ({timings['appearance_s']:.1f} s)")
    else:
        appearance_report = {"status": "skipped (--no-textures)"}

    if simulate_workers:
        t = time.time()
        simulate_physics(model, simulate_workers, log=log)
        timings["physics_s"] = time.time() - t

    correctives_report = {"status": "all_pbs is zeros (pose correctives not learned)"}
    if correctives:
        t = time.time()
        pbs, correctives_report = build_correctives(model, seed)
        model.all_pbs = np.asarray(pbs, dtype=np.float64)
        model.validate()
        timings["correctives_s"] = time.time() - t

    checks = model_checks(model, shape["landmarks"], seed)
    timings["total_s"] = time.time() - t_start
    rep = _build_report(model, info, seed, shape, pose, appearance_report,
                        correctives_report, checks, timings)
    return model, rep, {"shape": shape, "pose": pose}


def _model_info(seed, n_subjects, shape, pose):
    """The ``info`` strings stored in the packaged model."""
    return {
        "builder": f"nimble_addon.build v{BUILDER_VERSION}",
        "seed": str(seed),
        "built_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "skin_source": "@webxr-input-profiles/assets generic-hand right.glb (MIT)",
        "shape_space": f"{n_subjects} synthetic subjects from published hand anthropometry",
        "pose_space": f"{pose['report']['poses']} poses: grasp taxonomy, gestures, natural",
        "measure_landmarks": json.dumps({k: [int(i) for i in v]
                                         for k, v in shape["landmarks"].items()}),
        "pose_rest_preset": "rest = relaxed natural pose; flat = all-zero pose_aa (template)",
    }


def _new_model(template, shape, pose, surface, info):
    """The NimbleModel of the template, shape and pose spaces (no correctives, no textures)."""
    nb, ns = int(template["bone_v_sep"]), int(template["skin_v_sep"])
    jreg = np.asarray(template["jreg_bone"], dtype=np.float64)
    vert = shape["vert"]
    attach = None
    if template.get("attach_vertex") is not None:
        attach = {"vertex": np.asarray(template["attach_vertex"]),
                  "bone": np.asarray(template["attach_bone"])}
    v = vert.shape[0]

    def opt(key):
        val = template.get(key)
        return None if val is None else np.asarray(val)

    return NimbleModel(
        vert=vert,
        bone_v_sep=nb,
        skin_v_sep=ns,
        bone_f=np.asarray(template["bone_f"]),
        muscle_f=np.asarray(template["muscle_f"]),
        skin_f=np.asarray(template["skin_f"]),
        all_sw=np.asarray(template["all_sw"], dtype=np.float64),
        all_pbs=np.zeros((v, 3, N_POSE_FEATURES)),
        jreg_bone=jreg,
        shape_basis=shape["shape_basis"],
        shape_pm_mean=shape["shape_pm_mean"],
        shape_pm_std=shape["shape_pm_std"],
        pose_basis=pose["pose_basis"],
        pose_mean=pose["pose_mean"],
        pose_pm_mean=pose["pose_pm_mean"],
        pose_pm_std=pose["pose_pm_std"],
        skin_v_surface_mask=surface,
        bone_part=opt("bone_part"),
        muscle_group=opt("muscle_group"),
        muscle_tets=opt("muscle_tets"),
        skin_tets=opt("skin_tets"),
        skin_uv=opt("skin_uv"),
        skin_uv_f=opt("skin_uv_f"),
        pose_presets=pose["pose_presets"],
        shape_semantic=shape["shape_semantic"],
        muscle_attachments=attach,
        info=info,
    )


def _build_report(model, info, seed, shape, pose, appearance_report, correctives_report, checks,
                  timings):
    """The build report (``build_report.json``)."""
    return {
        "builder": info["builder"],
        "built_utc": info["built_utc"],
        "seeds": {"shape_population": seed, "pose_corpus": seed, "theta_check": seed + 7,
                  "appearance": seed},
        "counts": model.counts(),
        "shape_space": shape["report"],
        "pose_space": pose["report"],
        "appearance": appearance_report,
        "pose_correctives": correctives_report,
        "model_checks": checks,
        "paper": report_mod.PAPER_FIGURES,
        "sources": {"anthropometry": list(anth.SOURCES),
                    "pose": list(pose_space.SOURCES)},
        "build_time_s": timings,
        "platform": {"python": platform.python_version(), "numpy": np.__version__},
    }


def simulate_physics(model, workers=2, log=print):
    """Run the physics training data (``nimble_addon.build.physics.dataset``) for ``model`` in
    ``workers`` parallel processes; resumable: poses already in the cache are skipped."""
    import subprocess
    import sys
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        path = save_packaged(model, Path(tmp) / "geometry.npz")
        log(f"physics: simulating the training poses in {workers} worker(s) (resumable)")
        procs = [subprocess.Popen([sys.executable, "-m", "nimble_addon.build.physics.dataset",
                                   "--model", str(path), "--workers", str(workers),
                                   "--worker", str(k)], cwd=ROOT) for k in range(workers)]
        codes = [p.wait() for p in procs]
    if any(codes):
        raise RuntimeError(f"physics workers failed (exit codes {codes})")


def model_checks(model, landmarks, seed=0, n=16):
    """Quick property checks of a built model (also in tests/test_packaged_model.py)."""
    rng = np.random.default_rng(seed + 11)
    out = {}
    ns = int(model.skin_v_sep)
    rest_j = model.rest_joints()[0]
    rest = anth.measure(model.vert[ns:], rest_j, landmarks)
    out["rest_hand_length_mm"] = float(rest["hand_length_mm"])
    out["rest_hand_breadth_mm"] = float(rest["hand_breadth_mm"])
    out["rest_hand_thickness_mm"] = float(rest["hand_thickness_mm"])
    theta = rng.standard_normal((n, N_POSE_PCA))
    posed = model.forward(dtype=np.float64, theta=theta)
    part = model.bone_part
    err = 0.0
    if part is not None:
        for p in range(20):
            idx = np.flatnonzero(part == p)[:60]
            d0 = np.linalg.norm(model.vert[idx, None] - model.vert[None, idx], axis=-1)
            d = np.linalg.norm(posed.bone_v[:, idx, None] - posed.bone_v[:, None, idx], axis=-1)
            err = max(err, float(np.abs(d - d0).max()))
    out["bone_rigidity_max_error_mm"] = err
    betas = np.array([[-2.0] + [0.0] * (N_SHAPE_PCA - 1), [2.0] + [0.0] * (N_SHAPE_PCA - 1)])
    shaped = model.forward(dtype=np.float64, beta=betas, pose_aa=np.zeros((20, 3)))
    m = anth.measure(shaped.skin_v, shaped.rest_joints, landmarks)
    out["beta0_pm2_hand_length_mm"] = [float(x) for x in m["hand_length_mm"]]
    sem = model.shape_semantic
    errs = []
    for hl, hb in ((170.0, 76.0), (185.0, 85.0), (200.0, 92.0)):
        beta = sem["matrix"] @ np.array([hl, hb]) + sem["offset"]
        o = model.forward(dtype=np.float64, beta=beta[:N_SHAPE_PCA], pose_aa=np.zeros((20, 3)))
        mm = anth.measure(o.skin_v[0], o.rest_joints[0], landmarks)
        errs.append([hl, hb, float(mm["hand_length_mm"]), float(mm["hand_breadth_mm"])])
    out["semantic_roundtrip_requested_vs_measured_mm"] = errs
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python -m nimble_addon.build",
                                     description="Build the packaged NIMBLE model.")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=PACKAGED_MODEL_PATH)
    parser.add_argument("--report", type=Path, default=None,
                        help="report path (default: build_report.json next to --out)")
    parser.add_argument("--figure", type=Path, default=FIGURE_PATH)
    parser.add_argument("--no-render", action="store_true", help="skip the doc figure")
    parser.add_argument("--no-textures", action="store_true")
    parser.add_argument("--simulate", type=int, default=0, metavar="WORKERS",
                        help="first simulate the physics training poses that are not cached "
                             "yet, in this many processes (0: learn from the cache only)")
    parser.add_argument("--subjects", type=int, default=shape_space.N_SUBJECTS)
    parser.add_argument("--poses", type=int, default=pose_space.N_POSES_TARGET)
    args = parser.parse_args(argv)

    t0 = time.time()
    from .template import load_or_build_template, template_report

    template = load_or_build_template()
    t_template = time.time() - t0
    print(f"template: {template['vert'].shape[0]} vertices ({t_template:.1f} s)")
    model, rep, _ = build_model(template, seed=args.seed, n_subjects=args.subjects,
                                n_poses=args.poses, textures=not args.no_textures,
                                simulate_workers=args.simulate)
    t = time.time()
    rep = {"template": template_report(template), **rep}
    rep["build_time_s"]["template_s"] = t_template
    path = save_packaged(model, args.out)
    from .keypoints import write_regressor

    rep["keypoints_dataset21"] = write_regressor(model)
    rep["build_time_s"]["save_s"] = time.time() - t
    rep["packaged_file"] = {"path": str(path.relative_to(ROOT)) if path.is_relative_to(ROOT)
                            else str(path), "size_mb": path.stat().st_size / 1e6,
                            "textures": model.has_textures}
    if model.has_textures:  # the geometry-only size, for the < 10 MB budget
        import dataclasses
        import tempfile

        with tempfile.TemporaryDirectory() as tmp:
            geo = save_packaged(dataclasses.replace(model, textures_space=None),
                                Path(tmp) / "geometry.npz")
            rep["packaged_file"]["geometry_only_size_mb"] = geo.stat().st_size / 1e6
    t = time.time()
    load_packaged(path)
    rep["packaged_file"]["load_time_s"] = time.time() - t
    print(f"wrote {path} ({rep['packaged_file']['size_mb']:.2f} MB, loads in "
          f"{rep['packaged_file']['load_time_s']:.2f} s)")
    if not args.no_render:
        t = time.time()
        try:
            report_mod.render_template_figure(path, args.figure)
            rep["figure"] = str(args.figure.relative_to(ROOT)) \
                if args.figure.is_relative_to(ROOT) else str(args.figure)
            print(f"rendered {args.figure}")
        except RuntimeError as exc:
            rep["figure"] = f"render failed: {exc}"
            print(rep["figure"])
        if rep["pose_correctives"].get("status") == "learned from physics":
            try:  # LBS vs LBS + correctives, fist and thumb adduction (docs/PHYSICS.md)
                from .physics import render as physics_render

                rep["pose_correctives"]["figures"] = physics_render.render_comparisons(path)
            except Exception as exc:  # noqa: BLE001 - a figure must not lose the model
                rep["pose_correctives"]["figures"] = f"render failed: {exc}"
        rep["build_time_s"]["figure_s"] = time.time() - t
    rep["build_time_s"]["wall_total_s"] = time.time() - t0
    report_path = args.report or path.parent / "build_report.json"
    report_mod.write_report(report_path, rep)
    print(f"wrote {report_path} (build {rep['build_time_s']['wall_total_s']:.0f} s)")
    return 0
