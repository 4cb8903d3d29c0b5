"""The scene's job keys and camera effects (numpy only): validation, the draws each key
controls, exposure targets, sensor noise."""

import numpy as np
import pytest

from nimble_addon import capture as cap
from nimble_addon import dataset as ds


def _capture(table):
    return ds.parse_job({"samples": 1, "capture": table}).capture_settings()


def test_scene_keys_are_validated(tmp_path):
    bad = {
        "hdri_dirs": [str(tmp_path / "missing")],
        "hdri_kinds": {"synthetic": 0, "photo": 0, "user": 0},
        "exposure": {"keyy": [0.1, 0.2]},
        "occluders": {"probability": 2},
        "pose_source": "gaussian",
        "backgrounds": [str(tmp_path / "none")],
        "capture": {"blur": 1},
    }
    for key, value in bad.items():
        with pytest.raises(ds.JobError, match=key):
            ds.parse_job({"samples": 1, key: value})
    with pytest.raises(ds.JobError, match="f_stop"):
        ds.parse_job({"samples": 1, "capture": {"f_stop": [8, 2]}})
    with pytest.raises(ds.JobError, match="count"):
        ds.parse_job({"samples": 1, "occluders": {"count": [1.5, 2]}})
    job = ds.parse_job({"samples": 1, "hdri_dirs": [str(tmp_path)], "exposure": False})
    assert job.hdri_dirs == (str(tmp_path.resolve()),) and job.exposure_settings() is None
    # The defaults leave the digest of a job that does not set these keys alone.
    assert ds.parse_job({"samples": 1}).digest() == ds.parse_job(
        {"samples": 1, "pose_source": "prior", "hdri_dirs": []}).digest()


def test_extra_draws_leave_the_main_stream_alone():
    """Exposure, capture, occluders and pose redraws use a second stream: switching them
    on changes nothing else in a sample."""
    plain = ds.parse_job({"samples": 4, "exposure": False})
    full = ds.parse_job({"samples": 4, "occluders": {"probability": 1.0, "count": [2, 3]}})
    capture = _capture({"noise_probability": 1.0})
    for i in range(4):
        a = ds.draw_sample(plain, i, ["a", "b"])
        b = ds.draw_sample(full, i, ["a", "b"], capture=capture)
        for k in ("theta", "beta", "alpha", "root_rotation"):
            np.testing.assert_array_equal(a[k], b[k])
        assert a["camera"] == b["camera"] and a["light"] == b["light"]
        assert a["hdri"] == b["hdri"]
        assert a["exposure"] is None and b["exposure"]["key"] > 0
        assert 2 <= len(b["occluders"]) <= 3 and not a["occluders"]
        assert b["capture"]["noise"] is not None


def test_hdri_kinds_weights():
    names = ["s1", "s2", "p1", "p2", "p3", "p4", "p5", "p6"]
    kinds = {n: "synthetic" if n.startswith("s") else "photo" for n in names}
    job = ds.parse_job({"samples": 1, "hdri_kinds": {"synthetic": 1.0, "photo": 3.0}})
    got = [ds.draw_sample(job, i, names, kinds)["hdri_kind"] for i in range(400)]
    share = np.mean([k == "photo" for k in got])
    assert 0.68 < share < 0.82
    only = ds.parse_job({"samples": 1, "hdri_kinds": {"synthetic": 0.0}})
    assert {ds.draw_sample(only, i, names, kinds)["hdri"] for i in range(50)} <= set(names[2:])


def test_low_key_fraction_and_exposure_target():
    spec = dict(cap.EXPOSURE_DEFAULTS, low_key_fraction=0.25)
    rng = np.random.default_rng(0)
    draws = [cap.draw_exposure(rng, spec) for _ in range(2000)]
    low = np.array([d["low_key"] for d in draws])
    assert 0.22 < low.mean() < 0.28
    keys = np.array([d["key"] for d in draws])
    assert keys[low].max() <= spec["low_key"][1] < spec["key"][0] <= keys[~low].min()
    rng_ = spec["hand_luminance"]
    for key in (0.01, 0.15, 5.0):
        for albedo in (0.02, 0.3, 0.9):
            t = cap.exposure_target(key, albedo, rng_)
            assert rng_[0] < t < rng_[1]
    # Inside the range the target is proportional to the albedo: dark skin stays darker.
    assert cap.exposure_target(0.15, 0.1, rng_) == pytest.approx(
        cap.exposure_target(0.15, 0.3, rng_) / 3)
    # With the default albedo weight the contrast between skin types is halved in stops.
    w = spec["albedo_weight"]
    assert cap.exposure_target(0.15, 0.1, rng_, w) == pytest.approx(
        cap.exposure_target(0.15, 0.3, rng_, w) / 3 ** w)
    assert 0 < w < 1


def test_capture_probabilities_and_records():
    spec = _capture({"dof_probability": 0.0, "noise_probability": 1.0,
                                       "jpeg_probability": 1.0, "jpeg_quality": 80,
                                       "white_balance_jitter": 0.0})
    c = cap.draw_capture(np.random.default_rng(1), spec)
    assert c["dof"] is None and c["jpeg_quality"] == 80 and c["noise"]["read"] > 0
    assert c["white_balance_error"] == [1.0, 1.0, 1.0]
    spec = _capture({"dof_probability": 1.0, "f_stop": [2.0, 4.0]})
    stops = [cap.draw_capture(np.random.default_rng(i), spec)["dof"]["f_stop"]
             for i in range(50)]
    assert 2.0 <= min(stops) and max(stops) <= 4.0


def test_sensor_noise_grows_with_the_signal():
    flat = np.full((200, 200, 3), 0.5)
    dark = np.full((200, 200, 3), 0.3)
    n1 = cap.srgb_to_linear(cap.add_sensor_noise(flat, 0.005, 0)) - cap.srgb_to_linear(flat)
    n2 = cap.srgb_to_linear(cap.add_sensor_noise(dark, 0.005, 0)) - cap.srgb_to_linear(dark)
    # Shot noise: variance = read^2 (1 + 40 x linear value).
    for n, v in ((n1, flat), (n2, dark)):
        expected = 0.005 * np.sqrt(1 + 40 * cap.srgb_to_linear(v[0, 0, 0]))
        assert n.std() == pytest.approx(expected, rel=0.05) and abs(n.mean()) < 5e-4
    np.testing.assert_array_equal(cap.add_sensor_noise(flat, 0.01, 7),
                                  cap.add_sensor_noise(flat, 0.01, 7))


def test_render_presets_carry_capture_settings_under_the_jobs():
    from nimble_addon.dataset import parse_preset

    preset = parse_preset({"capture": {"jpeg_probability": 1.0, "dof_probability": 0.0}},
                          where="p.json")
    job = ds.parse_job({"samples": 1, "capture": {"dof_probability": 1.0}})
    c = job.capture_settings(preset.capture)
    assert c["jpeg_probability"] == 1.0 and c["dof_probability"] == 1.0
    assert c["noise_probability"] == cap.CAPTURE_DEFAULTS["noise_probability"]
    with pytest.raises(ds.JobError, match="jpeg_probability"):
        parse_preset({"capture": {"jpeg_probability": 2}}, where="p.json")
    with pytest.raises(ds.JobError, match="unknown setting"):
        parse_preset({"capture": {"sharpen": 1}}, where="p.json")
