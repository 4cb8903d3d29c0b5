"""The NIMBLE hand as a quasi-static soft-tissue problem (see docs/PHYSICS.md).

Simulated vertices: all muscle vertices, then all skin vertices (x = [muscle | skin]).

- Bones are rigid and posed exactly by the forward kinematics (their vertices have a single
  skinning weight, so LBS moves them rigidly). They are boundary conditions only.
- Muscle vertices listed in ``muscle_attachments`` follow their bone rigidly (fixed).
- Skin tet nodes that lie inside a bone follow that bone rigidly (fixed).
- Materials (stable Neo-Hookean): muscle μ_L = 1, ν = 0.49 (nearly incompressible);
  skin/fat μ_L = 0.3, ν = 0.45 (softer). Units: energy in μ_L·mm³; only ratios matter.
- Coupling of the two separate tet meshes (muscle, skin): *embedding springs*. Every muscle
  surface vertex is located (barycentric) in the skin tet that contains it at rest; a spring
  ties the muscle vertex to that point of the skin tet. Bone surface points (a subsample,
  away from the joints) are tied to the skin tet containing them the same way. So the skin
  tets act as the fat matrix in which bones and muscles are embedded: muscle bulges push
  the skin outward, and the skin follows the bones.
- Contacts (one-sided quadratic penalties on point-triangle distances, re-detected each
  Newton iteration with gpytoolbox's AABB tree):
  skin surface vertices stay ≥ ``SKIN_MUSCLE_GAP`` outside the muscle surface;
  muscle surface vertices stay ≥ ``MUSCLE_BONE_GAP`` outside the bone surface;
  skin surface vertices of one finger chain stay outside the skin of other chains and the
  palm (pairs that are close at rest, i.e. across the finger webs, are ignored).
"""

import numpy as np
import scipy.sparse as sp

from ...constants import BONE_HEAD_JOINT, JOINT_BONE
from ... import forward as fw
from ...rotations import aa_to_matrix
from . import contact, fem, solver

MUSCLE = dict(mu=1.0, nu=0.49)
SKIN = dict(mu=0.3, nu=0.45)
K_EMBED = 3.0        # muscle-in-skin embedding springs (per point, μ_L·mm)
K_BONE_TIE = 10.0    # bone-in-skin ties
K_CONTACT = 50.0     # contact penalty stiffness (tissue-tissue)
K_SELF = 10.0        # skin self-contact (finger-finger, finger-palm): softer
SKIN_MUSCLE_GAP = 2.0
#: skin "inside" a muscle by more than this is an artefact of a folded (inverted) LBS muscle
#: surface, not a contact: the muscle's own elasticity unfolds it
SKIN_MUSCLE_MAX_DEPTH = 6.0
MUSCLE_BONE_GAP = 0.5
SELF_GAP = 0.5
SELF_REST_EXCLUDE_MM = 14.0
#: deeper finger-finger/palm penetrations come from the rigid bones themselves coming too
#: close (LBS of an over-tight pose): soft tissue cannot resolve them, so they are left alone
SELF_MAX_DEPTH = 4.0
JOINT_EXCLUDE_MM = 6.0

#: Finger chain of each bone: 0 palm (carpal, metacarpals 2-5), 1 thumb (met1, pro1, dis1),
#: 2..5 index..little (pro, int, dis).
BONE_CHAIN = np.array([0, 1, 1, 1] + [c for f in range(4) for c in (0, f + 2, f + 2, f + 2)])


def _params(mat):
    mu_l = mat["mu"]
    lam_l = 2 * mat["nu"] / (1 - 2 * mat["nu"]) * mu_l
    return fem.lame_to_snh(mu_l, lam_l)


