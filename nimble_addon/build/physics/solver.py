"""Quasi-static solve: minimize elastic + spring + contact energy over the free vertices with a
sparse Newton method (PSD-projected Hessian, SuperLU/COLAMD factorization, backtracking line
search). Contacts are re-detected at every Newton iteration and linearized as one-sided plane
penalties (normal and barycentric weights frozen within the iteration).

Energy terms (x: (n, 3) positions of all simulated vertices; fixed ones are boundary values):

- elastic: ``fem.TetMesh`` (stable Neo-Hookean);
- springs: ``k/2 Σ_r |(C x)_r − d_r|²`` with a sparse (m, n) matrix C (one weight row per
  tie, e.g. ``x_i − Σ_a w_a x_a``) and targets d (m, 3);
- contacts: ``k/2 Σ_c min(0, a_c · x − gap_c)²`` with a sparse (mc, 3n) matrix A of rows
  ``n ⊗ (e_p − Σ_a b_a e_a)`` (point minus triangle point, along the outward normal n).
"""

import time

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spl


class Contacts:
    """A frozen (linearized) contact set: rows A (mc, 3n) CSR, gaps (mc,), stiffness (mc,)."""

    def __init__(self, A, gap, k):
        self.A = A
        self.gap = np.asarray(gap, float)
        self.k = np.asarray(k, float)

    @staticmethod
    def empty(n):
        return Contacts(sp.csr_matrix((0, 3 * n)), np.zeros(0), np.zeros(0))

    @staticmethod
    def from_pairs(n, point, tri, bary, normal, gap, k):
        """point (mc,) vertex ids (or -1 for a fixed obstacle point); tri (mc, 3) vertex ids or
        -1 for fixed obstacle vertices; bary (mc, 3); normal (mc, 3) outward at the obstacle;
        gap (mc,) wanted clearance minus the fixed part (see ``hand``)."""
        mc = len(gap)
        rows, cols, vals = [], [], []
        r = np.arange(mc)
        for c in range(3):
            ok = point >= 0
            rows.append(r[ok])
            cols.append(3 * point[ok] + c)
            vals.append(normal[ok, c])
            for a in range(3):
                ok = tri[:, a] >= 0
                rows.append(r[ok])
                cols.append(3 * tri[ok, a] + c)
                vals.append(-bary[ok, a] * normal[ok, c])
        A = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                          shape=(mc, 3 * n))
        return Contacts(A, gap, np.broadcast_to(k, (mc,)))

    def energy_grad(self, xf):
        """xf: (3n,) -> (energy, grad (3n,), active mask)."""
        if len(self.gap) == 0:
            return 0.0, np.zeros_like(xf), np.zeros(0, bool)
        r = self.A @ xf - self.gap
        act = r < 0
        ra = np.where(act, r, 0.0)
        return float(0.5 * np.dot(self.k, ra * ra)), self.A.T @ (self.k * ra), act

    def hessian(self, act):
        if len(self.gap) == 0 or not act.any():
            return None
        Aa = self.A[np.flatnonzero(act)]
        return (Aa.T @ sp.diags(self.k[act]) @ Aa).tocsr()


class Problem:
    """Static parts of a quasi-static problem.

    tets: fem.TetMesh over all n vertices; free: (n,) bool; C (m, n) CSR spring rows with
    stiffness k_spring (m,); ``contact_fn(x) -> Contacts`` (may be None).
    """

    def __init__(self, tets, free, C=None, k_spring=None, contact_fn=None):
        self.tets = tets
        self.n = tets.n_vertices
        self.free = np.asarray(free, bool)
        self.free_dof = (3 * np.flatnonzero(self.free)[:, None] + np.arange(3)).ravel()
        if C is None:
            C = sp.csr_matrix((0, self.n))
            k_spring = np.zeros(0)
        self.C = sp.csr_matrix(C)
        self.k_spring = np.asarray(k_spring, float)
        CtKC = (self.C.T @ sp.diags(self.k_spring) @ self.C).tocsr()
        self.H_spring = sp.kron(CtKC, sp.eye(3), format="csr")  # xyz-interleaved
        self.contact_fn = contact_fn

    def spring_energy_grad(self, x, d):
        if self.C.shape[0] == 0:
            return 0.0, np.zeros_like(x)
        r = self.C @ x - d
        e = 0.5 * float(np.dot(self.k_spring, (r * r).sum(1)))
        return e, self.C.T @ (self.k_spring[:, None] * r)

    def total(self, x, d, contacts):
        e_el, g_el = self.tets.gradient(x)
        e_sp, g_sp = self.spring_energy_grad(x, d)
        e_c, g_c, act = contacts.energy_grad(x.ravel())
        return e_el + e_sp + e_c, g_el.ravel() + g_sp.ravel() + g_c, act

    def energy(self, x, d, contacts):
        e_c = contacts.energy_grad(x.ravel())[0] if len(contacts.gap) else 0.0
        return self.tets.energy(x) + self.spring_energy_grad(x, d)[0] + e_c


