"""Convert a finished batch folder to the formats hand-pose loaders read (numpy only).

``convert(in_dir, fmt, out_dir)`` with fmt one of ``FORMATS``:

- ``coco``: ``annotations.json`` in the COCO keypoint format (one category "hand" with the 21
  keypoints and their skeleton; per hand: keypoints with visibility 0/1/2, bbox, area, an RLE
  segmentation of the hand's visible pixels, and ``side``, ``keypoint_convention``,
  ``hand_index``), with the images in ``images/``.
- ``freihand``: the FreiHAND layout, ``training_K.json``, ``training_xyz.json`` (camera
  metres), ``training_scale.json``, ``training/rgb/%08d.png`` and ``training/mask/%08d.png``,
  one entry per hand, plus ``training_meta.json`` (source sample, hand index, side).
- ``npz``: one ``<manifest>.npz`` per shard: images (N, H, W, 3) uint8, hand masks
  (N, H, W) uint8, depth (N, H, W) float32 metres when the batch has a depth pass, keypoints
  (N, MAXH, 21, ...) with ``hand_valid`` (N, MAXH), K, world_to_camera, and every annotation as
  JSON text.

The input must be a finished batch: every manifest ``complete`` and every sample it lists
complete (``dataset.sample_complete``). Anything else raises ``ConvertError`` before a file is
written; the output is built in a temporary folder beside ``out_dir`` and moved into place at
the end, so a failure leaves nothing behind.
"""

import json
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from . import dataset as ds
from .constants import KEYPOINT21_NAMES
from .png_io import PNGError, png_bytes, read_png

FORMATS = ("coco", "freihand", "npz")

#: Bones of the 21-keypoint skeleton (COCO's 1-based pairs).
SKELETON21 = tuple((0, 1 + 4 * d) for d in range(5)) + tuple(
    (1 + 4 * d + k, 2 + 4 * d + k) for d in range(5) for k in range(3))


class ConvertError(ValueError):
    """The input folder or the arguments cannot be converted; the message says why."""


# --------------------------------------------------------------------------- reading a batch
def read_batch(in_dir):
    """Validate a finished batch folder -> list of (manifest name, [annotation dict, ...])."""
    src = Path(in_dir)
    if not src.is_dir():
        raise ConvertError(f"--in {src}: not a folder")
    manifests = sorted(src.glob("manifest*.json"))
    if not manifests:
        raise ConvertError(f"--in {src}: no manifest*.json (not a batch folder)")
    shards = []
    for mpath in manifests:
        try:
            man = json.loads(mpath.read_text())
        except (OSError, ValueError) as exc:
            raise ConvertError(f"{mpath}: unreadable manifest ({exc})") from None
        if not isinstance(man, dict) or man.get("format") != "nimble-dataset":
            raise ConvertError(f"{mpath}: not a nimble-dataset manifest")
        if man.get("status") != "complete":
            raise ConvertError(f"{mpath}: the batch is not finished (status "
                               f"{man.get('status')!r}); run it to completion first")
        anns = []
        for sid in man.get("samples", []):
            if not ds.sample_complete(src, sid):
                raise ConvertError(f"{src}: sample {sid} is missing or incomplete")
            try:
                ann = json.loads((src / f"{sid}.json").read_text())
                check_annotation(ann, sid)
            except (OSError, ValueError) as exc:
                raise ConvertError(f"{src / (sid + '.json')}: {exc}") from None
            anns.append(ann)
        if not anns:
            raise ConvertError(f"{mpath}: lists no samples")
        shards.append((mpath.stem, anns))
    return shards


def check_annotation(ann, sid):
    for key in ("image_size", "camera"):
        if key not in ann:
            raise ValueError(f"annotation of {sid} has no '{key}'")
    for hand in hands_of(ann):
        kp = np.asarray(hand["keypoints_2d"], dtype=np.float64)
        if kp.shape != (21, 2):
            raise ValueError(f"annotation of {sid}: keypoints_2d must be (21, 2), got "
                             f"{kp.shape}")


