"""The bpy-free dataset helpers: camera maths, job validation, seeds, sharding, atomic files,
resume checks (nimble_addon.dataset)."""

import json
import math
import os

import numpy as np
import pytest

from nimble_addon import dataset as ds


def test_intrinsics_match_blender_definition():
    # 36 mm sensor, 50 mm lens, 200 x 100 px (horizontal fit): f = 50/36 * 200 px.
    K = ds.intrinsics(200, 100, 50.0, 36.0)
    assert K[0, 0] == pytest.approx(50 / 36 * 200) and K[1, 1] == K[0, 0]
    assert (K[0, 2], K[1, 2]) == (99.5, 49.5)
    # Portrait images fit the sensor vertically in AUTO mode.
    Kp = ds.intrinsics(100, 200, 50.0, 36.0)
    assert Kp[0, 0] == pytest.approx(50 / 36 * 200)


def test_opencv_extrinsics_and_projection_of_the_principal_axis():
    cam = ds.look_at(eye=(0.0, -1.0, 0.0), target=(0.0, 0.0, 0.0))
    w2c = ds.world_to_camera_opencv(cam)
    K = ds.intrinsics(64, 48, 35.0)
    uv, z = ds.project(np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.1], [0.1, 0.0, 0.0]]), K, w2c)
    np.testing.assert_allclose(uv[0], K[:2, 2])
    assert z[0] == pytest.approx(1.0)
    assert uv[1, 1] < K[1, 2]  # world up (+z) is image up (smaller v)
    assert uv[2, 0] > K[0, 2]  # world +x is to the right when looking along +y
    # w2c is rigid and its inverse maps the OpenCV origin back to the eye.
    np.testing.assert_allclose(np.linalg.inv(w2c)[:3, 3], [0.0, -1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(w2c[:3, :3] @ w2c[:3, :3].T, np.eye(3), atol=1e-12)


@pytest.mark.parametrize("seed", range(5))
def test_frame_points_fits_every_point_inside_the_margin(seed):
    rng = np.random.default_rng(seed)
    pts = rng.normal(size=(500, 3)) * [0.08, 0.03, 0.1] + rng.normal(size=3)
    d = rng.normal(size=3)
    K = ds.intrinsics(160, 120, 50.0)
    cam = ds.frame_points(pts, d, K, (160, 120), margin=0.1, roll=0.3)
    uv, z = ds.project(pts, K, ds.world_to_camera_opencv(cam))
    assert np.all(z > 0)
    lo, hi = uv.min(axis=0), uv.max(axis=0)
    # Inside the frame with the margin, and tight along at least one axis.
    half = np.array([80.0, 60.0])
    c = K[:2, 2]
    assert np.all(lo >= c - half * 0.9 - 1e-6) and np.all(hi <= c + half * 0.9 + 1e-6)
    slack = np.minimum(lo - (c - half * 0.9), (c + half * 0.9) - hi)
    assert slack.min() < 0.5
    # The camera looks along -d.
    np.testing.assert_allclose(cam[:3, 2], d / np.linalg.norm(d), atol=1e-9)


def _job(**kw):
    base = {"samples": 4, "seed": 1, "preset": "preview", "resolution": [128, 128]}
    base.update(kw)
    return ds.parse_job(base, presets=["preview", "final", "dataset"],
                        hdris=["studio", "outdoor", "interior"])


def test_minimal_job_parses_with_defaults():
    job = _job()
    assert job.samples == 4 and job.resolution == (128, 128) and job.preset == "preview"
    assert job.sample_ids() == ["000000", "000001", "000002", "000003"]
    assert job.needed_tissues() == ("skin",)
    assert _job(passes=["bone_index"]).needed_tissues() == ("skin", "muscle", "bone")
    assert _job(wrinkles=True).needed_tissues() == ("skin", "muscle", "bone")


@pytest.mark.parametrize("bad, words", [
    ({"samples": 0}, "'samples'"),
    ({"samples": "4"}, "'samples'"),
    ({"samples": True}, "'samples'"),
    ({"seed": -1}, "'seed'"),
    ({"preset": "nope"}, "unknown preset"),
    ({"resolution": [128]}, "'resolution'"),
    ({"resolution": [4, 4]}, "'resolution'"),
    ({"resolution": [128.5, 128]}, "'resolution'"),
    ({"samplez": 3}, "unknown key"),
    ({"hdris": ["mars"]}, "unknown HDRI"),
    ({"hdri_strength": [2, 1]}, "'hdri_strength'"),
    ({"passes": ["albedo"]}, "unknown pass"),
    ({"view": "inside"}, "'view'"),
    ({"focal_mm": [0, 50]}, "'focal_mm'"),
    ({"theta_scale": float("nan")}, "'theta_scale'"),
    ({"id_prefix": "../x"}, "'id_prefix'"),
    ({"wrinkles": "yes"}, "'wrinkles'"),
    ({"wrinkles": True, "tissues": ["skin"]}, "'wrinkles'.*muscle"),
])
def test_bad_jobs_name_the_problem(bad, words):
    with pytest.raises(ds.JobError, match=words):
        _job(**bad)


def test_job_files_json_and_toml(tmp_path):
    (tmp_path / "a.json").write_text(json.dumps({"samples": 2, "seed": 3}))
    (tmp_path / "a.toml").write_text('samples = 2\nseed = 3\n')
    assert ds.load_job(tmp_path / "a.json").to_dict() == ds.load_job(tmp_path / "a.toml").to_dict()
    (tmp_path / "b.json").write_text("{samples: 2")
    with pytest.raises(ds.JobError, match="not valid JSON"):
        ds.load_job(tmp_path / "b.json")
    (tmp_path / "b.toml").write_text("samples = = 2")
    with pytest.raises(ds.JobError, match="not valid TOML"):
        ds.load_job(tmp_path / "b.toml")
    (tmp_path / "c.yaml").write_text("samples: 2")
    with pytest.raises(ds.JobError, match=".json or .toml"):
        ds.load_job(tmp_path / "c.yaml")
    with pytest.raises(ds.JobError, match="not found"):
        ds.load_job(tmp_path / "missing.json")


def test_samples_are_reproducible_alone_and_independent_of_sharding():
    job = _job(samples=10)
    names = ["interior", "outdoor", "studio"]
    full = [ds.draw_sample(job, i, names) for i in job.indices()]
    again = ds.draw_sample(job, 7, names)
    for key in ("theta", "beta", "alpha", "root_rotation"):
        np.testing.assert_array_equal(full[7][key], again[key])
    assert full[7]["camera"] == again["camera"] and full[7]["hdri"] == again["hdri"]
    # Different samples differ; different job seeds differ.
    assert not np.array_equal(full[0]["theta"], full[1]["theta"])
    other = ds.draw_sample(_job(samples=10, seed=2), 7, names)
    assert not np.array_equal(other["theta"], again["theta"])
    # Truncated priors.
    assert all(np.abs(s["theta"]).max() <= job.truncate for s in full)
    # Shards partition the samples.
    shards = [ds.shard_indices(job.indices(), (i, 3)) for i in range(3)]
    assert sorted(sum(shards, [])) == job.indices()
    assert len({len(s) for s in shards}) <= 2


@pytest.mark.parametrize("text", ["1", "3/3", "-1/2", "a/b", "1/0", "0/2/3"])
def test_bad_shards(text):
    with pytest.raises(ds.JobError, match="--shard"):
        ds.parse_shard(text)


def test_random_root_rotation_angles_are_bounded():
    rng = np.random.default_rng(0)
    angles = [np.linalg.norm(ds.random_rotation_aa(rng, 60.0)) for _ in range(200)]
    assert max(angles) <= math.radians(60.0) + 1e-12
    assert np.linalg.norm(ds.random_rotation_aa(rng, 0.0)) == 0


def test_atomic_writes_leave_no_temp_and_normal_permissions(tmp_path):
    p = ds.atomic_write_json(tmp_path / "x.json", {"a": np.arange(3)})
    assert json.loads(p.read_text()) == {"a": [0, 1, 2]}
    assert [q.name for q in tmp_path.iterdir()] == ["x.json"]
    assert (p.stat().st_mode & 0o044) == 0o044 or os.umask(0o022) & 0o044

    def failing(path):
        open(path, "wb").write(b"half")
        raise RuntimeError("crash")

    with pytest.raises(RuntimeError):
        ds.atomic_write_with(tmp_path / "y.png", failing)
    assert sorted(q.name for q in tmp_path.iterdir()) == ["x.json"]


def test_sample_complete_detects_missing_and_truncated_files(tmp_path):
    (tmp_path / "000001.png").write_bytes(b"x" * 100)
    assert not ds.sample_complete(tmp_path, "000001")  # no JSON yet
    ds.atomic_write_json(tmp_path / "000001.json",
                         {"files": {"000001.png": ds.file_record(tmp_path / "000001.png")}})
    assert ds.sample_complete(tmp_path, "000001")
    (tmp_path / "000001.png").write_bytes(b"x" * 50)  # truncated
    assert not ds.sample_complete(tmp_path, "000001")
    (tmp_path / "000001.png").unlink()
    assert not ds.sample_complete(tmp_path, "000001")
    (tmp_path / "000001.png").write_bytes(b"x" * 100)
    (tmp_path / "000001.json").write_text('{"files": {"000001.png": {"si')  # truncated JSON
    assert not ds.sample_complete(tmp_path, "000001")


def test_annotation_keypoints_are_the_projected_21_joints():
    rng = np.random.default_rng(3)
    joints = rng.normal(size=(25, 3)) * 0.05
    cam = ds.frame_points(joints, (1.0, -1.0, 0.5), ds.intrinsics(128, 128, 50), (128, 128))
    K, w2c = ds.intrinsics(128, 128, 50), ds.world_to_camera_opencv(cam)
    s = ds.draw_sample(_job(), 0, ["studio"])
    ann = ds.annotation(s, joints, K, w2c, (128, 128))
    kp3 = np.array(ann["keypoints_3d"])
    np.testing.assert_array_equal(kp3, joints[list(ds.KEYPOINT21_FROM_JOINT25)])
    uv, _ = ds.project(
        kp3, np.array(ann["camera"]["K"]), np.array(ann["camera"]["world_to_camera"])
    )
    np.testing.assert_allclose(uv, ann["keypoints_2d"], atol=1e-9)
    assert np.array(ann["joints_3d"]).shape == (25, 3) and ann["image_size"] == [128, 128]
    json.dumps(ann)  # plain JSON types only


def test_output_dir_checks(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(ds.JobError, match="not a folder"):
        ds.check_output_dir(f)
    with pytest.raises(ds.JobError, match="not a folder"):
        ds.check_output_dir(f / "sub")
    assert ds.check_output_dir(tmp_path / "new" / "deeper") == tmp_path / "new" / "deeper"
    assert not (tmp_path / "new").exists()


def test_camera_directions_stay_clear_of_the_forearm():
    joints = np.zeros((25, 3))
    joints[11] = (0.0, -0.1, 0.0)  # forearm axis: +y
    rng = np.random.default_rng(0)
    for _ in range(200):
        d = ds.clear_of_forearm(rng.normal(size=3), joints, 45.0)
        assert d @ [0.0, 1.0, 0.0] <= math.cos(math.radians(45.0)) + 1e-12
        assert np.linalg.norm(d) == pytest.approx(1.0)
    d = np.array([0.0, 0.0, 1.0])
    np.testing.assert_array_equal(ds.clear_of_forearm(d, joints, 45.0), d)


def test_every_declared_job_key_is_documented_and_has_a_working_default():
    from pathlib import Path

    table = (Path(__file__).resolve().parents[1] / "docs" / "RENDERING.md").read_text()
    for name, default in ds.JOB_DEFAULTS.items():
        assert f"`{name}`" in table, name
    job = _job()
    # Every default is accepted by its own rule (parse of the defaults is the identity).
    again = ds.parse_job(dict(job.to_dict()), presets=["preview"], hdris=["studio"])
    assert again == job and again.digest() == job.digest()
