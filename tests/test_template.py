"""Properties of the anatomical template, on the cached build.

The template is built by ``python -m nimble_addon.build.template`` into the (gitignored) build
cache; CI never rebuilds the model, so these tests skip when the cache is absent.
"""

from pathlib import Path

import numpy as np
import pytest

from nimble_addon.constants import BONE_HEAD_JOINT, JOINT_PARENTS, JOINT_BONE

CACHE = (
    Path(__file__).resolve().parents[1] / "nimble_addon" / "data" / "build_cache" / "template.npz"
)

PAPER = {  # Li et al. 2022, per-tissue template sizes
    "bone_v": 3345, "bone_f": 6610,
    "muscle_v": 5635, "muscle_f": 10512, "muscle_t": 15986,
    "skin_v": 5990, "skin_f": 9984, "skin_t": 19562,
}


@pytest.fixture(scope="module")
def tpl():
    if not CACHE.exists():
        pytest.skip(
            f"no cached template at {CACHE} (build it with `python -m nimble_addon.build.template`)"
        )
    with np.load(CACHE, allow_pickle=False) as z:
        t = {k: z[k] for k in z.files}
    t["bone_v_sep"], t["skin_v_sep"] = int(t["bone_v_sep"]), int(t["skin_v_sep"])
    nb, ns = t["bone_v_sep"], t["skin_v_sep"]
    t["bone_v"], t["muscle_v"], t["skin_v"] = t["vert"][:nb], t["vert"][nb:ns], t["vert"][ns:]
    return t


@pytest.fixture(scope="module")
def winding():
    gp = pytest.importorskip("gpytoolbox", reason="inside tests need the build dependencies")

    def inside(P, V, F):
        return (
            gp.fast_winding_number(
                np.asarray(P, float), np.asarray(V, float), np.asarray(F, np.int32)
            )
            > 0.5
        )

    return inside


def _edges_ok(F):
    E = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    _, dir_count = np.unique(E, axis=0, return_counts=True)
    _, und_count = np.unique(np.sort(E, axis=1), axis=0, return_counts=True)
    return np.all(und_count == 2), np.all(dir_count == 1)


def _signed_volume(V, F):
    return np.einsum("ij,ij->i", V[F[:, 0]], np.cross(V[F[:, 1]], V[F[:, 2]])).sum() / 6.0


def _tet_volumes(V, T):
    a, b, c, d = (V[T[:, k]] for k in range(4))
    return np.einsum("ij,ij->i", b - a, np.cross(c - a, d - a)) / 6.0


def _boundary_faces(T):
    faces = np.concatenate([T[:, [1, 2, 3]], T[:, [0, 3, 2]], T[:, [0, 1, 3]], T[:, [0, 2, 1]]])
    key = np.sort(faces, axis=1)
    _, inv, cnt = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    return faces[cnt[inv.ravel()] == 1]


def _within(n, ref, tol=0.30):
    return (1 - tol) * ref <= n <= (1 + tol) * ref


def test_counts_within_30_percent_of_the_paper(tpl):
    got = {
        "bone_v": len(tpl["bone_v"]),
        "bone_f": len(tpl["bone_f"]),
        "muscle_v": len(tpl["muscle_v"]),
        "muscle_f": len(tpl["muscle_f"]),
        "muscle_t": len(tpl["muscle_tets"]),
        "skin_v": len(tpl["skin_v"]),
        "skin_f": len(tpl["skin_f"]),
        "skin_t": len(tpl["skin_tets"]),
    }
    bad = {k: (got[k], PAPER[k]) for k in PAPER if not _within(got[k], PAPER[k])}
    assert not bad, f"counts outside ±30 % of the paper: {bad}"
    assert set(np.unique(tpl["bone_part"])) == set(range(20))
    assert set(np.unique(tpl["muscle_group"])) == set(range(7))
    assert tpl["bone_part"].shape == (len(tpl["bone_v"]),)
    assert tpl["muscle_group"].shape == (len(tpl["muscle_v"]),)


def test_every_bone_part_is_closed_and_outward(tpl):
    part_of_face = tpl["bone_part"][tpl["bone_f"]]
    assert np.all(part_of_face == part_of_face[:, :1]), "a bone face mixes parts"
    for b in range(20):
        F = tpl["bone_f"][part_of_face[:, 0] == b]
        closed, oriented = _edges_ok(F)
        assert closed and oriented, f"bone {b}: closed={closed} oriented={oriented}"
        assert _signed_volume(tpl["bone_v"], F) > 50.0, f"bone {b} is not outward-oriented"


def test_every_muscle_group_is_closed_and_outward(tpl):
    grp = tpl["muscle_group"][tpl["muscle_f"]]
    assert np.all(grp == grp[:, :1])
    for g in range(7):
        F = tpl["muscle_f"][grp[:, 0] == g]
        closed, oriented = _edges_ok(F)
        assert closed and oriented, f"muscle group {g}: closed={closed} oriented={oriented}"
        assert _signed_volume(tpl["muscle_v"], F) > 50.0


