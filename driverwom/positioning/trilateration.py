"""Trilateration: distances to known APs -> a position (report section 3.6, appendix C).

Five solvers, all vectorised across scans by ``solve_batch`` (or a ``Trilaterator``, which keeps
the per-AP-subset geometry between calls, as the per-scan engine needs):

* ``linear`` - appendix C exactly: the first heard AP is the linearising tool (j = 1), the
  sphere equations become ``A x = b`` (eq. 3.5-3.7, C.5-C.7), solved by least squares when
  more APs are heard than unknowns.
* ``coordinate-free`` - Thomas & Ros (2005), eq. 3.8, from Cayley-Menger (bi)determinants
  only. In 3-D three heard APs are the base triangle and the receiver the tip of the
  tetrahedron; in 2-D the planar form: two are the base segment and the receiver the apex of
  the triangle (the base: the largest triangle / longest segment among the heard APs). The
  remaining APs only choose between the two mirror solutions.
  When the measured lengths cannot close the triangle/tetrahedron (its squared area/volume
  determinant is negative) the fix is "out of reach", which is how the report counts failures.
* ``gauss-newton`` - what the report lacked: weighted non-linear least squares on the range
  residuals ``(|x - a_i| - d_i) / sigma_i`` (Gauss-Newton's normal equations, with Newton's
  curvature where it helps, in a trust region; answers agree with scipy's least_squares to
  a millimetre), weights from each distance's log-normal variance, Huber down-weighting of
  outliers, and the position covariance ``(J^T W J)^-1``.
* ``ml-rssi`` - maximum likelihood in the RSSI domain. Under log-normal shadowing the RSSI is
  ``const - slope log10(r)`` plus Gaussian noise, so its residual is, exactly,
  ``(ln|x - a_i| - ln d_i) / s_i`` with ``s_i`` the ln-distance sigma (recovered from the
  distance sigma by ``pathloss.ln_sigma_from``): the same solver in a better-behaved domain,
  where a far AP's huge distance error is just a few dB.
* ``plain-gauss-newton`` - the textbook method the others are measured against: unweighted
  least squares on the ranges, no outlier handling, covariance from the residuals.

``dim=2`` works in the x-y plane (the report's choice): anchors' z is ignored and distances are
taken as horizontal (an AP 1 m above the receiver at 5 m adds 0.1 m). No solver raises on bad
data: too few APs, collinear/coplanar APs, non-finite or non-positive distances and fixes
farther than max(MIN_MARGIN_M, the box's diagonal) outside the APs' bounding box all give a
``Fix`` with ``ok=False`` and a reason. ``solve_batch`` reads NaN as "AP not heard"; the
one-scan functions read it as bad input.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from itertools import combinations

import numpy as np

from .pathloss import ln_sigma_from

TOO_FEW = "too few APs"
OUT_OF_REACH = "out of reach"
DEGENERATE = "degenerate geometry"
NON_FINITE = "non-finite input"
NON_POSITIVE = "non-positive distance"
FAR_OUTSIDE = "far outside the APs"
NO_CONVERGENCE = "did not converge"
_REASONS = (
    "",
    TOO_FEW,
    OUT_OF_REACH,
    DEGENERATE,
    NON_FINITE,
    NON_POSITIVE,
    FAR_OUTSIDE,
    NO_CONVERGENCE,
)
(
    _TOO_FEW,
    _OUT_OF_REACH,
    _DEGENERATE,
    _NON_FINITE,
    _NON_POSITIVE,
    _FAR_OUTSIDE,
    _NO_CONVERGENCE,
) = range(1, len(_REASONS))

GEOMETRY_RTOL = 1e-3  # thinnest/longest spread of the heard APs below this = collinear/coplanar
MIN_MARGIN_M = 10.0  # a fix may lie this far (or one AP-box diagonal) outside the APs' box
HUBER_K = 1.5  # residuals beyond 1.5 sigma count linearly (95 % efficiency for Gaussian data)
MAX_ITER = 30
# Converged when a step moves less than STEP_TOL_M or changes the cost (chi^2 / 2 of the
# normalised residuals) by less than COST_TOL: Newton's steps shrink quadratically, so the
# strict values cost one iteration more than loose ones and leave exact data exact.
STEP_TOL_M = 1e-5
COST_TOL = 1e-9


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


# --- geometry of one set of heard APs ---------------------------------------------------------


@dataclass(frozen=True)
class _Geometry:
    """What every scan hearing exactly these APs shares: computed once per mask."""

    idx: np.ndarray  # heard AP columns, config order (idx[0] is appendix C's reference AP)
    a: np.ndarray  # (k, dim) their positions
    pinv: np.ndarray  # (dim, k-1) pseudo-inverse of appendix C's A
    base2: np.ndarray  # (k-1,) squared distances to the reference AP, C.4
    base: np.ndarray  # (dim,) positions in idx of coordinate-free's base segment / triangle


def _widest_base(a: np.ndarray) -> np.ndarray:
    """The coordinate-free base: the pair (2-D) or triangle (3-D) of heard APs with the
    largest Cayley-Menger determinant, i.e. the longest segment / largest triangle. With three
    APs in 2-D that is the report's choice up to order; with more it keeps the base away from
    the near-coincident or near-collinear choices a fixed "first APs" rule can make."""
    dim = a.shape[1]
    sq = np.sum((a[:, None] - a[None]) ** 2, axis=2)
    best, best_size = None, -np.inf
    for combo in combinations(range(len(a)), dim):
        size = float(cayley_menger(sq[np.ix_(combo, combo)]))
        if size > best_size * (1 + 1e-9):
            best, best_size = combo, size
    return np.array(best)


def _degenerate(points: np.ndarray, dim: int) -> bool:
    """Collinear (2-D) or coplanar (3-D) APs: the position is ambiguous along the missing
    direction, however many APs there are."""
    centred = points - points.mean(axis=0)
    s = np.linalg.svd(centred, compute_uv=False)
    return len(s) < dim or s[dim - 1] <= GEOMETRY_RTOL * max(s[0], 1e-12)


def _inv_small(H: np.ndarray) -> np.ndarray:
    """Inverses of a stack of symmetric 2x2 / 3x3 matrices by the adjugate: no exception on a
    singular one (NaN instead), and far cheaper than LAPACK for matrices this small."""
    adj = np.empty_like(H)
    if H.shape[-1] == 2:
        a, b, c = H[:, 0, 0], H[:, 0, 1], H[:, 1, 1]
        det = a * c - b * b
        adj[:, 0, 0], adj[:, 1, 1] = c, a
        adj[:, 0, 1] = adj[:, 1, 0] = -b
        scale = (a + c) ** 2
    else:
        r0, r1, r2 = H[:, 0], H[:, 1], H[:, 2]
        adj[:, 0], adj[:, 1], adj[:, 2] = np.cross(r1, r2), np.cross(r2, r0), np.cross(r0, r1)
        det = (r0 * adj[:, 0]).sum(axis=1)
        scale = (H[:, 0, 0] + H[:, 1, 1] + H[:, 2, 2]) ** 3
    good = np.abs(det) > 1e-12 * scale
    with np.errstate(divide="ignore", invalid="ignore"):
        adj /= det[:, None, None]
    adj[~good] = np.nan
    return adj


def _residual_cov(resid: np.ndarray, dof: int, unit_cov: np.ndarray) -> np.ndarray:
    """sigma unknown: scale the unit-weight covariance by the residual variance. ``dof`` =
    k - dim >= 1 always, as every solver needs k >= dim + 1 APs."""
    return unit_cov * (np.sum(resid**2, axis=1) / dof)[:, None, None]


# --- linear least squares (appendix C) --------------------------------------------------------


def _linear(geo: _Geometry, d: np.ndarray, sig: np.ndarray | None, x0=None):
    """Positions and covariances for rows of distances d (r, k)."""
    a, pinv = geo.a, geo.pinv
    rhs = 0.5 * (d[:, :1] ** 2 - d[:, 1:] ** 2 + geo.base2)  # b_i1, C.5
    x = a[0] + rhs @ pinv.T  # eq. 3.7; least squares when k - 1 > dim
    # d x / d d: d1 enters every b_i1 with +d1, d_i only b_i1 with -d_i.
    grad = np.empty((len(d), a.shape[1], a.shape[0]))
    grad[:, :, 0] = d[:, :1] * pinv.sum(axis=1)
    grad[:, :, 1:] = -d[:, None, 1:] * pinv[None]
    if sig is None:
        unit = np.einsum("mik,mjk->mij", grad, grad)
        resid = np.linalg.norm(x[:, None, :] - a[None], axis=2) - d
        return x, _residual_cov(resid, a.shape[0] - a.shape[1], unit), None
    return x, np.einsum("mik,mk,mjk->mij", grad, sig**2, grad), None


# --- coordinate-free (Thomas & Ros 2005, eq. 3.8) ---------------------------------------------


def cayley_menger(sq: np.ndarray) -> np.ndarray:
    """Thomas & Ros' bideterminant ``D(p1..pk; q1..qk) = 2 (-1/2)^k det [[0, 1^T], [1, M]]``
    of the (..., k, k) squared distances ``M_ij = |p_i - q_j|^2``. With p = q it is
    ``(k-1)!^2`` times the squared (k-1)-volume: D(p1, p2) = |p1p2|^2, D(p1, p2, p3) =
    4 area^2, D(p1..p4) = 36 volume^2, negative when the lengths cannot close the simplex."""
    k = sq.shape[-1]
    bordered = np.ones((*sq.shape[:-2], k + 1, k + 1))
    bordered[..., 0, 0] = 0.0
    bordered[..., 1:, 1:] = sq
    return 2.0 * (-0.5) ** k * np.linalg.det(bordered)


def _against_tip(base_sq: np.ndarray, cols: list[int], tip_sq: np.ndarray) -> np.ndarray:
    """Squared distances (r, k, k) of the k base points against base points ``cols`` and the
    receiver (last column, measured): the matrix of D(p1..pk; q1..q(k-1), p)."""
    sq = np.empty((len(tip_sq), len(base_sq), len(cols) + 1))
    sq[:, :, :-1] = base_sq[:, cols]
    sq[:, :, -1] = tip_sq
    return sq


def _with_tip(base_sq: np.ndarray, tip_sq: np.ndarray) -> np.ndarray:
    """Squared distances (r, k+1, k+1) among the k base points and the receiver."""
    k = len(base_sq)
    sq = np.zeros((len(tip_sq), k + 1, k + 1))
    sq[:, :k, :k] = base_sq
    sq[:, :k, k] = tip_sq
    sq[:, k, :k] = tip_sq
    return sq


def _coordinate_free(geo: _Geometry, d: np.ndarray, sig: np.ndarray | None, x0=None):
    a = geo.a
    dim = a.shape[1]
    rest = np.setdiff1d(np.arange(len(a)), geo.base)
    base, others = a[geo.base], a[rest]
    diff = base[:, None, :] - base[None, :, :]
    base_sq = np.einsum("ijk,ijk->ij", diff, diff)
    tip_sq = d[:, geo.base] ** 2
    volume = cayley_menger(_with_tip(base_sq, tip_sq))  # D(p1..p_dim, p)
    size = float(cayley_menger(base_sq))  # D(p1, p2) or D(p1, p2, p3)
    reach = volume >= -1e-9 * size * float(np.max(base_sq))  # tolerance for rounding only
    height = np.sqrt(np.clip(volume, 0.0, None))
    v1 = base[1] - base[0]
    if dim == 2:
        # p = p1 + (D(p1,p2; p1,p) v1 +- sqrt(D(p1,p2,p)) v1_perp) / D(p1,p2)
        along = cayley_menger(_against_tip(base_sq, [0], tip_sq))
        centre = base[0] + along[:, None] * v1 / size
        offset = height[:, None] * np.array([-v1[1], v1[0]]) / size
    else:
        # eq. 3.8, with Thomas & Ros' D(p1,p2,p3; p1,p2,p4) multiplying v2 (the report prints
        # D(p1,p2,p3; p1,p3,p4) twice, a typo: that one multiplies v1).
        v2 = base[2] - base[0]
        c1 = cayley_menger(_against_tip(base_sq, [0, 2], tip_sq))
        c2 = cayley_menger(_against_tip(base_sq, [0, 1], tip_sq))
        centre = base[0] + (-c1[:, None] * v1 + c2[:, None] * v2) / size
        offset = height[:, None] * np.cross(v1, v2) / size
    candidates = np.stack([centre + offset, centre - offset])  # (2, r, dim)
    ranges = np.linalg.norm(candidates[:, :, None, :] - others[None, None], axis=3)
    misfit = np.sum((ranges - d[None, :, rest]) ** 2, axis=2)  # the other APs pick the sign
    x = np.where((misfit[0] <= misfit[1])[:, None], candidates[0], candidates[1])
    # The fix rests on the base distances alone: its covariance is theirs, propagated through
    # the range geometry; without sigmas (and with no redundancy) it is unknown.
    if sig is None:
        cov = np.full((len(d), dim, dim), np.nan)
    else:
        _, jac, _ = _model(x, base, d[:, geo.base], sig[:, geo.base], 1.0, log_domain=False)
        cov = _inv_small(np.einsum("mki,mkj->mij", jac, jac))
    return x, cov, ~reach


# --- Gauss-Newton / Newton in a trust region, and ML in the RSSI domain ----------------------
#
# These solve every scan of a batch in one pass, whatever APs it heard: arrays span all the
# anchors, and an unheard AP's residual and Jacobian row are zero (``heard``), so it adds
# nothing to a cost, gradient or Hessian. One pass over (scans, anchors) instead of one per
# heard-AP subset: a walk meets ~15 subsets, and numpy's per-call cost was most of the time.


def _model(x, a, target, scale, heard, log_domain: bool):
    """Normalised residuals r (r, n), their Jacobian (r, n, dim) and curvature terms; zero
    where ``heard`` (r, n) is 0.

    Each residual's Hessian is ``k2 (I - b u u^T)`` with u the unit vector from the AP; as
    u u^T is proportional to J J^T, Newton's Hessian of 0.5 sum r^2 is
    ``sum (1 - r k1) J J^T + r k2 I``, returned as (c_jj, c_eye) = (1 - r k1, r k2).
    Range residual (rho - d) / sigma: k1 = sigma / rho, k2 = 1 / (rho sigma); log residual
    (ln rho - ln d) / s: k1 = 2 s, k2 = 1 / (rho^2 s)."""
    diff = x[:, None, :] - a[None]
    rng = np.maximum(np.sqrt(np.einsum("mkd,mkd->mk", diff, diff)), 1e-9)
    if log_domain:
        r = (np.log(rng) - target) / scale * heard
        inv = heard / (rng * rng * scale)
        return r, diff * inv[..., None], (1.0 - 2.0 * r * scale, r * inv)
    r = (rng - target) / scale * heard
    inv = heard / (rng * scale)
    return r, diff * inv[..., None], (1.0 - r * scale / rng, r * inv)


def _huber_cost(r: np.ndarray, k: float) -> np.ndarray:
    """Half the squared residuals up to ``k``, linear beyond; ``k`` = inf: plain least
    squares (the other branch would be inf - inf)."""
    if math.isinf(k):
        return 0.5 * np.sum(r * r, axis=1)
    ar = np.abs(r)
    return np.sum(np.where(ar <= k, 0.5 * r * r, k * ar - 0.5 * k * k), axis=1)


def _huber_weight(r: np.ndarray, k: float) -> np.ndarray:
    return np.minimum(1.0, k / np.maximum(np.abs(r), 1e-12))


def _newton_step(r, jac, curv, k: float):
    """The step ``-H^-1 g`` on the Huber cost (IRLS weights), H Newton's Hessian where it is
    positive definite - its curvature terms converge in a few steps where Gauss-Newton crawls
    along the flat valley of three APs with large residuals - else Gauss-Newton's, which
    always is, so every step points downhill."""
    w = _huber_weight(r, k)
    wj = jac * w[..., None]
    g = np.einsum("mki,mk->mi", wj, r)
    c_jj, c_eye = curv
    gauss = np.einsum("mki,mkj->mij", wj, jac)
    newton = np.einsum("mki,mkj->mij", wj * c_jj[..., None], jac)
    diag = np.arange(jac.shape[-1])
    newton[:, diag, diag] += (w * c_eye).sum(axis=1)[:, None]
    H = np.where(_positive_definite(newton)[:, None, None], newton, gauss)
    return -np.einsum("mij,mj->mi", _inv_small(H), g)


def _positive_definite(H: np.ndarray) -> np.ndarray:
    """Sylvester's criterion for a stack of 2x2 / 3x3 symmetric matrices."""
    pd = (H[:, 0, 0] > 0) & (H[:, 0, 0] * H[:, 1, 1] > H[:, 0, 1] ** 2)
    if H.shape[-1] == 3:
        pd &= np.linalg.det(H) > 0
    return pd