def hands_of(ann):
    """The per-hand records of an annotation (a one-hand record for annotations that put a
    single right hand's keypoints at the top level)."""
    if "hands" in ann:
        return ann["hands"]
    vis = np.asarray(ann.get("keypoints_visible", [True] * 21), dtype=bool)
    return [{"hand_index": 0, "side": ann.get("side", "right"),
             "keypoint_convention": ann.get("keypoint_convention", "nimble_joints21"),
             "keypoints_2d": ann["keypoints_2d"], "keypoints_3d": ann.get("keypoints_3d"),
             "keypoints_visibility": np.where(vis, 2, 1).tolist()}]


def _camera_points(ann, hand):
    if "keypoints_cam" in hand:
        return np.asarray(hand["keypoints_cam"], dtype=np.float64)
    w2c = np.asarray(ann["camera"]["world_to_camera"], dtype=np.float64)
    p = np.asarray(hand["keypoints_3d"], dtype=np.float64)
    return p @ w2c[:3, :3].T + w2c[:3, 3]


def visibility(ann, hand):
    """(21,) COCO visibility: 0 outside the image, 1 hidden, 2 visible."""
    w, h = ann["image_size"]
    uv = np.asarray(hand["keypoints_2d"], dtype=np.float64)
    v = np.asarray(hand.get("keypoints_visibility", [2] * 21), dtype=np.int64)
    inside = (uv[:, 0] >= -0.5) & (uv[:, 0] < w - 0.5) & (uv[:, 1] >= -0.5) & (uv[:, 1] < h - 0.5)
    return np.where(inside, np.maximum(v, 1), 0)


def hand_mask_of(src, ann):
    """(H, W) uint8 hand ids (0 = none, hand k is k + 1) or None when the batch has none."""
    name = ann.get("files_hand_mask") or f"{ann['id']}.hands.png"
    path = Path(src) / name
    if not path.is_file():
        return None
    try:
        mask = read_png(path)
    except PNGError as exc:
        raise ConvertError(str(exc)) from None
    w, h = ann["image_size"]
    if mask.shape != (h, w):
        raise ConvertError(f"{path}: mask is {mask.shape}, the image is {(h, w)}")
    return mask


def depth_of(src, ann):
    """(H, W) float32 metres from the sample's EXR depth pass, or None."""
    exr = (ann.get("passes") or {}).get("file")
    if not exr or "depth" not in ((ann.get("passes") or {}).get("layers") or []):
        return None
    import OpenEXR

    with OpenEXR.File(str(Path(src) / exr), separate_channels=True) as f:
        for part in f.parts:
            for name, ch in part.channels.items():
                full = f"{part.name()}.{name}"
                if full.endswith("Depth.V") or full.endswith("Depth.Z") or name in ("Z", "Depth.Z"):
                    return np.asarray(ch.pixels, dtype=np.float32)
    return None


# --------------------------------------------------------------------------- COCO RLE
def _encode_value(x):
    """One value of COCO's LEB128-like code (5 bits a character, sign-aware)."""
    out = bytearray()
    more = True
    while more:
        c = x & 0x1F
        x >>= 5
        more = not ((c & 0x10 and x == -1) or (not c & 0x10 and x == 0))
        if more:
            c |= 0x20
        out.append(c + 48)
    return out


def rle_encode(mask):
    """Binary mask (H, W) -> COCO compressed RLE {"size": [H, W], "counts": str}."""
    m = np.asarray(mask, dtype=bool).T.reshape(-1)  # column-major, as COCO counts
    change = np.flatnonzero(m[1:] != m[:-1]) + 1
    runs = np.diff(np.concatenate([[0], change, [m.size]])).tolist()
    if m.size and m[0]:
        runs = [0] + runs
    out = bytearray()
    for i, x in enumerate(runs):
        out += _encode_value(x - runs[i - 2] if i > 2 else x)
    return {"size": [int(mask.shape[0]), int(mask.shape[1])], "counts": out.decode("ascii")}


