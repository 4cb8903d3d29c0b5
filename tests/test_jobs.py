"""The declared job format and the hardening of the bpy-free dataset helpers: bounded root
rotations, per-sample job digests, strict JSON/TOML reading, id prefixes and temporaries,
strict JSON writing, the render flags' and presets' rules (nimble_addon.dataset)."""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from nimble_addon import PACKAGED_MODEL_PATH
from nimble_addon import dataset as ds

PRESETS = ["preview", "final", "dataset"]
HDRIS = ["studio", "outdoor", "interior"]


def _job(**kw):
    base = {"samples": 4, "seed": 1, "preset": "preview", "resolution": [64, 64]}
    base.update(kw)
    return ds.parse_job(base, presets=PRESETS, hdris=HDRIS)


class CountingRng:
    """A numpy Generator that refuses more than ``limit`` draws (a hang becomes a failure)."""

    def __init__(self, seed, limit):
        self.rng, self.limit, self.calls = np.random.default_rng(seed), limit, 0

    def __getattr__(self, name):
        method = getattr(self.rng, name)

        def counted(*a, **kw):
            self.calls += 1
            if self.calls > self.limit:
                raise RuntimeError(f"more than {self.limit} random draws")
            return method(*a, **kw)

        return counted


@pytest.mark.parametrize("max_deg", [180.0, 30.0, 1.0, 0.1, 1e-6, 1e-300])
def test_root_rotation_takes_two_draws_for_any_range(max_deg):
    for seed in range(50):
        rng = CountingRng(seed, limit=2)
        aa = ds.random_rotation_aa(rng, max_deg)
        assert rng.calls == 2
        assert np.linalg.norm(aa) <= math.radians(max_deg) * (1 + 1e-12)
        assert np.all(np.isfinite(aa))


@pytest.mark.parametrize("max_deg", [180.0, 60.0, 1.0, 1e-6])
def test_root_rotation_angles_follow_the_restricted_uniform_distribution(max_deg):
    """Kolmogorov-Smirnov against the angle CDF of a uniform rotation restricted to the
    cone, (a - sin a) / (A - sin A) (for tiny A its limit (a / A)^3)."""
    rng = np.random.default_rng(7)
    A = math.radians(max_deg)
    a = np.sort([np.linalg.norm(ds.random_rotation_aa(rng, max_deg)) for _ in range(2000)])
    t = a / A
    cdf = t ** 3 if A < 1e-3 else (a - np.sin(a)) / (A - math.sin(A))
    emp = np.arange(1, len(a) + 1) / len(a)
    assert np.max(np.abs(emp - cdf)) < 1.63 / math.sqrt(len(a))  # 1 % level
    # Uniform axes: the mean axis is near zero.
    axes = np.array([ds.random_rotation_aa(rng, max_deg) for _ in range(2000)])
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    assert np.linalg.norm(axes.mean(axis=0)) < 0.1


def test_dry_run_of_a_tiny_cone_draws_every_sample():
    job = _job(samples=200, root_rotation_deg=1e-6)
    for i in job.indices():
        s = ds.draw_sample(job, i, HDRIS)
        assert np.linalg.norm(s["root_rotation"]) <= math.radians(1e-6) * (1 + 1e-12)


def test_completeness_checks_each_samples_own_job_digest(tmp_path):
    a, b = _job(seed=1), _job(seed=2)
    assert a.digest() != b.digest()
    (tmp_path / "000000.png").write_bytes(b"png")
    ds.atomic_write_json(tmp_path / "000000.json", {
        "files": {"000000.png": ds.file_record(tmp_path / "000000.png")},
        "job_digest": a.digest()})
    assert ds.sample_complete(tmp_path, "000000", a.digest())
    assert not ds.sample_complete(tmp_path, "000000", b.digest())
    assert ds.sample_state(tmp_path, "000000", b.digest()) == "foreign"
    (tmp_path / "000001.json").write_text("[1, 2]")  # valid JSON, not an annotation
    assert ds.sample_state(tmp_path, "000001", a.digest()) == "incomplete"


def test_the_packaged_model_named_empty_or_by_path_is_the_same_job(tmp_path):
    base = _job().digest()
    assert _job(model=str(PACKAGED_MODEL_PATH)).digest() == base
    assert _job(model="").digest() == base
    # Keys at their default values do not change the digest; others do.
    assert _job(theta_scale=1.0).digest() == base and _job(theta_scale=0.5).digest() != base
    assert _job(samples=40).digest() == base  # a job can be extended
    assert _job(model=str(tmp_path / "other")).digest() != base


