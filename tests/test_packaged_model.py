"""The packaged model (nimble_addon/data/nimble_model.npz) and its build report: its checks
(shape space, pose space, presets, measurements, report). Skipped with a reason when
the model has not been built (``python -m nimble_addon.build``)."""

import json

import numpy as np
import pytest

from nimble_addon import PACKAGED_MODEL_PATH
from nimble_addon.constants import BONE_HEAD_JOINT, BONE_TAIL_JOINT

if not PACKAGED_MODEL_PATH.is_file():
    pytest.skip(f"the packaged model is not built ({PACKAGED_MODEL_PATH} missing; run "
                "`python -m nimble_addon.build`)", allow_module_level=True)

from nimble_addon.build import anthropometry as anth
from nimble_addon.build import pose_space as ps

REPORT_PATH = PACKAGED_MODEL_PATH.parent / "build_report.json"
PAPER = {"bone": 3345, "muscle": 5635, "skin": 5990}
REQUIRED_PRESETS = ("rest", "flat", "fist", "point", "pinch", "ok", "grasp", "thumb_adduction")


@pytest.fixture(scope="module")
def landmarks(model):
    return {k: np.asarray(v) for k, v in json.loads(model.info["measure_landmarks"]).items()}


@pytest.fixture(scope="module")
def joint_model(model):
    return ps.JointModel(model.rest_joints()[0])


def rest_measures(model, landmarks, beta=None):
    out = model.forward(dtype=np.float64, beta=beta, pose_aa=np.zeros((20, 3)))
    return anth.measure(out.skin_v, out.rest_joints, landmarks)


def test_counts_parts_and_groups(model):
    counts = model.counts()
    for tissue, n in PAPER.items():
        assert 0.7 * n <= counts[tissue]["vertices"] <= 1.3 * n, tissue
    assert sorted(np.unique(model.bone_part)) == list(range(20))
    assert sorted(np.unique(model.muscle_group)) == list(range(7))


