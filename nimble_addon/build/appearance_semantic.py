"""Semantic appearance sliders for the packaged model: the appearance population's labels
(Fitzpatrick type, age, sex, melanin) with each hand's α, and the linear regression of α on
the labels, written to ``nimble_addon/data/appearance_semantic.json`` (a few kB).

    python -m nimble_addon.build.appearance_semantic [--resolution 512]

The population is the one the appearance PCA was fitted to (``population.sample_population``
with the model's seed); its diffuse maps are regenerated here at the diffuse basis resolution
on the packaged skin's own UV layout, and each hand's α is the least-squares fit of
(map - mean) by Σ_k α_k std_k basis_k over the texels the components touch. The regressor is
α ≈ offset + matrix · (fitzpatrick, age, male), fitted by least squares over the 42 hands.
Takes ~4 minutes (42 hands at 512²)."""

import argparse
import json
import time
from pathlib import Path

import numpy as np

from ..constants import N_APPEARANCE_PCA
from ..loading import PACKAGED_MODEL_PATH, load_model
from .appearance import mesh_inputs
from .appearance import population as pop_mod
from .appearance.builder import geometry

OUT = Path(__file__).resolve().parents[1] / "data" / "appearance_semantic.json"
NAMES = ("fitzpatrick", "age", "male")


def packaged_skin_mesh(model):
    """The packaged skin (flat pose, mean shape) with its UVs as a SkinMesh."""
    sl = model.tissue_slices["skin"]
    verts = model.forward(pose_aa=np.zeros((20, 3))).vertices[0][sl]
    return mesh_inputs.SkinMesh(verts=verts, faces=np.asarray(model.faces("skin")),
                                uv=np.asarray(model.skin_uv), uv_f=np.asarray(model.skin_uv_f),
                                joints=model.rest_joints()[0], source="packaged model")


def population_alpha(model, resolution=None, seed=0, n_hands=42, log=print):
    """(people [dict], alpha (N, 10), fit report) for the model's diffuse PCA."""
    space = model.textures_space["diffuse"]
    k, h, w, _ = space.basis.shape
    res = int(resolution or h)
    if res != h:
        raise ValueError(f"resolution: the diffuse basis is {h}², use that")
    mh = space.mean.shape[0]
    mean = np.asarray(space.mean, dtype=np.float32).reshape(h, mh // h, w, mh // w, 3).mean((1, 3))
    basis = np.asarray(space.basis[:N_APPEARANCE_PCA], dtype=np.float64)
    b = basis * np.asarray(space.std[:N_APPEARANCE_PCA])[:, None, None, None]
    touched = np.abs(basis).max(axis=(0, 3)) > 1e-3 * np.abs(basis).max()
    a_mat = b[:, touched].reshape(len(b), -1).T  # (T*3, K)
    t0 = time.time()
    r, an, regions = geometry(packaged_skin_mesh(model), res)
    people = pop_mod.sample_population(n_hands, seed)
    ctx = pop_mod.build_context(r, an, regions, seed)
    alphas, total, resid = [], np.zeros((h, w, 3)), []
    for i, ind in enumerate(people):
        x = pop_mod.hand_maps(ctx, ind)["diffuse"].astype(np.float64)
        total += x
        y = (x - mean)[touched].reshape(-1)
        a, *_ = np.linalg.lstsq(a_mat, y, rcond=None)
        alphas.append(a)
        resid.append(float(np.sqrt(np.mean((y - a_mat @ a) ** 2))))
        if i % 6 == 5:
            log(f"[appearance_semantic] hand {i + 1}/{n_hands} ({time.time() - t0:.0f} s)")
    pop_mean = total / n_hands
    report = {
        "mean_map_rms_difference": float(np.sqrt(np.mean((pop_mean - mean)[touched] ** 2))),
        "fit_rms_residual_median": float(np.median(resid)),
    }
    return people, np.array(alphas), report


def regress(people, alpha):
    """(offset (10,), matrix (10, 3), r2 (10,)) of alpha ≈ offset + matrix · labels."""
    x = np.array([[p["fitzpatrick"], p["age"], 1.0 if p["sex"] == "M" else 0.0] for p in people])
    design = np.hstack([np.ones((len(x), 1)), x])
    coef, *_ = np.linalg.lstsq(design, alpha, rcond=None)  # (4, 10)
    pred = design @ coef
    ss = ((alpha - alpha.mean(0)) ** 2).sum(0)
    r2 = 1.0 - ((alpha - pred) ** 2).sum(0) / np.maximum(ss, 1e-12)
    return coef[0], coef[1:].T, r2


def build(out=OUT, resolution=None, log=print):
    model = load_model(PACKAGED_MODEL_PATH)
    people, alpha, report = population_alpha(model, resolution, log=log)
    offset, matrix, r2 = regress(people, alpha)
    data = {
        "names": list(NAMES),
        "ranges": {"fitzpatrick": [1.0, 6.0], "age": [18.0, 85.0], "male": [0.0, 1.0]},
        "offset": np.round(offset, 5).tolist(),
        "matrix": np.round(matrix, 6).tolist(),
        "r2": np.round(r2, 4).tolist(),
        "diffuse_std": np.round(np.asarray(model.textures_space["diffuse"].std), 6).tolist(),
        "population": [{"fitzpatrick": p["fitzpatrick"], "age": round(p["age"], 1),
                        "sex": p["sex"], "melanin": round(p["melanin"], 4),
                        "alpha": np.round(a, 4).tolist()} for p, a in zip(people, alpha)],
        "report": {k: round(v, 6) for k, v in report.items()},
    }
    Path(out).write_text(json.dumps(data, separators=(",", ":")))
    log(f"[appearance_semantic] wrote {out} ({Path(out).stat().st_size} bytes); r2 {data['r2']}")
    return data


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(OUT))
    ap.add_argument("--resolution", type=int, default=None)
    args = ap.parse_args(argv)
    build(args.out, args.resolution)


if __name__ == "__main__":
    main()
