"""Rasterize the skin mesh into its UV space: per-texel face, barycentrics, 3D position, normal
and the tangent frame Blender's Normal Map node uses; and fill texels outside the UV charts.

Image convention (all maps here): array row 0 is the *top* of the image, i.e. v = 1, like a PNG
file; texel (r, c) has its centre at u = (c + 0.5) / W, v = 1 - (r + 0.5) / H.
"""

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from ...mesh import vertex_normals
from .mesh_inputs import SkinMesh


@dataclass
class UVRaster:
    """Per-texel geometry, all (H, W, ...) arrays; ``mask`` (H, W) bool marks chart texels.

    face (H, W) int (-1 outside); bary (H, W, 3); pos (H, W, 3) mm; normal (H, W, 3) unit
    (interpolated vertex normals); tangent (H, W, 3) unit, orthogonal to normal; bitangent
    (H, W, 3) = sign · normal × tangent; pu, pv (H, W, 3): dP/du, dP/dv of the texel's face
    (mm per UV unit). Outside texels are filled from the nearest chart texel.
    """

    mask: np.ndarray
    face: np.ndarray
    bary: np.ndarray
    pos: np.ndarray
    normal: np.ndarray
    tangent: np.ndarray
    bitangent: np.ndarray
    pu: np.ndarray
    pv: np.ndarray
    fill_index: tuple

    @property
    def shape(self):
        return self.mask.shape

    def dilate(self, img):
        """Fill texels outside the charts with their nearest chart texel: img (H, W, ...)."""
        return img[self.fill_index]


def _normalize(v, eps=1e-12):
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), eps)


def face_uv_derivatives(mesh: SkinMesh):
    """Per-face dP/du, dP/dv (F, 3) each and the UV-orientation sign (F,)."""
    p = mesh.verts[mesh.faces]  # (F, 3, 3)
    t = mesh.uv[mesh.uv_f]  # (F, 3, 2)
    e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    d1, d2 = t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]
    det = d1[:, 0] * d2[:, 1] - d2[:, 0] * d1[:, 1]
    det_safe = np.where(np.abs(det) < 1e-14, 1e-14, det)
    pu = (e1 * d2[:, 1:2] - e2 * d1[:, 1:2]) / det_safe[:, None]
    pv = (e2 * d1[:, 0:1] - e1 * d2[:, 0:1]) / det_safe[:, None]
    return pu, pv, np.sign(det_safe)


def uv_vertex_tangents(mesh: SkinMesh, vn):
    """MikkTSpace-like tangents on the UV vertices: area-weighted sums of the faces' dP/du,
    Gram-Schmidt against the vertex normal; the bitangent sign from dP/dv.
    Returns tangent (M, 3), sign (M,), normal (M, 3) (the vertex normal of each UV vertex)."""
    pu, pv, _ = face_uv_derivatives(mesh)
    p = mesh.verts[mesh.faces]
    area = 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)
    m = mesh.uv.shape[0]
    t_acc = np.zeros((m, 3))
    b_acc = np.zeros((m, 3))
    n_uv = np.zeros((m, 3))
    for k in range(3):
        np.add.at(t_acc, mesh.uv_f[:, k], _normalize(pu) * area[:, None])
        np.add.at(b_acc, mesh.uv_f[:, k], _normalize(pv) * area[:, None])
        n_uv[mesh.uv_f[:, k]] = vn[mesh.faces[:, k]]
    t = _normalize(t_acc - (t_acc * n_uv).sum(1, keepdims=True) * n_uv)
    sign = np.where((np.cross(n_uv, t) * b_acc).sum(1) < 0, -1.0, 1.0)
    return t, sign, n_uv