@pytest.mark.parametrize("text, suffix, words", [
    ('{"samples": 2, "seed": 1e250}', ".json", "'seed'"),
    ('{"samples": 2, "start_index": 1e250}', ".json", "'start_index'"),
    ('{"samples": 2, "start_index": 1' + "0" * 250 + "}", ".json", "'start_index'"),
    ('{"samples": 1' + "0" * 5000 + "}", ".json", "not valid JSON"),
    ("samples = 1" + "0" * 5000 + "\n", ".toml", "not valid TOML"),
    ('{"samples": ' + "[" * 100000 + "]" * 100000 + "}", ".json", "nested too deeply"),
    ('{"samples": 2, "theta_scale": NaN}', ".json", "not valid JSON"),
    ('{"samples": 1000000000000}', ".json", "'samples'"),
    ('{"samples": 1e12}', ".json", "'samples'"),
    ('{"samples": 2, "id_prefix": "' + "x" * 240 + '"}', ".json", "'id_prefix'"),
    ('{"samples": 2, "start_index": 9999999999}', ".json", "'start_index'"),
    ('[1, 2]', ".json", "expected a table"),
    ('samples = 2\nseed = 1979-05-27\n', ".toml", "'seed'"),
    ("\xff\xfe", ".json", "not valid JSON"),
])
def test_hostile_job_files_are_clear_errors(tmp_path, text, suffix, words):
    path = tmp_path / f"job{suffix}"
    path.write_bytes(text.encode("utf-8", "surrogateescape") if text != "\xff\xfe"
                     else b"\xff\xfe{}")
    with pytest.raises(ds.JobError, match=words):
        ds.load_job(path, presets=PRESETS, hdris=HDRIS)


def test_job_files_with_a_byte_order_mark_are_read(tmp_path):
    (tmp_path / "a.json").write_bytes(b"\xef\xbb\xbf" + json.dumps({"samples": 2}).encode())
    (tmp_path / "a.toml").write_bytes(b"\xef\xbb\xbfsamples = 2\n")
    assert ds.load_job(tmp_path / "a.json").samples == 2
    assert ds.load_job(tmp_path / "a.toml").samples == 2


@pytest.mark.parametrize("prefix", ["[x]", "a*", "a?", "a/b", "a\\b", ".hidden", "a\nb",
                                    "a\x00", "x" * 101])
def test_id_prefixes_with_glob_or_path_characters_are_refused(prefix):
    with pytest.raises(ds.JobError, match="'id_prefix'"):
        _job(id_prefix=prefix)


def test_long_ids_still_fit_every_file_name(tmp_path):
    job = _job(id_prefix="é" * 50, start_index=ds.jobs.MAX_INDEX - 4)
    sid = job.sample_ids()[-1]
    tmp = ds.temp_path(tmp_path / f"{sid}.masks.muscle3.exr")  # the longest name written
    assert len(tmp.name.encode()) < 255
    tmp.unlink()


def test_clean_up_matches_its_own_temporaries_by_plain_strings(tmp_path):
    dead = "p999999999"  # no such process
    names = [f".a[1]000001.{dead}.x.tmp.png", f".a[1]000001.masks.skin.{dead}.y.tmp.exr",
             f".a[1]000002.{dead}.z.tmp.png", "a[1]000001.png", f".a[1]0000011.{dead}.w.tmp.png"]
    for n in names:
        (tmp_path / n).write_bytes(b"x")
    ds.remove_stale_temps(tmp_path, "a[1]000001")
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(names[2:])
    # A dead writer's or this process's temporaries go; a live writer's stay.
    import os

    mine = ds.temp_path(tmp_path / "manifest.json")
    live = tmp_path / f".manifest.p{os.getppid()}.q.tmp.json"
    live.write_bytes(b"x")
    (tmp_path / f".manifest.{dead}.q.tmp.json").write_bytes(b"x")
    assert f".p{os.getpid()}." in mine.name
    ds.remove_stale_temps(tmp_path, "manifest", ds.temp_names(tmp_path))
    assert live.exists() and not mine.exists()
    assert not (tmp_path / f".manifest.{dead}.q.tmp.json").exists()


def test_probe_finds_an_unwritable_folder(tmp_path):
    ds.probe_writable(tmp_path)
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(ds.OutputError, match="cannot write"):
        ds.probe_writable(tmp_path / "missing")


def test_annotations_are_strict_json(tmp_path):
    with pytest.raises(ValueError, match="non-finite"):
        ds.atomic_write_json(tmp_path / "x.json", {"a": np.array([1.0, np.nan])})
    with pytest.raises(ValueError, match="non-finite"):
        ds.atomic_write_json(tmp_path / "x.json", {"a": float("inf")})
    assert list(tmp_path.iterdir()) == []
    # numpy scalars and arrays of every kind become plain JSON values
    ds.atomic_write_json(tmp_path / "y.json", {"b": np.bool_(True), "m": np.array([True, False]),
                                               "i": np.int64(3), "f": np.float32(0.5)})
    assert json.loads((tmp_path / "y.json").read_text()) == {
        "b": True, "m": [True, False], "i": 3, "f": 0.5}


def test_write_errors_that_stop_a_run():
    import errno

    assert ds.is_fatal_write_error(OSError(errno.ENOSPC, "No space left on device"))
    assert ds.is_fatal_write_error(OSError(errno.EROFS, "Read-only file system"))
    assert not ds.is_fatal_write_error(OSError(errno.ENOENT, "missing"))
    assert not ds.is_fatal_write_error(RuntimeError("render failed"))


