"""Sequences: per-bone slerp trajectories (core), pose files, job checks, and a rendered
sequence that resumes per frame (Blender, toy model)."""

import json

import numpy as np
import pytest

from nimble_addon import dataset as ds
from nimble_addon import load_model
from nimble_addon.dataset import sequences as seq
from nimble_addon.rotations import aa_to_quat
from render_support import run_cli


def job(**kw):
    return ds.parse_job(dict({"samples": 2, "kind": "sequence", "frames": 5}, **kw),
                        presets=["preview", "dataset"], hdris=["studio"])


def angle_between(a, b):
    qa, qb = aa_to_quat(a), aa_to_quat(b)
    return 2 * np.arccos(np.clip(np.abs((qa * qb).sum(-1)), 0, 1))


@pytest.mark.parametrize("trajectory", ["prior", "presets"])
def test_trajectories_slerp_every_bone_at_constant_speed(trajectory):
    model = load_model()
    j = job(trajectory=trajectory)
    s = ds.draw_sample(j, 0, ["studio"])
    poses = seq.trajectory_pose_aa(j, model, s, 0, s["hands"][0])
    assert poses.shape == (5, 20, 3)
    np.testing.assert_allclose(poses[:, 0], np.broadcast_to(s["root_rotation"], (5, 3)))
    steps = np.array([angle_between(poses[f], poses[f + 1]) for f in range(4)])  # (4, 20)
    np.testing.assert_allclose(steps, np.broadcast_to(steps[0], steps.shape), atol=1e-6)
    if trajectory == "prior":
        np.testing.assert_allclose(poses[0, 1:], model.theta_to_pose_aa(s["theta"])[0, 1:],
                                   atol=1e-9)
    else:
        starts = [np.allclose(poses[0, 1:], p[1:], atol=1e-9)
                  for p in model.pose_presets.values()]
        assert any(starts)
    again = seq.trajectory_pose_aa(j, model, s, 0, s["hands"][0])
    np.testing.assert_array_equal(poses, again)  # drawn from the sample's own stream


def test_pose_file_sets_the_frames_and_is_checked(tmp_path):
    poses = np.random.default_rng(0).normal(size=(3, 20, 3)) * 0.2
    (tmp_path / "p.json").write_text(json.dumps({"pose_aa": poses.tolist()}))
    j = job(pose_file=str(tmp_path / "p.json"))
    assert seq.n_frames(j) == 3
    s = ds.draw_sample(j, 1, ["studio"])
    got = seq.trajectory_pose_aa(j, load_model(), s, 0, s["hands"][0])
    np.testing.assert_allclose(got[:, 1:], poses[:, 1:])
    (tmp_path / "bad.json").write_text(json.dumps({"pose_aa": [[0, 0, 0]]}))
    with pytest.raises(ds.JobError, match="pose_file"):
        seq.n_frames(job(pose_file=str(tmp_path / "bad.json")))
    with pytest.raises(ds.JobError, match="pose_file"):
        ds.parse_job({"samples": 1, "pose_file": str(tmp_path / "p.json")})


def test_rendered_sequence_resumes_per_frame(toy_official_folder, tmp_path):
    spec = {"samples": 1, "seed": 3, "preset": "preview", "resolution": [64, 64],
            "cycles_samples": 1, "kind": "sequence", "frames": 3,
            "model": str(toy_official_folder)}
    (tmp_path / "job.json").write_text(json.dumps(spec))
    out = tmp_path / "out"
    res = run_cli("batch", "--job", tmp_path / "job.json", "--out", out)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    ids = [f"000000_f{f:04d}" for f in range(3)]
    man = json.loads((out / "manifest.json").read_text())
    assert man["samples"] == ids and man["status"] == "complete"
    anns = [json.loads((out / f"{i}.json").read_text()) for i in ids]
    assert [a["sequence"]["frame"] for a in anns] == [0, 1, 2]
    assert anns[0]["camera"] == anns[2]["camera"]  # one camera for the whole sequence
    assert not np.allclose(anns[0]["hands"][0]["pose_aa"], anns[2]["hands"][0]["pose_aa"])
    # damage one frame: only that frame is rendered again
    (out / f"{ids[1]}.png").write_bytes(b"broken")
    res = run_cli("batch", "--job", tmp_path / "job.json", "--out", out)
    assert res.returncode == 0 and "2 already complete, 1 to render" in res.stdout
    assert ds.sample_complete(out, ids[1])
