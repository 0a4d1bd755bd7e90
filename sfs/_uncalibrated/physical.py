r"""Physical self-calibration: lights, intensities and normals under a non-Lambertian model.

The images are modelled as ``I_kp = a_p e_k R(n_p, l_k)`` with ``R`` the model's radiance
(torch path of :mod:`reflectance`, differentiable). :class:`Problem` holds the cost with the
per-pixel albedo ``a_p`` projected out in closed form (weighted least squares); with it,
:func:`gbr_cost` measures how a GBR of a solution raises the cost (exactly not at all for
Lambert). :func:`solve_lm` fits every unknown at once: per pixel the gradients ``p, q`` (so the
normals face the viewer) and the albedo, per light the direction (a free 3-vector, normalised)
and the log-intensity (mean 1 enforced), by Levenberg-Marquardt with the Schur complement of
the per-pixel blocks onto the lights, and Cauchy weights from the residuals' MAD (IRLS).

With ``grid``, a penalty on the discrete curl of the gradients ties the normals to one surface:
per-pixel normals alone leave a near-free rotation of all normals and lights about an axis in
the image plane, which the physics constrains only weakly. :func:`light_uncertainty` gives the
predicted angular spread of each light at a solution (Gauss-Newton covariance, the pixels
eliminated), which sees that weakness where the GBR curvature, with the normals held, does not.
"""

from __future__ import annotations

import numpy as np

from .gbr import gbr_matrix


class Problem:
    """The joint cost for one model on the (K, P) matrix ``M`` with weights ``W``."""

    def __init__(self, model, M: np.ndarray, W: np.ndarray, dtype=None, device=None):
        import torch

        self.torch = torch
        self.dt = dtype or torch.float64
        self.dev = device or "cpu"
        self.model = model
        self.M = torch.as_tensor(M, dtype=self.dt, device=self.dev)
        self.W = torch.as_tensor(W, dtype=self.dt, device=self.dev)
        self.energy = float((self.W * self.M * self.M).sum())

    def tensors(self, normals: np.ndarray, lights: np.ndarray, e: np.ndarray):
        t = self.torch
        nz = np.maximum(normals[:, 2], 1e-3)
        pq = np.stack([-normals[:, 0] / nz, -normals[:, 1] / nz], 1)
        return (t.tensor(pq, dtype=self.dt, device=self.dev, requires_grad=True),
                t.tensor(lights, dtype=self.dt, device=self.dev, requires_grad=True),
                t.tensor(np.log(e), dtype=self.dt, device=self.dev, requires_grad=True))

    def predict(self, pq, lights, loge):
        """(K, P) shading with unit albedo, the per-pixel albedo, and the unit normals."""
        t = self.torch
        n = t.cat([-pq, t.ones_like(pq[:, :1])], 1)
        n = n / n.norm(dim=1, keepdim=True)
        e = t.exp(loge - loge.mean())
        R = self.model.radiance(n, lights / lights.norm(dim=1, keepdim=True)) * e[:, None]
        a = (self.W * self.M * R).sum(0) / (self.W * R * R).sum(0).clamp_min(1e-300)
        return R, a, n

    def residual(self, pq, lights, loge):
        R, a, _ = self.predict(pq, lights, loge)
        return a[None, :] * R - self.M

    def cost(self, pq, lights, loge, sigma: float | None):
        r = self.residual(pq, lights, loge)
        if sigma is None:
            return (self.W * r * r).sum() / self.energy
        s2 = sigma * sigma
        return (self.W * s2 * self.torch.log1p(r * r / s2)).sum() / self.energy

    def sigma(self, pq, lights, loge) -> float:
        with self.torch.no_grad():
            r = self.residual(pq, lights, loge)[self.W > 0].cpu().numpy()
        mad = 1.4826 * float(np.median(np.abs(r - np.median(r))))
        return max(mad, 1e-9 * float(np.sqrt(self.energy / max(float(self.W.sum()), 1.0))))


