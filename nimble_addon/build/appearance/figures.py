"""Report figures (build time only; matplotlib from requirements-build.txt)."""

from pathlib import Path

import numpy as np



def _to_u8(img):
    return (np.clip(img, 0, 1) * 255 + 0.5).astype(np.uint8)


def _save_doc_png(img, path):
    """Save a uint8 RGB image as a 256-colour PNG (small enough for the docs)."""
    from PIL import Image

    im = Image.fromarray(img).quantize(256, method=Image.Quantize.MEDIANCUT, dither=Image.NONE)
    im.save(path, optimize=True)


def _shrink(img, size):
    from PIL import Image

    return np.asarray(Image.fromarray(_to_u8(img)).resize((size, size), Image.LANCZOS))


def contact_sheet(space, path, n=12, seed=7, tile=230, cols=4):
    rng = np.random.default_rng(seed)
    alpha = rng.standard_normal((n, space.basis.shape[0]))
    tiles = [_shrink(space.evaluate(alpha[i: i + 1])[0], tile) for i in range(n)]
    rows = [np.concatenate(tiles[r * cols:(r + 1) * cols], 1) for r in range(n // cols)]
    _save_doc_png(np.concatenate(rows, 0), path)


def loo_plot(report, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for m, d in report["maps"].items():
        loo = np.array(d["loo_rmse_vs_components"])
        axes[0].plot(np.arange(len(loo)), loo, "o-", label=m)
        ev = np.array(d["cumulative_explained_variance"])
        axes[1].plot(np.arange(1, len(ev) + 1), ev, "o-", label=m)
    axes[0].set_xlabel("number of components")
    axes[0].set_ylabel("leave-one-out RMSE (map units)")
    axes[0].set_title("Reconstruction of held-out hands")
    axes[1].set_xlabel("number of components")
    axes[1].set_ylabel("cumulative explained variance")
    axes[1].set_ylim(0, 1)
    axes[1].set_title("Compactness")
    for a in axes:
        a.grid(alpha=0.3)
        a.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def population_sheet(cdir, people, path, tile=128):
    """The 42 population diffuse maps, ordered by Fitzpatrick type (rows) and age (columns)."""
    order = sorted(range(len(people)), key=lambda i: (people[i]["fitzpatrick"], people[i]["age"]))
    tiles = []
    for i in order:
        with np.load(Path(cdir) / f"hand_{i:03d}.npz") as z:
            tiles.append(_shrink(z["diffuse"].astype(np.float32), tile))
    cols = 7
    while len(tiles) % cols:
        tiles.append(np.zeros_like(tiles[0]))
    rows = [np.concatenate(tiles[r * cols:(r + 1) * cols], 1) for r in range(len(tiles) // cols)]
    _save_doc_png(np.concatenate(rows, 0), path)


def maps_figure(space_by_map, path, tile=384):
    tiles = [_shrink(space_by_map[m].mean, tile) for m in ("diffuse", "normal", "spec")]
    _save_doc_png(np.concatenate(tiles, 1), path)


def write_all(textures, report, people, cdir, mask, out_dir):
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = {
        "contact_sheet": out / "appearance_contact_sheet.png",
        "loo_rmse": out / "appearance_loo_rmse.png",
        "population": out / "appearance_population.png",
        "mean_maps": out / "appearance_mean_maps.png",
    }
    contact_sheet(textures["diffuse"], files["contact_sheet"])
    loo_plot(report, files["loo_rmse"])
    population_sheet(cdir, people, files["population"])
    maps_figure(textures, files["mean_maps"])
    root = Path(__file__).resolve().parents[3]
    return {
        k: str(v.relative_to(root)) if v.is_relative_to(root) else str(v) for k, v in files.items()
    }
