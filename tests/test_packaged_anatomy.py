"""The packaged model's anatomy, with numpy only, so CI checks the
shipped data itself (tests/test_template.py checks the build cache, which CI does not have).

- every bone part and muscle group is a closed, consistently oriented, outward surface;
- every tet has positive volume and the tets fill their tissue's surface;
- all bone and muscle vertices are inside the skin, and no bone vertex is inside a muscle
  (generalized winding numbers, ``nimble_addon.wrinkle_weights.winding_numbers``).
"""

import numpy as np
import pytest

from nimble_addon import PACKAGED_MODEL_PATH
from nimble_addon.wrinkle_weights import winding_numbers  # tested in tests/test_wrinkles.py

if not PACKAGED_MODEL_PATH.is_file():
    pytest.skip(f"the packaged model is not built ({PACKAGED_MODEL_PATH} missing; run "
                "`python -m nimble_addon.build`)", allow_module_level=True)


def _closed_and_oriented(F):
    E = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    _, directed = np.unique(E, axis=0, return_counts=True)
    _, undirected = np.unique(np.sort(E, axis=1), axis=0, return_counts=True)
    return bool(np.all(undirected == 2)), bool(np.all(directed == 1))


def _signed_volume(V, F):
    return float(np.einsum("ij,ij->i", V[F[:, 0]], np.cross(V[F[:, 1]], V[F[:, 2]])).sum() / 6)


def _tet_volumes(V, T):
    a, b, c, d = (V[T[:, k]] for k in range(4))
    return np.einsum("ij,ij->i", b - a, np.cross(c - a, d - a)) / 6.0


def _faces_of(F, vertex_label, label):
    """The faces whose vertices all carry ``label``."""
    return F[np.all(vertex_label[F] == label, axis=1)]


def test_every_part_and_group_is_a_closed_outward_surface(model):
    sl = model.tissue_slices
    surfaces = [("skin", model.vert[sl["skin"]], model.skin_f)]
    bone_v, muscle_v = model.vert[sl["bone"]], model.vert[sl["muscle"]]
    for p in range(20):
        surfaces.append((f"bone part {p}", bone_v, _faces_of(model.bone_f, model.bone_part, p)))
    for g in range(7):
        surfaces.append((f"muscle group {g}", muscle_v,
                         _faces_of(model.muscle_f, model.muscle_group, g)))
    n_bone = sum(len(f) for name, _, f in surfaces if name.startswith("bone"))
    n_muscle = sum(len(f) for name, _, f in surfaces if name.startswith("muscle"))
    assert n_bone == len(model.bone_f) and n_muscle == len(model.muscle_f), \
        "a face spans two parts or groups"
    for name, V, F in surfaces:
        assert len(F) > 0, name
        closed, oriented = _closed_and_oriented(F)
        assert closed and oriented, f"{name}: closed={closed} oriented={oriented}"
        assert _signed_volume(V, F) > 0, f"{name}: faces point inwards"


@pytest.mark.parametrize("tissue", ["muscle", "skin"])
def test_tets_are_positive_and_fill_the_surface(model, tissue):
    V = model.vert[model.tissue_slices[tissue]]
    T = model.muscle_tets if tissue == "muscle" else model.skin_tets
    F = model.muscle_f if tissue == "muscle" else model.skin_f
    vol = _tet_volumes(V, T)
    assert vol.min() > 0, f"{tissue}: {int((vol <= 0).sum())} tets with non-positive volume"
    np.testing.assert_allclose(vol.sum(), _signed_volume(V, F), rtol=1e-3)


def test_bones_and_muscles_inside_the_skin_and_no_bone_inside_a_muscle(model):
    sl = model.tissue_slices
    skin_v = model.vert[sl["skin"]]
    bone_v, muscle_v = model.vert[sl["bone"]], model.vert[sl["muscle"]]
    w_bone = winding_numbers(bone_v, skin_v, model.skin_f)
    w_muscle = winding_numbers(muscle_v, skin_v, model.skin_f)
    assert np.all(w_bone > 0.5), f"{int((w_bone <= 0.5).sum())} bone vertices outside the skin"
    assert np.all(w_muscle > 0.5), \
        f"{int((w_muscle <= 0.5).sum())} muscle vertices outside the skin"
    w = winding_numbers(bone_v, muscle_v, model.muscle_f)
    assert np.all(w < 0.5), f"{int((w >= 0.5).sum())} bone vertices inside a muscle"
