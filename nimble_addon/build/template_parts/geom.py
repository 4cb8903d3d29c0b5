"""Small geometry helpers shared by the template builders (numpy/scipy/gpytoolbox)."""

import numpy as np

from ...mesh import vertex_normals


def signed_volume(V, F):
    """Volume enclosed by a closed triangle mesh (positive when outward-oriented)."""
    return float(np.einsum("ij,ij->i", V[F[:, 0]], np.cross(V[F[:, 1]], V[F[:, 2]])).sum() / 6.0)


def tet_volumes(V, T):
    """Signed volumes (T,) of tets; positive for the orientation (b-a)·((c-a)×(d-a)) > 0."""
    a, b, c, d = (V[T[:, k]] for k in range(4))
    return np.einsum("ij,ij->i", b - a, np.cross(c - a, d - a)) / 6.0


def tet_dihedral_angles(V, T):
    """All six dihedral angles (T, 6) in degrees."""
    P = V[T]  # (T, 4, 3)
    # face k is opposite vertex k; outward-ish normals
    faces = ((1, 2, 3), (0, 3, 2), (0, 1, 3), (0, 2, 1))
    N = []
    for i, j, k in faces:
        n = np.cross(P[:, j] - P[:, i], P[:, k] - P[:, i])
        N.append(n / (np.linalg.norm(n, axis=1, keepdims=True) + 1e-300))
    out = []
    for a in range(4):
        for b in range(a + 1, 4):
            c = np.clip(-np.einsum("ij,ij->i", N[a], N[b]), -1, 1)
            out.append(np.degrees(np.arccos(c)))
    return np.stack(out, 1)


def edge_manifold_report(F):
    """(closed, consistently_oriented): every undirected edge used by exactly two faces, and
    every directed edge exactly once."""
    E = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    _, cnt_dir = np.unique(E, axis=0, return_counts=True)
    _, cnt_und = np.unique(np.sort(E, axis=1), axis=0, return_counts=True)
    return bool(np.all(cnt_und == 2)), bool(np.all(cnt_dir == 1))


def components(F, n):
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    i = np.concatenate([F[:, 0], F[:, 1], F[:, 2]])
    j = np.concatenate([F[:, 1], F[:, 2], F[:, 0]])
    A = sp.coo_matrix((np.ones(len(i)), (i, j)), shape=(n, n))
    return connected_components(A, directed=False)[1]


def winding_number(P, V, F):
    """Generalized winding number of points P (n, 3) w.r.t. the triangle mesh (V, F)."""
    import gpytoolbox as gp

    return gp.fast_winding_number(
        np.asarray(P, float), np.asarray(V, float), np.asarray(F, np.int32)
    )


def inside(P, V, F):
    return winding_number(P, V, F) > 0.5


def signed_distance(P, V, F):
    """Signed distance (negative inside) to a closed mesh."""
    import gpytoolbox as gp

    d = np.sqrt(gp.squared_distance(np.asarray(P, float), V, F.astype(np.int32), use_cpp=True)[0])
    return np.where(inside(P, V, F), -d, d)


def closest_points(P, V, F):
    """(sqd (n,), face (n,), barycentric (n, 3)) of the closest points of P on (V, F)."""
    import gpytoolbox as gp

    sqd, idx, lmb = gp.squared_distance(np.asarray(P, float), np.asarray(V, float),
                                        np.asarray(F, np.int32), use_cpp=True)
    return sqd, np.asarray(idx, np.int64), lmb


def ray_hits(origins, dirs, V, F):
    """Distance along each ray (origins + t·dirs, unit dirs) to the first hit of (V, F); inf if
    none."""
    import gpytoolbox as gp

    t, _, _ = gp.ray_mesh_intersect(np.asarray(origins, float), np.asarray(dirs, float), V,
                                    F.astype(np.int32))
    t = np.asarray(t, float)
    t[~np.isfinite(t)] = np.inf
    return t


def orient_outward(V, F):
    return F if signed_volume(V, F) > 0 else F[:, ::-1].copy()