def rasterize(mesh: SkinMesh, height, width=None):
    """Rasterize ``mesh`` into an (height, width) UV image -> UVRaster."""
    width = width or height
    uvpix = np.empty_like(mesh.uv)
    uvpix[:, 0] = mesh.uv[:, 0] * width - 0.5  # texel-centre pixel coordinates
    uvpix[:, 1] = (1.0 - mesh.uv[:, 1]) * height - 0.5
    face = np.full((height, width), -1, dtype=np.int64)
    bary = np.zeros((height, width, 3))
    tri = uvpix[mesh.uv_f]  # (F, 3, 2)
    lo = np.floor(tri.min(1)).astype(int)
    hi = np.ceil(tri.max(1)).astype(int)
    lo = np.clip(lo, 0, [width - 1, height - 1])
    hi = np.clip(hi, 0, [width - 1, height - 1])
    eps = 1e-6
    for f in range(tri.shape[0]):
        (x0, y0), (x1, y1) = lo[f], hi[f]
        xs, ys = np.meshgrid(np.arange(x0, x1 + 1), np.arange(y0, y1 + 1))
        a, b, c = tri[f]
        det = (b[0] - a[0]) * (c[1] - a[1]) - (c[0] - a[0]) * (b[1] - a[1])
        if abs(det) < 1e-12:
            continue
        w1 = ((xs - a[0]) * (c[1] - a[1]) - (c[0] - a[0]) * (ys - a[1])) / det
        w2 = ((b[0] - a[0]) * (ys - a[1]) - (xs - a[0]) * (b[1] - a[1])) / det
        w0 = 1.0 - w1 - w2
        inside = (w0 >= -eps) & (w1 >= -eps) & (w2 >= -eps)
        if not inside.any():
            continue
        yy, xx = ys[inside], xs[inside]
        face[yy, xx] = f
        bary[yy, xx] = np.stack([w0[inside], w1[inside], w2[inside]], axis=1)
    mask = face >= 0
    _, fill_index = ndimage.distance_transform_edt(~mask, return_indices=True)
    fill_index = (fill_index[0], fill_index[1])
    face = face[fill_index]
    bary = bary[fill_index]

    vn = vertex_normals(mesh.verts, mesh.faces)
    t_uv, s_uv, _ = uv_vertex_tangents(mesh, vn)
    fv = mesh.faces[face]  # (H, W, 3)
    fuv = mesh.uv_f[face]
    bw = bary[..., None]
    pos = (mesh.verts[fv] * bw).sum(2)
    normal = _normalize((vn[fv] * bw).sum(2))
    tangent = (t_uv[fuv] * bw).sum(2)
    tangent = _normalize(tangent - (tangent * normal).sum(-1, keepdims=True) * normal)
    sign = np.where((s_uv[fuv] * bary).sum(-1) < 0, -1.0, 1.0)
    bitangent = sign[..., None] * np.cross(normal, tangent)
    pu, pv, _ = face_uv_derivatives(mesh)
    return UVRaster(mask=mask, face=face, bary=bary, pos=pos, normal=normal, tangent=tangent,
                    bitangent=bitangent, pu=pu[face], pv=pv[face], fill_index=fill_index)


def chart_mask(uv, uv_f, height, width=None):
    """(height, width) bool: texels whose centre lies in a UV triangle (same convention as
    ``rasterize``, without the per-texel geometry). uv (M, 2), uv_f (F, 3)."""
    width = width or height
    px = np.empty((len(uv), 2))
    px[:, 0] = np.asarray(uv)[:, 0] * width - 0.5
    px[:, 1] = (1.0 - np.asarray(uv)[:, 1]) * height - 0.5
    mask = np.zeros((height, width), bool)
    tri = px[np.asarray(uv_f)]
    lo = np.clip(np.floor(tri.min(1)).astype(int), 0, [width - 1, height - 1])
    hi = np.clip(np.ceil(tri.max(1)).astype(int), 0, [width - 1, height - 1])
    for f in range(tri.shape[0]):
        a, b, c = tri[f]
        det = (b[0] - a[0]) * (c[1] - a[1]) - (c[0] - a[0]) * (b[1] - a[1])
        if abs(det) < 1e-12:
            continue
        xs, ys = np.meshgrid(np.arange(lo[f, 0], hi[f, 0] + 1), np.arange(lo[f, 1], hi[f, 1] + 1))
        w1 = ((xs - a[0]) * (c[1] - a[1]) - (c[0] - a[0]) * (ys - a[1])) / det
        w2 = ((b[0] - a[0]) * (ys - a[1]) - (xs - a[0]) * (b[1] - a[1])) / det
        inside = (w1 >= -1e-6) & (w2 >= -1e-6) & (1 - w1 - w2 >= -1e-6)
        mask[ys[inside], xs[inside]] = True
    return mask
