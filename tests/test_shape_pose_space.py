"""The shape- and pose-space builders (nimble_addon/build), on the toy model: always runnable,
no build cache needed. Properties, not frozen numbers."""

import json

import numpy as np
import pytest

pytest.importorskip("scipy")

from nimble_addon.build import anthropometry as anth
from nimble_addon.build import pose_space as ps
from nimble_addon.build import shape_space as ss
from nimble_addon.constants import (
    BONE_HEAD_JOINT, BONE_TAIL_JOINT, JOINT_BONE, JOINT_PARENTS,
)
from toy_model import toy_joints, toy_official_dict


def toy_template(seed=0):
    d = toy_official_dict(seed, quirks=False)
    t = {k: d[k] for k in ("vert", "bone_v_sep", "skin_v_sep", "bone_f", "muscle_f", "skin_f",
                           "all_sw", "jreg_bone", "skin_v_surface_mask")}
    t["joints"] = toy_joints()
    t["bone_part"] = np.repeat(np.arange(20), 8)
    t["muscle_group"] = np.repeat(np.arange(7), 8)
    return t


@pytest.fixture(scope="module")
def template():
    return toy_template()


@pytest.fixture(scope="module")
def shape(template):
    return ss.build_shape_space(template, n_subjects=40, seed=3)


@pytest.fixture(scope="module")
def pose():
    return ps.build_pose_space(toy_joints(), seed=1, n_target=100, n_check=300)


# --------------------------------------------------------------------------- PCA
def test_pca_is_orthonormal_ordered_and_reconstructs():
    rng = np.random.default_rng(0)
    data = rng.normal(size=(50, 6)) @ rng.normal(size=(6, 12)) + rng.normal(size=12)
    res = ss.pca(data)
    c = res["components"]
    np.testing.assert_allclose(c @ c.T, np.eye(len(c)), atol=1e-10)
    assert np.all(np.diff(res["eigenvalues"]) <= 1e-9)
    assert np.all(np.diff(res["explained"]) >= -1e-12) and res["explained"][-1] == pytest.approx(1)
    coords = (data - res["mean"]) @ c.T
    np.testing.assert_allclose(coords @ c + res["mean"], data, atol=1e-9)
    np.testing.assert_allclose(coords.var(axis=0, ddof=1), res["eigenvalues"], rtol=1e-9, atol=1e-9)
    at = ss.explained_at(res["explained"])
    assert set(at) == {1, 5, 10, 15, 20, 25, 30} and at[30] == pytest.approx(1.0)


def test_semantic_regressor_recovers_a_linear_map():
    rng = np.random.default_rng(1)
    x = rng.normal([185, 84], [10, 5], size=(60, 2))
    m = rng.normal(size=(5, 2))
    b = rng.normal(size=5)
    matrix, offset = ss.semantic_regressor(x @ m.T + b, x)
    np.testing.assert_allclose(matrix, m, atol=1e-9)
    np.testing.assert_allclose(offset, b, atol=1e-7)


# --------------------------------------------------------------------------- anthropometry
def test_population_sex_differences_and_correlations():
    pop = anth.sample_population(4000, seed=5)
    male = pop["sex"] == "male"
    for key in ("hand_length_mm", "hand_breadth_mm", "hand_thickness_mm"):
        assert pop[key][male].mean() > pop[key][~male].mean()
    # Manning: 2D:4D is lower in men.
    assert pop["digit_ratio_2d4d"][male].mean() < pop["digit_ratio_2d4d"][~male].mean()
    r = np.corrcoef(pop["hand_length_mm"][male], pop["hand_breadth_mm"][male])[0, 1]
    assert r == pytest.approx(anth.CORRELATION[0, 1], abs=0.06)
    for sex in ("male", "female"):
        assert np.all(np.linalg.eigvalsh(anth.covariance(sex)) > 0)


def test_landmarks_and_measures(template):
    ns = template["skin_v_sep"]
    lm = anth.find_landmarks(template["vert"][ns:], template["skin_v_surface_mask"],
                             template["joints"], template["all_sw"][ns:])
    m = anth.measure(template["vert"][ns:], template["joints"], lm)
    assert m["hand_length_mm"] > 0 and m["hand_breadth_mm"] > 0 and m["hand_thickness_mm"] > 0
    # Uniform scaling about the wrist scales every measure by the same factor.
    scaled = template["joints"][0] + 1.1 * (template["vert"][ns:] - template["joints"][0])
    js = template["joints"][0] + 1.1 * (template["joints"] - template["joints"][0])
    m2 = anth.measure(scaled, js, lm)
    for k in ("hand_length_mm", "hand_breadth_mm", "hand_thickness_mm"):
        assert m2[k] == pytest.approx(1.1 * m[k])


