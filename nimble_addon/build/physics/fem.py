"""Stable Neo-Hookean tetrahedra (Smith, de Goes, Kim 2018, "Stable Neo-Hookean Flesh Simulation").

Energy density (the paper's eq. 14 form without the log term, which is rest-stable on its own):

    Ψ(F) = μ/2 (tr(FᵀF) − 3) + λ/2 (J − α)²,   α = 1 + μ/λ,   J = det F,

with (μ, λ) re-parametrized from the Lamé parameters as μ = 4/3 μ_L, λ = λ_L + 5/6 μ_L so that
the small-strain response matches linear elasticity. At F = I: P = 0 (rest-stable); for J → 0
or J < 0 the energy stays finite and the gradient points back (no inversion singularity).

Shapes: T tets, n vertices. F is row-major: F[i, j] = ∂x_i/∂X_j; flattened index 3 i + j.
"""

import numpy as np
import scipy.sparse as sp

# Levi-Civita symbol (3, 3, 3)
_EPS = np.zeros((3, 3, 3))
for _i, _j, _k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
    _EPS[_i, _j, _k] = 1.0
    _EPS[_i, _k, _j] = -1.0

# (81, 9): vec(∂²J/∂F²) = _EPS2 @ vec(F), from ∂²J/∂F_lj∂F_nq = ε_lnr ε_jqs F_rs
_EPS2 = np.einsum("lnr,jqs->ljnqrs", _EPS, _EPS).reshape(81, 9)


def lame_to_snh(mu_lame, lam_lame):
    """Lamé (μ_L, λ_L) -> stable Neo-Hookean (μ, λ)."""
    return 4.0 / 3.0 * mu_lame, lam_lame + 5.0 / 6.0 * mu_lame


