"""How photographic the dataset renders look to a hand detector trained on real photographs.

    bash scripts/setup_detector_venv.sh                      # once: MediaPipe Hands venv
    .venv/bin/python benchmarks/bench_realism.py --out DIR [--job JOB.json] [--json R.json]
        [--sheet SHEET.jpg] [--samples 24] [--seed 0]

Renders a dataset job (by default the default job, ``{"samples": 24, "seed": 0}``) with the
batch command line into ``DIR`` (resumable: a finished folder is reused), runs MediaPipe Hands
0.10.21 (its weights ship in its wheel) on every image in the detector venv, and prints

- the detection rate: a ground-truth hand counts as found when a detected hand's landmark box
  overlaps its keypoint box with IoU >= 0.3;
- keypoint agreement of the found hands: the 2D error of each of the 21 keypoints divided by
  the longer side of the ground-truth keypoint box — median, PCK@0.1 (share below 0.1), and
  the wrist and finger-MCP errors (where real datasets and this model put those joints);
- both split by skin type (Fitzpatrick class from the ITA angle of the sample's mean diffuse
  albedo: > 55° I, 41-55 II, 28-41 III, 10-28 IV, -30-10 V, < -30 VI), by view (palm, back or
  side towards the camera, from the palm normal of the 3D keypoints) and by HDRI.

``--sheet`` draws a contact sheet (JPEG): ground-truth keypoints green, detected red, with each
sample's skin class, view, HDRI and result.
"""

import argparse
import json
import math
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

DETECTOR_PYTHON = ROOT / ".venv-detector" / "bin" / "python"
MCP = (2, 5, 9, 13, 17)  # thumb MCP, then index..little MCP in the 21-keypoint order
ITA_CLASSES = ((55.0, "I"), (41.0, "II"), (28.0, "III"), (10.0, "IV"), (-30.0, "V"))
SYNTHETIC_HDRIS = {"studio", "outdoor", "interior"}


def render_job(job, out):
    """Render ``job`` (a dict) into folder ``out`` with the batch CLI in a subprocess."""
    out.mkdir(parents=True, exist_ok=True)
    job_path = out.parent / f"{out.name}.job.json"
    job_path.write_text(json.dumps(job))
    cmd = [str(ROOT / ".venv/bin/python"), str(ROOT / "rendering/run_cli.py"), "batch",
           "--job", str(job_path), "--out", str(out)]
    subprocess.run(cmd, check=True)


def load_samples(out):
    """[(png path, annotation dict)] of the finished samples in ``out``, by id."""
    samples = []
    for ann_path in sorted(out.glob("*.json")):
        if ann_path.name in ("manifest.json",) or ann_path.name.endswith(".job.json"):
            continue
        png = ann_path.with_suffix(".png")
        if png.is_file():
            samples.append((png, json.loads(ann_path.read_text())))
    return samples


def hand_records(ann):
    """The annotated hands of one sample: a list of dicts with ``keypoints_2d`` (21, 2) px,
    ``keypoints_3d`` (21, 3) world, ``alpha`` and ``side`` (right unless stated)."""
    hands = ann.get("hands")
    if isinstance(hands, list) and hands:
        return hands
    return [ann]


def detect(paths, python=DETECTOR_PYTHON):
    """{image path: [detected hands]} from benchmarks/realism/detect.py in the detector venv."""
    if not Path(python).is_file():
        sys.exit(f"error: no detector venv at {python}; run bash scripts/setup_detector_venv.sh")
    proc = subprocess.run([str(python), str(ROOT / "benchmarks/realism/detect.py"),
                           *map(str, paths)], capture_output=True, text=True, check=True)
    found = {}
    for line in proc.stdout.splitlines():
        if line.startswith("{"):
            rec = json.loads(line)
            found[rec["image"]] = rec.get("hands", [])
    return found


