"""The headless batch CLI end to end on the toy model: a 4-sample job at 128 x 128, its
annotations against the render and Blender's own projection, resume, redo of damaged
samples, single-sample re-rendering, sharding, and rejection of bad jobs."""

import json
import struct

import numpy as np
import pytest

from nimble_addon import dataset as ds
from render_support import run_blender, run_cli

JOB = {"samples": 4, "seed": 1, "preset": "preview", "resolution": [128, 128],
       "cycles_samples": 2, "passes": ["depth", "tissue_index", "bone_index"]}

BATCH_CODE = r"""
import numpy as np
from bpy_extras.object_utils import world_to_camera_view
from mathutils import Vector
from nimble_hand.rendering import batch
checks = {}
original = batch.BatchRenderer.render_sample
def wrapped(self, index, **kw):
    result = original(self, index, **kw)
    sid = "%06d" % index
    ann = json.load(open(OUT + "/" + sid + ".json"))
    scene = self.scene
    W, H = ann["image_size"]
    uv = []
    for p in ann["keypoints_3d"]:
        c = world_to_camera_view(scene, scene.camera, Vector(p))
        uv.append([c.x * W - 0.5, (1.0 - c.y) * H - 0.5])  # OpenCV pixel centres
    checks[sid] = uv
    return result
batch.BatchRenderer.render_sample = wrapped
rc = ext.cli_main(["batch", "--job", JOB, "--out", OUT])
print(json.dumps({"rc": rc, "blender_uv": checks}))
"""


def _png_size(path):
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">II", head[16:24])


@pytest.fixture(scope="module")
def toy_job(toy_official_folder, tmp_path_factory):
    d = tmp_path_factory.mktemp("batch")
    job = dict(JOB, model=str(toy_official_folder))
    (d / "job.json").write_text(json.dumps(job))
    return d / "job.json"


@pytest.fixture(scope="module")
def batch_out(toy_job, tmp_path_factory):
    out = tmp_path_factory.mktemp("batch_out") / "ds"
    code = f"JOB = {str(toy_job)!r}\nOUT = {str(out)!r}\n" + BATCH_CODE
    res, data = run_blender(code)
    assert res.returncode == 0 and data is not None, res.stdout[-3000:] + res.stderr[-3000:]
    assert data["rc"] == 0, res.stdout[-3000:] + res.stderr[-3000:]
    return out, data, res.stdout


IDS = ["000000", "000001", "000002", "000003"]


def test_batch_writes_png_json_exr_and_manifest(batch_out):
    out, _, stdout = batch_out
    for sid in IDS:
        assert _png_size(out / f"{sid}.png") == (128, 128)
        assert (out / f"{sid}.exr").is_file()
        assert ds.sample_complete(out, sid)
    m = json.loads((out / "manifest.json").read_text())
    assert m["status"] == "complete" and m["samples"] == IDS
    assert m["stats"]["rendered"] == 4
    assert "ETA" in stdout
    assert not list(out.glob("*.tmp*")) and not list(out.glob(".*"))


def test_annotations_project_onto_keypoints_and_agree_with_blender(batch_out):
    out, data, _ = batch_out
    n_visible = 0
    for sid in IDS:
        ann = json.loads((out / f"{sid}.json").read_text())
        for key, shape in (("theta", (30,)), ("beta", (20,)), ("alpha", (10,)),
                           ("joints_3d", (25, 3)), ("keypoints_3d", (21, 3)),
                           ("keypoints_2d", (21, 2))):
            assert np.array(ann[key]).shape == shape, key
        K = np.array(ann["camera"]["K"])
        w2c = np.array(ann["camera"]["world_to_camera"])
        assert K.shape == (3, 3) and w2c.shape == (4, 4) and ann["image_size"] == [128, 128]
        j3 = np.array(ann["joints_3d"])
        uv, z = ds.project(j3[list(ds.KEYPOINT21_FROM_JOINT25)], K, w2c)
        assert np.all(z > 0)
        assert ann["keypoint_convention"] == "dataset21"
        assert ann["joint_keypoints"]["convention"] == "nimble_joints21"
        np.testing.assert_allclose(uv, ann["joint_keypoints"]["keypoints_2d"], atol=0.5)
        uv, _ = ds.project(np.array(ann["keypoints_3d"]), K, w2c)
        np.testing.assert_allclose(uv, ann["keypoints_2d"], atol=1e-6)
        np.testing.assert_allclose(ann["keypoints_2d"], data["blender_uv"][sid], atol=0.5)
        vis = ann["keypoints_visible"]
        assert len(vis) == 21 and all(isinstance(v, bool) for v in vis)
        n_visible += sum(vis)
    assert 0 < n_visible <= 4 * 21


