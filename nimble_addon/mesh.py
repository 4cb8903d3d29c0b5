"""Triangle-mesh maths shared by the rig, the render scene and the build tools (numpy only).

Shapes: V vertices, F faces; ``co`` (V, 3) coordinates, ``faces`` (F, 3) vertex indices.
"""

import numpy as np


def connected_components(n, faces):
    """Component label (n,) of each of n vertices joined by ``faces`` (F, k), numbered 0..c-1
    in order of their smallest vertex."""
    labels = np.arange(n)
    if len(faces) == 0:
        return labels
    f = np.asarray(faces)
    for _ in range(10000):
        m = labels[f].min(axis=1)
        new = labels.copy()
        np.minimum.at(new, f.ravel(), np.repeat(m, f.shape[1]))
        new = new[new]
        if np.array_equal(new, labels):
            break
        labels = new
    _, inverse = np.unique(labels, return_inverse=True)
    return inverse


def outward_faces(co, faces):
    """Faces (F, 3) with each closed part wound so its normals point outward.

    A connected component is flipped when it is closed (every edge shared by two faces), its
    signed volume is negative, and it is not a cavity (its bounding box does not lie inside
    another component's). Returns (faces, flipped (F,) bool)."""
    faces = np.asarray(faces, dtype=np.int64)
    flipped = np.zeros(len(faces), dtype=bool)
    if len(faces) == 0:
        return faces, flipped
    comp = connected_components(len(co), faces)[faces[:, 0]]
    p = co - co.mean(axis=0)  # (signed volume of a closed part does not depend on the origin)
    a, b, c = p[faces[:, 0]], p[faces[:, 1]], p[faces[:, 2]]
    vol = np.bincount(comp, weights=np.einsum("ij,ij->i", a, np.cross(b, c)))
    n_comp = len(vol)
    # closed: each undirected edge appears exactly twice within the component
    edges = np.sort(np.stack([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]], 1), axis=2)
    e = edges.reshape(-1, 2)
    _, inv, counts = np.unique(e, axis=0, return_inverse=True, return_counts=True)
    open_edge = (counts != 2)[inv.reshape(-1)].reshape(-1, 3).any(axis=1)
    closed = np.bincount(comp, weights=open_edge, minlength=n_comp) == 0
    lo = np.full((n_comp, 3), np.inf)
    hi = np.full((n_comp, 3), -np.inf)
    comp3, pts = np.repeat(comp, 3), co[faces.reshape(-1)]
    np.minimum.at(lo, comp3, pts)
    np.maximum.at(hi, comp3, pts)
    for k in np.flatnonzero(closed & (vol < 0)):
        inside_other = np.any(np.all(lo <= lo[k], axis=1) & np.all(hi >= hi[k], axis=1)
                              & (np.arange(n_comp) != k))
        if not inside_other:
            flipped |= comp == k
    out = faces.copy()
    out[flipped] = out[flipped][:, ::-1]
    return out, flipped


def face_keys(faces, n):
    """(F,) int64: one number per face (F, k) of a mesh of n vertices, equal for two faces
    only when they have the same corners in the same order (n ** k must fit in int64)."""
    keys = np.zeros(len(faces), dtype=np.int64)
    for col in np.asarray(faces, dtype=np.int64).T:
        keys = keys * n + col
    return keys


def edge_keys(edges, n):
    """(E,) int64: one number per undirected edge (E, 2) of a mesh of n vertices."""
    return face_keys(np.sort(np.asarray(edges, dtype=np.int64).reshape(-1, 2), axis=1), n)


def positions_in(keys, reference):
    """(M,) the position of each of ``keys`` (M,) in ``reference`` (R,) of distinct values,
    ``R`` where it is not there."""
    reference = np.asarray(reference)
    if not len(reference):
        return np.zeros(len(keys), dtype=np.int64)
    order = np.argsort(reference)
    pos = np.clip(np.searchsorted(reference[order], keys), 0, len(reference) - 1)
    return np.where(reference[order][pos] == keys, order[pos], len(reference))


def planar_uv(points):
    """A planar UV projection (N, 2) of points (N, 3) onto their two widest axes (for models
    without UVs, e.g. the toy model)."""
    p = np.asarray(points, dtype=np.float64)
    ext = np.ptp(p, axis=0)
    a, b = np.argsort(ext)[::-1][:2]
    lo = p.min(axis=0)
    return np.stack([(p[:, a] - lo[a]) / max(ext[a], 1e-9),
                     (p[:, b] - lo[b]) / max(ext[b], 1e-9)], axis=-1)


def edges_of(faces):
    """Unique undirected edges (E, 2) of triangles (F, 3)."""
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    e.sort(axis=1)
    return np.unique(e, axis=0)


def neighbour_mean(values, edges, n):
    """Mean of the neighbours' values (vertices without neighbours keep their own value).

    values: (n, ...) -> (n, ...)."""
    vals = np.asarray(values, dtype=np.float64)
    flat = vals.reshape(n, -1)
    acc = np.zeros_like(flat)
    np.add.at(acc, edges[:, 0], flat[edges[:, 1]])
    np.add.at(acc, edges[:, 1], flat[edges[:, 0]])
    deg = np.bincount(edges.ravel(), minlength=n).astype(np.float64)
    out = flat.copy()
    has = deg > 0
    out[has] = acc[has] / deg[has, None]
    return out.reshape(vals.shape)


def taubin_smooth(v, faces, iterations=30, lam=0.5, mu=-0.53):
    """Taubin λ|μ smoothing of a surface (removes folds and noise, keeps the overall shape
    without the shrinking plain Laplacian smoothing has). v: (N, 3), faces: (F, 3) -> (N, 3)."""
    v = np.asarray(v, dtype=np.float64)
    n = len(v)
    edges = edges_of(faces)
    out = v.copy()
    for _ in range(int(iterations)):
        out = out + lam * (neighbour_mean(out, edges, n) - out)
        out = out + mu * (neighbour_mean(out, edges, n) - out)
    return out


def vertex_normals(v, faces):
    """Area-weighted unit vertex normals (N, 3) (zero for vertices in no face)."""
    v = np.asarray(v, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    vn = np.zeros_like(v)
    for k in range(3):
        np.add.at(vn, f[:, k], fn)
    norm = np.linalg.norm(vn, axis=1, keepdims=True)
    return np.divide(vn, norm, out=np.zeros_like(vn), where=norm > 0)