def _locate_in_tets(points, X, T):
    """Containing tet index (or -1) and barycentric weights (n, 4) of points in tets (X, T)."""
    from ...collision import points_in_tets

    t = points_in_tets(points, X, T, cell=8.0)
    w = np.zeros((len(points), 4))
    ok = t >= 0
    P = X[T[t[ok]]]
    A = np.transpose(P[:, 1:] - P[:, :1], (0, 2, 1))
    lam = np.linalg.solve(A, (points[ok] - P[:, 0])[..., None])[..., 0]
    w[ok, 1:] = lam
    w[ok, 0] = 1 - lam.sum(1)
    return t, w


def _closest(P, V, F):
    import gpytoolbox as gp

    sqd, idx, lmb = gp.squared_distance(np.asarray(P, float), np.asarray(V, float),
                                        np.asarray(F, np.int32), use_cpp=True)
    return np.sqrt(sqd), np.asarray(idx, np.int64), np.asarray(lmb, float)


class HandPhysics:
    """Build once per model; ``simulate(pose_aa)`` returns the equilibrium muscle and skin.

    model: a NimbleModel with muscle_tets, skin_tets, muscle_group, muscle_attachments.
    """

    def __init__(self, model, log=None):
        self.model = model
        self.log = log
        nb, ns = int(model.bone_v_sep), int(model.skin_v_sep)
        self.nb, self.ns = nb, ns
        V = model.vert
        self.B0, self.M0, self.S0 = V[:nb], V[nb:ns], V[ns:]
        nm, nsk = ns - nb, V.shape[0] - ns
        self.nm, self.nsk = nm, nsk
        n = nm + nsk
        self.n = n
        self.X = np.concatenate([self.M0, self.S0])
        mt = np.asarray(model.muscle_tets, np.int64)
        st = np.asarray(model.skin_tets, np.int64)
        mu_m, lam_m = _params(MUSCLE)
        mu_s, lam_s = _params(SKIN)
        T = np.concatenate([mt, st + nm])
        mu = np.concatenate([np.full(len(mt), mu_m), np.full(len(st), mu_s)])
        lam = np.concatenate([np.full(len(mt), lam_m), np.full(len(st), lam_s)])
        self.tets = fem.TetMesh(self.X, T, mu, lam)
        self.tets.exact = np.arange(len(self.tets.T)) < len(mt)  # exact projection: muscle
        self.n_muscle_tets = len(mt)

        # bone part of every bone vertex, and the rigid bone of every fixed vertex
        self.bone_part = np.asarray(model.bone_part, np.int64)
        fixed_bone = np.full(n, -1, np.int64)
        att = model.muscle_attachments
        fixed_bone[np.asarray(att["vertex"], np.int64)] = np.asarray(att["bone"], np.int64)
        # skin tet nodes inside a bone follow it
        import gpytoolbox as gp

        wn = gp.fast_winding_number(self.S0, self.B0, np.asarray(model.bone_f, np.int32))
        inside = np.flatnonzero(wn > 0.5)
        if len(inside):
            _, fi, _ = _closest(self.S0[inside], self.B0, model.bone_f)
            fixed_bone[nm + inside] = self.bone_part[model.bone_f[fi, 0]]
        self.fixed_bone = fixed_bone
        self.free = fixed_bone < 0

        # --- embedding springs: muscle surface vertices in skin tets
        msurf = np.unique(model.muscle_f)
        t, w = _locate_in_tets(self.M0[msurf], self.S0, st)
        ok = t >= 0
        rows, cols, vals = [], [], []
        r0 = 0
        m_idx, m_t, m_w = msurf[ok], t[ok], w[ok]
        k = len(m_idx)
        rows += [np.arange(k)] + [np.arange(k)] * 4
        cols += [m_idx] + [nm + st[m_t, a] for a in range(4)]
        vals += [np.ones(k)] + [-m_w[:, a] for a in range(4)]
        r0 = k
        self.n_embed = k
        # --- bone ties: bone vertices (away from joints, subsampled) in skin tets
        rest_j = model.rest_joints()[0]
        dj = np.linalg.norm(self.B0[:, None] - rest_j[None], axis=-1).min(1)
        cand = np.flatnonzero(dj > JOINT_EXCLUDE_MM)[::2]
        t, w = _locate_in_tets(self.B0[cand], self.S0, st)
        ok = t >= 0
        b_idx, b_t, b_w = cand[ok], t[ok], w[ok]
        kb = len(b_idx)
        rr = r0 + np.arange(kb)
        rows += [rr] * 4
        cols += [nm + st[b_t, a] for a in range(4)]
        vals += [b_w[:, a] for a in range(4)]
        self.tie_bone_vertex = b_idx
        self.n_bone_ties = kb
        C = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                          shape=(r0 + kb, n))
        kspr = np.concatenate([np.full(k, K_EMBED), np.full(kb, K_BONE_TIE)])
        # springs between two fixed vertices carry no information; harmless

        # --- contact bookkeeping
        self.skin_surf = np.flatnonzero(model.skin_v_surface_mask)
        self.muscle_surf = msurf
        self.muscle_f = np.asarray(model.muscle_f, np.int64)
        self.skin_f = np.asarray(model.skin_f, np.int64)
        self.bone_f = np.asarray(model.bone_f, np.int64)
        dom = np.argmax(model.all_sw[ns:], axis=1)
        jb = np.asarray(JOINT_BONE)
        # fingertip joints belong to their distal bone
        dom_bone = np.where(jb[dom] >= 0, jb[dom], jb[np.maximum(dom - 1, 0)])
        self.skin_chain = BONE_CHAIN[dom_bone]
        fc = self.skin_chain[self.skin_f]
        self.face_chain_min, self.face_chain_max = fc.min(1), fc.max(1)
        self.muscle_surface = contact.Surface(self.muscle_f)
        self.bone_surface = contact.Surface(self.bone_f)
        self.self_sets = {}
        for c in range(1, 6):
            pc = self.skin_surf[self.skin_chain[self.skin_surf] == c]
            faces = np.flatnonzero((self.face_chain_min != c) & (self.face_chain_max != c))
            if len(pc) and len(faces):
                self.self_sets[c] = (pc, contact.Surface(self.skin_f[faces]))
        self.problem = solver.Problem(self.tets, self.free, C, kspr, self._contacts)
        self._bone_v = None
        if log:
            log(f"hand physics: {n} vertices ({self.free.sum()} free), {len(T)} tets, "
                f"{k} embedding springs, {kb} bone ties, {len(inside)} skin nodes in bone")

    # ------------------------------------------------------------------ kinematics
    def kinematics(self, pose_aa):
        """pose_aa (20, 3) -> (bone_v (NB, 3), skin transforms (25, 4, 4), LBS [muscle|skin])."""
        m = self.model
        out = m.forward(dtype=np.float64, pose_aa=pose_aa)
        rot = aa_to_matrix(np.asarray(pose_aa, float)[None])
        _, skin_tf = fw.kinematic_chain(rot, m.rest_joints())
        return out.bone_v[0], skin_tf[0], out.vertices[0, self.nb:]

    def boundary(self, pose_aa, x_init):
        """Fixed positions (rigid bones) written into x_init; spring targets d."""
        bone_v, tf, _ = self.kinematics(pose_aa)
        x = np.array(x_init, float)
        fb = np.flatnonzero(~self.free)
        bt = tf[np.asarray(BONE_HEAD_JOINT)[self.fixed_bone[fb]]]
        x[fb] = np.einsum("nij,nj->ni", bt[:, :3, :3], self.X[fb]) + bt[:, :3, 3]
        d = np.zeros((self.problem.C.shape[0], 3))
        d[self.n_embed:] = bone_v[self.tie_bone_vertex]
        self._bone_v = bone_v
        return x, d

    # ------------------------------------------------------------------ contacts
    def _contacts(self, x):
        nm = self.nm
        M, S = x[:nm], x[nm:]
        pts, tris, barys, nrms, gaps, kinds = [], [], [], [], [], []
        # 1. skin surface outside muscle (both free)
        p = self.skin_surf
        sd, fi, lmb, q, nf = self.muscle_surface.signed(S[p], M)
        act = (sd < SKIN_MUSCLE_GAP + 0.5) & (sd > -SKIN_MUSCLE_MAX_DEPTH)
        deep = np.flatnonzero(act & (sd < 0))
        if len(deep):  # confirm "inside" with winding numbers (LBS can fold muscle surfaces)
            w = contact.winding_numbers(S[p[deep]], M, self.muscle_f)
            act[deep[w < 0.5]] = False
        pts.append(nm + p[act])
        tris.append(self.muscle_f[fi[act]])
        barys.append(lmb[act])
        nrms.append(nf[act])
        gaps.append(np.full(act.sum(), SKIN_MUSCLE_GAP))
        kinds.append(np.full(act.sum(), K_CONTACT))
        # 2. muscle surface outside bone (bone fixed)
        B = self._bone_v
        p = self.muscle_surf[self.free[self.muscle_surf]]
        sd, fi, lmb, q, nf = self.bone_surface.signed(M[p], B)
        act = sd < MUSCLE_BONE_GAP + 0.5
        pts.append(p[act])
        tris.append(np.full((act.sum(), 3), -1))
        barys.append(lmb[act])
        nrms.append(nf[act])
        gaps.append(MUSCLE_BONE_GAP + np.einsum("nc,nc->n", nf[act], q[act]))
        kinds.append(np.full(act.sum(), K_CONTACT))
        # 3. skin self-contact between finger chains (and a chain against the palm)
        for c, (pc, surf) in self.self_sets.items():
            sd, fi, lmb, q, nf = surf.signed(S[pc], S)
            F = surf.F
            q0 = np.einsum("nk,nkc->nc", lmb, self.S0[F[fi]])
            far_at_rest = np.linalg.norm(self.S0[pc] - q0, axis=1) > SELF_REST_EXCLUDE_MM
            act = (sd < SELF_GAP + 0.5) & (sd > -SELF_MAX_DEPTH) & far_at_rest
            pts.append(nm + pc[act])
            tris.append(nm + F[fi[act]])
            barys.append(lmb[act])
            nrms.append(nf[act])
            gaps.append(np.full(act.sum(), SELF_GAP))
            kinds.append(np.full(act.sum(), K_SELF))
        point = np.concatenate(pts)
        tri = np.concatenate(tris).astype(np.int64)
        bary = np.concatenate(barys)
        normal = np.concatenate(nrms)
        gap = np.concatenate(gaps)
        # fixed vertices in a contact: move their contribution into the gap
        fixed_p = (point >= 0) & ~self.free[np.maximum(point, 0)]
        gap = gap - np.where(fixed_p, np.einsum("nc,nc->n", normal, x[np.maximum(point, 0)]), 0)
        point = np.where(fixed_p, -1, point)
        for a in range(3):
            fa = (tri[:, a] >= 0) & ~self.free[np.maximum(tri[:, a], 0)]
            gap = gap + np.where(fa, bary[:, a] * np.einsum("nc,nc->n", normal,
                                                              x[np.maximum(tri[:, a], 0)]), 0)
            tri[fa, a] = -1
        self.last_contact_counts = [len(g) for g in gaps]
        return solver.Contacts.from_pairs(self.n, point, tri, bary, normal, gap,
                                          np.concatenate(kinds))

    # ------------------------------------------------------------------ solve
    def simulate(self, pose_aa, x_init=None, **kw):
        kw.setdefault('max_step', 6.0)
        """Equilibrium [muscle | skin] positions (n, 3) for pose_aa (20, 3), from LBS (or
        x_init). Returns (x, lbs, info)."""
        _, _, lbs = self.kinematics(pose_aa)
        x0, d = self.boundary(pose_aa, lbs if x_init is None else x_init)
        x, info = solver.solve(self.problem, x0, d, log=self.log, **kw)
        return x, lbs, info