def box(points, size=None):
    """(x0, y0, x1, y1) of (N, 2) points, clipped to the image ``size`` (W, H) if given."""
    p = np.asarray(points, float)
    x0, y0 = p.min(0)
    x1, y1 = p.max(0)
    if size is not None:
        x0, x1 = np.clip([x0, x1], 0, size[0])
        y0, y1 = np.clip([y0, y1], 0, size[1])
    return x0, y0, x1, y1


def iou(a, b):
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / union if union > 0 else 0.0


def skin_class(model, alpha, cache={}):
    """Fitzpatrick class (I..VI) and ITA angle (deg) of the mean diffuse albedo at ``alpha``."""
    import colour

    key = tuple(np.round(alpha, 6))
    if key not in cache:
        diffuse = model.textures(np.asarray(alpha, float)[None])["diffuse"][0]
        h, w = diffuse.shape[:2]
        u, v = model.skin_uv.T
        rows = np.clip(((1 - v) * (h - 1)).round().astype(int), 0, h - 1)
        cols = np.clip((u * (w - 1)).round().astype(int), 0, w - 1)
        srgb = np.median(diffuse[rows, cols].astype(float), axis=0)
        lab = colour.XYZ_to_Lab(colour.sRGB_to_XYZ(srgb))
        ita = math.degrees(math.atan2(lab[0] - 50.0, lab[2]))
        cls = next((c for t, c in ITA_CLASSES if ita > t), "VI")
        cache[key] = (cls, ita)
    return cache[key]


def view_of(rec, ann):
    """'palm', 'back' or 'side': which face of the hand looks at the camera."""
    kp = np.asarray(rec["keypoints_3d"], float)
    normal = np.cross(kp[5] - kp[0], kp[17] - kp[0])  # out of the palm of a right hand
    if rec.get("side", ann.get("side", "right")) == "left":
        normal = -normal
    w2c = np.asarray((rec.get("camera") or ann["camera"])["world_to_camera"], float)
    eye = -w2c[:3, :3].T @ w2c[:3, 3]
    to_eye = eye - kp[[0, 5, 9, 13, 17]].mean(0)
    c = normal @ to_eye / (np.linalg.norm(normal) * np.linalg.norm(to_eye) + 1e-12)
    return "palm" if c > 0.5 else "back" if c < -0.5 else "side"


def hdri_label(ann):
    hdri = ann.get("hdri") or {}
    name = str(hdri.get("name", "?"))
    kind = hdri.get("kind") or ("synthetic" if name in SYNTHETIC_HDRIS else "photo")
    return name, kind


def evaluate(samples, found, model):
    """Per ground-truth hand: a dict of its labels, whether it was found and its errors."""
    rows = []
    for png, ann in samples:
        size = ann.get("image_size", [None, None])
        for rec in hand_records(ann):
            gt = np.asarray(rec["keypoints_2d"], float)
            gt_box = box(gt, size)
            side = max(gt_box[2] - gt_box[0], gt_box[3] - gt_box[1], 1.0)
            best, best_iou = None, 0.0
            for hand in found.get(str(png), []):
                o = iou(gt_box, box(hand["landmarks"], size))
                if o > best_iou:
                    best, best_iou = hand, o
            cls, ita = skin_class(model, rec.get("alpha", ann.get("alpha")))
            name, kind = hdri_label(ann)
            row = {"id": ann.get("id", png.stem), "png": str(png), "skin": cls, "ita": float(ita),
                   "view": view_of(rec, ann), "hdri": name, "hdri_kind": kind,
                   "side": rec.get("side", ann.get("side", "right")),
                   "found": bool(best is not None and best_iou >= 0.3), "iou": float(best_iou),
                   "gt": gt.tolist(), "det": best["landmarks"] if best else None}
            if row["found"]:
                err = np.linalg.norm(np.asarray(best["landmarks"]) - gt, axis=1) / side
                row.update(median=float(np.median(err)), pck=float((err < 0.1).mean()),
                           wrist=float(err[0]), mcp=float(err[list(MCP)].mean()))
            rows.append(row)
    return rows


