"""Semantic pose controls (core, no bpy): the anatomical axes agree with the independently
built pose library, values add linearly, bad input is refused."""

import numpy as np
import pytest

import nimble_addon
from blender_helpers import requires_packaged
from nimble_addon import pose_controls as pc
from nimble_addon.constants import BONE_NAMES


def _projection(matrix, pose_aa):
    """Least-squares value of each control on its own bones for a pose (20, 3)."""
    return np.einsum("cbk,bk->c", matrix, pose_aa) / np.einsum("cbk,cbk->c", matrix, matrix)


@requires_packaged
def test_axes_agree_with_the_pose_library():
    model = nimble_addon.load_model()
    m = pc.control_matrix(model.rest_joints()[0])
    fist = dict(zip(pc.CONTROL_NAMES, _projection(m, np.asarray(model.pose_presets["fist"]))))
    spread = dict(zip(pc.CONTROL_NAMES,
                      _projection(m, np.asarray(model.pose_presets["spread"]))))
    flat = dict(zip(pc.CONTROL_NAMES, _projection(m, np.asarray(model.pose_presets["flat"]))))
    for f in pc.FINGERS:
        assert 0.7 < fist[f"{f}_curl"] < 1.3, (f, fist)  # a fist is a full curl
        assert abs(spread[f"{f}_curl"]) < 0.15  # spreading does not curl
        assert flat[f"{f}_curl"] == pytest.approx(0.0, abs=1e-9)
    for f in ("index", "ring", "little"):
        assert spread[f"{f}_spread"] > 0.5, (f, spread)
    assert fist["thumb_flexion"] > 0.3


@requires_packaged
def test_curl_moves_its_fingertip_palmar():
    model = nimble_addon.load_model()
    joints = model.rest_joints()[0]
    v, u, n = pc.palm_frame(joints)
    m = pc.control_matrix(joints)
    base = model.forward(pose_aa=np.zeros((20, 3))).joints[0]
    for f, tip in zip(pc.FINGERS, ("dis2_end", "dis3_end", "dis4_end", "dis5_end")):
        values = np.zeros(pc.N_CONTROLS)
        values[pc.CONTROL_NAMES.index(f"{f}_curl")] = 0.5
        out = model.forward(pose_aa=pc.apply_controls(np.zeros((20, 3)), values, m)).joints[0]
        j = nimble_addon.JOINT_NAMES.index(tip)
        moved = out - base
        assert moved[j] @ n > 5.0  # mm towards the palm
        others = np.linalg.norm(moved, axis=1)
        finger = [i for i, name in enumerate(nimble_addon.JOINT_NAMES)
                  if name[-1:] == tip[3] or name.startswith(tip[:4])]
        assert np.all(others[[i for i in range(25) if i not in finger]] < 1e-9)


def test_controls_touch_only_their_bones_and_add_linearly():
    rng = np.random.default_rng(3)
    joints = np.asarray(nimble_addon.load_model().rest_joints()[0]) if \
        nimble_addon.PACKAGED_MODEL_PATH.is_file() else None
    if joints is None:
        pytest.skip("no packaged model")
    m = pc.control_matrix(joints)
    base = rng.normal(size=(20, 3)) * 0.2
    base[0] = 0.0
    for c, name in enumerate(pc.CONTROL_NAMES):
        values = np.zeros(pc.N_CONTROLS)
        values[c] = 0.7
        out = pc.apply_controls(base, values, m)
        changed = np.flatnonzero(np.abs(out - base).max(axis=1) > 1e-12)
        assert set(changed) == set(pc.bones_of(name)), (name, [BONE_NAMES[b] for b in changed])
    # finger rows are linear in the values
    a, b = rng.uniform(-0.5, 0.5, pc.N_CONTROLS), rng.uniform(-0.5, 0.5, pc.N_CONTROLS)
    a[-2:] = b[-2:] = 0.0
    zero = np.zeros((20, 3))
    assert np.allclose(pc.apply_controls(zero, a + b, m),
                       pc.apply_controls(zero, a, m) + pc.apply_controls(zero, b, m))