def tetrahedralize(V, F, minratio=1.6, mindihedral=12.0, maxvolume=-1.0):
    """Quality tet mesh of the closed surface (V, F), surface kept (tetgen -Y).

    Returns (nodes, tets) with the input vertices first and positively oriented tets.
    """
    import os
    import tempfile

    import tetgen

    tg = tetgen.TetGen(np.asarray(V, float), np.asarray(F, np.int32))
    cwd = os.getcwd()
    with tempfile.TemporaryDirectory() as tmp:  # tetgen writes _skipped.* files on failure
        os.chdir(tmp)
        try:
            nodes, tets = tg.tetrahedralize(
                nobisect=True,
                quality=True,
                minratio=minratio,
                mindihedral=mindihedral,
                maxvolume=maxvolume,
                quiet=True,
            )[:2]
        finally:
            os.chdir(cwd)
    nodes = np.asarray(nodes, float)
    tets = np.asarray(tets, np.int64)
    if not np.allclose(nodes[: len(V)], V):
        raise RuntimeError("tetgen reordered the surface vertices")
    vol = tet_volumes(nodes, tets)
    tets[vol < 0] = tets[vol < 0][:, [0, 2, 1, 3]]
    return nodes, tets


def remesh(V, F, h, iters=10):
    import gpytoolbox as gp

    V2, F2 = gp.remesh_botsch(np.asarray(V, float), np.asarray(F, np.int32), iters, float(h), True)
    return np.asarray(V2, float), np.asarray(F2, np.int64)


def improve_tets(V, T, fixed, threshold=15.0, rounds=12, seed=0, n_trials=16, surface_F=None,
                 surface_step=0.0):
    """Smart smoothing of the interior tet nodes (``fixed`` (n,) bool marks the surface) that
    belong to poor tets (minimum dihedral below ``threshold`` degrees): each is moved to the best of
    a few trial positions (towards the centroid of its neighbours, or seeded random nudges) when
    that raises
    the worst dihedral angle of its incident tets and keeps them positive. The surface nodes
    never move, unless ``surface_step`` > 0: then surface nodes of poor tets may also slide in
    their tangent plane (normals from ``surface_F``) by up to that distance in all. Returns V."""
    rng = np.random.default_rng(seed)
    V = V.copy()
    V0 = V.copy()
    incident = [[] for _ in range(len(V))]
    for t, tet in enumerate(T):
        for v in tet:
            incident[v].append(t)
    incident = [np.array(i, np.int64) for i in incident]
    for _ in range(rounds):
        q = tet_dihedral_angles(V, T).min(1)
        bad = np.where(q < threshold)[0]
        cand = np.unique(T[bad])
        if surface_step > 0:
            N = vertex_normals(V, surface_F)
        else:
            cand = cand[~fixed[cand]]
        if len(cand) == 0:
            break
        improved = False
        for v in cand:
            ts = incident[v]
            nb = np.unique(T[ts])
            nb = nb[nb != v]
            centroid = V[nb].mean(0)
            p0 = V[v].copy()
            best_q = tet_dihedral_angles(V, T[ts]).min()
            best_p = p0
            h = np.linalg.norm(V[nb] - p0, axis=1).mean()
            if fixed[v]:
                d = rng.normal(size=(n_trials, 3))
                d -= (d @ N[v])[:, None] * N[v]
                d *= surface_step / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
                trials = list(
                    V0[v] + d * rng.uniform(0.3, 1.0, size=(n_trials, 1))
                )  # total slide <= step
            else:
                trials = [p0 + step * (centroid - p0) for step in (1.0, 0.6, 0.3, 0.15)]
                trials += list(p0 + rng.normal(scale=0.15 * h, size=(n_trials, 3)))
            for trial in trials:
                V[v] = trial
                if tet_volumes(V, T[ts]).min() <= 0:
                    continue
                qv = tet_dihedral_angles(V, T[ts]).min()
                if qv > best_q + 1e-6:
                    best_q, best_p = qv, V[v].copy()
            V[v] = best_p
            improved |= not np.array_equal(best_p, p0)
        if not improved:
            break
    return V



def to_manifold(V, F):
    """A manifold3d solid from a closed triangle mesh (unused vertices dropped)."""
    import manifold3d

    used = np.unique(F)
    remap = -np.ones(len(V), np.int64)
    remap[used] = np.arange(len(used))
    mesh = manifold3d.Mesh(vert_properties=np.ascontiguousarray(V[used], dtype=np.float32),
                           tri_verts=np.ascontiguousarray(remap[F], dtype=np.uint32))
    return manifold3d.Manifold(mesh)


def pairwise_intersection_volumes(solids, others=None, tol=1e-3):
    """{(i, j): volume} of the pairwise intersections larger than tol (mm³) among ``solids``
    (i < j), or between ``solids`` and ``others``."""
    out = {}
    if others is None:
        for i in range(len(solids)):
            for j in range(i + 1, len(solids)):
                v = (solids[i] ^ solids[j]).volume()
                if v > tol:
                    out[(i, j)] = float(v)
    else:
        for i, a in enumerate(solids):
            for j, b in enumerate(others):
                v = (a ^ b).volume()
                if v > tol:
                    out[(i, j)] = float(v)
    return out