@pytest.mark.parametrize("flags, words", [
    ({"margin": "1"}, "--margin"),
    ({"margin": "nan"}, "--margin"),
    ({"focal_mm": "nan"}, "--focal-mm"),
    ({"azimuth": "nan"}, "--azimuth"),
    ({"hdri_strength": "nan"}, "--hdri-strength"),
    ({"hdri_strength": "-1"}, "--hdri-strength"),
    ({"theta": ["1e300"]}, "--theta"),
    ({"beta": ["1e300"]}, "--beta"),
    ({"theta": ["1"] * 31}, "--theta"),
    ({"samples": "1e12"}, "--samples"),
    ({"samples": "1000000000000"}, "--samples"),
    ({"resolution": ["65536", "65536"]}, "--resolution"),
    ({"seed": "-3"}, "--seed"),
    ({"view": "inside"}, "--view"),
    ({"side": "both"}, "--side"),
    ({"tissues": ["skin", "nerve"]}, "--tissues"),
    ({"out": ""}, "--out"),
    ({"out": "x.jpg"}, "--out"),
    ({"blend": "scene_dir"}, "--blend"),
    ({"pose": "fist", "theta": ["1"]}, "--pose and --theta"),
])
def test_render_flags_use_the_job_rules(flags, words):
    values = {"out": "a.png", **flags}
    with pytest.raises(ds.JobError, match=words):
        ds.parse_render_flags(values)


def test_render_flags_and_job_keys_share_one_rule():
    f = ds.parse_render_flags({"out": "a.png", "margin": "0.3", "theta": ["1", "-2"],
                               "resolution": ["64", "48"]})
    assert f.margin == 0.3 and f.theta[:3] == (1.0, -2.0, 0.0) and f.resolution == (64, 48)
    assert len(f.theta) == 30
    with pytest.raises(ds.JobError) as job_err:
        _job(margin=[1.0, 1.0])
    with pytest.raises(ds.JobError) as flag_err:
        ds.parse_render_flags({"out": "a.png", "margin": "1"})
    # The same limits, from the one declaration of the job key.
    assert "[0, 0.9]" in str(job_err.value) and "[0, 0.9]" in str(flag_err.value)


@pytest.mark.parametrize("content, words", [
    ({"theta": "1, 2"}, "'theta'"),
    ({"theta": [1, "x"]}, "'theta'"),
    ({"beta": [1e300]}, "'beta'"),
    ({"root": {"rotation": [0, 0, float("inf")]}}, "not valid JSON"),
    ([1, 2], "expected a table"),
])
def test_params_files_are_checked_like_flags(tmp_path, content, words):
    p = tmp_path / "p.json"
    p.write_text(json.dumps(content))
    with pytest.raises(ds.JobError, match=words):
        ds.load_params(p)


def test_params_from_an_annotation(tmp_path):
    p = tmp_path / "p.json"
    p.write_text(json.dumps({"theta": [0.5] * 30, "root": {"rotation": [0.1, 0, 0]},
                             "id": "000001", "keypoints_2d": [[1, 2]]}))
    params = ds.load_params(p)
    assert params.theta == (0.5,) * 30 and params.root_rotation == (0.1, 0.0, 0.0)
    assert params.beta is None


@pytest.mark.parametrize("change, words", [
    ({"resolution": [65536, 65536]}, "'resolution'"),
    ({"cycles": {"samples": 10 ** 9}}, "samples"),
    ({"render": {"resolution_percentage": 1000}}, "resolution_percentage"),
    ({"cycles": {"samples": float("nan")}}, "not valid JSON"),
    ({"cycles": {"device": ["CPU"]}}, "device"),
    ({"colour": 1}, "unknown key"),
])
def test_presets_are_validated_like_jobs(tmp_path, change, words):
    shipped = Path(__file__).resolve().parents[1] / "render_presets" / "dataset.json"
    data = json.loads(shipped.read_text())
    data.update(change)
    p = tmp_path / "p.json"
    p.write_text(json.dumps(data))
    with pytest.raises(ds.JobError, match=words):
        ds.parse_preset(ds.read_table(p, "preset file"), where=p)


def test_a_replaced_key_names_its_replacement():
    with pytest.raises(ds.JobError, match="'background_probability' is replaced by "
                                          "'background_kinds'"):
        ds.parse_job({"samples": 1, "background_probability": 0.5})


def test_shipped_presets_pass_their_rules():
    for p in (Path(__file__).resolve().parents[1] / "render_presets").glob("*.json"):
        preset = ds.parse_preset(ds.read_table(p, "preset file"), where=p)
        assert preset.resolution is not None


def test_output_folder_paths_that_would_misplace_files(tmp_path):
    for bad in ("", "   ", "a\x00b"):
        with pytest.raises(ds.JobError, match="--out"):
            ds.check_output_dir(bad)
    with pytest.raises(ds.JobError, match="--out"):
        ds.check_output_dir(tmp_path / ("x" * 300) / "y")