def transform(normals, lights, e, g):
    """Unit normals, unit lights and intensities (mean 1) after the GBR ``g`` (numpy)."""
    G = gbr_matrix(*g)
    Bg = normals @ np.linalg.inv(G)
    Sg = (lights * e[:, None]) @ G.T
    eg = np.linalg.norm(Sg, axis=1)
    return Bg / np.linalg.norm(Bg, axis=1, keepdims=True), Sg / eg[:, None], eg / eg.mean()


def gbr_cost(problem: Problem, normals, lights, e):
    """``cost(mu, nu, lam)``: the cost after a GBR of the solution, with the albedo
    re-projected, over its value at the identity (floored at 1e-8 of the images' energy): a
    curvature ``c`` means a GBR step ``d`` raises the cost by a factor ``1 + c d^2 / 2``."""
    torch = problem.torch

    def raw(g):
        pq, L, loge = problem.tensors(*transform(normals, lights, e, g))
        with torch.no_grad():
            return float(problem.cost(pq, L, loge, None))

    ref = max(raw((0.0, 0.0, 1.0)), 1e-8)
    return lambda g: raw(g) / ref


def _jvp(fn, primals, tangents):
    """``fn(*primals)`` and its forward-mode derivative along ``tangents``."""
    import torch.autograd.forward_ad as fwAD

    with fwAD.dual_level():
        duals = [fwAD.make_dual(p, t) for p, t in zip(primals, tangents, strict=True)]
        out = fn(*duals)
        u = fwAD.unpack_dual(out)
        return u.primal, u.tangent


def curl_operator(grid: np.ndarray):
    """Sparse (cells, 2P) map of the gradients ``(p, q)`` (rows of the masked pixels of ``grid``,
    flattened) to ``d_u q + d_v p`` on each 2 x 2 cell inside ``grid`` (zero for a height field:
    ``p_y = q_x`` with ``y = -v``)."""
    from scipy import sparse

    h, w = grid.shape
    index = np.full((h, w), -1)
    index[grid] = np.arange(int(grid.sum()))
    cell = grid[:-1, :-1] & grid[:-1, 1:] & grid[1:, :-1] & grid[1:, 1:]
    r, c = np.nonzero(cell)
    a, b, d, f = index[r, c], index[r, c + 1], index[r + 1, c], index[r + 1, c + 1]
    rows = np.repeat(np.arange(r.size), 8)
    # d_u q: right column minus left; d_v p: lower row minus upper; each averaged over two.
    cols = np.stack([2 * b + 1, 2 * a + 1, 2 * f + 1, 2 * d + 1,
                     2 * d, 2 * a, 2 * f, 2 * b], 1).ravel()
    vals = np.tile([0.5, -0.5, 0.5, -0.5, 0.5, -0.5, 0.5, -0.5], r.size)
    return sparse.csr_matrix((vals, (rows, cols)), shape=(r.size, 2 * index.max() + 2))


def _grid_step(U, V, C, gp, gl, lam, D2, pqv):
    """The damped Gauss-Newton step with the integrability term ``D2 = beta^2 D^T D`` coupling
    the pixels: a sparse pixel system (3P), Schur-complemented onto the lights (4K)."""
    from scipy import sparse
    from scipy.sparse.linalg import splu

    P, K = U.shape[0], V.shape[0]
    blocks = sparse.block_diag(list(U), format="csc")
    # Embed D2 (over p, q) into the 3-per-pixel layout (p, q, a).
    sel = np.arange(3 * P).reshape(P, 3)[:, :2].ravel()
    E = sparse.csc_matrix((np.ones(2 * P), (sel, np.arange(2 * P))), shape=(3 * P, 2 * P))
    H = blocks + E @ D2 @ E.T
    H = H + sparse.diags(lam * H.diagonal() + 1e-12)
    g = gp.reshape(-1) + E @ (D2 @ pqv)
    Vd = V + lam * (np.einsum("kaa->ka", V)[..., None] * np.eye(4) + 1e-12 * np.eye(4))
    Cf = np.zeros((3 * P, 4 * K))
    for k in range(K):
        Cf[:, 4 * k:4 * k + 4] = C[k].reshape(3 * P, 4)
    lu = splu(H.tocsc())
    HiC = lu.solve(Cf)
    S = -Cf.T @ HiC
    for k in range(K):
        S[4 * k:4 * k + 4, 4 * k:4 * k + 4] += Vd[k]
    rhs = gl.reshape(-1) - HiC.T @ g
    dl = np.linalg.solve(S, -rhs)
    dp = -lu.solve(g + Cf @ dl)
    return dp.reshape(P, 3), dl.reshape(K, 4)


