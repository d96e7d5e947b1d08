"""Trilateration: distances to known APs -> a position (report section 3.6, appendix C).

Four solvers, all vectorised across scans by ``solve_batch``:

* ``linear`` - appendix C exactly: the first heard AP is the linearising tool (j = 1), the
  sphere equations become ``A x = b`` (eq. 3.5-3.7, C.5-C.7), solved by least squares when
  more APs are heard than unknowns.
* ``coordinate-free`` - Thomas & Ros (2005), eq. 3.8, from Cayley-Menger (bi)determinants
  only. In 3-D the first three heard APs are the base triangle and the receiver the tip of
  the tetrahedron; in 2-D the planar form: the first two are the base segment and the receiver
  the apex of the triangle. The remaining APs only choose between the two mirror solutions.
  When the measured lengths cannot close the triangle/tetrahedron (its squared area/volume
  determinant is negative) the fix is "out of reach", which is how the report counts failures.
* ``gauss-newton`` - what the report lacked: Levenberg-Marquardt on the range residuals
  ``(|x - a_i| - d_i) / sigma_i``, weights from each distance's log-normal variance, Huber
  down-weighting of outliers, and the position covariance ``(J^T W J)^-1``.
* ``ml-rssi`` - maximum likelihood in the RSSI domain. Under log-normal shadowing the RSSI is
  ``const - slope log10(r)`` plus Gaussian noise, so its residual is, exactly,
  ``(ln|x - a_i| - ln d_i) / s_i`` with ``s_i`` the ln-distance sigma (recovered from the
  distance sigma by ``pathloss.ln_sigma_from``): the same solver in a better-behaved domain,
  where a far AP's huge distance error is just a few dB.

``dim=2`` works in the x-y plane (the report's choice): anchors' z is ignored and distances are
taken as horizontal. No solver raises on bad data: too few APs, collinear/coplanar APs,
non-finite or non-positive distances and fixes far outside the APs' bounding box all give a
``Fix`` with ``ok=False`` and a reason.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .pathloss import ln_sigma_from

TOO_FEW = "too few APs"
OUT_OF_REACH = "out of reach"
DEGENERATE = "degenerate geometry"
NON_FINITE = "non-finite input"
NON_POSITIVE = "non-positive distance"
FAR_OUTSIDE = "far outside the APs"
NO_CONVERGENCE = "did not converge"

GEOMETRY_RTOL = 1e-3  # thinnest/longest spread of the heard APs below this = collinear/coplanar
MIN_MARGIN_M = 10.0  # a fix may lie this far (or one AP-box diagonal) outside the APs' box
HUBER_K = 1.5  # residuals beyond 1.5 sigma count linearly (95 % efficiency for Gaussian data)
MAX_ITER = 30
STEP_TOL_M = 1e-4


@dataclass
class Fix:
    ok: bool
    position: np.ndarray  # (dim,) metres, NaN when not ok
    cov: np.ndarray | None  # (dim, dim) m^2, None when not ok or unknown
    reason: str  # "" when ok


@dataclass
class BatchResult:
    positions: np.ndarray  # (m, dim), NaN where no fix
    ok: np.ndarray  # (m,) bool
    reasons: list[str]  # "" where ok
    cov: np.ndarray  # (m, dim, dim), NaN where no fix or unknown

    def fix(self, i: int) -> Fix:
        cov = self.cov[i] if self.ok[i] and np.all(np.isfinite(self.cov[i])) else None
        return Fix(bool(self.ok[i]), self.positions[i].copy(), cov, self.reasons[i])


# --- Cayley-Menger determinants ---------------------------------------------------------------

def cayley_menger(sq: np.ndarray) -> np.ndarray:
    """Thomas & Ros' bideterminant ``D(p1..pk; q1..qk) = 2 (-1/2)^k det [[0, 1^T], [1, M]]``
    of the (..., k, k) squared distances ``M_ij = |p_i - q_j|^2``. With p = q it is
    ``(k-1)!^2`` times the squared k-1 volume: D(p1, p2) = |p1p2|^2, D(p1, p2, p3) = 4 area^2,
    D(p1..p4) = 36 volume^2, negative when the lengths cannot close the simplex."""
    k = sq.shape[-1]
    bordered = np.ones((*sq.shape[:-2], k + 1, k + 1))
    bordered[..., 0, 0] = 0.0
    bordered[..., 1:, 1:] = sq
    return 2.0 * (-0.5) ** k * np.linalg.det(bordered)


def _pairwise_sq(points: np.ndarray) -> np.ndarray:
    diff = points[:, None, :] - points[None, :, :]
    return np.einsum("ijk,ijk->ij", diff, diff)


# --- shared batch machinery -------------------------------------------------------------------

class _Batch:
    """One call of ``solve_batch``: inputs checked, rows grouped by their heard-AP mask."""

    def __init__(self, anchors, d, sigma, dim: int) -> None:
        if dim not in (2, 3):
            raise ValueError(f"dim must be 2 or 3, got {dim}")
        anchors = np.asarray(anchors, dtype=float)
        d = np.atleast_2d(np.asarray(d, dtype=float))
        if anchors.ndim != 2 or anchors.shape[1] < dim or anchors.shape[0] != d.shape[1]:
            raise ValueError(f"anchors {anchors.shape} do not match distances {d.shape}")
        self.dim = dim
        self.anchors = anchors[:, :dim]
        self.d = d
        self.m, self.n = d.shape
        heard = ~np.isnan(d)
        if sigma is None:
            self.sigma = None
        else:
            self.sigma = np.broadcast_to(np.asarray(sigma, dtype=float), d.shape)
            heard &= ~np.isnan(self.sigma)
        self.heard = heard
        self.positions = np.full((self.m, dim), np.nan)
        self.cov = np.full((self.m, dim, dim), np.nan)
        self.reasons = np.full(self.m, "", dtype=object)
        bad_sigma = np.zeros(self.m, bool)
        if self.sigma is not None:
            s = np.where(heard, self.sigma, 1.0)
            bad_sigma = np.any(~np.isfinite(s) | (s <= 0), axis=1)
        dd = np.where(heard, d, 1.0)
        self.reasons[np.any(dd <= 0, axis=1)] = NON_POSITIVE
        self.reasons[np.any(~np.isfinite(dd), axis=1) | bad_sigma] = NON_FINITE
        if not np.all(np.isfinite(self.anchors)):
            self.reasons[:] = NON_FINITE
        count = heard.sum(axis=1)
        self.reasons[(self.reasons == "") & (count < dim + 1)] = TOO_FEW
        key = heard.astype(np.int64) @ (np.int64(1) << np.arange(self.n, dtype=np.int64))
        key[self.reasons != ""] = -1
        self.keys, self.group = np.unique(key, return_inverse=True)

    def groups(self):
        """(row indices, heard AP indices) per mask of well-posed geometry."""
        for g, key in enumerate(self.keys):
            if key < 0:
                continue
            rows = np.flatnonzero(self.group == g)
            idx = np.flatnonzero((int(key) >> np.arange(self.n)) & 1)
            if _degenerate(self.anchors[idx], self.dim):
                self.reasons[rows] = DEGENERATE
                continue
            yield rows, idx

    def sigmas(self, rows, idx) -> np.ndarray | None:
        return None if self.sigma is None else self.sigma[np.ix_(rows, idx)]

    def finish(self) -> BatchResult:
        ok = self.reasons == ""
        bad = ok & ~np.all(np.isfinite(self.positions), axis=1)
        self.reasons[bad] = NO_CONVERGENCE
        lo, hi = self.anchors.min(axis=0), self.anchors.max(axis=0)
        margin = max(MIN_MARGIN_M, float(np.linalg.norm(hi - lo)))
        with np.errstate(invalid="ignore"):
            far = np.any((self.positions < lo - margin) | (self.positions > hi + margin), axis=1)
        self.reasons[(self.reasons == "") & far] = FAR_OUTSIDE
        ok = self.reasons == ""
        self.positions[~ok] = np.nan
        self.cov[~ok] = np.nan
        return BatchResult(self.positions, ok, [str(r) for r in self.reasons], self.cov)


def _degenerate(points: np.ndarray, dim: int) -> bool:
    """Collinear (2-D) or coplanar (3-D) APs: the position is ambiguous along the missing
    direction, however many APs there are."""
    centred = points - points.mean(axis=0)
    s = np.linalg.svd(centred, compute_uv=False)
    return len(s) < dim or s[dim - 1] <= GEOMETRY_RTOL * max(s[0], 1e-12)


def _residual_cov(rows_resid: np.ndarray, dof: int, unit_cov: np.ndarray) -> np.ndarray:
    """sigma unknown: scale the unit-weight covariance by the residual variance (NaN when
    there is no redundancy to estimate it from)."""
    if dof <= 0:
        return np.full_like(unit_cov, np.nan)
    s2 = np.sum(rows_resid**2, axis=1) / dof
    return unit_cov * s2[:, None, None]


# --- linear least squares (appendix C) --------------------------------------------------------

def _linear_solve(a: np.ndarray, d: np.ndarray, sig: np.ndarray | None):
    """Positions (m, dim) and covariances for rows of distances d (m, k) to anchors a (k, dim)."""
    ref = a[0]
    A = a[1:] - ref  # C.7
    pinv = np.linalg.pinv(A)  # (dim, k-1): exact inverse for k-1 = dim (eq. 3.7), LS above
    base2 = np.sum(A**2, axis=1)  # d_i1^2, C.4
    rhs = 0.5 * (d[:, :1] ** 2 - d[:, 1:] ** 2 + base2)  # b_i1, C.5
    x = ref + rhs @ pinv.T
    # d x / d d: d1 enters every b_i1 with +d1, d_i only b_i1 with -d_i.
    grad = np.empty((len(d), a.shape[1], a.shape[0]))
    grad[:, :, 0] = d[:, :1] * pinv.sum(axis=1)
    grad[:, :, 1:] = -d[:, None, 1:] * pinv[None]
    if sig is None:
        unit = np.einsum("mik,mjk->mij", grad, grad)
        resid = np.linalg.norm(x[:, None, :] - a[None], axis=2) - d
        return x, _residual_cov(resid, a.shape[0] - a.shape[1], unit)
    return x, np.einsum("mik,mk,mjk->mij", grad, sig**2, grad)


def _linear_group(b: _Batch, rows, idx) -> None:
    b.positions[rows], b.cov[rows] = _linear_solve(
        b.anchors[idx], b.d[np.ix_(rows, idx)], b.sigmas(rows, idx))


# --- coordinate-free (Thomas & Ros 2005, eq. 3.8) ---------------------------------------------

def _bideterminant(base_sq: np.ndarray, cols: list[int], tip_sq: np.ndarray) -> np.ndarray:
    """D(base; base[cols] + tip) for each row: the base points against the base points in
    ``cols`` plus the receiver, whose squared distances to the base are ``tip_sq`` (m, k)."""
    m, k = tip_sq.shape
    sq = np.empty((m, k, k))
    sq[:, :, : k - 1] = base_sq[:, cols]
    sq[:, :, k - 1] = tip_sq
    return cayley_menger(sq)


def _coordinate_free_group(b: _Batch, rows, idx) -> None:
    dim = b.dim
    a = b.anchors[idx]
    base = a[:dim]
    d = b.d[np.ix_(rows, idx)]
    tip_sq = d[:, :dim] ** 2
    base_sq = _pairwise_sq(base)
    m = len(rows)
    volume = cayley_menger(np.broadcast_to(_full_sq(base_sq, tip_sq), (m, dim + 1, dim + 1)))
    size = float(cayley_menger(base_sq))  # D(p1, p2) or D(p1, p2, p3)
    tol = 1e-9 * size * float(np.max(base_sq))
    reach = volume >= -tol
    height = np.sqrt(np.clip(volume, 0.0, None))
    v1 = base[1] - base[0]
    if dim == 2:
        # p = p1 + (D(p1,p2; p1,p) v1 +- sqrt(D(p1,p2,p)) v1_perp) / D(p1,p2)
        along = _bideterminant(base_sq, [0], tip_sq)
        perp = np.array([-v1[1], v1[0]])
        centre = base[0] + along[:, None] * v1 / size
        offset = height[:, None] * perp / size
    else:
        # eq. 3.8, with Thomas & Ros' second determinant D(p1,p2,p3; p1,p2,p4) for v2 (the
        # report prints D(p1,p2,p3; p1,p3,p4) twice, a typo: that one multiplies v1).
        v2 = base[2] - base[0]
        c1 = _bideterminant(base_sq, [0, 2], tip_sq)
        c2 = _bideterminant(base_sq, [0, 1], tip_sq)
        centre = base[0] + (-c1[:, None] * v1 + c2[:, None] * v2) / size
        offset = height[:, None] * np.cross(v1, v2) / size
    candidates = np.stack([centre + offset, centre - offset])  # (2, m, dim)
    extra, extra_d = a[dim:], d[:, dim:]
    ranges = np.linalg.norm(candidates[:, :, None, :] - extra[None, None], axis=3)
    misfit = np.sum((ranges - extra_d[None]) ** 2, axis=2)  # (2, m)
    x = np.where((misfit[0] <= misfit[1])[:, None], candidates[0], candidates[1])
    b.positions[rows] = x
    b.reasons[rows[~reach]] = OUT_OF_REACH
    # The fix rests on the base distances alone, so its covariance is theirs propagated
    # through the range geometry; without sigmas (and no redundancy) it is unknown.
    if b.sigma is not None:
        b.cov[rows] = _range_cov(x, base, d[:, :dim], b.sigmas(rows, idx)[:, :dim])


def _full_sq(base_sq: np.ndarray, tip_sq: np.ndarray) -> np.ndarray:
    """Squared distances among base points + receiver, (m, k+1, k+1)."""
    m, k = tip_sq.shape
    sq = np.zeros((m, k + 1, k + 1))
    sq[:, :k, :k] = base_sq
    sq[:, :k, k] = tip_sq
    sq[:, k, :k] = tip_sq
    return sq


# --- Gauss-Newton / Levenberg-Marquardt and ML in the RSSI domain -----------------------------

def _model(x, a, target, scale, log_domain: bool):
    """Normalised residuals (m, k) and their Jacobian (m, k, dim) at positions x (m, dim)."""
    diff = x[:, None, :] - a[None]
    rng = np.maximum(np.sqrt(np.einsum("mkd,mkd->mk", diff, diff)), 1e-9)
    if log_domain:
        r = (np.log(rng) - target) / scale
        jac = diff / (rng**2 * scale)[..., None]
    else:
        r = (rng - target) / scale
        jac = diff / (rng * scale)[..., None]
    return r, jac


def _huber_cost(r: np.ndarray) -> np.ndarray:
    ar = np.abs(r)
    return np.sum(np.where(ar <= HUBER_K, 0.5 * r**2, HUBER_K * ar - 0.5 * HUBER_K**2), axis=1)


def _normal(r, jac, weight_mask):
    w = weight_mask * np.minimum(1.0, HUBER_K / np.maximum(np.abs(r), 1e-12))
    H = np.einsum("mk,mki,mkj->mij", w, jac, jac)
    g = np.einsum("mk,mki,mk->mi", w, jac, r)
    return H, g


def _range_cov(x, a, d, sig) -> np.ndarray:
    """(J^T J)^-1 of the normalised range residuals at x: the position covariance."""
    r, jac = _model(x, a, d, sig, log_domain=False)
    H, _ = _normal(r, jac, np.ones_like(r))
    return _inv(H)


def _inv(H: np.ndarray) -> np.ndarray:
    out = np.full_like(H, np.nan)
    good = np.abs(np.linalg.det(H)) > 1e-12 * np.einsum("mii->m", H) ** H.shape[-1]
    out[good] = np.linalg.inv(H[good])
    return out


def _domain(d, sig, log_domain: bool):
    if log_domain:
        scale = 1.0 if sig is None else ln_sigma_from(d, sig)
        return np.log(d), np.broadcast_to(scale, d.shape)
    return d, np.broadcast_to(1.0 if sig is None else sig, d.shape)


def _lm(x0, a, target, scale, log_domain: bool):
    """Levenberg-Marquardt with Huber IRLS weights, all rows at once."""
    x = x0.copy()
    m, dim = x.shape
    lam = np.full(m, 1e-3)
    ones = np.ones_like(target)
    eye = np.eye(dim)
    r, jac = _model(x, a, target, scale, log_domain)
    cost = _huber_cost(r)
    active = np.ones(m, bool)
    for _ in range(MAX_ITER):
        H, g = _normal(r[active], jac[active], ones[active])
        damp = lam[active, None, None] * (H * eye + 1e-9 * eye)
        step = -np.linalg.solve(H + damp, g[..., None])[..., 0]
        x_try = x[active] + step
        r_try, jac_try = _model(x_try, a, target[active], scale[active], log_domain)
        cost_try = _huber_cost(r_try)
        better = cost_try < cost[active]
        rows = np.flatnonzero(active)
        up = rows[better]
        x[up], r[up], jac[up], cost[up] = x_try[better], r_try[better], jac_try[better], \
            cost_try[better]
        lam[rows] = np.where(better, lam[rows] * 0.3, lam[rows] * 10.0)
        small = np.linalg.norm(step, axis=1) < STEP_TOL_M
        active[rows[(better & small) | (lam[rows] > 1e8)]] = False
        if not active.any():
            break
    return x, r, jac


def _robust_solve(a, d, sig, x0, log_domain: bool):
    target, scale = _domain(d, sig, log_domain)
    x, r, jac = _lm(x0, a, np.asarray(target, float), np.ascontiguousarray(scale), log_domain)
    unit = _inv(_normal(r, jac, np.ones_like(r))[0])
    if sig is None:
        return x, _residual_cov(r, a.shape[0] - a.shape[1], unit)
    return x, unit


def _robust_group(b: _Batch, rows, idx, log_domain: bool) -> None:
    a, d, sig = b.anchors[idx], b.d[np.ix_(rows, idx)], b.sigmas(rows, idx)
    b.positions[rows], b.cov[rows] = _robust_solve(a, d, sig, _start(a, d, sig), log_domain)


def _start(a, d, sig) -> np.ndarray:
    """The linear fix where it lies among the APs, else the centroid weighted by 1/d."""
    x0, _ = _linear_solve(a, d, sig)
    w = 1.0 / d
    centroid = (w @ a) / w.sum(axis=1, keepdims=True)
    lo, hi = a.min(axis=0), a.max(axis=0)
    pad = 0.5 * np.linalg.norm(hi - lo)
    inside = np.all((x0 >= lo - pad) & (x0 <= hi + pad), axis=1)
    return np.where(inside[:, None], x0, centroid)


# --- public API -------------------------------------------------------------------------------

_GROUP_SOLVERS: dict[str, Callable[[_Batch, np.ndarray, np.ndarray], None]] = {
    "linear": _linear_group,
    "coordinate-free": _coordinate_free_group,
    "gauss-newton": lambda b, rows, idx: _robust_group(b, rows, idx, log_domain=False),
    "ml-rssi": lambda b, rows, idx: _robust_group(b, rows, idx, log_domain=True),
}


def solve_batch(method: str, anchors, d, dim: int = 2, sigma=None) -> BatchResult:
    """Positions for m scans at once: ``d`` (m, n) metres with NaN = unheard, ``sigma`` (m, n)
    metres (each distance's standard deviation) or None for equal weights."""
    if method not in _GROUP_SOLVERS:
        raise ValueError(f"unknown trilateration method {method!r}, expected one of "
                         f"{tuple(_GROUP_SOLVERS)}")
    batch = _Batch(anchors, d, sigma, dim)
    solve = _GROUP_SOLVERS[method]
    for rows, idx in batch.groups():
        solve(batch, rows, idx)
    return batch.finish()


def _single(method: str, anchors, d, sigma, dim: int) -> Fix:
    d = np.asarray(d, dtype=float)
    if not np.all(np.isfinite(d)) or (sigma is not None and not np.all(np.isfinite(sigma))):
        return Fix(False, np.full(dim, np.nan), None, NON_FINITE)
    sig = None if sigma is None else np.asarray(sigma, dtype=float)[None]
    return solve_batch(method, anchors, d[None], dim, sig).fix(0)


def linear(anchors, d, dim: int = 2, *, sigma=None) -> Fix:
    """Appendix C linearisation; the first AP is the reference, least squares when n > dim+1."""
    return _single("linear", anchors, d, sigma, dim)


def coordinate_free(anchors, d, dim: int = 2, *, sigma=None) -> Fix:
    """Thomas & Ros (2005) closed form, eq. 3.8; "out of reach" when the lengths don't close."""
    return _single("coordinate-free", anchors, d, sigma, dim)


def gauss_newton(anchors, d, sigma=None, dim: int = 2, x0=None) -> Fix:
    """Weighted, Huber-robust non-linear least squares on the ranges, with covariance.
    ``x0`` replaces the linear fix as the starting point."""
    return _robust_single(anchors, d, sigma, dim, x0, log_domain=False)


def ml_rssi(anchors, d, sigma=None, dim: int = 2, x0=None) -> Fix:
    """Maximum likelihood in the RSSI domain (log-normal shadowing), Huber-robust."""
    return _robust_single(anchors, d, sigma, dim, x0, log_domain=True)


def _robust_single(anchors, d, sigma, dim, x0, log_domain: bool) -> Fix:
    method = "ml-rssi" if log_domain else "gauss-newton"
    if x0 is None:
        return _single(method, anchors, d, sigma, dim)
    d = np.asarray(d, dtype=float)
    if not (np.all(np.isfinite(d)) and np.all(np.isfinite(x0))):
        return Fix(False, np.full(dim, np.nan), None, NON_FINITE)
    batch = _Batch(anchors, d[None], None if sigma is None else np.asarray(sigma)[None], dim)
    start = np.asarray(x0, dtype=float)[None, :dim]
    for rows, idx in batch.groups():
        a, dd, sig = batch.anchors[idx], batch.d[np.ix_(rows, idx)], batch.sigmas(rows, idx)
        batch.positions[rows], batch.cov[rows] = _robust_solve(a, dd, sig, start, log_domain)
    return batch.finish().fix(0)


METHODS: dict[str, Callable[..., Fix]] = {
    "linear": linear,
    "coordinate-free": coordinate_free,
    "gauss-newton": gauss_newton,
    "ml-rssi": ml_rssi,
}