def _information(r, jac, k: float):
    """Fisher information of the (Huber-weighted) fit: the inverse position covariance."""
    return np.einsum("mk,mki,mkj->mij", _huber_weight(r, k), jac, jac)


def _trust_newton(x0, radius, a, target, scale, heard, log_domain: bool, k: float):
    """Trust-region Newton with Huber IRLS weights, all rows at once; rows leave the loop as
    they converge. Each row's step is the Newton step cut to its trust ``radius`` (metres),
    which doubles after a step that lowered the cost and shrinks to a quarter of a step that
    did not: one rejection, not Levenberg-Marquardt's several rounds of damping, tames an
    overshoot."""
    x = x0.copy()
    m = len(x)
    radius = radius.copy()
    r, jac, curv = _model(x, a, target, scale, heard, log_domain)
    step = _newton_step(r, jac, curv, k)
    cost = _huber_cost(r, k)
    active = np.ones(m, bool)
    for _ in range(MAX_ITER):
        sel = slice(None) if active.all() else np.flatnonzero(active)
        before, room = cost[sel], radius[sel]
        length = np.sqrt((step[sel] ** 2).sum(axis=1))
        with np.errstate(divide="ignore", invalid="ignore"):
            cut = np.minimum(1.0, room / length)
        length *= cut
        x_try = x[sel] + step[sel] * cut[:, None]
        r_try, jac_try, curv_try = _model(x_try, a, target[sel], scale[sel], heard[sel], log_domain)
        cost_try = _huber_cost(r_try, k)
        better = cost_try < before
        # Converged: the step (taken or not) is negligible, or a taken one gained next to
        # nothing; a NaN step (singular Hessian) ends the row too.
        done = ~(length >= STEP_TOL_M) | (better & (before - cost_try < COST_TOL))
        radius[sel] = np.where(better, np.maximum(room, 2.0 * length), 0.25 * length)
        if better.all():
            x[sel], r[sel], jac[sel], cost[sel] = x_try, r_try, jac_try, cost_try
            step[sel] = _newton_step(r_try, jac_try, curv_try, k)
        elif better.any():
            rows = np.arange(m)[sel][better]
            x[rows], r[rows], jac[rows], cost[rows] = (
                x_try[better],
                r_try[better],
                jac_try[better],
                cost_try[better],
            )
            step[rows] = _newton_step(
                r_try[better], jac_try[better], (curv_try[0][better], curv_try[1][better]), k
            )
        active[sel] = ~done
        if not active.any():
            break
    return x, r, jac