def factorize(A):
    """Sparse SPD factorization -> solve function. CHOLMOD through ``cholespy`` when
    installed (≈10× faster than SuperLU here), else SuperLU (COLAMD)."""
    try:
        from cholespy import CholeskySolverD, MatrixType
    except ImportError:
        lu = spl.splu(sp.csc_matrix(A), permc_spec="COLAMD")
        return lu.solve
    C = sp.coo_matrix(A)
    chol = CholeskySolverD(A.shape[0], C.row.astype(np.int32), C.col.astype(np.int32),
                           np.ascontiguousarray(C.data, dtype=np.float64), MatrixType.COO)

    def solve_fn(b):
        out = np.zeros(A.shape[0])
        chol.solve(np.ascontiguousarray(b, dtype=np.float64), out)
        return out

    return solve_fn


def solve(problem, x0, d=None, max_iter=12, tol_step=0.02, tol_grad=1e-4, max_step=3.0,
          damping=1e-3, pcg_iter=25, log=None):
    """Newton on the free vertices from x0 (n, 3) (fixed vertices keep their x0 values).

    d: spring targets (m, 3). The Newton system ``(H + δ·mean(diag H)·I) dx = −g`` (H the
    PSD-projected Hessian with the current contacts, δ = ``damping``, a Levenberg-Marquardt
    safeguard against the near-zero modes of inverted elements) is solved by conjugate
    gradients preconditioned with a Cholesky factorization of the first iteration's matrix
    (re-factorized when CG stalls). Steps are capped at ``max_step`` mm per vertex, then an
    Armijo backtracking line search. Stops when the largest vertex step is below
    ``tol_step`` mm, the free gradient's max norm is below ``tol_grad``·(initial), or after
    ``max_iter``. Returns (x, info dict with iterations, energies, residuals, timings).
    """
    x = np.array(x0, dtype=float)
    if d is None:
        d = np.zeros((problem.C.shape[0], 3))
    fd = problem.free_dof
    info = {"iterations": 0, "energy": [], "grad_inf": [], "step_mm": [], "contacts": [],
            "cg_iters": [], "factorizations": 0, "time_s": 0.0, "converged": False}
    t0 = time.time()
    g0 = None
    precond = None
    for it in range(max_iter):
        contacts = problem.contact_fn(x) if problem.contact_fn else Contacts.empty(problem.n)
        e, g, act = problem.total(x, d, contacts)
        gf = g[fd]
        ginf = float(np.abs(gf).max()) if len(gf) else 0.0
        g0 = ginf if g0 is None else g0
        info["energy"].append(e)
        info["grad_inf"].append(ginf)
        info["contacts"].append(int(act.sum()))
        if ginf <= tol_grad * max(g0, 1e-12) or ginf < 1e-10:
            info["converged"] = True
            break
        H = problem.tets.hessian(x) + problem.H_spring
        Hc = contacts.hessian(act)
        if Hc is not None:
            H = H + Hc
        Hf = H[fd][:, fd].tocsr()
        Hf = Hf + sp.eye(Hf.shape[0], format="csr") * (damping * Hf.diagonal().mean())
        dx, n_cg = None, 0
        if precond is not None:
            M = spl.LinearOperator(Hf.shape, matvec=precond, dtype=float)
            counter = [0]

            def cb(_):
                counter[0] += 1

            sol, status = spl.cg(Hf, -gf, rtol=1e-2, maxiter=pcg_iter, M=M, callback=cb)
            n_cg = counter[0]
            if status == 0 and np.dot(sol, gf) < 0:
                dx = sol
        if dx is None:
            precond = factorize(Hf)
            info["factorizations"] += 1
            dx = -precond(gf)
        info["cg_iters"].append(n_cg)
        if np.dot(dx, gf) > 0:  # not a descent direction (should not happen): gradient step
            dx = -gf / np.maximum(Hf.diagonal(), 1e-12)
        big = np.abs(dx).reshape(-1, 3).max() if len(dx) else 0.0
        if big > max_step:
            dx = dx * (max_step / big)
        # backtracking (Armijo) line search on the energy with the frozen contact set
        alpha, slope = 1.0, float(np.dot(dx, gf))
        xv = x.ravel()
        while True:
            xt = xv.copy()
            xt[fd] += alpha * dx
            et = problem.energy(xt.reshape(-1, 3), d, contacts)
            if et <= e + 1e-4 * alpha * slope or alpha < 1e-3:
                break
            alpha *= 0.5
        x = xt.reshape(-1, 3)
        step = float(np.abs(alpha * dx).reshape(-1, 3).max()) if len(dx) else 0.0
        info["step_mm"].append(step)
        info["iterations"] = it + 1
        if log:
            log(f"  it {it}: E {e:.6g} |g| {ginf:.3g} step {step:.3g} mm alpha {alpha:.3g} "
                f"contacts {int(act.sum())} cg {n_cg} t {time.time() - t0:.1f}s")
        if step < tol_step:
            info["converged"] = True
            break
    info["time_s"] = time.time() - t0
    return x, info
