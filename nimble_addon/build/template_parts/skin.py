"""Skin template: the webxr generic right hand, scaled, smoothed, remeshed, UV-transferred and
tetrahedralized."""

import numpy as np

from . import geom, source

#: Source joint -> anatomical region, for measuring the breadth without the thumb.
THUMB_JOINTS = (1, 2, 3, 4)


def _weld(P, F, eps=1e-7):
    import gpytoolbox as gp

    Vw, _, svj, Fw = gp.remove_duplicate_vertices(P, faces=F, epsilon=eps)
    return np.asarray(Vw, float), np.asarray(Fw, np.int64), np.asarray(svj, np.int64)


def breadth_at_mcp(V, joints, thumb_mask, slab=4.0):
    """Palm breadth across the skin at the metacarpal heads (MCP joints 6, 11, 16, 21), measured
    along z (across the hand) in a slab of the hand's long axis, thumb vertices excluded."""
    # the MCP line is oblique: take the radial side at the index MCP, the ulnar at the little one
    sel_r = (~thumb_mask) & (np.abs(V[:, 0] - joints[6, 0]) < slab)
    sel_u = (~thumb_mask) & (np.abs(V[:, 0] - joints[21, 0]) < slab)
    return float(V[sel_u, 2].max() - V[sel_r, 2].min())


def hand_length(V):
    """Wrist joint (origin) to the extreme of the middle fingertip along the hand axis (+x)."""
    return float(V[:, 0].max())


def build_skin(
    cache_dir, target_length=185.0, target_breadth=85.0, edge=3.0, tet_quality=(2.0, 10.0), seed=0
):
    """Returns dict: V (n, 3) skin tet nodes (surface first), F (m, 3) outward surface faces,
    T (t, 4) positive tets, n_surface, uv (k, 2), uv_f (m, 3), src_joints (25, 3) the webxr
    joints in the model frame, src_joint_rot (25, 3, 3), thumb_mask (n_surface,), scale info."""
    import gpytoolbox as gp

    src = source.load_source_hand(cache_dir)
    P, F, UV = src["positions"], src["faces"], src["uv"]
    J = src["joints"]
    Vw, Fw, svj = _weld(P, F)
    dom_w = np.zeros(len(Vw), np.int64)
    dom_w[svj] = src["dominant_joint"]

    # model frame, mm; uniform scale to the target length, then a breadth scale across the hand
    Mw = source.to_model_frame(Vw, J[0], 1000.0)
    Jm = source.to_model_frame(J, J[0], 1000.0)
    thumb_w = np.isin(dom_w, THUMB_JOINTS)
    s_len = target_length / hand_length(Mw)
    b0 = breadth_at_mcp(Mw * s_len, Jm * s_len, thumb_w)
    s_z = target_breadth / b0
    S = np.diag([s_len, s_len, s_len * s_z])
    Mw, Jm = Mw @ S, Jm @ S
    Morig = source.to_model_frame(P, J[0], 1000.0) @ S
    rot = np.einsum("ij,njk->nik", source.SOURCE_TO_MODEL_ROT, src["joint_rot"])

    # smooth (two loop subdivisions of the low-poly source), then isotropic remesh
    Vs, Fs = gp.subdivide(Mw, Fw.astype(np.int32), method="loop", iters=2)
    Vs, Fs = np.asarray(Vs, float), np.asarray(Fs, np.int64)
    Vr, Fr = geom.remesh(Vs, Fs, edge, iters=12)
    Fr = geom.orient_outward(Vr, Fr)
    # length is measured on the final surface: rescale isotropically to hit the target exactly
    k = target_length / hand_length(Vr)
    Vr, Jm, Morig, Mw = Vr * k, Jm * k, Morig * k, Mw * k

    # region (thumb) label from the source's dominant joint, by nearest welded source vertex
    _, fi, lmb = geom.closest_points(Vr, Mw, Fw)
    corner = Fw[fi, np.argmax(lmb, 1)]
    thumb = thumb_w[corner]

    uv, uv_f = transfer_uv(Vr, Fr, Morig, F, UV)
    # the artist skinning weights, interpolated at the closest source point
    _, fo, lo = geom.closest_points(Vr, Morig, F)
    weights = np.einsum("nk,nkj->nj", lo, src["weights"][F[fo]])

    nodes, T = geom.tetrahedralize(Vr, Fr, *tet_quality)
    fixed = np.arange(len(nodes)) < len(Vr)
    nodes = geom.improve_tets(nodes, T, fixed, threshold=12.0, seed=seed)
    return dict(V=nodes, F=Fr, T=T, n_surface=len(Vr), uv=uv, uv_f=uv_f, src_joints=Jm,
                src_joint_rot=rot, thumb_mask=thumb, scale=(s_len * k, s_z),
                surface_weights=weights)


def transfer_uv(V, F, Psrc, Fsrc, UVsrc):
    """Per-corner UVs for (V, F) from the source mesh (Psrc, Fsrc) with per-vertex UVs (glTF
    convention), by closest-point barycentric transfer within one UV chart per face.

    Returns uv (k, 2) in Blender's convention (origin bottom-left: v = 1 - v_glTF) and uv_f (m, 3).
    """
    chart_v = geom.components(Fsrc, len(Psrc))
    chart_f = chart_v[Fsrc[:, 0]]
    cen = V[F].mean(1)
    _, fi, _ = geom.closest_points(cen, Psrc, Fsrc)
    face_chart = chart_f[fi]
    pairs = np.stack([F.ravel(), np.repeat(face_chart, 3)], 1)
    upairs, inv = np.unique(pairs, axis=0, return_inverse=True)
    uv = np.zeros((len(upairs), 2))
    for c in np.unique(upairs[:, 1]):
        sel = upairs[:, 1] == c
        Fc = Fsrc[chart_f == c]
        _, fc, lmb = geom.closest_points(V[upairs[sel, 0]], Psrc, Fc)
        uv[sel] = np.einsum("nk,nkd->nd", lmb, UVsrc[Fc[fc]])
    uv[:, 1] = 1.0 - uv[:, 1]
    return uv, inv.reshape(-1, 3)