def _start(a, d, heard, target, scale, log_domain: bool, k: float) -> np.ndarray:
    """Where the iterative solvers begin: the heard APs' centroid weighted by 1/d, unless the
    linearised least-squares fix explains the ranges ten times better. From the centroid,
    under heavy shadowing, the iterations land in the right one of the cost's minima more
    often than from a linear fix (bench_solvers.py's data: 8.4 m vs 8.9 m mean error); with
    (nearly) exact ranges the linear fix is (nearly) the answer, and the centroid may lie in
    another minimum's basin. The linear fix here subtracts the mean sphere equation instead
    of appendix C's first one, so neither start depends on the order of the APs."""
    w = heard / d
    centroid = (w @ a) / w.sum(axis=1, keepdims=True)
    # |x|^2 - 2 a_i.x + |a_i|^2 = d_i^2, minus its mean over the heard i:
    # 2 (a_i - mean a).x = rhs_i, solved by its normal equations row by row
    count = heard.sum(axis=1, keepdims=True)
    a2 = np.sum(a * a, axis=1)
    d2 = d * d * heard
    mean_a = (heard @ a) / count
    A = 2.0 * (a[None] - mean_a[:, None]) * heard[..., None]  # (r, n, dim)
    rhs = (a2 - (heard @ a2)[:, None] / count) - (d2 - d2.sum(axis=1, keepdims=True) / count)
    lin = np.einsum(
        "mij,mj->mi", _inv_small(np.einsum("mki,mkj->mij", A, A)), np.einsum("mki,mk->mi", A, rhs)
    )
    lin_cost = _huber_cost(_model(lin, a, target, scale, heard, log_domain)[0], k)
    centroid_cost = _huber_cost(_model(centroid, a, target, scale, heard, log_domain)[0], k)
    return np.where((lin_cost < 0.1 * centroid_cost)[:, None], lin, centroid)


