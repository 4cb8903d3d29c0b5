"""Plausible poses at run time (``nimble_addon.pose_limits``, numpy only): the checker agrees
with the build's joint model and capsule test, the default pose source never yields a DOF out
of range or interpenetrating bones, and the other sources (presets with noise, pose files)."""

import json

import numpy as np
import pytest

import nimble_addon
from nimble_addon import dataset as ds
from nimble_addon.pose_limits import (DOF_INDEX, PoseChecker, PoseSource, interpenetration,
                                      load_pose_file)

pytestmark = pytest.mark.skipif(not nimble_addon.PACKAGED_MODEL_PATH.is_file(),
                                reason="needs the packaged model")


@pytest.fixture(scope="module")
def model():
    return nimble_addon.load_model()


@pytest.fixture(scope="module")
def checker(model):
    return PoseChecker(model)


def _q(checker, theta):
    return checker.dof_angles(theta=theta)


def test_checker_agrees_with_the_joint_model_and_capsule_test(checker):
    jm = checker.joint_model
    rng = np.random.default_rng(3)
    thetas = np.clip(rng.standard_normal((60, 30)), -2.5, 2.5)
    q = np.array([_q(checker, t) for t in thetas])
    inside = jm.within(q, tol=checker.tol_deg).all(axis=1)
    hit, _ = interpenetration(jm, checker.radii, q, shrink=checker.shrink)
    got = np.array([checker.plausible(theta=t) for t in thetas])
    np.testing.assert_array_equal(got, inside & ~hit)
    assert 0 < got.sum() < len(got)  # the prior draws both kinds


def test_a_dof_pushed_out_of_range_is_reported(checker, model):
    jm = checker.joint_model
    q = _q(checker, np.zeros(30))
    i = DOF_INDEX["index_pip_flex"]
    q[i] = jm.upper[i] + 20.0
    r = checker.check(pose_aa=jm.to_pose_aa(q))
    assert not r["ok"] and "index_pip_flex" in r["dofs_out_of_range"]


def test_crossed_fingers_interpenetrate(checker):
    """Index abducted far towards the middle finger, both straight: their capsules cross."""
    jm = checker.joint_model
    q = _q(checker, np.zeros(30))
    for f in ("index", "middle"):
        q[DOF_INDEX[f"{f}_mcp_flex"]] = q[DOF_INDEX[f"{f}_pip_flex"]] = 0.0
    q[DOF_INDEX["index_mcp_abd"]] = -60.0
    r = PoseChecker(checker.model, tol_deg=1e3).check(pose_aa=jm.to_pose_aa(q))
    assert r["colliding_pairs"] and not r["ok"]


def test_presets_pass(checker, model):
    for name, aa in model.pose_presets.items():
        assert checker.plausible(pose_aa=aa), name


def test_default_source_never_yields_an_implausible_pose(model, checker):
    job = ds.parse_job({"samples": 40, "seed": 5})
    source = PoseSource(model)
    for i in range(40):
        s = ds.draw_sample(job, i, ["studio"], poses=source)
        assert s["pose"]["checked"] and s["pose_aa"] is None
        jm = checker.joint_model
        q = _q(checker, s["theta"])
        assert jm.within(q, tol=checker.tol_deg).all()
        assert not interpenetration(jm, checker.radii, q[None])[0][0]
        assert not checker.check(theta=s["theta"], beta=s["beta"])["colliding_pairs"]
    assert 0.1 < source.rejection_rate < 0.8
    # A sample whose first θ is accepted keeps it: the unchecked draw is the same θ.
    plain = [ds.draw_sample(job, i, ["studio"]) for i in range(40)]
    firsts = [i for i in range(40) if ds.draw_sample(job, i, ["studio"], poses=source)
              ["pose"]["draws"] == 1]
    assert firsts
    for i in firsts:
        np.testing.assert_array_equal(plain[i]["theta"],
                                      ds.draw_sample(job, i, ["studio"], poses=source)["theta"])


def test_every_hand_of_a_sample_gets_a_checked_pose(model, checker):
    job = ds.parse_job({"samples": 20, "seed": 2, "hands": 3, "hand_people": "different"})
    source = PoseSource(model)
    plain = PoseSource(model, check=False)
    redrawn = 0
    for i in range(20):
        s = ds.draw_sample(job, i, ["studio"], poses=source)
        unchecked = ds.draw_sample(job, i, ["studio"], poses=plain)
        assert len(s["hands"]) == 3
        for h, u in zip(s["hands"], unchecked["hands"]):
            assert h["pose"]["checked"]
            assert checker.plausible(h["theta"], h["pose_aa"], h["beta"])
            redrawn += h["pose"]["draws"] > 1
            if h["pose"]["draws"] == 1:  # accepted at once: the unchecked draw
                np.testing.assert_array_equal(h["theta"], u["theta"])
        assert len({h["theta"].tobytes() for h in s["hands"]}) == 3
    assert redrawn > 0  # the other hands' priors do fail the check and are redrawn


def test_presets_source_adds_noise_within_ranges(model, checker):
    source = PoseSource(model, "presets", noise=1.5)
    job = ds.parse_job({"samples": 10, "pose_source": "presets"})
    names = set()
    for i in range(10):
        s = ds.draw_sample(job, i, ["studio"], poses=source)
        assert s["theta"] is None and s["pose_aa"].shape == (20, 3)
        names.add(s["pose"]["preset"])
        base = model.pose_presets[s["pose"]["preset"]]
        assert not np.allclose(s["pose_aa"][1:], base[1:])  # noise was added
        assert checker.plausible(pose_aa=s["pose_aa"])
    assert len(names) > 1


def test_pose_files(tmp_path, model):
    rng = np.random.default_rng(0)
    theta = rng.standard_normal((3, 30))
    p = tmp_path / "poses.json"
    p.write_text(json.dumps({"theta": theta.tolist()}))
    assert load_pose_file(p)[0] == "theta"
    aa = np.stack([model.pose_presets["fist"], model.pose_presets["point"]])
    q = tmp_path / "poses.npz"
    np.savez(q, pose_aa=aa)
    kind, arr = load_pose_file(q)
    assert kind == "pose_aa" and arr.shape == (2, 20, 3)
    src = PoseSource(model, "file", file=q)
    got = [src.draw(i, None, None, None)["pose_aa"] for i in range(3)]
    np.testing.assert_allclose(got[0], aa[0])
    np.testing.assert_allclose(got[2], aa[0])  # index mod N
    src = PoseSource(model, "file", file=p)
    np.testing.assert_allclose(src.draw(1, None, None, None)["theta"], theta[1])
    bad = tmp_path / "bad.json"
    for content, msg in (({"theta": [[1, 2]]}, "(N, 30)"), ({"x": 1}, "exactly one"),
                         ({"theta": [[float("nan")] * 30]}, "NaN")):
        bad.write_text(json.dumps(content))
        with pytest.raises(ValueError, match=msg.replace("(", r"\(").replace(")", r"\)")):
            load_pose_file(bad)
    with pytest.raises(ds.JobError, match="pose_file"):
        ds.parse_job({"samples": 1, "pose_source": "file", "pose_file": str(bad)})