# --------------------------------------------------------------------------- writers
def _link_or_copy(src, dst):
    try:
        os.link(src, dst)
    except OSError:
        shutil.copyfile(src, dst)


def _dump(path, obj):
    Path(path).write_text(json.dumps(ds.to_jsonable(obj)))


def write_coco(src, shards, out):
    (out / "images").mkdir()
    images, annotations = [], []
    for _, anns in shards:
        for ann in anns:
            image_id = len(images) + 1
            w, h = ann["image_size"]
            name = f"{ann['id']}.png"
            _link_or_copy(Path(src) / name, out / "images" / name)
            images.append({"id": image_id, "file_name": f"images/{name}", "width": w,
                           "height": h, "sample_id": ann["id"]})
            mask = hand_mask_of(src, ann)
            for k, hand in enumerate(hands_of(ann)):
                uv = np.asarray(hand["keypoints_2d"], dtype=np.float64)
                v = visibility(ann, hand)
                kps = np.concatenate([np.where(v[:, None] > 0, uv, 0.0), v[:, None]], axis=1)
                rec = {"id": len(annotations) + 1, "image_id": image_id, "category_id": 1,
                       "iscrowd": 0, "keypoints": kps.reshape(-1).tolist(),
                       "num_keypoints": int((v > 0).sum()),
                       "side": hand.get("side", "right"),
                       "keypoint_convention": hand.get("keypoint_convention"),
                       "hand_index": hand.get("hand_index", k)}
                if mask is not None:
                    hm = mask == hand.get("mask_id", k + 1)
                    ys, xs = np.nonzero(hm)
                    rec["segmentation"] = rle_encode(hm)
                    rec["area"] = float(hm.sum())
                    rec["bbox"] = ([float(xs.min()) - 0.5, float(ys.min()) - 0.5,
                                    float(xs.max() - xs.min() + 1), float(ys.max() - ys.min() + 1)]
                                   if hm.any() else [0.0, 0.0, 0.0, 0.0])
                else:  # no mask in the batch: the projected box only
                    box = hand.get("bbox") or _keypoint_box(uv, v)
                    rec["segmentation"] = []
                    rec["bbox"] = box
                    rec["area"] = float(box[2] * box[3])
                annotations.append(rec)
    _dump(out / "annotations.json", {
        "info": {"description": "NIMBLE synthetic hands", "source": str(src)},
        "images": images, "annotations": annotations,
        "categories": [{"id": 1, "name": "hand", "supercategory": "hand",
                        "keypoints": list(KEYPOINT21_NAMES),
                        "skeleton": [[a + 1, b + 1] for a, b in SKELETON21]}],
    })


def _keypoint_box(uv, v):
    p = uv[v > 0] if (v > 0).any() else uv
    lo, hi = p.min(axis=0), p.max(axis=0)
    return [float(lo[0]), float(lo[1]), float(hi[0] - lo[0]), float(hi[1] - lo[1])]


def write_freihand(src, shards, out):
    (out / "training" / "rgb").mkdir(parents=True)
    (out / "training" / "mask").mkdir(parents=True)
    Ks, xyzs, scales, meta = [], [], [], []
    for _, anns in shards:
        for ann in anns:
            mask = hand_mask_of(src, ann)
            for k, hand in enumerate(hands_of(ann)):
                i = len(Ks)
                xyz = _camera_points(ann, hand)
                Ks.append(np.asarray(ann["camera"]["K"], dtype=np.float64))
                xyzs.append(xyz)
                scales.append(float(np.linalg.norm(xyz[10] - xyz[9])))  # middle MCP -> PIP
                _link_or_copy(Path(src) / f"{ann['id']}.png", out / "training" / "rgb"
                              / f"{i:08d}.png")
                if mask is not None:
                    hm = (mask == hand.get("mask_id", k + 1)).astype(np.uint8) * 255
                    (out / "training" / "mask" / f"{i:08d}.png").write_bytes(png_bytes(hm))
                meta.append({"index": i, "sample_id": ann["id"], "hand_index": k,
                             "side": hand.get("side", "right"),
                             "keypoint_convention": hand.get("keypoint_convention"),
                             "mask": mask is not None})
    _dump(out / "training_K.json", Ks)
    _dump(out / "training_xyz.json", xyzs)
    _dump(out / "training_scale.json", scales)
    _dump(out / "training_meta.json", meta)


