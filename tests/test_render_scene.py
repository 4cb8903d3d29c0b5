"""The dataset scene end to end on the toy model (small renders): a user's HDRI folder, the
extension folder left untouched, exposure metered into the job's range, occluders in the
masks and the keypoint visibility, a background image behind the hand, capture effects
(noise, JPEG, depth of field, motion blur)."""

import json

import numpy as np
import pytest

from render_support import ROOT, png_rgb, run_cli, write_solid_png

BASE = {"samples": 2, "seed": 4, "preset": "preview", "resolution": [48, 48],
        "cycles_samples": 2, "passes": ["tissue_index"],
        "camera_elevation": [20, 60], "margin": 0.2}


def _snapshot(root):
    skip = {".git", "__pycache__", ".pytest_cache", "output", ".venv", "dist"}
    out = {}
    for p in root.rglob("*"):
        if any(part in skip for part in p.relative_to(root).parts):
            continue
        if p.is_file():
            st = p.stat()
            out[str(p.relative_to(root))] = (st.st_size, st.st_mtime_ns)
    return out


def _write_exr(path):
    import OpenEXR

    h, w = 32, 64
    rgb = np.ones((h, w, 3), np.float16)
    rgb[: h // 2] *= np.float16(2.0)  # a brighter sky than ground
    OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage},
                 {"RGB": rgb}).write(str(path))


def _read_index(exr):
    import OpenEXR

    with OpenEXR.File(str(exr), separate_channels=True) as f:
        for part in f.parts:
            for name, c in part.channels.items():
                if name.endswith("Object Index.X"):
                    return np.rint(np.asarray(c.pixels)).astype(int)
    raise AssertionError("no Object Index layer")


@pytest.fixture(scope="module")
def scene_jobs(toy_official_folder, tmp_path_factory):
    d = tmp_path_factory.mktemp("scene")
    (d / "maps").mkdir()
    _write_exr(d / "maps" / "grey_sky.exr")
    (d / "bg").mkdir()
    write_solid_png(d / "bg" / "red.png", (0.9, 0.05, 0.05), (64, 40))
    common = dict(BASE, model=str(toy_official_folder), hdri_dirs=[str(d / "maps")],
                  hdris=["maps/grey_sky"])
    jobs = {
        "occluded": dict(common, occluders={"probability": 1.0, "count": [2, 2]}),
        "plain": dict(common),
        "map_behind": dict(common, background_kinds={"photo": 0}),
        "backdrop": dict(common, backgrounds=[str(d / "bg")], passes=[],
                         background_kinds={"hdri": 0, "photo": 0},
                         capture={"noise_probability": 1.0, "jpeg_probability": 1.0,
                                  "motion_blur_probability": 1.0, "dof_probability": 1.0}),
    }
    before = _snapshot(ROOT)
    outs = {}
    for name, job in jobs.items():
        (d / f"{name}.json").write_text(json.dumps(job))
        res = run_cli("batch", "--job", d / f"{name}.json", "--out", d / name)
        assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
        outs[name] = d / name
    after = _snapshot(ROOT)
    return outs, before, after, d


def test_user_hdri_folder_is_used_and_the_extension_folder_is_not_written(scene_jobs):
    outs, before, after, d = scene_jobs
    for sid in ("000000", "000001"):
        ann = json.loads((outs["plain"] / f"{sid}.json").read_text())
        assert ann["hdri"]["name"] == "maps/grey_sky" and ann["hdri"]["kind"] == "user"
    assert before == after
    assert sorted(p.name for p in (d / "maps").iterdir()) == ["grey_sky.exr"]


def test_exposure_lands_in_the_range(scene_jobs):
    outs = scene_jobs[0]
    for name in ("plain", "occluded"):
        for sid in ("000000", "000001"):
            e = json.loads((outs[name] / f"{sid}.json").read_text())["exposure"]
            lo, hi = e["hand_luminance_range"]
            assert e["metered"] and e["hand_pixels"] > 0
            assert lo <= e["hand_luminance"] <= hi
            assert e["hand_luminance"] == pytest.approx(e["target"], rel=0.35)


