"""``convert --to coco|freihand|npz`` on small finished batches made with the core (the
annotations and hand masks the batch writes, images drawn from the masks), validated with
pycocotools; bad folders give a clear error and write nothing."""

import json
import sys

import numpy as np
import pytest

from nimble_addon import dataset as ds
from nimble_addon import ground_truth as gt
from nimble_addon import load_model
from nimble_addon.convert import ConvertError, convert, rle_encode
from nimble_addon.png_io import png_bytes, read_png

from conftest import ROOT

SIZE = (96, 72)


def make_batch(folder, model, n=4, seed=0):
    """A finished batch: n samples, sample i with 1 + i % 2 hands (left and right)."""
    rng = np.random.default_rng(seed)
    folder.mkdir(parents=True, exist_ok=True)
    ids = []
    for i in range(n):
        hands = []
        for k in range(1 + i % 2):
            out = model.forward(theta=rng.standard_normal(30) * 0.7, beta=rng.standard_normal(20),
                                root_rotation=rng.standard_normal(3) * 0.3,
                                side="left" if (i + k) % 2 else "right")
            mw = np.eye(4)
            mw[:3, 3] = [0.0, 0.12 * k, 0.03 * k]
            hands.append((out, mw))
        pts = np.concatenate([gt.transform(o.skin_v[0], gt.model_to_world(mw))
                              for o, mw in hands])
        K = ds.intrinsics(*SIZE, 50)
        cam = ds.frame_points(pts, ds.direction_from_angles(40 * i, 50), K, SIZE, margin=0.05)
        w2c = ds.world_to_camera_opencv(cam)
        records, mask = gt.annotate_hands(model, hands, K, w2c, SIZE)
        sid = f"{i:06d}"
        image = np.zeros(SIZE[::-1] + (3,), np.uint8) + 40
        image[mask > 0] = [200, 150, 120]
        (folder / f"{sid}.png").write_bytes(png_bytes(image))
        (folder / f"{sid}.hands.png").write_bytes(png_bytes(mask))
        ann = {"version": 2, "id": sid, "index": i, "image_size": list(SIZE),
               "camera": {"K": K, "world_to_camera": w2c, "convention": "opencv"},
               "hands": records,
               "files": {name: ds.file_record(folder / name)
                         for name in (f"{sid}.png", f"{sid}.hands.png")}}
        ds.atomic_write_json(folder / f"{sid}.json", ann)
        ids.append(sid)
    ds.atomic_write_json(folder / "manifest.json", {"format": "nimble-dataset",
                                                    "status": "complete", "samples": ids})
    return folder


@pytest.fixture(scope="module")
def batch(tmp_path_factory):
    return make_batch(tmp_path_factory.mktemp("batch") / "b", load_model())


def annotations(batch):
    return [json.loads((batch / f"{i:06d}.json").read_text()) for i in range(4)]


def test_coco_loads_in_pycocotools_with_masks_and_keypoints(batch, tmp_path):
    from pycocotools import mask as mask_utils
    from pycocotools.coco import COCO

    out = convert(batch, "coco", tmp_path / "coco")
    coco = COCO(str(out / "annotations.json"))
    assert len(coco.getImgIds()) == 4
    anns = annotations(batch)
    assert len(coco.getAnnIds()) == sum(len(a["hands"]) for a in anns)
    for img in coco.loadImgs(coco.getImgIds()):
        src = next(a for a in anns if a["id"] == img["sample_id"])
        assert (out / img["file_name"]).is_file()
        mask = read_png(batch / f"{src['id']}.hands.png")
        got = coco.loadAnns(coco.getAnnIds(imgIds=img["id"]))
        assert len(got) == len(src["hands"])
        for a, hand in zip(got, src["hands"]):
            assert a["side"] == hand["side"] and a["keypoint_convention"] == "dataset21"
            kp = np.asarray(a["keypoints"]).reshape(21, 3)
            assert set(kp[:, 2]) <= {0, 1, 2} and (kp[:, 2] == 2).any()
            shown = kp[:, 2] > 0
            np.testing.assert_allclose(kp[shown, :2], np.asarray(hand["keypoints_2d"])[shown])
            np.testing.assert_array_equal(coco.annToMask(a), mask == hand["mask_id"])
            assert a["area"] == pytest.approx(mask_utils.area(a["segmentation"]))
    # the encoder agrees with pycocotools' own on awkward masks
    rng = np.random.default_rng(0)
    for m in (np.ones((5, 7), bool), np.zeros((4, 3), bool), rng.uniform(size=(33, 17)) < 0.5):
        ref = mask_utils.encode(np.asfortranarray(m.astype(np.uint8)))
        assert rle_encode(m)["counts"] == ref["counts"].decode()


