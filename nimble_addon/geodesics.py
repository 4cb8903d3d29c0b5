"""Geodesic distances along a triangle mesh's edges (Dijkstra), up to a cut-off.

``save_official`` writes these for the skin (``skin_v_gd``): the authors' collision handling
turns them into soft weights and ignores every distance above 30 mm, so only the
neighbourhood within the cut-off is searched and farther pairs are +inf.
"""

import heapq

import numpy as np


def edge_graph(vertices, faces):
    """Undirected edge graph of a triangle mesh: (neighbours, lengths), per vertex a list of
    neighbour indices and a list of the matching edge lengths (mm)."""
    faces = np.asarray(faces, dtype=np.int64)
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    edges = np.unique(np.sort(edges, axis=1), axis=0)
    lengths = np.linalg.norm(vertices[edges[:, 0]] - vertices[edges[:, 1]], axis=1)
    n = vertices.shape[0]
    neighbours = [[] for _ in range(n)]
    weights = [[] for _ in range(n)]
    for (a, b), w in zip(edges.tolist(), lengths.tolist()):
        neighbours[a].append(b)
        weights[a].append(w)
        neighbours[b].append(a)
        weights[b].append(w)
    return neighbours, weights


def surface_geodesics(vertices, faces, cutoff=30.0, dtype=np.float32):
    """vertices: (N, 3) mm; faces: (F, 3) -> (N, N) distances along the edges, 0 on the
    diagonal, +inf where the distance exceeds ``cutoff`` (and for vertices on no face).

    One bounded Dijkstra per vertex: the cost grows with N times the number of vertices
    within the cut-off, not with N².
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    n = vertices.shape[0]
    neighbours, weights = edge_graph(vertices, faces)
    out = np.full((n, n), np.inf, dtype=dtype)
    push, pop = heapq.heappush, heapq.heappop
    for source in range(n):
        best = {source: 0.0}
        heap = [(0.0, source)]
        done = set()
        while heap:
            d, v = pop(heap)
            if v in done:
                continue
            done.add(v)
            for u, w in zip(neighbours[v], weights[v]):
                nd = d + w
                if nd <= cutoff and nd < best.get(u, np.inf):
                    best[u] = nd
                    push(heap, (nd, u))
        idx = np.fromiter(best.keys(), dtype=np.int64, count=len(best))
        out[source, idx] = np.fromiter(best.values(), dtype=np.float64, count=len(best))
    return out
