"""Checks of the packaged model's physics-learned pose correctives.

Skipped, with the reason, when the packaged model or its correctives are not built
(``python -m nimble_addon.build`` then ``python -m nimble_addon.build.correctives``).
"""

import json

import numpy as np
import pytest

from nimble_addon import collision
from nimble_addon.loading import PACKAGED_MODEL_PATH

REPORT = PACKAGED_MODEL_PATH.parent / "build_report.json"
EXTREMES = ("fist", "flat", "spread", "pinch", "thumb_adduction")


@pytest.fixture(scope="module")
def model():
    if not PACKAGED_MODEL_PATH.is_file():
        pytest.skip(f"packaged model not built ({PACKAGED_MODEL_PATH}); run "
                    "python -m nimble_addon.build")
    import nimble_addon as na

    m = na.load_packaged(PACKAGED_MODEL_PATH)
    if not np.any(m.all_pbs):
        pytest.skip("packaged model has no pose correctives (all_pbs is zero); run "
                    "python -m nimble_addon.build.correctives")
    if m.muscle_tets is None:
        pytest.skip("packaged model has no muscle tets")
    return m


@pytest.fixture(scope="module")
def poses(model):
    rng = np.random.default_rng(2024)
    rand = model.theta_to_pose_aa(rng.standard_normal((50, 30)))
    named = [model.pose_presets[n] for n in EXTREMES if n in model.pose_presets]
    assert len(named) >= 4, f"presets missing: {sorted(model.pose_presets)}"
    return np.concatenate([rand, np.stack(named)])


def _volumes(model, muscle_v):
    T = model.muscle_tets
    g = model.muscle_group[T[:, 0]]
    a, b, c, d = (muscle_v[..., T[:, k], :] for k in range(4))
    vol = np.einsum("...ij,...ij->...i", b - a, np.cross(c - a, d - a)) / 6.0
    return np.stack([vol[..., g == k].sum(-1) for k in range(int(g.max()) + 1)], -1)


def _posed(model, pose_aa, pbs=None, **kw):
    keep = model.all_pbs
    try:
        if pbs is not None:
            model.all_pbs = pbs
        return model.forward(pose_aa=pose_aa, **kw)
    finally:
        model.all_pbs = keep


def test_correctives_halve_muscle_volume_change(model, poses):
    nb, ns = model.bone_v_sep, model.skin_v_sep
    rest = _volumes(model, model.vert[nb:ns])
    lbs = _posed(model, poses, np.zeros_like(model.all_pbs)).muscle_v
    cor = _posed(model, poses).muscle_v
    dv_lbs = np.abs(100 * (_volumes(model, lbs) / rest - 1)).mean()
    dv_cor = np.abs(100 * (_volumes(model, cor) / rest - 1)).mean()
    assert dv_cor <= 0.5 * dv_lbs, (dv_cor, dv_lbs)
    assert dv_cor < 3.0, dv_cor


def test_handle_collision_leaves_no_skin_inside_muscle(model, poses):
    sm = model.skin_v_surface_mask
    out = _posed(model, poses, handle_collision=True)
    for b in range(len(poses)):
        inside = collision.points_in_tets(out.skin_v[b][sm], out.muscle_v[b], model.muscle_tets)
        assert not np.any(inside >= 0), f"pose {b}: {(inside >= 0).sum()} skin vertices inside"
    try:
        import gpytoolbox as gp
    except ImportError:
        return
    for b in range(0, len(poses), 5):  # an independent test: generalized winding numbers
        w = gp.fast_winding_number(out.skin_v[b][sm], out.muscle_v[b],
                                   model.muscle_f.astype(np.int32))
        assert not np.any(np.asarray(w) > 0.5), f"pose {b}"


def test_correctives_are_not_trivial_in_a_fist(model):
    fist = model.pose_presets["fist"]
    lbs = _posed(model, fist, np.zeros_like(model.all_pbs)).vertices[0]
    cor = _posed(model, fist).vertices[0]
    assert np.linalg.norm(cor - lbs, axis=1).max() > 0.5


def test_bones_have_no_correctives(model):
    assert not np.any(model.all_pbs[: model.bone_v_sep])


def test_report_has_held_out_figures(model):
    if not REPORT.is_file():
        pytest.skip("no build_report.json")
    rep = json.loads(REPORT.read_text()).get("pose_correctives", {})
    held = rep.get("held_out")
    assert held, "build_report.json: pose_correctives.held_out missing"
    for case in ("lbs", "lbs_correctives", "physics"):
        assert "muscle_volume_change_percent_mean_abs_per_group" in held[case]
        assert "skin_surface_inside_muscle_fraction_mean" in held[case]
        assert "bone_outside_envelope_fraction_mean" in held[case]
    for case in ("lbs", "lbs_correctives"):
        assert "vertex_error_vs_physics_mm_mean" in held[case]
        assert "vertex_error_vs_physics_mm_max" in held[case]
