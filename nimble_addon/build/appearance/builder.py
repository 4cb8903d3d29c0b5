"""``build_appearance``: population -> per-map PCA texture spaces + a report."""

import hashlib
import io
import json
import os
import time
from pathlib import Path

import numpy as np

from ...model import TextureSpace
from . import anatomy as an_mod
from . import pca
from . import population as pop_mod
from . import raster as raster_mod
from . import spectral as sp
from .mesh_inputs import CACHE, SkinMesh, load_skin_mesh

MAPS = ("diffuse", "normal", "spec")
CODE_VERSION = "appearance-v1"
N_COMPONENTS = 10


def latest_cache_dir():
    """The cache folder of the most recent build (``build_cache/appearance/latest.txt``)."""
    return CACHE / "appearance" / (CACHE / "appearance" / "latest.txt").read_text().strip()


def _cache_key(mesh, res, n_hands, seed):
    h = hashlib.sha1()
    for a in (mesh.verts, mesh.faces, mesh.uv, mesh.uv_f, mesh.joints):
        h.update(np.ascontiguousarray(np.round(a, 4)).tobytes())
    h.update(f"{CODE_VERSION}|{res}|{n_hands}|{seed}".encode())
    for name in ("population.py", "relief.py", "anatomy.py", "spectral.py", "raster.py",
                 "mesh_inputs.py"):
        h.update((Path(__file__).parent / name).read_bytes())
    return h.hexdigest()[:16]


def geometry(mesh, res):
    """Rasterize and classify at ``res`` -> (raster, anatomy, regions)."""
    r = raster_mod.rasterize(mesh, res)
    an = an_mod.attach_positions(an_mod.classify(r, mesh), r)
    return r, an, an_mod.region_masks(an)


def npz_size(arrays):
    """Bytes of ``np.savez_compressed`` of the given arrays."""
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return buf.tell()


def quantize(x, step):
    return np.round(np.asarray(x, dtype=np.float64) / step) * step


def sample_texels(space, rows, cols, alpha, clip=True):
    """Evaluate a TextureSpace at chosen full-resolution texels only (same maths as
    ``TextureSpace.evaluate``): rows, cols (T,) ints; alpha (B, n) -> (B, T, 3)
    (``clip=False``: without the final clip to [0, 1])."""
    H, W = space.size
    k, h, w, c = space.basis.shape

    def axis(idx, n_in, n_out):
        x = np.clip((idx + 0.5) * (n_in / n_out) - 0.5, 0.0, n_in - 1)
        i0 = np.floor(x).astype(np.int64)
        return i0, np.minimum(i0 + 1, n_in - 1), x - i0

    y0, y1, fy = axis(rows, h, H)
    x0, x1, fx = axis(cols, w, W)
    b = space.basis
    up = (
        b[:, y0, x0] * ((1 - fy) * (1 - fx))[None, :, None]
        + b[:, y0, x1] * ((1 - fy) * fx)[None, :, None]
        + b[:, y1, x0] * (fy * (1 - fx))[None, :, None]
        + b[:, y1, x1] * (fy * fx)[None, :, None]
    )
    n = alpha.shape[1]
    coeffs = alpha * space.std[:n]
    out = space.mean[rows, cols][None] + np.einsum("bk,ktc->btc", coeffs, up[:n])
    return np.clip(out, 0, 1) if clip else out


def luminance_span(diffuse_space, mask, n_draws=100, seed=1, n_texels=20000):
    """Mean linear luminance of the skin texels over ``n_draws`` α ~ N(0, 1): returns
    (per-draw means (n_draws,), p5, p95, ratio p95 / p5)."""
    rng = np.random.default_rng(seed)
    rr, cc = np.nonzero(mask)
    pick = rng.choice(len(rr), size=min(n_texels, len(rr)), replace=False)
    alpha = rng.standard_normal((n_draws, N_COMPONENTS))
    vals = sample_texels(diffuse_space, rr[pick], cc[pick], alpha)
    lum = sp.luminance(sp.srgb_decode(vals)).mean(1)
    p5, p95 = np.percentile(lum, [5, 95])
    return lum, float(p5), float(p95), float(p95 / p5)


#: Component (basis) resolution per map for 2048² means: what the 25 MB budget affords
#: (measured: ~18.5 MB compressed for the three maps). The normal map gets the finest
#: components because its hand-to-hand variation (crease and wrinkle depth with age) is
#: the finest-grained.
DEFAULT_BASIS_RESOLUTION = {"diffuse": 512, "normal": 768, "spec": 512}


def population_contrast(an, regions, mask, people, cdir):
    """Per Fitzpatrick type: min and mean over its hands of the crease/palm and nail/skin
    luminance ratios of their diffuse maps (``contrast.feature_contrast``)."""
    from .contrast import contrast_masks, feature_contrast

    masks = contrast_masks(an, regions, mask)
    per = {}
    for i, ind in enumerate(people):
        with np.load(cdir / f"hand_{i:03d}.npz") as z:
            c = feature_contrast(z["diffuse"].astype(np.float32), masks)
        per.setdefault(str(ind["fitzpatrick"]), []).append(c)
    return {
        t: {
            k: {
                "min": round(min(c[k] for c in v), 3),
                "mean": round(float(np.mean([c[k] for c in v])), 3),
            }
            for k in ("crease", "nail")
        }
        for t, v in sorted(per.items())
    }