class TetMesh:
    """Rest-state precomputation for a set of tets.

    X: (n, 3) rest positions; T: (t, 4) vertex indices; mu, lam: scalars or (t,) SNH params.
    Tets are re-oriented to positive volume; degenerate ones (|vol| < 1e-9 mm³) are dropped.
    """

    def __init__(self, X, T, mu, lam):
        X = np.asarray(X, float)
        T = np.asarray(T, np.int64).copy()
        Dm = np.stack([X[T[:, k]] - X[T[:, 0]] for k in (1, 2, 3)], axis=2)  # (t, 3, 3) columns
        vol = np.linalg.det(Dm) / 6.0
        flip = vol < 0
        T[flip] = T[flip][:, [0, 2, 1, 3]]
        keep = np.abs(vol) > 1e-9
        T = T[keep]
        mu = np.broadcast_to(np.asarray(mu, float), flip.shape)[keep]
        lam = np.broadcast_to(np.asarray(lam, float), flip.shape)[keep]
        Dm = np.stack([X[T[:, k]] - X[T[:, 0]] for k in (1, 2, 3)], axis=2)
        self.T = T
        self.vol = np.linalg.det(Dm) / 6.0
        Dinv = np.linalg.inv(Dm)  # (t, 3, 3)
        # F = Ds Dinv = Σ_k x_k ⊗ G[k]; G (t, 4, 3), G[0] = -ΣG[1:]
        G = np.empty((len(T), 4, 3))
        G[:, 1:] = Dinv
        G[:, 0] = -Dinv.sum(axis=1)
        self.G = G
        self.mu = mu
        self.lam = lam
        self.alpha = 1.0 + mu / lam
        self.n_vertices = X.shape[0]
        #: tets whose Hessian is projected exactly (eigen-decomposition); see ``hessian``
        self.exact = np.ones(len(T), bool)
        # dF/dx as a (t, 9, 12) matrix: B[3l + j, 3k + l] = G[k, j]
        B = np.zeros((len(T), 3, 3, 4, 3))
        for c in range(3):
            B[:, c, :, :, c] = G.transpose(0, 2, 1)
        self.B = B.reshape(len(T), 9, 12)
        # sparsity pattern of the assembled (3n, 3n) Hessian, and where each element entry goes
        dof = (3 * T[:, :, None] + np.arange(3)[None, None]).reshape(-1, 12)  # (t, 12)
        rows = np.repeat(dof, 12, axis=1).ravel()
        cols = np.tile(dof, (1, 12)).ravel()
        n3 = 3 * X.shape[0]
        key = rows * n3 + cols
        uniq, self._slot = np.unique(key, return_inverse=True)
        self._pattern = sp.csr_matrix(
            (np.zeros(len(uniq)), (uniq // n3, uniq % n3)), shape=(n3, n3))
        self._pattern.sort_indices()
        # csr_matrix built from sorted unique (row, col) keeps that order in .data

    def deformation_gradient(self, x):
        """x: (n, 3) -> F (t, 3, 3)."""
        return np.einsum("tki,tkj->tij", x[self.T], self.G)

    def energy_density(self, F):
        ic = np.einsum("tij,tij->t", F, F)
        J = np.linalg.det(F)
        return 0.5 * self.mu * (ic - 3.0) + 0.5 * self.lam * (J - self.alpha) ** 2

    def energy(self, x):
        return float(np.dot(self.vol, self.energy_density(self.deformation_gradient(x))))

    @staticmethod
    def _cofactor(F):
        """∂det F/∂F (t, 3, 3): columns f1×f2, f2×f0, f0×f1."""
        f0, f1, f2 = F[:, :, 0], F[:, :, 1], F[:, :, 2]
        return np.stack([np.cross(f1, f2), np.cross(f2, f0), np.cross(f0, f1)], axis=2)

    def gradient(self, x):
        """x: (n, 3) -> (energy, grad (n, 3))."""
        F = self.deformation_gradient(x)
        J = np.linalg.det(F)
        C = self._cofactor(F)
        P = self.mu[:, None, None] * F + (self.lam * (J - self.alpha))[:, None, None] * C
        e = float(np.dot(self.vol, 0.5 * self.mu * (np.einsum("tij,tij->t", F, F) - 3.0)
                         + 0.5 * self.lam * (J - self.alpha) ** 2))
        gk = self.vol[:, None, None] * np.einsum("tij,tkj->tki", P, self.G)  # (t, 4, 3)
        g = np.zeros((self.n_vertices, 3))
        np.add.at(g, self.T.ravel(), gk.reshape(-1, 3))
        return e, g

    def hessian(self, x, project=True):
        """Assembled (3n, 3n) CSR Hessian, per-tet 9×9 blocks projected to PSD if ``project``."""
        F = self.deformation_gradient(x)
        J = np.linalg.det(F)
        C = self._cofactor(F).reshape(-1, 9)
        t = len(F)
        HF = np.eye(9)[None] * self.mu[:, None, None]
        HF = HF + self.lam[:, None, None] * C[:, :, None] * C[:, None, :]
        # ∂²J/∂F_lj∂F_nq = ε_lnr ε_jqs F_rs
        HJ = (F.reshape(t, 9) @ _EPS2.T).reshape(t, 9, 9)
        HF = HF + (self.lam * (J - self.alpha))[:, None, None] * HJ
        if project:
            # exact PSD projection (eigen-decomposition) where ``self.exact`` (the muscle);
            # elsewhere a cheaper bound: the ∂²J term's eigenvalues are at most Σσ ≤ √3‖F‖
            # in magnitude, so clamping its coefficient to ±μ/(√3‖F‖) keeps μI + ... PSD.
            ex = self.exact
            s = self.lam * (J - self.alpha)
            bound = self.mu / (np.sqrt(3.0) * np.sqrt(np.einsum("tij,tij->t", F, F)) + 1e-12)
            s_c = np.where(ex, s, np.clip(s, -bound, bound))
            HF = HF + (s_c - s)[:, None, None] * HJ
            if ex.any():
                w, Q = np.linalg.eigh(HF[ex])
                HF[ex] = np.einsum("tij,tj,tkj->tik", Q, np.maximum(w, 0.0), Q)
        HF = HF * self.vol[:, None, None]
        He = np.matmul(self.B.transpose(0, 2, 1), np.matmul(HF, self.B))  # (t, 12, 12)
        H = self._pattern.copy()
        H.data = np.bincount(self._slot, weights=He.ravel(), minlength=len(H.data))
        return H
