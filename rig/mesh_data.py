"""Mesh data of the rig's objects: a triangle mesh from arrays, vertex groups from weights."""

import numpy as np

import bpy

from ..nimble_addon.constants import BONE_NAMES, N_BONES


def make_mesh(name, co, faces):
    """A new mesh ``name`` with vertices ``co`` (n, 3) and triangles ``faces`` (F, 3)."""
    me = bpy.data.meshes.new(name)
    me.vertices.add(len(co))
    me.vertices.foreach_set("co", np.asarray(co, dtype=np.float32).ravel())
    nf = len(faces)
    if nf:
        me.loops.add(3 * nf)
        me.loops.foreach_set("vertex_index", np.asarray(faces, dtype=np.int32).ravel())
        me.polygons.add(nf)
        me.polygons.foreach_set("loop_start", np.arange(0, 3 * nf, 3, dtype=np.int32))
    me.update(calc_edges=True)
    return me


def vertex_groups(obj, weights, names=BONE_NAMES):
    """One vertex group per bone (``names``) from (n, 20) weights (zeros left out)."""
    groups = [obj.vertex_groups.new(name=b) for b in names]
    rows, cols = np.nonzero(weights > 0)
    vals = weights[rows, cols]
    for b in range(N_BONES):
        sel = cols == b
        idx, w = rows[sel], vals[sel]
        vg = groups[b]
        # group identical weights (rigid parts have many 1.0s) to cut the number of calls
        uniq, inv = np.unique(w, return_inverse=True)
        if len(uniq) < 0.5 * len(w):
            for u, val in enumerate(uniq):
                vg.add(idx[inv == u].tolist(), float(val), "REPLACE")
        else:
            for i, val in zip(idx.tolist(), w.tolist()):
                vg.add([i], val, "REPLACE")
