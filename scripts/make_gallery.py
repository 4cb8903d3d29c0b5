"""Render the README's gallery: 8 diverse hands (pose, shape, appearance, lighting) with the
packaged model, through the batch command line, plus a contact sheet and an x-ray still.

    .venv/bin/python scripts/make_gallery.py [--size 320] [--samples 48]

Writes docs/images/gallery/<id>.png (+ .json annotations), docs/images/gallery.png (the
4 x 2 contact sheet) and docs/images/xray.png.
"""

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from PIL import Image  # a build requirement (requirements-build.txt)

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "rendering"))
OUT = ROOT / "docs" / "images"

JOB = {
    "samples": 8, "seed": 2022, "preset": "preview",
    "theta_scale": 1.0, "beta_scale": 1.5, "alpha_scale": 1.5, "truncate": 2.0,
    "root_rotation_deg": 25.0, "camera_elevation": [5.0, 70.0], "camera_roll": [-15.0, 15.0],
    "focal_mm": [45.0, 70.0], "margin": [0.06, 0.1], "light_probability": 0.3,
    "hdri_strength": [0.9, 1.2], "collision": True,
    "forearm_clearance_deg": 75.0,
}


def read_png_bpy(path):
    import bpy

    img = bpy.data.images.load(str(path))
    w, h = img.size
    px = np.array(img.pixels[:], dtype=np.float32).reshape(h, w, 4)[::-1, :, :3]
    bpy.data.images.remove(img)
    return (np.clip(px, 0, 1) * 255 + 0.5).astype(np.uint8)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", type=int, default=320)
    ap.add_argument("--samples", type=int, default=48)
    ap.add_argument("--model", default="")
    ap.add_argument("--out", default=str(OUT), help="folder for gallery/, gallery.png, xray.png")
    a = ap.parse_args(argv)
    out_dir = Path(a.out)
    from run_cli import load_extension

    ext = load_extension()
    gallery = out_dir / "gallery"
    job = dict(JOB, resolution=[a.size, a.size], cycles_samples=a.samples, model=a.model)
    gallery.mkdir(parents=True, exist_ok=True)
    for old in list(gallery.glob("*.png")) + list(gallery.glob("*.json")):
        old.unlink()  # the gallery is regenerated from scratch
    job_path = gallery / "job.json"
    job_path.write_text(json.dumps(job, indent=1) + "\n")
    code = ext.cli_main(["batch", "--job", str(job_path), "--out", str(gallery)])
    if code:
        return code
    tiles = [read_png_bpy(gallery / f"{i:06d}.png") for i in range(8)]
    rows = [np.concatenate(tiles[r * 4:(r + 1) * 4], axis=1) for r in range(2)]
    Image.fromarray(np.concatenate(rows, axis=0)).save(out_dir / "gallery.png")
    args = ["render", "--out", str(out_dir / "xray.png"), "--view", "xray", "--preset", "preview",
            "--resolution", str(2 * a.size), str(2 * a.size), "--samples", str(a.samples),
            "--hdri", "studio", "--azimuth", "-80", "--elevation", "55", "--theta", "0.5",
            "--builder", "mesh"]
    if a.model:
        args += ["--model", a.model]
    return ext.cli_main(args)


if __name__ == "__main__":
    sys.exit(main())