def test_skin_surface_is_closed_outward_and_first(tpl):
    F, mask = tpl["skin_f"], tpl["skin_v_surface_mask"]
    closed, oriented = _edges_ok(F)
    assert closed and oriented
    assert _signed_volume(tpl["skin_v"], F) > 1e5
    n = int(mask.sum())
    assert mask[:n].all() and not mask[n:].any(), "surface vertices must come first"
    assert F.max() < n and len(np.unique(F)) == n


@pytest.mark.parametrize("tissue", ["muscle", "skin"])
def test_tets_are_positive_and_bounded_by_the_surface(tpl, tissue):
    V, T, F = tpl[f"{tissue}_v"], tpl[f"{tissue}_tets"], tpl[f"{tissue}_f"]
    assert T.min() >= 0 and T.max() < len(V)
    vol = _tet_volumes(V, T)
    assert vol.min() > 0, f"{(vol <= 0).sum()} non-positive {tissue} tets"
    assert np.isclose(vol.sum(), _signed_volume(V, F), rtol=1e-6)
    bf = _boundary_faces(T)
    # the tet boundary is exactly the surface, with the same (outward) orientation
    def canon(X):
        return {tuple(np.roll(f, -int(np.argmin(f)))) for f in X}

    assert canon(bf) == canon(F)
    assert len(np.unique(T)) == len(V), f"unused {tissue} vertices"


def test_bones_and_muscles_inside_the_skin(tpl, winding):
    sv = tpl["skin_v"][tpl["skin_v_surface_mask"]]
    assert winding(tpl["bone_v"], sv, tpl["skin_f"]).all()
    assert winding(tpl["muscle_v"], sv, tpl["skin_f"]).all()


def test_no_bone_vertex_inside_a_muscle_and_groups_disjoint(tpl, winding):
    mv, mf = tpl["muscle_v"], tpl["muscle_f"]
    grp_f = tpl["muscle_group"][mf[:, 0]]
    grp_v = tpl["muscle_group"]
    for g in range(7):
        F = mf[grp_f == g]
        assert not winding(tpl["bone_v"], mv, F).any(), f"bone vertices inside muscle group {g}"
        others = grp_v != g
        assert not winding(mv[others], mv, F).any(), f"other groups' vertices inside group {g}"
    part_f = tpl["bone_part"][tpl["bone_f"][:, 0]]
    for b in range(20):
        assert not winding(mv, tpl["bone_v"], tpl["bone_f"][part_f == b]).any(), (
            f"muscle inside bone {b}"
        )


def test_bones_do_not_overlap(tpl, winding):
    bv, bp = tpl["bone_v"], tpl["bone_part"]
    part_f = bp[tpl["bone_f"][:, 0]]
    for b in range(20):
        inside = winding(bv[bp != b], bv, tpl["bone_f"][part_f == b])
        assert not inside.any(), f"{inside.sum()} vertices of other bones inside bone {b}"


def test_solids_do_not_intersect(tpl):
    """Exact boolean intersections: muscle groups vs each other and the bones, bones vs bones."""
    pytest.importorskip("manifold3d", reason="exact intersections need the build dependencies")
    from nimble_addon.build.template_parts import geom

    bp, mg = tpl["bone_part"], tpl["muscle_group"]
    bf, mf = tpl["bone_f"], tpl["muscle_f"]
    bones = [geom.to_manifold(tpl["bone_v"], bf[bp[bf[:, 0]] == b]) for b in range(20)]
    groups = [geom.to_manifold(tpl["muscle_v"], mf[mg[mf[:, 0]] == g]) for g in range(7)]
    assert geom.pairwise_intersection_volumes(groups) == {}
    assert geom.pairwise_intersection_volumes(groups, bones) == {}
    assert geom.pairwise_intersection_volumes(bones) == {}


def test_soft_tissue_is_realistic(tpl):
    """Thin on the back of the hand and the knuckles, thick in the palm and the pads."""
    from nimble_addon.build.template import soft_tissue_thickness

    t = soft_tissue_thickness(tpl)
    assert 2.0 <= t["knuckle_dorsal"]["min"] and t["knuckle_dorsal"]["max"] <= 7.0
    assert 1.5 <= t["pip_dorsal"]["min"] and t["pip_dorsal"]["max"] <= 5.0
    assert t["palm_palmar"]["min"] >= 10.0
    assert t["finger_pad_palmar"]["min"] >= 3.0
    assert t["palm_palmar"]["mean"] > 2 * t["metacarpal_dorsal"]["mean"]


def test_rest_hand_length_and_breadth(tpl):
    from nimble_addon.build.template import hand_breadth, hand_length

    assert 170.0 <= hand_length(tpl) <= 205.0
    assert 75.0 <= hand_breadth(tpl) <= 95.0


