"""Signed point-surface distances for contact detection (build time; gpytoolbox AABB tree).

The closest point comes from ``gpytoolbox.squared_distance``; the inside/outside sign uses the
angle-weighted pseudo-normal of the closest feature (face, edge or vertex; Bærentzen & Aanæs
2005), exact for closed, consistently oriented meshes. Open meshes (the per-finger skin
pieces used for self-contact) use the single face normal on boundary edges.
"""

import numpy as np


def closest(P, V, F):
    """(dist (n,), face (n,), barycentric (n, 3)) of the closest points of P on (V, F)."""
    import gpytoolbox as gp

    sqd, idx, lmb = gp.squared_distance(np.asarray(P, float), np.asarray(V, float),
                                        np.asarray(F, np.int32), use_cpp=True)
    return np.sqrt(np.maximum(sqd, 0)), np.asarray(idx, np.int64), np.asarray(lmb, float)


class Surface:
    """Topology of a triangle mesh (F (m, 3) indexing some vertex array) for pseudo-normals."""

    def __init__(self, F):
        F = np.asarray(F, np.int64)
        self.F = F
        # edge opposite corner a of face f: (F[f, a+1], F[f, a+2])
        e = np.stack([F[:, [1, 2]], F[:, [2, 0]], F[:, [0, 1]]], axis=1).reshape(-1, 2)
        key = np.sort(e, axis=1)
        uniq, inv = np.unique(key, axis=0, return_inverse=True)
        inv = inv.ravel()
        self.face_edge = inv.reshape(-1, 3)
        owner = np.repeat(np.arange(len(F)), 3)
        ef = np.full((len(uniq), 2), -1, np.int64)
        order = np.argsort(inv, kind="stable")
        first = np.ones(len(order), bool)
        first[1:] = inv[order][1:] != inv[order][:-1]
        ef[inv[order][first], 0] = owner[order][first]
        ef[inv[order][~first], 1] = owner[order][~first]
        ef[ef[:, 1] < 0, 1] = ef[ef[:, 1] < 0, 0]
        self.edge_faces = ef

    def normals(self, V):
        """(face normals (m, 3) unit, vertex pseudo-normals (nV, 3) unit) for positions V."""
        F = self.F
        a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
        n = np.cross(b - a, c - a)
        n /= np.linalg.norm(n, axis=1, keepdims=True) + 1e-300
        vn = np.zeros((V.shape[0], 3))
        for k, (p, q, r) in enumerate(((a, b, c), (b, c, a), (c, a, b))):
            u, w = q - p, r - p
            cosang = np.einsum("ij,ij->i", u, w) / (np.linalg.norm(u, axis=1)
                                                    * np.linalg.norm(w, axis=1) + 1e-300)
            ang = np.arccos(np.clip(cosang, -1, 1))
            for c_ in range(3):
                vn[:, c_] += np.bincount(F[:, k], weights=ang * n[:, c_], minlength=V.shape[0])
        vn /= np.linalg.norm(vn, axis=1, keepdims=True) + 1e-300
        return n, vn

    def signed(self, P, V, eps=1e-6):
        """Signed distances of P to the surface on V. Returns (sd (n,), face (n,),
        bary (n, 3), q (n, 3) closest points, normal (n, 3) unit outward contact normals)."""
        dist, fi, lmb = closest(P, V, self.F)
        fn, vn = self.normals(V)
        tri = self.F[fi]
        q = np.einsum("nk,nkc->nc", lmb, V[tri])
        pn = fn[fi].copy()
        small = lmb < eps
        nz = small.sum(1)
        # edge: exactly one barycentric is zero -> edge opposite that corner
        e_rows = np.flatnonzero(nz == 1)
        if len(e_rows):
            corner = np.argmax(small[e_rows], axis=1)
            edge = self.face_edge[fi[e_rows], corner]
            f2 = self.edge_faces[edge]
            en = fn[f2[:, 0]] + fn[f2[:, 1]]
            pn[e_rows] = en / (np.linalg.norm(en, axis=1, keepdims=True) + 1e-300)
        v_rows = np.flatnonzero(nz >= 2)
        if len(v_rows):
            corner = np.argmax(lmb[v_rows], axis=1)
            pn[v_rows] = vn[tri[v_rows, corner]]
        d = P - q
        sgn = np.where(np.einsum("nc,nc->n", d, pn) < 0, -1.0, 1.0)
        sd = sgn * dist
        normal = np.where(
            (dist > 1e-4)[:, None], sgn[:, None] * d / np.maximum(dist, 1e-300)[:, None], fn[fi]
        )
        return sd, fi, lmb, q, normal


def winding_numbers(P, V, F):
    """Generalized winding numbers of points P w.r.t. (V, F) (gpytoolbox, fast)."""
    import gpytoolbox as gp

    return np.asarray(gp.fast_winding_number(np.asarray(P, float), np.asarray(V, float),
                                             np.asarray(F, np.int32)), float)
