"""Batches with left hands and several hands per image (Blender, toy model): per-hand records,
the hand-id mask against the object-index pass, and ``convert --to coco`` on the result."""

import json

import numpy as np
import pytest

from nimble_addon.png_io import read_png
from render_support import run_cli

JOB = {"samples": 2, "seed": 5, "preset": "preview", "resolution": [96, 96],
       "cycles_samples": 1, "passes": ["tissue_index", "amodal"], "hands": 2, "hand_people": "same"}


@pytest.fixture(scope="module")
def two_hand_batch(toy_official_folder, tmp_path_factory):
    d = tmp_path_factory.mktemp("hands")
    (d / "job.json").write_text(json.dumps(dict(JOB, model=str(toy_official_folder))))
    out = d / "out"
    res = run_cli("batch", "--job", d / "job.json", "--out", out)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    return out


def object_index(path):
    import OpenEXR

    with OpenEXR.File(str(path), separate_channels=True) as f:
        part = next(p for p in f.parts if "Object Index" in p.name())
        return np.rint(next(iter(part.channels.values())).pixels).astype(int)


def test_each_hand_is_annotated_and_masked(two_hand_batch):
    for sid in ("000000", "000001"):
        ann = json.loads((two_hand_batch / f"{sid}.json").read_text())
        hands = ann["hands"]
        assert len(hands) == 2 and ann["version"] == 2
        assert {h["side"] for h in hands} == {"left", "right"}  # one person's two hands
        assert ann["side"] == hands[0]["side"]
        np.testing.assert_allclose(hands[0]["beta"], hands[1]["beta"])
        for h in hands:
            assert h["keypoint_convention"] == "dataset21"
            assert len(h["keypoints_2d"]) == 21 and len(h["keypoints_visibility"]) == 21
            assert len(h["bone_poses"]["camera"]) == 20 and "visible_fraction" in h
        mask = read_png(two_hand_batch / f"{sid}.hands.png")
        idx = object_index(two_hand_batch / f"{sid}.exr")
        for k, h in enumerate(hands):
            ours = mask == k + 1
            rendered = idx == h["object_pass_index"]["skin"]
            if rendered.sum() < 20:
                continue
            iou = (ours & rendered).sum() / (ours | rendered).sum()
            assert iou > 0.8, (sid, k, iou)


def amodal_masks(path):
    import OpenEXR

    with OpenEXR.File(str(path), separate_channels=True) as f:
        return {name: np.asarray(ch.pixels) for name, ch in f.parts[0].channels.items()}


def test_every_hand_has_its_amodal_masks(two_hand_batch):
    """Each hand's skin rendered alone lands in its own layer (hand 0 plain, hand k
    ``hand<k>.``), and its box is the hand's rasterized amodal box."""
    for sid in ("000000", "000001"):
        ann = json.loads((two_hand_batch / f"{sid}.json").read_text())
        masks = amodal_masks(two_hand_batch / f"{sid}.masks.exr")
        for k, rec in enumerate(ann["hands"]):
            layer = f"hand{k}." if k else ""
            assert {layer + n for n in ("skin", "muscle_group", "bone_part")} <= set(masks)
            skin = masks[layer + "skin"] > 0
            if rec["bbox"] is None or skin.sum() < 20:
                continue
            ys, xs = np.nonzero(skin)
            box = [xs.min(), ys.min(), xs.max() + 1 - xs.min(), ys.max() + 1 - ys.min()]
            np.testing.assert_allclose(box, rec["bbox"], atol=2.5, err_msg=f"{sid} hand {k}")


def test_convert_the_rendered_batch_to_coco(two_hand_batch, tmp_path):
    from pycocotools.coco import COCO

    res = run_cli("convert", "--in", two_hand_batch, "--to", "coco", "--out", tmp_path / "c")
    assert res.returncode == 0, res.stderr
    coco = COCO(str(tmp_path / "c" / "annotations.json"))
    assert len(coco.getImgIds()) == 2 and len(coco.getAnnIds()) == 4
    sides = [a["side"] for a in coco.loadAnns(coco.getAnnIds())]
    assert sorted(sides) == ["left", "left", "right", "right"]


def test_left_hands_with_the_rig_builder_land_on_their_render(toy_official_folder, tmp_path):
    """The annotation and mask come from the core's left hand, the image from the rig's left
    hand: the mask agrees with the rendered object index."""
    job = {"samples": 2, "seed": 2, "preset": "preview", "resolution": [96, 96],
           "cycles_samples": 1, "passes": ["tissue_index"], "left_probability": 1.0,
           "model": str(toy_official_folder)}
    (tmp_path / "job.json").write_text(json.dumps(job))
    out = tmp_path / "out"
    res = run_cli("batch", "--job", tmp_path / "job.json", "--out", out, "--builder", "rig")
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    for sid in ("000000", "000001"):
        ann = json.loads((out / f"{sid}.json").read_text())
        assert ann["side"] == "left" and ann["hands"][0]["side"] == "left"
        idx = object_index(out / f"{sid}.exr")
        mask = read_png(out / f"{sid}.hands.png")
        iou = ((mask == 1) & (idx == 1)).sum() / ((mask == 1) | (idx == 1)).sum()
        assert iou > 0.8, (sid, iou)