@dataclass(frozen=True)
class _Robust:
    """An iterative solver over whole batches: ``log_domain`` picks the ranges' or the RSSI's
    residuals, ``weighted`` the log-normal sigmas (else equal weights, covariance from the
    residuals) and ``huber_k`` the outlier handling (inf: plain least squares)."""

    log_domain: bool
    weighted: bool = True
    huber_k: float = HUBER_K

    def __call__(self, a, d, sig, heard, x0=None):
        """Rows of distances ``d`` and sigmas ``sig`` (r, n) to all anchors ``a`` (n, dim),
        ``heard`` (r, n) 1.0/0.0 (the unheard ones' values are never read)."""
        d = np.where(heard > 0, d, 1.0)
        sig = None if sig is None or not self.weighted else np.where(heard > 0, sig, 1.0)
        if self.log_domain:
            target = np.log(d)
            scale = np.ones_like(d) if sig is None else ln_sigma_from(d, sig)
        else:
            target, scale = d, np.ones_like(d) if sig is None else sig
        if x0 is None:
            start = _start(a, d, heard, target, scale, self.log_domain, self.huber_k)
        else:
            start = np.broadcast_to(x0, (len(d), a.shape[1]))
        # the ranges' own scale: curvature changes within it
        radius = 0.5 * np.where(heard > 0, d, np.inf).min(axis=1)
        x, r, jac = _trust_newton(
            np.array(start, dtype=float),
            radius,
            a,
            target,
            scale,
            heard,
            self.log_domain,
            self.huber_k,
        )
        unit = _inv_small(_information(r, jac, self.huber_k))
        if sig is None:
            return x, _residual_cov(r, heard.sum(axis=1) - a.shape[1], unit)
        return x, unit