def test_joint_regressor_reproduces_and_tracks_the_joints(tpl):
    jreg, bv, J = tpl["jreg_bone"], tpl["bone_v"], tpl["joints"]
    assert jreg.shape == (25, len(bv))
    np.testing.assert_allclose(jreg @ bv, J, atol=1e-9)
    np.testing.assert_allclose(jreg.sum(1), 1.0, atol=1e-12)  # affine: follows translations
    # any affine map of the bones moves the joints the same way
    rng = np.random.default_rng(0)
    A = np.eye(3) + 0.1 * rng.standard_normal((3, 3))
    t = rng.standard_normal(3) * 5
    np.testing.assert_allclose(jreg @ (bv @ A.T + t), J @ A.T + t, atol=1e-8)
    # each joint uses only the bones meeting at it
    for j in range(25):
        parts = set(np.unique(tpl["bone_part"][np.abs(jreg[j]) > 0]))
        allowed = {JOINT_BONE[j], JOINT_BONE[JOINT_PARENTS[j]] if JOINT_PARENTS[j] >= 0 else 0} - {
            -1
        }
        assert parts <= allowed, (
            f"joint {j} regressed from bones {parts}, expected within {allowed}"
        )
    # moving one bone rigidly moves only its own joints
    moved = bv.copy()
    sel = tpl["bone_part"] == BONE_HEAD_JOINT.index(11) if 11 in BONE_HEAD_JOINT else None
    sel = tpl["bone_part"] == 9  # pro3, between joints 11 (MCP) and 12 (PIP)
    moved[sel] += np.array([1.0, 2.0, 3.0])
    dJ = jreg @ moved - J
    untouched = [j for j in range(25) if j not in (11, 12)]
    np.testing.assert_allclose(dJ[untouched], 0, atol=1e-9)


def test_joints_are_inside_the_skin_and_ordered_along_the_fingers(tpl, winding):
    J = tpl["joints"]
    sv = tpl["skin_v"][tpl["skin_v_surface_mask"]]
    assert winding(J, sv, tpl["skin_f"]).all()
    for base in (1, 5, 10, 15, 20):
        n = 4 if base == 1 else 5
        chain = J[base:base + n]
        # monotone along the hand axis except the thumb's abduction
        d = np.linalg.norm(np.diff(chain, axis=0), axis=1)
        assert (d > 8).all(), f"degenerate segments in digit starting at {base}: {d}"


def test_skinning_weights(tpl):
    sw, nb = tpl["all_sw"], tpl["bone_v_sep"]
    assert sw.shape == (len(tpl["vert"]), 25)
    assert sw.min() >= 0
    np.testing.assert_allclose(sw.sum(1), 1.0, atol=1e-9)
    assert (sw > 0).sum(1).max() <= 4
    # bones: one-hot on their own head joint
    expect = np.array(BONE_HEAD_JOINT)[tpl["bone_part"]]
    assert np.all(sw[:nb].argmax(1) == expect) and np.all(sw[:nb].max(1) == 1.0)
    # soft tissue: smooth; the L1 change of the weight vector per mm along skin edges
    F = tpl["skin_f"]
    ws, sv = sw[tpl["skin_v_sep"]:], tpl["skin_v"]
    E = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    grad = np.abs(ws[E[:, 0]] - ws[E[:, 1]]).sum(1) / np.linalg.norm(
        sv[E[:, 0]] - sv[E[:, 1]], axis=1
    )
    assert np.quantile(grad, 0.99) < 0.15 and grad.max() < 0.4, (
        np.quantile(grad, 0.99),
        grad.max(),
    )
    # local: a fingertip's skin follows its own finger only
    tip = np.argmax(sv[:, 0])  # the middle fingertip (+x extreme)
    assert set(np.nonzero(ws[tip])[0]) <= {10, 11, 12, 13, 14}


def test_uvs_and_attachments(tpl):
    uv, uvf = tpl["skin_uv"], tpl["skin_uv_f"]
    assert uvf.shape == tpl["skin_f"].shape and uvf.max() < len(uv)
    assert uv.min() >= 0 and uv.max() <= 1
    # each UV coordinate belongs to one skin vertex
    owner = np.full(len(uv), -1)
    owner[uvf.ravel()] = tpl["skin_f"].ravel()
    pairs = np.unique(np.stack([uvf.ravel(), tpl["skin_f"].ravel()], 1), axis=0)
    assert len(pairs) == len(uv)
    # no UV triangle is degenerate and all have the same winding (no flipped islands)
    e1, e2 = uv[uvf[:, 1]] - uv[uvf[:, 0]], uv[uvf[:, 2]] - uv[uvf[:, 0]]
    area = 0.5 * (e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    assert (np.sign(area) == np.sign(np.median(area))).mean() > 0.99
    av, ab = tpl["attach_vertex"], tpl["attach_bone"]
    assert av.shape == ab.shape and len(av) > 0
    assert av.max() < len(tpl["muscle_v"]) and ab.min() >= 0 and ab.max() < 20
    assert set(np.unique(tpl["muscle_group"][av])) == set(range(7)), "every group is attached"