def test_bone_parts_move_rigidly_under_random_theta(model):
    rng = np.random.default_rng(0)
    beta = rng.standard_normal((8, 20))
    posed = model.forward(dtype=np.float64, theta=rng.standard_normal((8, 30)), beta=beta)
    unposed = model.forward(dtype=np.float64, beta=beta, pose_aa=np.zeros((20, 3)))
    for part in range(20):
        idx = np.flatnonzero(model.bone_part == part)
        idx = idx[:: max(1, len(idx) // 40)]
        d0 = np.linalg.norm(unposed.bone_v[:, idx, None] - unposed.bone_v[:, None, idx], axis=-1)
        d1 = np.linalg.norm(posed.bone_v[:, idx, None] - posed.bone_v[:, None, idx], axis=-1)
        np.testing.assert_allclose(d1, d0, atol=1e-6, err_msg=f"bone part {part}")


def test_beta_moves_joints_with_their_bones(model):
    """Under β each bone part is an affine image of its rest self (the population is built that
    way and PCA keeps it), and the regressed joints are where the parts' maps take them."""
    rng = np.random.default_rng(1)
    nb = int(model.bone_v_sep)
    rest_j = model.rest_joints()[0]
    for beta in rng.standard_normal((4, 20)) * 1.5:
        out = model.forward(dtype=np.float64, beta=beta, pose_aa=np.zeros((20, 3)))
        bone_v = out.bone_v[0]
        joints = out.rest_joints[0]
        np.testing.assert_allclose(joints, model.jreg_bone @ bone_v, atol=1e-9)
        for part in range(20):
            idx = np.flatnonzero(model.bone_part == part)
            x = np.column_stack([model.vert[:nb][idx], np.ones(len(idx))])
            coef, *_ = np.linalg.lstsq(x, bone_v[idx], rcond=None)
            assert np.abs(x @ coef - bone_v[idx]).max() < 1e-3, f"part {part} is not affine"
            for j in (BONE_HEAD_JOINT[part], BONE_TAIL_JOINT[part]):
                mapped = np.append(rest_j[j], 1.0) @ coef
                assert np.linalg.norm(mapped - joints[j]) < 1.0, (part, j)


def test_presets_exist_with_shape_and_are_within_ranges(model, joint_model):
    presets = model.pose_presets
    for name in REQUIRED_PRESETS:
        assert name in presets, name
    assert len(presets) >= len(REQUIRED_PRESETS) + 3
    for name, aa in presets.items():
        assert aa.shape == (20, 3), name
        np.testing.assert_allclose(aa[0], 0.0, err_msg=name)
        q, resid = joint_model.from_aa57(aa[1:].reshape(-1))
        assert resid < 1e-6, name
        assert joint_model.within(q, tol=0.5).all(), (name, [
            ps.DOF_NAMES[i] for i in np.flatnonzero(~joint_model.within(q, tol=0.5))])
    np.testing.assert_allclose(presets["flat"], 0.0, atol=1e-9)
    hit, _ = ps.interpenetration(joint_model, ps.soft_radii(
        model.rest_joints()[0], model.vert[int(model.skin_v_sep):],
        model.all_sw[int(model.skin_v_sep):], model.skin_v_surface_mask),
        np.array([joint_model.from_aa57(presets[n][1:].reshape(-1))[0] for n in presets]))
    assert not hit.any(), [n for n, h in zip(presets, hit) if h]


def test_theta_samples_are_within_the_joint_ranges(model, joint_model):
    rng = np.random.default_rng(2)
    aa = model.theta_to_pose_aa(rng.standard_normal((1000, 30)))[:, 1:].reshape(1000, -1)
    q, resid = joint_model.from_aa57(aa)
    assert resid.max() < 1e-6  # θ only reaches the anatomical degrees of freedom
    within = joint_model.within(q, tol=5.0)
    assert within.mean() > 0.97
    assert within.mean(axis=0).min() > 0.85


def test_rest_hand_length_and_breadth(model, landmarks):
    m = rest_measures(model, landmarks)
    assert 170.0 <= float(m["hand_length_mm"][0]) <= 205.0
    assert 75.0 <= float(m["hand_breadth_mm"][0]) <= 95.0


def test_first_shape_component_changes_hand_size(model, landmarks):
    beta = np.zeros((2, 20))
    beta[:, 0] = (-1.0, 1.0)
    m = rest_measures(model, landmarks, beta)
    assert m["hand_length_mm"][1] > m["hand_length_mm"][0] + 5.0


def test_semantic_regressor_round_trip(model, landmarks):
    sem = model.shape_semantic
    assert tuple(sem["names"]) == ("hand_length_mm", "hand_breadth_mm")
    assert sem["matrix"].shape == (20, 2) and sem["offset"].shape == (20,)
    for hl, hb in ((172.0, 77.0), (185.0, 84.0), (198.0, 91.0), (180.0, 88.0)):
        beta = sem["matrix"] @ np.array([hl, hb]) + sem["offset"]
        m = rest_measures(model, landmarks, beta)
        assert float(m["hand_length_mm"][0]) == pytest.approx(hl, abs=3.0)
        assert float(m["hand_breadth_mm"][0]) == pytest.approx(hb, abs=3.0)


def test_build_report_has_the_figures():
    assert REPORT_PATH.is_file(), f"{REPORT_PATH} missing"
    rep = json.loads(REPORT_PATH.read_text())
    for space in ("shape_space", "pose_space"):
        ev = rep[space]["explained_variance"]
        assert set(ev) >= {"1", "5", "10", "15", "20", "25", "30"}
        values = [ev[k] for k in ("1", "5", "10", "15", "20", "25", "30")]
        assert all(0 < v <= 1.0 + 1e-9 for v in values) and values == sorted(values)
    assert rep["shape_space"]["subjects"] >= 60
    assert rep["pose_space"]["poses"] >= 1000
    assert rep["paper"]["pose_explained_variance"]["30"] == 0.95
    for key in ("counts", "build_time_s", "seeds", "sources", "model_checks"):
        assert key in rep
    t = rep["template"]
    assert "rest_hand_length_mm" in t and "rest_hand_breadth_mm" in t
    assert "skin_tets" in t and "muscle_tets" in t


def test_packaged_file_is_small_without_textures(model):
    if model.has_textures:
        rep = json.loads(REPORT_PATH.read_text())
        assert rep["packaged_file"]["geometry_only_size_mb"] < 10.0
    else:
        assert PACKAGED_MODEL_PATH.stat().st_size < 10e6