def _prediction(problem):
    """``f(pq, a, L, loge)``: the images (K, P) of gradients ``pq``, albedos ``a``, lights ``L``
    (normalised here) and log intensities ``loge`` under ``problem``'s model (torch)."""
    torch = problem.torch

    def model(pq_, a_, L_, loge_):
        n = torch.cat([-pq_, torch.ones_like(pq_[:, :1])], 1)
        n = n / n.norm(dim=1, keepdim=True)
        R = problem.model.radiance(n, L_ / L_.norm(dim=1, keepdim=True))
        return a_[None, :] * torch.exp(loge_)[:, None] * R

    return model


def solve_lm(problem: Problem, normals, lights, e, *, max_iter: int = 30, robust: bool = True,
             grid: np.ndarray | None = None, integrability: float = 0.0, progress=None):
    """Levenberg-Marquardt on every unknown at once, by the Schur complement of the per-pixel
    blocks (gradients and albedo, 3 per pixel) onto the per-light ones (direction and
    log-intensity, 4 per light), as in bundle adjustment; Cauchy weights (IRLS) when robust.

    With ``grid`` (the (H, W) mask whose pixels are the columns of the images) and
    ``integrability`` > 0, the squared discrete curl of the gradients, weighted by
    ``integrability`` times the mean photometric curvature of a gradient, is added to the cost:
    the normals are tied to one surface. Returns ``(normals, lights, e, albedo, cost,
    iterations, stopped)``."""
    import warnings

    torch = problem.torch
    dt, dev = problem.dt, problem.dev
    pq, L, loge = (v.detach() for v in problem.tensors(normals, lights, e))
    M, W0 = problem.M, problem.W
    K, P = M.shape

    model = _prediction(problem)

    with torch.no_grad():
        R, a, _ = problem.predict(pq, L, loge)
    a = a * torch.exp(loge - loge.mean()).mean()
    lam = 1e-3
    it, stopped = 0, False

    def weights(r):
        if not robust:
            return W0
        res = r[W0 > 0]
        s = max(1.4826 * float((res - res.median()).abs().median()), 1e-12)
        return W0 / (1 + (r / s) ** 2)

    D = curl_operator(grid) if grid is not None and integrability > 0 else None
    D2 = None  # beta^2 D^T D, scaled at the first iteration

    def cost_of(r, Wt, pq_=None):
        c = float((Wt * r * r).sum())
        if D2 is not None:
            v = (pq if pq_ is None else pq_).cpu().numpy().ravel()
            c += float(v @ (D2 @ v))
        return c / problem.energy

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # torch's jvp decompositions
        r = model(pq, a, L, loge) - M
        Wt = weights(r)
        cost = cost_of(r, Wt)
        for it in range(1, max_iter + 1):
            zP, zL = torch.zeros_like(pq), torch.zeros_like(L)
            cols_p = []
            for j in range(2):
                t = zP.clone()
                t[:, j] = 1
                cols_p.append(_jvp(model, (pq, a, L, loge), (t, torch.zeros_like(a), zL,
                                                               torch.zeros_like(loge)))[1])
            cols_p.append(r + M)  # d r / d a = the prediction over a
            cols_p[-1] = cols_p[-1] / a[None, :]
            cols_l = []
            for j in range(3):
                t = zL.clone()
                t[:, j] = 1
                cols_l.append(_jvp(model, (pq, a, L, loge), (zP, torch.zeros_like(a), t,
                                                               torch.zeros_like(loge)))[1])
            cols_l.append(r + M)  # d r / d log e
            Jp = torch.stack(cols_p, -1)  # (K, P, 3)
            Jl = torch.stack(cols_l, -1)  # (K, P, 4)
            wJp, wJl = Wt[..., None] * Jp, Wt[..., None] * Jl
            U = torch.einsum("kpa,kpb->pab", wJp, Jp)
            V = torch.einsum("kpa,kpb->kab", wJl, Jl)
            C = torch.einsum("kpa,kpb->kpab", wJp, Jl)  # (K, P, 3, 4)
            gp = torch.einsum("kpa,kp->pa", wJp, r)
            gl = torch.einsum("kpa,kp->ka", wJl, r)
            eye3 = torch.eye(3, dtype=dt, device=dev)
            eye4 = torch.eye(4, dtype=dt, device=dev)
            if D is not None and D2 is None:
                beta2 = integrability * float(torch.diagonal(U[:, :2, :2], dim1=1,
                                                             dim2=2).mean())
                D2 = beta2 * (D.T @ D)
                cost = cost_of(r, Wt)
            while True:
                if D2 is not None:
                    dp_, dl_ = _grid_step(U.cpu().numpy(), V.cpu().numpy(), C.cpu().numpy(),
                                          gp.cpu().numpy(), gl.cpu().numpy(), lam, D2,
                                          pq.cpu().numpy().ravel())
                    dp = torch.as_tensor(dp_, dtype=dt, device=dev)
                    dl = torch.as_tensor(dl_, dtype=dt, device=dev)
                    return_step = True
                else:
                    return_step = False
                if not return_step:
                    Ud = U + lam * (torch.diagonal(U, dim1=1, dim2=2)[..., None] * eye3
                                    + 1e-12 * eye3)
                    Vd = V + lam * (torch.diagonal(V, dim1=1, dim2=2)[..., None] * eye4
                                    + 1e-12 * eye4)
                    Ui = torch.linalg.inv(Ud)  # (P, 3, 3)
                    # Schur complement onto the lights: V - sum_p C^T U^-1 C (dense 4K x 4K)
                    UiC = torch.einsum("pab,kpbc->kpac", Ui, C)
                    S = -torch.einsum("kpab,jpac->kbjc", C, UiC).reshape(4 * K, 4 * K)
                    S = S + torch.block_diag(*Vd)
                    rhs = gl - torch.einsum("kpab,pa->kb", UiC, gp)
                    dl = torch.linalg.solve(S, -rhs.reshape(-1)).reshape(K, 4)
                    dp = -torch.einsum("pab,pb->pa", Ui,
                                       gp + torch.einsum("kpab,kb->pa", C, dl))
                pq_n, a_n = pq + dp[:, :2], a + dp[:, 2]
                L_n, loge_n = L + dl[:, :3], loge + dl[:, 3]
                L_n = L_n / L_n.norm(dim=1, keepdim=True)
                shift = loge_n.mean()
                loge_n, a_n = loge_n - shift, a_n * torch.exp(shift)
                r_n = model(pq_n, a_n, L_n, loge_n) - M
                c_n = cost_of(r_n, Wt, pq_n)
                if np.isfinite(c_n) and c_n < cost:
                    pq, a, L, loge, r = pq_n, a_n, L_n, loge_n, r_n
                    lam = max(lam / 3, 1e-9)
                    break
                lam *= 4
                if lam > 1e8:
                    break
            old = cost
            Wt = weights(r)
            cost = cost_of(r, Wt)
            if progress is not None and progress(it, cost):
                stopped = True
                break
            if lam > 1e8 or abs(old - cost) <= 1e-10 * old:
                break
    with torch.no_grad():
        n = torch.cat([-pq, torch.ones_like(pq[:, :1])], 1)
        n = n / n.norm(dim=1, keepdim=True)
        e_out = torch.exp(loge).cpu().numpy()
        final = cost_of(r, W0)
    return (n.cpu().numpy(), L.cpu().numpy(), e_out / e_out.mean(), a.cpu().numpy(), final,
            it, stopped)


