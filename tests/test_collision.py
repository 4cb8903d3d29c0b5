"""Run-time collision handling (``nimble_addon.collision``) on small synthetic meshes."""

from types import SimpleNamespace

import numpy as np
import pytest

from nimble_addon import collision

_CUBE_TETS = np.array([[0, 1, 3, 7], [0, 3, 2, 7], [0, 2, 6, 7],
                       [0, 6, 4, 7], [0, 4, 5, 7], [0, 5, 1, 7]])


def block(n=4, size=20.0, origin=(-10.0, -10.0, -10.0)):
    """Tet grid of a cube (mm): (X, T, outward boundary faces)."""
    g = np.stack(np.meshgrid(*(np.arange(n + 1),) * 3, indexing="ij"), -1).reshape(-1, 3)
    X = g * (size / n) + np.asarray(origin)

    def vid(i, j, k):
        return (i * (n + 1) + j) * (n + 1) + k

    T = []
    for i in range(n):
        for j in range(n):
            for k in range(n):
                c = [vid(i + (q & 1), j + ((q >> 1) & 1), k + ((q >> 2) & 1)) for q in range(8)]
                T += [[c[a] for a in t] for t in _CUBE_TETS]
    T = np.array(T)
    # orient tets positively, then boundary faces = faces used once, outward
    a, b, c, d = (X[T[:, i]] for i in range(4))
    neg = np.einsum("ij,ij->i", b - a, np.cross(c - a, d - a)) < 0
    T[neg] = T[neg][:, [0, 2, 1, 3]]
    faces = np.concatenate([T[:, [1, 2, 3]], T[:, [0, 3, 2]], T[:, [0, 1, 3]], T[:, [0, 2, 1]]])
    key = np.sort(faces, axis=1)
    _, inv, cnt = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    F = faces[cnt[inv.ravel()] == 1]
    return X, T, F


def sphere(radius=25.0, n=40):
    """A UV sphere (vertices (m, 3), outward faces)."""
    th = np.linspace(0, np.pi, n)[1:-1]
    ph = np.linspace(0, 2 * np.pi, 2 * n, endpoint=False)
    V = [[0, 0, radius]] + [[radius * np.sin(t) * np.cos(p), radius * np.sin(t) * np.sin(p),
                             radius * np.cos(t)] for t in th for p in ph] + [[0, 0, -radius]]
    V = np.array(V)
    m = len(ph)
    F = [[0, 1 + j, 1 + (j + 1) % m] for j in range(m)]
    for i in range(len(th) - 1):
        for j in range(m):
            a, b = 1 + i * m + j, 1 + i * m + (j + 1) % m
            F += [[a, a + m, b], [b, a + m, b + m]]
    last = 1 + (len(th) - 1) * m
    F += [[last + j, len(V) - 1, last + (j + 1) % m] for j in range(m)]
    F = np.array(F)
    c = V[F].mean(1)
    nrm = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    flip = np.einsum("ij,ij->i", nrm, c) < 0
    F[flip] = F[flip][:, ::-1]
    return V, F


def toy(dent=18.0):
    """A cube 'muscle' (20 mm) inside a sphere 'skin' (r = 25 mm) dented into the cube."""
    X, T, MF = block()
    S, SF = sphere()
    S = S.copy()
    # dent: skin vertices near +x are pulled inwards to x = 25 - dent (inside the cube)
    near = S[:, 0] > 22.0
    S[near, 0] = np.minimum(S[near, 0], 25.0 - dent + 0.2 * (S[near, 0] - 22.0))
    model = SimpleNamespace(
        bone_v_sep=0,
        skin_v_sep=len(X),
        skin_v_surface_mask=np.ones(len(S), bool),
        skin_f=SF,
        muscle_tets=T,
        muscle_group=np.zeros(len(X), np.int64),
        muscle_f=MF,
    )
    return model, X, S


def test_points_in_tets_of_the_cube():
    X, T, _ = block()
    P = np.array([[0, 0, 0], [9.9, 9.9, -9.9], [10.1, 0, 0], [0, -11, 0], [3, 4, -5.0]])
    inside = collision.points_in_tets(P, X, T) >= 0
    assert inside.tolist() == [True, True, False, False, True]


def test_resolve_pushes_skin_out_by_the_clearance_smoothly():
    model, X, S = toy()
    before = collision.points_in_tets(S, X, model.muscle_tets) >= 0
    assert before.sum() > 3
    new, info = collision.resolve_skin_muscle(S, X, model, clearance=2.0)
    assert info["n_inside"] == before.sum() and info["n_inside_after"] == 0
    assert not np.any(collision.points_in_tets(new, X, model.muscle_tets) >= 0)
    # the offending vertices are now at least 2 mm outside the cube (|p|∞ = 10 mm): each
    # leaves through its nearest face
    out_dist = np.linalg.norm(np.maximum(np.abs(new[before]) - 10.0, 0.0), axis=1)
    assert out_dist.min() >= 2.0 - 1e-6
    moved = np.linalg.norm(new - S, axis=1)
    # neighbours follow (smooth fall-off), far vertices stay
    e = np.concatenate([model.skin_f[:, [0, 1]], model.skin_f[:, [1, 2]]])
    ring1 = np.setdiff1d(np.unique(e[np.isin(e, np.flatnonzero(before)).any(1)]),
                         np.flatnonzero(before))
    assert np.all(moved[ring1] > 0) and moved[ring1].max() < moved[before].max()
    assert np.all(moved[S[:, 0] < 0] == 0)


def test_nothing_to_do_leaves_the_skin_unchanged():
    model, X, S = toy(dent=0.0)
    new, info = collision.resolve_skin_muscle(S, X, model)
    assert info["n_inside"] == 0 and np.array_equal(new, S)


def test_batch_wrapper():
    model, X, S = toy()
    out = collision.handle_collision_batch(np.stack([S, S]), np.stack([X, X]), model)
    assert out.shape == (2,) + S.shape
    assert np.allclose(out[0], out[1])


def test_closest_point_regions():
    a, b, c = np.zeros((1, 3)), np.array([[1.0, 0, 0]]), np.array([[0, 1.0, 0]])
    for p, q_ref in (([0.2, 0.2, 1.0], [0.2, 0.2, 0]), ([-1, -1, 0.0], [0, 0, 0]),
                     ([2, -1, 0.0], [1, 0, 0]), ([1, 1, 0.0], [0.5, 0.5, 0]),
                     ([0.5, -1, 0.0], [0.5, 0, 0])):
        q, _ = collision.closest_point_on_triangles(np.array([p], float), a, b, c)
        assert np.allclose(q[0], q_ref)


@pytest.mark.parametrize("rings", [0, 4])
def test_rings_parameter(rings):
    model, X, S = toy()
    new, _ = collision.resolve_skin_muscle(S, X, model, rings=rings)
    moved = np.linalg.norm(new - S, axis=1) > 0
    inside0 = collision.points_in_tets(S, X, model.muscle_tets) >= 0
    if rings == 0:
        assert np.array_equal(moved, inside0)
    else:
        assert moved.sum() > inside0.sum()