# --------------------------------------------------------------------------- deformation
def test_identity_factors_leave_the_template_unchanged(template):
    frames = ss.bone_frames(template["joints"])
    A, new_j = ss.subject_transforms(template["joints"], frames, np.ones(20), np.ones(20), 1, 1)
    np.testing.assert_allclose(new_j, template["joints"], atol=1e-10)
    v = ss.apply_transforms(template, A, new_j, frames, 1.0)
    np.testing.assert_allclose(v, template["vert"], atol=1e-9)


def test_chain_carries_joints_and_bones_move_affinely_per_part(template):
    rng = np.random.default_rng(2)
    j = template["joints"]
    frames = ss.bone_frames(j)
    A, new_j = ss.subject_transforms(j, frames, rng.uniform(0.9, 1.1, 20),
                                     rng.uniform(0.9, 1.1, 20), 1.05, 0.95)
    # Every child joint is its parent bone's map applied to the rest child joint.
    for c in range(1, 25):
        p = JOINT_PARENTS[c]
        b = JOINT_BONE[p]
        np.testing.assert_allclose(new_j[p] + A[b] @ (j[c] - j[p]), new_j[c], atol=1e-9)
    v = ss.apply_transforms(template, A, new_j, frames, 1.0)
    nb = template["bone_v_sep"]
    for part in range(20):
        idx = np.flatnonzero(template["bone_part"] == part)
        h = BONE_HEAD_JOINT[part]
        expect = new_j[h] + (template["vert"][idx] - j[h]) @ A[part].T
        np.testing.assert_allclose(v[:nb][idx], expect, atol=1e-9)
    # The regressor follows the chain (the toy regressor is exact per part).
    np.testing.assert_allclose(template["jreg_bone"] @ v[:nb], new_j, atol=1e-6)


def test_bone_frames_are_rotations(template):
    f = ss.bone_frames(template["joints"])
    np.testing.assert_allclose(np.einsum("bji,bjk->bik", f, f), np.broadcast_to(np.eye(3), f.shape),
                               atol=1e-12)
    assert np.allclose(np.linalg.det(f), 1.0)
    for b in range(20):
        a = template["joints"][BONE_TAIL_JOINT[b]] - template["joints"][BONE_HEAD_JOINT[b]]
        np.testing.assert_allclose(f[b][:, 0], a / np.linalg.norm(a), atol=1e-12)


# --------------------------------------------------------------------------- shape space
def test_shape_space_spans_the_population(shape, template):
    basis, std = shape["shape_basis"], shape["shape_pm_std"]
    assert basis.shape == (20, 3 * template["vert"].shape[0])
    np.testing.assert_allclose(basis @ basis.T, np.eye(20), atol=1e-8)
    assert np.all(std > 0) and np.all(np.diff(std) <= 1e-9)
    np.testing.assert_allclose(shape["shape_pm_mean"], 0)
    pop_v = shape["population"]["vertices"]
    np.testing.assert_allclose(shape["vert"], pop_v.mean(axis=0), atol=1e-9)
    betas = shape["betas"]  # normalized coordinates of the subjects: mean 0, sd 1
    np.testing.assert_allclose(betas.mean(axis=0), 0, atol=1e-9)
    np.testing.assert_allclose(betas.std(axis=0, ddof=1), 1, rtol=1e-6)
    # First component = larger hands.
    hl = shape["population"]["measured"]["hand_length_mm"]
    assert np.corrcoef(betas[:, 0], hl)[0, 1] > 0.5


def test_population_hits_its_anthropometric_targets(shape):
    pop = shape["population"]
    np.testing.assert_allclose(pop["measured"]["hand_length_mm"], pop["targets"]["hand_length_mm"],
                               atol=1.0)
    # The toy's box skin moves its breadth landmarks only roughly with the palm; the real
    # template fits to a hundredth of a millimetre (see the build report).
    hb_m, hb_t = pop["measured"]["hand_breadth_mm"], pop["targets"]["hand_breadth_mm"]
    assert np.corrcoef(hb_m, hb_t)[0, 1] > 0.9
    np.testing.assert_allclose(hb_m, hb_t, rtol=0.08)
    male = pop["sample"]["sex"] == "male"
    assert pop["measured"]["hand_length_mm"][male].mean() > \
        pop["measured"]["hand_length_mm"][~male].mean()