def light_uncertainty(problem: Problem, normals, lights, e, *, robust: bool = True,
                      grid: np.ndarray | None = None, integrability: float = 0.0):
    """Predicted angular standard deviation (degrees) of every light direction at a solution of
    :func:`solve_lm`: ``sigma^2`` times the Gauss-Newton inverse of the joint cost's Hessian
    with the per-pixel unknowns eliminated (the Schur complement onto the lights, the curl
    term included as in the solve), restricted to each light's tangent plane; ``sigma`` is the
    residuals' MAD. It sees every weak direction of the joint fit, a GBR or any other."""
    import warnings

    from scipy import sparse
    from scipy.sparse.linalg import splu

    torch = problem.torch
    pq, L, loge = (v.detach() for v in problem.tensors(normals, lights, e))
    loge = loge - loge.mean()
    M, W0 = problem.M, problem.W
    K, P = M.shape

    model = _prediction(problem)

    with torch.no_grad():
        a = problem.predict(pq, L, loge)[1]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # torch's jvp decompositions
        pred = model(pq, a, L, loge)
        r = pred - M
        res = r[W0 > 0]
        s = max(1.4826 * float((res - res.median()).abs().median()), 1e-12)
        Wt = W0 / (1 + (r / s) ** 2) if robust else W0
        prim = (pq, a, L, loge)
        zeros = [torch.zeros_like(v) for v in prim]
        cols_p, cols_l = [], []
        for which, n_cols, out in ((0, 2, cols_p), (2, 3, cols_l)):
            for j in range(n_cols):
                tang = list(zeros)
                tang[which] = zeros[which].clone()
                tang[which][:, j] = 1
                out.append(_jvp(model, prim, tang)[1])
    cols_p.append(pred / a[None, :])
    cols_l.append(pred)
    Jp, Jl = torch.stack(cols_p, -1), torch.stack(cols_l, -1)
    wJp = Wt[..., None] * Jp
    U = torch.einsum("kpa,kpb->pab", wJp, Jp).cpu().numpy()
    V = torch.einsum("kpa,kpb->kab", Wt[..., None] * Jl, Jl).cpu().numpy()
    C = torch.einsum("kpa,kpb->kpab", wJp, Jl).cpu().numpy()
    H = sparse.block_diag(list(U), format="csc")
    if grid is not None and integrability > 0:
        D = curl_operator(grid)
        D2 = integrability * float(np.mean(U[:, [0, 1], [0, 1]])) * (D.T @ D)
        sel = np.arange(3 * P).reshape(P, 3)[:, :2].ravel()
        E = sparse.csc_matrix((np.ones(2 * P), (sel, np.arange(2 * P))), shape=(3 * P, 2 * P))
        H = H + E @ D2 @ E.T
    H = H + sparse.diags(1e-9 * H.diagonal() + 1e-12)
    Cf = np.concatenate([C[k].reshape(3 * P, 4) for k in range(K)], axis=1)
    S = -Cf.T @ splu(H.tocsc()).solve(Cf)
    for k in range(K):
        S[4 * k:4 * k + 4, 4 * k:4 * k + 4] += V[k]
    # Each light's two tangent directions and its log-intensity; the mean log-intensity (traded
    # against the albedo) is the remaining gauge, left to the pseudo-inverse.
    Lu = (L / L.norm(dim=1, keepdim=True)).cpu().numpy()
    T = np.zeros((4 * K, 3 * K))
    for k in range(K):
        t1 = np.cross(Lu[k], [0.0, 0.0, 1.0] if abs(Lu[k, 2]) < 0.9 else [1.0, 0.0, 0.0])
        t1 /= np.linalg.norm(t1)
        T[4 * k:4 * k + 3, 3 * k], T[4 * k:4 * k + 3, 3 * k + 1] = t1, np.cross(Lu[k], t1)
        T[4 * k + 3, 3 * k + 2] = 1.0
    cov = s * s * np.linalg.pinv(T.T @ S @ T, rcond=1e-12, hermitian=True)
    var = np.array([cov[3 * k, 3 * k] + cov[3 * k + 1, 3 * k + 1] for k in range(K)])
    return np.degrees(np.sqrt(np.maximum(var, 0.0)))