PLAIN_GAUSS_NEWTON = "plain-gauss-newton"
_SOLVERS = {  # closed forms, solved per heard-AP subset
    "linear": _linear,
    "coordinate-free": _coordinate_free,
}
_ROBUST = {  # iterative, solved over whole batches
    "gauss-newton": _Robust(log_domain=False),
    "ml-rssi": _Robust(log_domain=True),
    PLAIN_GAUSS_NEWTON: _Robust(log_domain=False, weighted=False, huber_k=math.inf),
}


# --- public API -------------------------------------------------------------------------------


class Trilaterator:
    """Solvers bound to one set of anchors (n, 3): validates once and caches the geometry of
    every heard-AP subset it meets, so a single scan costs only its own arithmetic."""

    def __init__(self, anchors, dim: int = 2) -> None:
        if dim not in (2, 3):
            raise ValueError(f"dim must be 2 or 3, got {dim}")
        anchors = np.asarray(anchors, dtype=float)
        if anchors.ndim != 2 or anchors.shape[1] < dim:
            raise ValueError(f"anchors must be (n, {dim}) or (n, 3), got {anchors.shape}")
        self.dim = dim
        self.anchors = anchors[:, :dim]
        self.n = len(anchors)
        self.finite = bool(np.all(np.isfinite(self.anchors)))
        self.lo, self.hi = np.full(dim, -np.inf), np.full(dim, np.inf)  # nothing is solved
        if self.finite and self.n:
            lo, hi = self.anchors.min(axis=0), self.anchors.max(axis=0)
            margin = max(MIN_MARGIN_M, float(np.linalg.norm(hi - lo)))
            self.lo, self.hi = lo - margin, hi + margin
        self._bits = np.int64(1) << np.arange(self.n, dtype=np.int64)
        self._geometry: dict[int, _Geometry | None] = {}

    def geometry(self, key: int) -> _Geometry | None:
        """The cached geometry of heard-AP mask ``key`` (bit j = AP j), None if degenerate."""
        if key not in self._geometry:
            idx = np.flatnonzero((key >> np.arange(self.n)) & 1)
            a = self.anchors[idx]
            geo = None
            if not _degenerate(a, self.dim):
                A = a[1:] - a[0]  # C.7
                geo = _Geometry(idx, a, np.linalg.pinv(A), np.sum(A * A, axis=1), _widest_base(a))
            self._geometry[key] = geo
        return self._geometry[key]

    def solve(self, method: str, d, sigma=None, x0=None) -> BatchResult:
        """Positions for m scans: ``d`` (m, n) metres, NaN = unheard; ``sigma`` (m, n) each
        distance's standard deviation, or None for equal weights (covariance then from the
        residuals); ``x0`` (dim,) a start for the iterative solvers."""
        solver, robust = _SOLVERS.get(method), _ROBUST.get(method)
        if solver is None and robust is None:
            raise ValueError(
                f"unknown trilateration method {method!r}, expected one of {(*_SOLVERS, *_ROBUST)}"
            )
        d = np.asarray(d, dtype=float)
        if d.ndim == 1:
            d = d[None]
        if d.ndim != 2 or d.shape[1] != self.n:
            raise ValueError(f"distances {d.shape} do not match {self.n} anchors")
        m, dim = len(d), self.dim
        heard = ~np.isnan(d)
        values = d
        if sigma is not None:
            sigma = np.asarray(sigma, dtype=float)
            if sigma.shape != d.shape:
                sigma = np.broadcast_to(sigma, d.shape)
            heard &= ~np.isnan(sigma)
            values = np.concatenate([d, sigma], axis=1)  # one pass of checks over both
        filled = np.where(
            np.concatenate([heard, heard], axis=1) if sigma is not None else heard, values, 1.0
        )
        # Reason codes (index into _REASONS, 0 = fine); later checks take precedence.
        code = np.where(heard.sum(axis=1) < dim + 1, _TOO_FEW, 0)
        if sigma is not None:
            code[(filled[:, self.n :] <= 0).any(axis=1)] = _NON_FINITE
        code[(filled[:, : self.n] <= 0).any(axis=1)] = _NON_POSITIVE
        code[~np.isfinite(filled).all(axis=1) | (not self.finite)] = _NON_FINITE
        keys = np.where(code == 0, heard @ self._bits, -1)
        positions = np.full((m, dim), np.nan)
        cov = np.full((m, dim, dim), np.nan)
        for key, rows in _groups(keys):
            geo = self.geometry(key)
            if geo is None:
                code[rows] = _DEGENERATE
                continue
            if robust:
                continue  # solved below, with every other subset's scans
            sub = (slice(None), geo.idx) if len(rows) == m else np.ix_(rows, geo.idx)
            x, c, failed = solver(geo, d[sub], None if sigma is None else sigma[sub], x0)
            positions[rows], cov[rows] = x, c
            if failed is not None:
                code[rows[failed]] = _OUT_OF_REACH
        if robust:
            rows = np.flatnonzero(code == 0)
            if len(rows):
                sub = slice(None) if len(rows) == m else rows
                positions[rows], cov[rows] = robust(
                    self.anchors,
                    d[sub],
                    None if sigma is None else sigma[sub],
                    heard[sub].astype(float),
                    x0,
                )
        return self._finish(positions, cov, code)

    def _finish(self, positions, cov, code) -> BatchResult:
        with np.errstate(invalid="ignore"):
            far = ((positions < self.lo) | (positions > self.hi)).any(axis=1)
        wild = np.where(np.isfinite(positions).all(axis=1), _FAR_OUTSIDE * far, _NO_CONVERGENCE)
        code = np.where(code == 0, wild, code)
        ok = code == 0
        if not ok.all():
            positions[~ok] = np.nan
            cov[~ok] = np.nan
        return BatchResult(positions, ok, [_REASONS[c] for c in code.tolist()], cov)