def test_semantic_regressor_round_trip_on_the_toy(shape, template):
    sem = shape["shape_semantic"]
    assert sem["names"] == ("hand_length_mm", "hand_breadth_mm")
    assert sem["matrix"].shape == (20, 2) and sem["offset"].shape == (20,)
    nb, ns = template["bone_v_sep"], template["skin_v_sep"]
    for hl, hb in ((178.0, 80.0), (192.0, 88.0)):
        beta = sem["matrix"] @ [hl, hb] + sem["offset"]
        v = shape["vert"] + ((beta * shape["shape_pm_std"]) @ shape["shape_basis"]).reshape(-1, 3)
        joints = template["jreg_bone"] @ v[:nb]
        m = anth.measure(v[ns:], joints, shape["landmarks"])
        assert m["hand_length_mm"] == pytest.approx(hl, abs=3.0)
        assert m["hand_breadth_mm"] == pytest.approx(hb, abs=3.0)


# --------------------------------------------------------------------------- joint model
def test_joint_model_axes_and_round_trip():
    jm = ps.JointModel(toy_joints())
    norms = np.linalg.norm(jm.axes, axis=1)
    np.testing.assert_allclose(norms, 1.0, atol=1e-12)
    np.testing.assert_allclose(jm.to_pose_aa(jm.rest), 0.0, atol=1e-12)
    rng = np.random.default_rng(0)
    q = jm.lower + (jm.upper - jm.lower) * rng.random((20, ps.N_DOF))
    q2, resid = jm.from_aa57(jm.to_aa57(q))
    np.testing.assert_allclose(q2, q, atol=1e-9)
    assert resid.max() < 1e-9
    assert jm.within(q).all()


def _tip_after(jm, name, degrees, joint):
    q = jm.rest.copy()
    q[ps.DOF_INDEX[name]] += degrees
    return jm.posed(q[None])[0, joint, :3, 3]


def test_flexion_moves_towards_the_palm_and_abduction_radially():
    j = toy_joints()
    jm = ps.JointModel(j)
    _, r, n = anth.hand_frame(j)
    for f, tip in zip(ps.FINGERS, (9, 14, 19, 24)):
        for dof in ("mcp_flex", "pip_flex", "dip_flex"):
            moved = _tip_after(jm, f"{f}_{dof}", 20.0, tip) - j[tip]
            assert moved @ (-n) > 0, (f, dof)
        moved = _tip_after(jm, f"{f}_mcp_abd", 10.0, tip) - j[tip]
        assert moved @ r > 0, f
    # Thumb: flexion moves its tip towards the palm's ulnar side and palmar.
    moved = _tip_after(jm, "thumb_ip_flex", 20.0, 4) - j[4]
    assert moved @ (j[21] - j[4]) > 0
    moved = _tip_after(jm, "thumb_cmc_palmar_abd", 15.0, 4) - j[4]
    assert moved @ (-n) > 0


def test_segment_distance_matches_brute_force():
    rng = np.random.default_rng(4)
    p1, q1, p2, q2 = rng.normal(size=(4, 50, 3))
    d = ps.segment_distance(p1, q1, p2, q2)
    t = np.linspace(0, 1, 301)
    for i in range(50):
        a = p1[i] + t[:, None] * (q1[i] - p1[i])
        b = p2[i] + t[:, None] * (q2[i] - p2[i])
        brute = np.linalg.norm(a[:, None] - b[None], axis=-1).min()
        assert d[i] <= brute + 1e-9 and d[i] == pytest.approx(brute, abs=0.02)


# --------------------------------------------------------------------------- pose space
def test_pose_recipes_are_data_the_corpus_reads():
    """The recipe file names each pose once, with a known kind, covers the presets, and the
    reader applies it: the canonical poses are deterministic, and a recipe's steps matter
    (dropping one changes that pose and no other)."""
    recipes = ps.load_recipes()
    names = [r["name"] for r in recipes]
    assert len(names) == len(set(names)) >= 30
    assert {r["kind"] for r in recipes} == {"gesture", "power", "intermediate", "precision"}
    assert set(ps.PRESET_NAMES) <= set(names)
    jm = ps.JointModel(toy_joints())
    ik = ps.ThumbIK(jm, np.full(20, 8.0))
    a = ps.make_poses(jm, ik, np.random.default_rng(0), jitter=0.0)
    b = ps.make_poses(jm, ik, np.random.default_rng(5), jitter=0.0)
    assert list(a) == names and all(np.array_equal(a[n][1], b[n][1]) for n in names)
    changed = [dict(r, steps=r["steps"][1:]) if r["name"] == "claw" else r for r in recipes]
    c = ps.make_poses(jm, ik, np.random.default_rng(0), jitter=0.0, recipes=changed)
    assert [n for n in names if not np.array_equal(a[n][1], c[n][1])] == ["claw"]
    with pytest.raises(ValueError, match="unknown kind"):
        ps.make_poses(jm, ik, np.random.default_rng(0), recipes=[
            {"name": "x", "kind": "gesture", "steps": [{"elbow": 3}]}])