def test_dip_follows_pip_at_two_thirds():
    assert pc.CURL_DIP_DEG == pytest.approx(pc.CURL_PIP_DEG * 2 / 3)


def test_bad_values_are_refused():
    m = np.zeros((pc.N_CONTROLS, 20, 3))
    with pytest.raises(ValueError, match="pose controls"):
        pc.apply_controls(np.zeros((20, 3)), np.zeros(3), m)
    bad = np.zeros(pc.N_CONTROLS)
    bad[0] = np.nan
    with pytest.raises(ValueError, match="finite"):
        pc.apply_controls(np.zeros((20, 3)), bad, m)
    with pytest.raises(ValueError, match="unknown pose control"):
        pc.bones_of("elbow_flexion")


@requires_packaged
def test_component_labels_state_measured_effects():
    import re

    from nimble_addon import component_labels as cl

    model = nimble_addon.load_model()
    for what, n in (("theta", 30), ("beta", 20), ("alpha", 10)):
        labels = cl.component_labels(model, what)
        assert len(labels) == n and all(lab.startswith(f"{i + 1} · ")
                                        for i, lab in enumerate(labels))
    # β: the stated length change is what the skin does (fingertip to wrist along the mesh)
    lab = cl.beta_labels(model)[0]
    mm = float(re.search(r"Length ([+-][\d.]+)", lab).group(1))
    b = np.zeros(20)
    b[0] = 1.0
    flat = np.zeros((20, 3))
    j0 = model.forward(pose_aa=flat).joints[0]
    j1 = model.forward(pose_aa=flat, beta=b).joints[0]
    tip, wrist = nimble_addon.JOINT_NAMES.index("dis3_end"), 0
    measured = np.linalg.norm(j1[tip] - j1[wrist]) - np.linalg.norm(j0[tip] - j0[wrist])
    assert abs(measured - mm) < 0.3, (lab, measured)
    # α: a component labelled lighter/darker changes the full-resolution diffuse map that way
    i = next(k for k, lab in enumerate(cl.alpha_labels(model)) if "L*" in lab)
    a = np.zeros(10)
    a[i] = 1.0
    lighter = "Lighter" in cl.alpha_labels(model)[i]
    base = model.textures(np.zeros(10))["diffuse"][0].mean()
    moved = model.textures(a)["diffuse"][0].mean()
    assert (moved > base) == lighter
    with pytest.raises(ValueError, match="component labels"):
        cl.component_labels(model, "gamma")


@requires_packaged
def test_appearance_controls_regress_the_population():
    from nimble_addon import appearance_semantic as asem

    reg = asem.load_regressor()
    model = nimble_addon.load_model()
    assert reg is not None and reg.fits(model)
    # the population's α (projected from its regenerated maps) is standard-normal-like, as
    # the α of the hands the PCA was fitted to must be: a check the projection is right. Only
    # the leading components (99.9 % of the diffuse variance): the last ones hold fine
    # per-hand detail that the 512² regeneration does not reproduce exactly.
    alpha = np.array([p["alpha"] for p in reg.population])[:, :5]
    assert np.all(np.abs(alpha.mean(axis=0)) < 0.3) and np.all(alpha.std(axis=0) > 0.7)
    # darker skin with the Fitzpatrick type, on the full-resolution map
    lum = [model.textures(reg.alpha([t, 40.0, 0.0]))["diffuse"][0].mean() for t in (1, 3.5, 6)]
    assert lum[0] > lum[1] > lum[2]
    assert np.allclose(reg.values_from_alpha(reg.alpha([2.0, 60.0, 1.0])), [2.0, 60.0, 1.0])
    with pytest.raises(ValueError, match="appearance controls"):
        reg.alpha([1.0, 2.0])
    other = type("Space", (), {"std": model.textures_space["diffuse"].std * 2})()
    assert not reg.fits(type("Model", (), {"textures_space": {"diffuse": other}})())
    # (another model's PCA: the sliders are not offered)