def _groups(keys: np.ndarray):
    """(key, rows) for every valid heard-AP mask; one scan skips np.unique's sort."""
    if len(keys) == 1:
        if keys[0] >= 0:
            yield int(keys[0]), np.zeros(1, dtype=np.intp)
        return
    uniq, inverse = np.unique(keys, return_inverse=True)
    order = np.argsort(inverse, kind="stable")
    bounds = np.searchsorted(inverse[order], np.arange(len(uniq) + 1))
    for g, key in enumerate(uniq):
        if key >= 0:
            yield int(key), order[bounds[g] : bounds[g + 1]]


def solve_batch(method: str, anchors, d, dim: int = 2, sigma=None) -> BatchResult:
    """Positions for m scans at once: ``d`` (m, n) metres with NaN = unheard, ``sigma`` (m, n)
    metres (each distance's standard deviation) or None for equal weights."""
    return Trilaterator(anchors, dim).solve(method, d, sigma)


def _single(method: str, anchors, d, sigma, dim: int, x0=None) -> Fix:
    """One scan; unlike in a batch, NaN here is bad input, not an unheard AP."""
    d = np.asarray(d, dtype=float)
    finite = np.all(np.isfinite(d)) and (sigma is None or np.all(np.isfinite(sigma)))
    if not finite or (x0 is not None and not np.all(np.isfinite(x0))):
        return Fix(False, np.full(dim, np.nan), None, NON_FINITE)
    start = None if x0 is None else np.asarray(x0, dtype=float)[:dim]
    return Trilaterator(anchors, dim).solve(method, d[None], sigma, start).fix(0)