def test_pose_space_layout(pose):
    basis = pose["pose_basis"]
    assert basis.shape[0] >= 30 and basis.shape[1] == 57
    np.testing.assert_allclose(np.linalg.norm(basis, axis=1), 1.0, atol=1e-9)
    np.testing.assert_allclose(basis[:30] @ basis[:30].T, np.eye(30), atol=1e-8)
    assert pose["pose_mean"].shape == (57,)
    np.testing.assert_allclose(pose["pose_pm_mean"], 0)
    assert np.all(np.diff(pose["pose_pm_std"]) <= 1e-9) and pose["pose_pm_std"][0] > 0
    np.testing.assert_allclose(pose["pose_mean"],
                               pose["joint_model"].to_aa57(pose["corpus_q"]).mean(axis=0),
                               atol=1e-9)


def test_corpus_is_inside_ranges_and_free_of_interpenetration(pose):
    jm = pose["joint_model"]
    q = pose["corpus_q"]
    assert jm.within(q, tol=1e-9).all()
    hit, _ = ps.interpenetration(jm, pose["radii"], q)
    assert not hit.any()
    # DIP follows PIP (2/3) on average over the corpus.
    for f in ps.FINGERS:
        pip = q[:, ps.DOF_INDEX[f"{f}_pip_flex"]]
        dip = q[:, ps.DOF_INDEX[f"{f}_dip_flex"]]
        assert np.corrcoef(pip, dip)[0, 1] > 0.7


def test_presets(pose):
    presets = pose["pose_presets"]
    for name in ("rest", "flat", "fist", "point", "pinch", "ok", "grasp", "thumb_adduction",
                 "spread", "peace", "thumbs_up", "claw"):
        assert presets[name].shape == (20, 3)
        np.testing.assert_allclose(presets[name][0], 0.0)
    np.testing.assert_allclose(presets["flat"], 0.0, atol=1e-12)
    jm = pose["joint_model"]
    for name, aa in presets.items():
        q, resid = jm.from_aa57(aa[1:].reshape(-1))
        assert jm.within(q, tol=1e-6).all(), name
    # The fist flexes every finger far more than the relaxed rest pose does.
    qf = jm.from_aa57(presets["fist"][1:].reshape(-1))[0]
    qr = jm.from_aa57(presets["rest"][1:].reshape(-1))[0]
    for f in ps.FINGERS:
        i = ps.DOF_INDEX[f"{f}_pip_flex"]
        assert qf[i] > qr[i] + 30


def test_pinch_brings_thumb_and_index_tips_together(pose):
    jm = pose["joint_model"]
    q = jm.from_aa57(pose["pose_presets"]["pinch"][1:].reshape(-1))[0]
    world = jm.posed(q[None])[0]
    d_pinch = np.linalg.norm(world[4, :3, 3] - world[9, :3, 3])
    world0 = jm.posed(jm.rest[None])[0]
    d_flat = np.linalg.norm(world0[4, :3, 3] - world0[9, :3, 3])
    assert d_pinch < 0.5 * d_flat


def test_theta_samples_mostly_within_ranges(pose):
    rep = pose["report"]
    assert rep["theta_dof_fraction_within_ranges"] > 0.9
    assert 0.0 <= rep["theta_fraction_interpenetrating"] <= 1.0


# --------------------------------------------------------------------------- assembly
def test_build_model_on_the_toy_round_trips(tmp_path, template):
    from nimble_addon import load_packaged, save_packaged
    from nimble_addon.build import assemble

    # the toy's skin is a box per bone, too fat for its skeleton: capsules of 6 mm
    model, rep, _ = assemble.build_model(template, seed=0, n_subjects=30, n_poses=100,
                                         textures=False, correctives=False, pose_radii=[6.0] * 20,
                                         log=lambda *a: None)
    assert model.shape_basis.shape[0] >= 20 and model.pose_basis.shape[0] >= 30
    assert not np.any(model.all_pbs)
    for key in ("counts", "shape_space", "pose_space", "model_checks", "paper", "seeds"):
        assert key in rep
    loaded = load_packaged(save_packaged(model, tmp_path / "toy.npz"))
    assert sorted(loaded.pose_presets) == sorted(model.pose_presets)
    np.testing.assert_allclose(loaded.shape_semantic["matrix"], model.shape_semantic["matrix"])
    lm = json.loads(loaded.info["measure_landmarks"])
    assert set(lm) == {"tips", "breadth", "thickness"}
    out = loaded.forward(theta=np.zeros(30), beta=np.zeros(20))
    np.testing.assert_allclose(out.rest_joints[0], template["jreg_bone"] @ loaded.vert[
        : template["bone_v_sep"]], atol=1e-4)