def test_occluders_hide_keypoints_and_show_in_the_masks(scene_jobs):
    outs = scene_jobs[0]
    blocked_on_occluder, blocked, kept = 0, 0, 0
    for sid in ("000000", "000001"):
        occ = json.loads((outs["occluded"] / f"{sid}.json").read_text())
        plain = json.loads((outs["plain"] / f"{sid}.json").read_text())
        assert len(occ["occluders"]) <= 2 and not plain["occluders"]
        kept += len(occ["occluders"])
        assert occ["keypoints_2d"] == plain["keypoints_2d"]  # same pose and camera
        # Occluders that would hide more than half of the hand are removed.
        assert occ["exposure"]["hand_pixels"] >= 0.5 * plain["exposure"]["hand_pixels"] - 2
        idx = _read_index(outs["occluded"] / f"{sid}.exr")
        assert (idx == 9).any() == bool(occ["occluders"])
        assert not (_read_index(outs["plain"] / f"{sid}.exr") == 9).any()
        vo, vp = np.array(occ["keypoints_visible"]), np.array(plain["keypoints_visible"])
        assert not (vo & ~vp).any()  # an occluder never makes a keypoint visible
        for k in np.flatnonzero(vp & ~vo):
            u, v = np.rint(occ["keypoints_2d"][k]).astype(int)
            if 0 <= u < idx.shape[1] and 0 <= v < idx.shape[0]:
                blocked += 1
                blocked_on_occluder += idx[v, u] == 9
    assert kept >= 1
    if blocked:
        assert blocked_on_occluder >= 0.6 * blocked


def test_background_image_behind_the_hand_and_capture_recorded(scene_jobs):
    outs = scene_jobs[0]
    ann = json.loads((outs["backdrop"] / "000000.json").read_text())
    assert ann["background"]["file"].endswith("red.png")
    assert ann["capture"]["noise"] is not None and ann["capture"]["jpeg_quality"] >= 70
    assert ann["capture"]["motion_blur"]["travel"] > 0 and ann["capture"]["dof"]["f_stop"] > 0
    # Motion blur is centred on the annotated hand: the keypoints are those without it.
    plain = json.loads((outs["plain"] / "000000.json").read_text())
    np.testing.assert_allclose(ann["keypoints_2d"], plain["keypoints_2d"], atol=1e-6)
    rgb = png_rgb(outs["backdrop"] / "000000.png")
    corners = np.concatenate([rgb[:3, :3].reshape(-1, 3), rgb[-3:, -3:].reshape(-1, 3)])
    assert (corners[:, 0] > 2 * corners[:, 1]).mean() > 0.8  # red, not the grey map


def test_a_photo_behind_the_hand_leaves_masks_and_keypoints_alone(scene_jobs):
    outs = scene_jobs[0]
    kinds = []
    for sid in ("000000", "000001"):
        photo = json.loads((outs["plain"] / f"{sid}.json").read_text())
        hdri = json.loads((outs["map_behind"] / f"{sid}.json").read_text())
        assert hdri["background"] == {"kind": "hdri"}
        kinds.append(photo["background"]["kind"])
        assert photo["keypoints_2d"] == hdri["keypoints_2d"]
        assert photo["keypoints_visible"] == hdri["keypoints_visible"]
        a = _read_index(outs["plain"] / f"{sid}.exr")
        b = _read_index(outs["map_behind"] / f"{sid}.exr")
        assert (a == b).mean() > 0.995  # the same hand pixels (a few noisy edge samples)
        assert (a[b == 0] == 0).mean() > 0.99  # nothing of the photo in the index pass
    assert "photo" in kinds  # the default shows a shipped photo (with this seed, at least once)