def test_freihand_layout(batch, tmp_path):
    out = convert(batch, "freihand", tmp_path / "fh")
    Ks = json.loads((out / "training_K.json").read_text())
    xyz = np.asarray(json.loads((out / "training_xyz.json").read_text()))
    meta = json.loads((out / "training_meta.json").read_text())
    anns = annotations(batch)
    hands = [(a, h) for a in anns for h in a["hands"]]
    assert len(Ks) == len(xyz) == len(meta) == len(hands)
    for i, (a, h) in enumerate(hands):
        uv = xyz[i] @ np.asarray(Ks[i]).T
        np.testing.assert_allclose(uv[:, :2] / uv[:, 2:], h["keypoints_2d"], atol=1e-6)
        assert meta[i]["side"] == h["side"]
        assert (out / "training" / "rgb" / f"{i:08d}.png").is_file()
        m = read_png(out / "training" / "mask" / f"{i:08d}.png")
        np.testing.assert_array_equal(m > 0, read_png(batch / f"{a['id']}.hands.png")
                                      == h["mask_id"])


def test_npz_holds_images_masks_and_keypoints(batch, tmp_path):
    out = convert(batch, "npz", tmp_path / "npz")
    with np.load(out / "manifest.npz") as f:
        assert f["images"].shape == (4, SIZE[1], SIZE[0], 3)
        np.testing.assert_array_equal(f["images"][1], read_png(batch / "000001.png"))
        np.testing.assert_array_equal(f["hand_masks"][3], read_png(batch / "000003.hands.png"))
        assert f["hand_valid"].sum() == 6 and f["hand_valid"][0].tolist() == [True, False]
        anns = annotations(batch)
        np.testing.assert_allclose(f["keypoints_2d"][1, 1], anns[1]["hands"][1]["keypoints_2d"])
        assert f["hand_is_left"][1].tolist() == [h["side"] == "left" for h in anns[1]["hands"]]
        assert json.loads(str(f["annotations"][2]))["id"] == "000002"


def test_bad_folders_give_clear_errors_and_write_nothing(batch, tmp_path):
    import shutil

    unfinished = tmp_path / "unfinished"
    shutil.copytree(batch, unfinished)
    man = json.loads((unfinished / "manifest.json").read_text())
    man["status"] = "running"
    (unfinished / "manifest.json").write_text(json.dumps(man))
    missing = tmp_path / "missing"
    shutil.copytree(batch, missing)
    (missing / "000002.png").unlink()
    broken = tmp_path / "broken"
    shutil.copytree(batch, broken)
    (broken / "manifest.json").write_text("{not json")
    cases = [(unfinished, "coco", "not finished"), (missing, "coco", "000002"),
             (broken, "npz", "unreadable manifest"), (tmp_path / "nowhere", "coco", "not a folder"),
             (batch, "yolo", "--to")]
    for src, fmt, message in cases:
        out = tmp_path / f"out_{src.name}_{fmt}"
        with pytest.raises(ConvertError, match=message):
            convert(src, fmt, out)
        assert not out.exists()
    assert not list(tmp_path.glob(".out_*"))  # no temporary folder left
    full = tmp_path / "full"
    full.mkdir()
    (full / "x").write_text("keep")
    with pytest.raises(ConvertError, match="not an empty folder"):
        convert(batch, "coco", full)
    assert [p.name for p in full.iterdir()] == ["x"]


def test_cli_convert_exit_codes(batch, tmp_path):
    sys.path.insert(0, str(ROOT / "rendering"))
    import run_cli

    ext = run_cli.load_extension()
    assert ext.cli_main(["convert", "--in", str(batch), "--to", "coco",
                         "--out", str(tmp_path / "ok")]) == 0
    assert (tmp_path / "ok" / "annotations.json").is_file()
    assert ext.cli_main(["convert", "--in", str(tmp_path / "none"), "--to", "coco",
                         "--out", str(tmp_path / "bad")]) == 2
    assert not (tmp_path / "bad").exists()