def linear(anchors, d, dim: int = 2, *, sigma=None) -> Fix:
    """Appendix C linearisation; the first AP is the reference, least squares when n > dim+1."""
    return _single("linear", anchors, d, sigma, dim)


def coordinate_free(anchors, d, dim: int = 2, *, sigma=None) -> Fix:
    """Thomas & Ros (2005) closed form, eq. 3.8; "out of reach" when the lengths don't close."""
    return _single("coordinate-free", anchors, d, sigma, dim)


def gauss_newton(anchors, d, sigma=None, dim: int = 2, x0=None) -> Fix:
    """Weighted, Huber-robust non-linear least squares on the ranges, with covariance.
    ``x0`` replaces the linear fix as the starting point."""
    return _single("gauss-newton", anchors, d, sigma, dim, x0)


def plain_gauss_newton(anchors, d, sigma=None, dim: int = 2, x0=None) -> Fix:
    """Textbook Gauss-Newton: unweighted least squares on the ranges, no outlier handling
    (``sigma`` is ignored). The plain baseline ``evaluate`` measures the others against."""
    return _single(PLAIN_GAUSS_NEWTON, anchors, d, sigma, dim, x0)


def ml_rssi(anchors, d, sigma=None, dim: int = 2, x0=None) -> Fix:
    """Maximum likelihood in the RSSI domain (log-normal shadowing), Huber-robust."""
    return _single("ml-rssi", anchors, d, sigma, dim, x0)


METHODS: dict[str, Callable[..., Fix]] = {
    "linear": linear,
    "coordinate-free": coordinate_free,
    "gauss-newton": gauss_newton,
    "ml-rssi": ml_rssi,
    PLAIN_GAUSS_NEWTON: plain_gauss_newton,
}