def test_keypoints_land_on_the_rendered_hand(batch_out):
    """The written camera agrees with the image: keypoints (inside the hand) fall on pixels
    of the hand in the object-index pass."""
    import OpenEXR

    out, _, _ = batch_out
    hits = total = 0
    for sid in IDS:
        ann = json.loads((out / f"{sid}.json").read_text())
        with OpenEXR.File(str(out / f"{sid}.exr"), separate_channels=True) as f:
            part = next(p for p in f.parts if "Object Index" in p.name())
            mask = next(iter(part.channels.values())).pixels
        uv = np.rint(np.array(ann["keypoints_2d"])).astype(int)
        inside = (uv >= 0).all(axis=1) & (uv[:, 0] < 128) & (uv[:, 1] < 128)
        assert inside.all()
        hits += int((mask[uv[:, 1], uv[:, 0]] > 0).sum())
        total += len(uv)
    assert hits >= 0.9 * total, (hits, total)


def test_rerun_renders_nothing_and_damaged_samples_are_redone(batch_out, toy_job):
    out, _, _ = batch_out
    before = {p.name: p.stat().st_mtime_ns for p in out.iterdir()}
    res = run_cli("batch", "--job", toy_job, "--out", out)
    assert res.returncode == 0, res.stderr
    assert "0 to render" in res.stdout
    after = {p.name: p.stat().st_mtime_ns for p in out.iterdir() if p.name != "manifest.json"}
    assert all(after[n] == before[n] for n in after)

    ref = json.loads((out / "000002.json").read_text())
    (out / "000001.png").unlink()
    data = (out / "000002.png").read_bytes()
    (out / "000002.png").write_bytes(data[: len(data) // 2])
    res = run_cli("batch", "--job", toy_job, "--out", out)
    assert res.returncode == 0, res.stderr
    assert "2 to render" in res.stdout
    assert all(ds.sample_complete(out, sid) for sid in IDS)
    redone = json.loads((out / "000002.json").read_text())
    np.testing.assert_allclose(redone["keypoints_2d"], ref["keypoints_2d"], atol=1e-9)


@pytest.fixture(scope="module")
def one_sample(batch_out, toy_job, tmp_path_factory):
    """Sample 000003 alone, from the same job plus amodal masks (passes do not change what
    a sample draws)."""
    out = tmp_path_factory.mktemp("one") / "one"
    job = json.loads(toy_job.read_text())
    job["passes"] = job["passes"] + ["amodal"]
    path = toy_job.with_name("job_amodal.json")
    path.write_text(json.dumps(job))
    res = run_cli("batch", "--job", path, "--out", out, "--only", "000003")
    assert res.returncode == 0, res.stderr
    return out


def test_one_sample_renders_alone_identically(batch_out, one_sample):
    out, _, _ = batch_out
    a = json.loads((one_sample / "000003.json").read_text())
    b = json.loads((out / "000003.json").read_text())
    for key in ("theta", "beta", "alpha", "joints_3d", "keypoints_2d"):
        np.testing.assert_allclose(a[key], b[key], atol=1e-9)
    assert a["camera"] == b["camera"] and a["hdri"] == b["hdri"]
    assert sorted(p.name for p in one_sample.iterdir()) == [
        "000003.exr", "000003.hands.png", "000003.json", "000003.masks.exr", "000003.png",
        "manifest.json"]


def test_amodal_masks_cover_hidden_tissues(one_sample):
    """Each tissue rendered alone: the amodal masks contain what is visible of it in the
    beauty render's object-index pass, plus its hidden parts."""
    import OpenEXR

    with OpenEXR.File(str(one_sample / "000003.masks.exr")) as f:
        ch = {k: np.asarray(v.pixels) for k, v in f.channels().items()}
    with OpenEXR.File(str(one_sample / "000003.exr"), separate_channels=True) as f:
        part = next(p for p in f.parts if "Object Index" in p.name())
        tissue = np.rint(next(iter(part.channels.values())).pixels)
    assert set(ch) == {"skin", "muscle_group", "bone_part"}
    assert ch["skin"].dtype == np.uint32 and ch["skin"].shape == (128, 128)
    assert set(np.unique(ch["skin"])) <= {0, 1}
    assert ch["muscle_group"].max() <= 7 and ch["bone_part"].max() <= 20
    for index, mask in ((1, ch["skin"] > 0), (2, ch["muscle_group"] > 0),
                        (3, ch["bone_part"] > 0)):
        visible = tissue == index
        if visible.any():
            assert mask[visible].mean() > 0.97  # visible pixels are in the amodal mask
    assert ((ch["bone_part"] > 0) & (tissue != 3)).sum() > 0  # hidden bone is included
    assert len(set(np.unique(ch["bone_part"]).tolist()) - {0}) >= 12


BAD_CODE = r"""
import os
results = []
for name, args in CASES:
    out = os.path.join(BASE, name)
    rc = ext.cli_main([a.replace("{out}", out) for a in args])
    results.append([name, rc, os.path.exists(out)])
print(json.dumps(results))
"""


def test_malformed_jobs_exit_nonzero_and_write_nothing(tmp_path, toy_official_folder):
    jobs = {
        "not_json": "{samples: 4",
        "negative": json.dumps({"samples": -1}),
        "unknown_key": json.dumps({"samples": 2, "colour": "red"}),
        "bad_preset": json.dumps({"samples": 2, "preset": "ultra"}),
        "bad_res": json.dumps({"samples": 2, "resolution": [128, "x"]}),
        "bad_model": json.dumps({"samples": 2, "model": str(tmp_path / "no_model")}),
        "bad_hdri": json.dumps({"samples": 2, "hdris": ["moon"]}),
    }
    cases = []
    for name, text in jobs.items():
        (tmp_path / f"{name}.json").write_text(text)
        cases.append((name, ["batch", "--job", str(tmp_path / f"{name}.json"), "--out", "{out}"]))
    good = tmp_path / "good.json"
    good.write_text(json.dumps({"samples": 1, "model": str(toy_official_folder)}))
    cases += [
        ("missing_job", ["batch", "--job", str(tmp_path / "nope.json"), "--out", "{out}"]),
        ("bad_shard", ["batch", "--job", str(good), "--shard", "2/2", "--out", "{out}"]),
        ("bad_flag", ["batch", "--job", str(good), "--out", "{out}", "--frobnicate"]),
        ("bad_only", ["batch", "--job", str(good), "--out", "{out}", "--only", "999999"]),
        ("render_bad_theta", ["render", "--model", str(toy_official_folder), "--out",
                              "{out}/x.png", "--theta"] + ["1"] * 31),
        ("render_bad_pose", ["render", "--model", str(toy_official_folder), "--out",
                             "{out}/x.png", "--pose", "fist"]),
        ("render_bad_hdri", ["render", "--model", str(toy_official_folder), "--out",
                             "{out}/x.png", "--hdri", "moon"]),
    ]
    base = tmp_path / "outs"
    base.mkdir()
    code = f"CASES = {cases!r}\nBASE = {str(base)!r}\n" + BAD_CODE
    res, data = run_blender(code)
    assert data is not None, res.stdout[-2000:] + res.stderr[-2000:]
    for name, rc, exists in data:
        assert rc == 2, name
        assert not exists, name
    err = res.stderr
    for words in ("not valid JSON", "'samples'", "unknown key", "unknown preset",
                  "'resolution'", "'model'", "unknown HDRI", "job file not found", "--shard",
                  "frobnicate", "--only", "--theta", "--pose", "unknown HDRI 'moon'"):
        assert words in err, words
    assert list(base.iterdir()) == []


def test_shards_split_the_job(toy_job):
    res = run_cli("batch", "--job", toy_job, "--out", "/nonexistent_dir_never_made",
                  "--shard", "1/2", "--dry-run")
    assert res.returncode == 0, res.stderr
    ids = [json.loads(ln)["id"] for ln in res.stdout.splitlines() if ln.startswith("{")]
    assert ids == ["000001", "000003"]