def summary(rows):
    found = [r for r in rows if r["found"]]
    out = {"hands": len(rows), "found": len(found),
           "rate": len(found) / len(rows) if rows else float("nan")}
    for k in ("median", "pck", "wrist", "mcp"):
        out[k] = float(np.median([r[k] for r in found])) if found else float("nan")
    return out


def splits(rows, key):
    groups = defaultdict(list)
    for r in rows:
        groups[r[key]].append(r)
    return {k: summary(v) for k, v in sorted(groups.items())}


def contact_sheet(rows, path, tile=256, cols=6):
    from PIL import Image, ImageDraw

    n = len(rows)
    sheet = Image.new("RGB", (cols * tile, math.ceil(n / cols) * (tile + 16)), "white")
    draw = ImageDraw.Draw(sheet)
    for i, r in enumerate(rows):
        img = Image.open(r["png"]).convert("RGB")
        sx, sy = tile / img.width, tile / img.height
        img = img.resize((tile, tile))
        d = ImageDraw.Draw(img)
        for pts, colour_ in ((r["gt"], (0, 220, 0)), (r["det"], (255, 40, 40))):
            for x, y in pts or []:
                d.ellipse([x * sx - 2, y * sy - 2, x * sx + 2, y * sy + 2], fill=colour_)
        x0, y0 = (i % cols) * tile, (i // cols) * (tile + 16)
        sheet.paste(img, (x0, y0))
        label = (f"{r['id']} {r['skin']} {r['view']} {r['hdri']} "
                 f"{'FOUND' if r['found'] else 'missed'}")
        draw.text((x0 + 3, y0 + tile + 2), label, fill=(0, 0, 0))
    sheet.save(path, quality=85)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", required=True, type=Path, help="render folder (reused if finished)")
    ap.add_argument("--job", type=Path, help="job JSON (default: the default dataset job)")
    ap.add_argument("--samples", type=int, default=24)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", type=Path, help="write all figures and per-hand rows here")
    ap.add_argument("--sheet", type=Path, help="write a contact sheet (JPEG) here")
    ap.add_argument("--detector-python", type=Path, default=DETECTOR_PYTHON)
    ap.add_argument("--no-render", action="store_true", help="only evaluate what is in --out")
    a = ap.parse_args(argv)

    job = (json.loads(a.job.read_text()) if a.job
           else {"samples": a.samples, "seed": a.seed})
    if not a.no_render:
        render_job(job, a.out)
    samples = load_samples(a.out)
    if not samples:
        sys.exit(f"error: no finished samples in {a.out}")
    found = detect([p for p, _ in samples], a.detector_python)

    import nimble_addon

    model = nimble_addon.load_model(job.get("model") or None)
    rows = evaluate(samples, found, model)
    result = {"job": job, "all": summary(rows),
              **{f"by_{k}": splits(rows, k) for k in ("skin", "view", "hdri_kind", "hdri")},
              "rows": rows}

    def line(name, s):
        return (f"{name:<14} {s['found']:>3}/{s['hands']:<3} ({100 * s['rate']:5.1f} %)  "
                f"median {s['median']:.3f}  PCK@0.1 {100 * s['pck']:5.1f} %  "
                f"wrist {s['wrist']:.3f}  MCP {s['mcp']:.3f}")

    print(f"MediaPipe Hands 0.10.21 on {len(samples)} images of {a.out}")
    print(line("all", result["all"]))
    for k in ("skin", "view", "hdri_kind", "hdri"):
        print(f"-- by {k}")
        for name, s in result[f"by_{k}"].items():
            print(line(f"  {name}", s))
    if a.json:
        a.json.write_text(json.dumps(result, indent=1))
    if a.sheet:
        contact_sheet(rows, a.sheet)
        print(f"contact sheet: {a.sheet}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