def write_packaged(textures, report=None, path=None):
    """Replace the ``tex_*`` arrays of the packaged model (default: the add-on's) by
    ``textures`` {map: TextureSpace}, keeping every other entry; and its build report's
    ``appearance`` section by ``report`` (if given). Returns the Path."""
    from ...loading import PACKAGED_MODEL_PATH

    path = Path(path or PACKAGED_MODEL_PATH)
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    for m in MAPS:
        arrays[f"tex_{m}_mean"] = np.asarray(textures[m].mean, dtype=np.float16)
        arrays[f"tex_{m}_basis"] = np.asarray(textures[m].basis, dtype=np.float16)
        arrays[f"tex_{m}_std"] = np.asarray(textures[m].std, dtype=np.float32)
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez_compressed(tmp, **arrays)
    os.replace(tmp, path)
    rpath = path.with_name("build_report.json")
    if report is not None and rpath.is_file():
        full = json.loads(rpath.read_text())
        full["appearance"] = report
        rpath.write_text(json.dumps(full, indent=1) + "\n")
    return path


def build_appearance(
    template=None,
    seed=0,
    resolution=2048,
    basis_resolution=None,
    n_hands=42,
    mesh=None,
    figures=True,
    images_dir=None,
    verbose=True,
    map_resolution=None,
    quantize_storage=True,
):
    """Build the appearance model.

    template: the build template dict (see module ``mesh_inputs.from_template``), or None to
    use the cached template (``build_cache/template.npz``) or else the WebXR glb;
    mesh: a SkinMesh overriding both. resolution: mean-map size (square);
    basis_resolution: component size (None: ``DEFAULT_BASIS_RESOLUTION`` scaled to resolution);
    map_resolution: optional {map: (mean_res, basis_res)} overrides; quantize_storage: round the
    stored arrays onto coarse grids (documented in docs/APPEARANCE.md) so that they compress well.
    Returns (textures {"diffuse", "normal", "spec": TextureSpace}, report dict).
    Population maps are cached under ``build_cache/appearance/<key>/``.
    """
    t0 = time.time()
    log = (lambda *a: print("[appearance]", *a, flush=True)) if verbose else (lambda *a: None)
    if mesh is None:
        mesh = load_skin_mesh(template)
    assert isinstance(mesh, SkinMesh)
    res = int(resolution)
    key = _cache_key(mesh, res, n_hands, seed)
    cdir = CACHE / "appearance" / key
    cdir.mkdir(parents=True, exist_ok=True)
    log(
        f"mesh {mesh.source}: {len(mesh.verts)} verts, {len(mesh.faces)} faces; {res}² maps; "
        f"cache {cdir}"
    )

    r, an, regions = geometry(mesh, res)
    people = pop_mod.sample_population(n_hands, seed)
    ctx = None
    t_gen = time.time()
    for i, ind in enumerate(people):
        f = cdir / f"hand_{i:03d}.npz"
        if f.is_file():
            continue
        if ctx is None:
            ctx = pop_mod.build_context(r, an, regions, seed)
            log(f"context built ({time.time() - t_gen:.1f} s)")
        maps = pop_mod.hand_maps(ctx, ind)
        tmp = cdir / f"hand_{i:03d}.tmp.npz"
        np.savez(tmp, **{m: maps[m].astype(np.float16) for m in MAPS})
        os.replace(tmp, f)
        if i % 6 == 5:
            log(f"hand {i + 1}/{n_hands} ({time.time() - t_gen:.0f} s)")
    (cdir / "population.json").write_text(json.dumps(people, indent=1))
    gen_time = time.time() - t_gen
    del ctx

    if basis_resolution is None:
        map_res = {m: (res, DEFAULT_BASIS_RESOLUTION[m] * res // 2048) for m in MAPS}
    else:
        map_res = {m: (res, int(basis_resolution)) for m in MAPS}
    map_res.update(map_resolution or {})
    textures, per_map = {}, {}
    mask_full = r.mask
    for m in MAPS:
        mres, bres = map_res[m]
        step = res // mres
        proj = pca.Projector((mres, mres), (bres, bres))

        def load(i):
            with np.load(cdir / f"hand_{i:03d}.npz") as z:
                x = z[m].astype(np.float32)
            if step > 1:
                x = x.reshape(mres, step, mres, step, 3).mean((1, 3))
            return x

        total = np.zeros((mres, mres, 3))
        zs = []
        for i in range(n_hands):
            x = load(i)
            total += x
            zs.append(proj.z(x))
        mean = (total / n_hands).astype(np.float32)
        sq = np.array(
            [float(((load(i) - mean).astype(np.float64) ** 2).sum()) for i in range(n_hands)]
        )
        zs = np.stack(zs)
        zm, comps, lam, lam_all = pca.fit(zs, N_COMPONENTS)
        basis = proj.basis_from_z(comps)
        std = np.sqrt(lam)
        if quantize_storage:
            # mean on a 10-bit grid (finer than the authors' 8-bit PNGs); each component on a
            # grid whose error at |α| = 1 stays below 2^-13 of the map range
            mean = quantize(mean, 1.0 / 1023)
            basis = np.stack(
                [quantize(b_, 2.0**-12 / max(s_, 1e-12)) for b_, s_ in zip(basis, std)]
            )
        # exactly what the packaged model will hold (float16 maps)
        mean = mean.astype(np.float16).astype(np.float32)
        basis = basis.astype(np.float16).astype(np.float32)
        space = TextureSpace(mean=mean, basis=basis, std=std)
        textures[m] = space
        n_tex = mres * mres * 3
        total_var = sq.sum() / (n_hands - 1)
        loo = pca.loo_rmse(zs, sq, n_tex, N_COMPONENTS)
        stored = {
            f"tex_{m}_mean": mean.astype(np.float16),
            f"tex_{m}_basis": basis.astype(np.float16),
            f"tex_{m}_std": std.astype(np.float32),
        }
        per_map[m] = {
            "mean_resolution": [mres, mres],
            "basis_resolution": [bres, bres],
            "compressed_bytes": npz_size(stored),
            "explained_variance": (lam / total_var).round(5).tolist(),
            "explained_variance_of_projectable": (lam / lam_all.sum()).round(5).tolist(),
            "cumulative_explained_variance": np.cumsum(lam / total_var).round(5).tolist(),
            "std": std.round(5).tolist(),
            "loo_rmse_vs_components": loo.mean(0).round(5).tolist(),
            "loo_rmse_note": "all texels and channels at full (mean) resolution; k = 0..10",
        }
        log(
            f"{m}: {per_map[m]['compressed_bytes'] / 1e6:.2f} MB, "
            f"EV {np.round(lam[:4] / total_var, 3)}, "
            f"LOO {np.round(loo.mean(0)[[0, 1, 3, 10]], 4)}"
        )
        del zs

    contrast = population_contrast(an, regions, r.mask, people, cdir)
    log("crease / nail contrast by type: " + json.dumps(contrast))
    mask_d = mask_full
    dres = map_res["diffuse"][0]
    if dres != res:
        s = res // dres
        mask_d = mask_full.reshape(dres, s, dres, s).mean((1, 3)) > 0.5
    lum, p5, p95, ratio = luminance_span(textures["diffuse"], mask_d)
    pop_summary = {
        "n_hands": n_hands,
        "fitzpatrick_counts": {
            str(t): sum(p["fitzpatrick"] == t for p in people) for t in range(1, 7)
        },
        "sex_counts": {s: sum(p["sex"] == s for p in people) for s in ("F", "M")},
        "age_range": [
            round(min(p["age"] for p in people), 1),
            round(max(p["age"] for p in people), 1),
        ],
        "melanin_range": [
            round(min(p["melanin"] for p in people), 4),
            round(max(p["melanin"] for p in people), 4),
        ],
    }
    report = {
        "source_mesh": mesh.source,
        "seed": seed,
        "population": pop_summary,
        "maps": per_map,
        "compressed_mb_total": round(sum(v["compressed_bytes"] for v in per_map.values()) / 1e6, 3),
        "feature_contrast": contrast,
        "luminance_span": {
            "n_draws": 100,
            "p5": round(p5, 5),
            "p95": round(p95, 5),
            "ratio_p95_p5": round(ratio, 3),
        },
        "image_convention": "row 0 = top of the image (v = 1), like a PNG; normal maps "
        "tangent space (MikkTSpace-like UV tangents), encoded 0.5 + 0.5 n; diffuse sRGB-encoded",
        "timing_s": {"population": round(gen_time, 1), "total": None},
    }
    if figures:
        from . import figures as fig

        out = (
            Path(images_dir)
            if images_dir
            else Path(__file__).resolve().parents[3] / "docs" / "images"
        )
        report["figures"] = fig.write_all(textures, report, people, cdir, mask_d, out)
    stored = {}
    for m in MAPS:
        stored[f"tex_{m}_mean"] = textures[m].mean.astype(np.float16)
        stored[f"tex_{m}_basis"] = textures[m].basis.astype(np.float16)
        stored[f"tex_{m}_std"] = textures[m].std.astype(np.float32)
    np.savez_compressed(cdir / "textures.npz", **stored)
    (CACHE / "appearance" / "latest.txt").write_text(key)
    report["timing_s"]["total"] = round(time.time() - t0, 1)
    (cdir / "report.json").write_text(json.dumps(report, indent=1))
    log(
        f"done in {report['timing_s']['total']} s; {report['compressed_mb_total']} MB; "
        f"luminance p95/p5 {ratio:.2f}"
    )
    return textures, report