def write_npz(src, shards, out):
    for stem, anns in shards:
        sizes = {tuple(a["image_size"]) for a in anns}
        if len(sizes) != 1:
            raise ConvertError(f"{stem}: images of different sizes {sorted(sizes)} cannot be "
                               "stacked in one npz")
        (w, h), = sizes
        n = len(anns)
        max_h = max(len(hands_of(a)) for a in anns)
        images = np.zeros((n, h, w, 3), np.uint8)
        masks = np.zeros((n, h, w), np.uint8)
        depth = None
        kp2 = np.zeros((n, max_h, 21, 2))
        kpc = np.zeros((n, max_h, 21, 3))
        vis = np.zeros((n, max_h, 21), np.int8)
        valid = np.zeros((n, max_h), bool)
        left = np.zeros((n, max_h), bool)
        K = np.zeros((n, 3, 3))
        w2c = np.zeros((n, 4, 4))
        for i, ann in enumerate(anns):
            try:
                img = read_png(Path(src) / f"{ann['id']}.png")
            except PNGError as exc:
                raise ConvertError(str(exc)) from None
            if img.ndim == 2:
                img = np.repeat(img[..., None], 3, axis=2)
            if img.dtype == np.uint16:
                img = (img >> 8).astype(np.uint8)
            images[i] = img[..., :3]
            mask = hand_mask_of(src, ann)
            if mask is not None:
                masks[i] = mask
            d = depth_of(src, ann)
            if d is not None:
                if depth is None:
                    depth = np.full((n, h, w), np.inf, np.float32)
                depth[i] = d
            for k, hand in enumerate(hands_of(ann)):
                kp2[i, k] = hand["keypoints_2d"]
                kpc[i, k] = _camera_points(ann, hand)
                vis[i, k] = visibility(ann, hand)
                valid[i, k] = True
                left[i, k] = hand.get("side", "right") == "left"
            K[i] = ann["camera"]["K"]
            w2c[i] = ann["camera"]["world_to_camera"]
        arrays = dict(images=images, hand_masks=masks, keypoints_2d=kp2, keypoints_cam=kpc,
                      keypoints_visibility=vis, hand_valid=valid, hand_is_left=left, K=K,
                      world_to_camera=w2c, ids=np.array([a["id"] for a in anns]),
                      annotations=np.array([json.dumps(a) for a in anns]),
                      keypoint_names=np.array(KEYPOINT21_NAMES))
        if depth is not None:
            arrays["depth"] = depth
        np.savez(out / f"{stem}.npz", **arrays)


WRITERS = {"coco": write_coco, "freihand": write_freihand, "npz": write_npz}


def convert(in_dir, fmt, out_dir):
    """Convert a finished batch folder; returns the output folder. ConvertError on bad input
    (nothing written)."""
    if fmt not in FORMATS:
        raise ConvertError(f"--to: expected one of {list(FORMATS)}, got {fmt!r}")
    out = Path(out_dir)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise ConvertError(f"--out {out}: exists and is not an empty folder")
    src = Path(in_dir)
    if out.resolve() == src.resolve():
        raise ConvertError("--out: must not be the batch folder")
    shards = read_batch(src)
    parent = out.parent
    parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".tmp", dir=parent))
    try:
        WRITERS[fmt](src, shards, tmp)
        if out.exists():
            out.rmdir()
        os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out
