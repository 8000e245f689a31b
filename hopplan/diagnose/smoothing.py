"""The smoothing spline that scipy's `make_smoothing_spline` chooses by generalised cross-validation,
found in a fraction of its time: `gcv_spline`.

scipy searches its smoothing level with `minimize_scalar` (bounded, on (0, n)), and each of the
search's ~40 GCV evaluations walks the n samples in Python loops over numpy scalars: about 1 s for
a 20 s recording at 100 Hz, twice per diagnosis (the command and the tracker's remainder), before
any fit can start. Here the same GCV is evaluated with the same operations in the same order
(so to the same bits), its banded products and the numerator's sums vectorised over the samples
and the one truly sequential part, the three central bands of the inverse (Hutchinson and de Hoog
1985), a loop over Python floats; the same search then picks the same level, and scipy fits the
spline at it. `tests/test_smoothing.py` checks the level and the spline against scipy's own.
"""

from __future__ import annotations

import numpy as np
from scipy.interpolate import BSpline, make_smoothing_spline
from scipy.linalg import cholesky_banded, solve_banded
from scipy.optimize import minimize_scalar


def gcv_spline(x: np.ndarray, y: np.ndarray, w: np.ndarray | None = None) -> BSpline:
    """`make_smoothing_spline(x, y, w)` (1-D y): the cubic smoothing spline at the GCV level."""
    x, y = np.ascontiguousarray(x, dtype=float), np.ascontiguousarray(y, dtype=float)
    w = np.ones(x.size) if w is None else np.ascontiguousarray(w, dtype=float)
    if x.ndim != 1 or y.shape != x.shape or w.shape != x.shape or x.size < 5 or np.any(np.diff(x) <= 0) \
            or np.any(w <= 0):
        return make_smoothing_spline(x, y, w)  # scipy says what is wrong
    return make_smoothing_spline(x, y, w, lam=gcv_level(x, y, w))


def gcv_level(x: np.ndarray, y: np.ndarray, w: np.ndarray) -> float:
    """The smoothing level scipy's GCV search finds for samples (x ascending, y, weights w)."""
    X, wE = _natural_bands(x, w)
    n = x.size
    XtX, XtE = _banded_xty(X, w, X), _banded_xty(X, w, wE)
    est = minimize_scalar(_gcv, bounds=(0, n), method="Bounded", args=(X, XtX, wE, XtE, y))
    if not est.success:
        raise ValueError(f"Unable to find minimum of the GCV function: {est.message}")
    return float(est.x)


def _divided_difference(x: np.ndarray) -> np.ndarray:
    """Coefficients of the divided difference on points x (rows: sets of points), as scipy's
    `_coeff_of_divided_diff` forms them (products in the same order)."""
    m = x.shape[-1]
    out = np.empty(x.shape)
    for i in range(m):
        pp = np.ones(x.shape[:-1])
        for k in range(m):
            if k != i:
                pp = pp * (x[..., i] - x[..., k])
        out[..., i] = 1.0 / pp
    return out


def _natural_bands(x: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The design matrix in the natural-spline basis and the penalty matrix over the weights, 5 bands
    each (LAPACK banded storage), as `make_smoothing_spline` builds them."""
    n = x.size
    t = np.r_[[x[0]] * 3, x, [x[-1]] * 3]
    B = BSpline.design_matrix(x, t, 3)
    X = np.zeros((5, n))
    for i in range(1, 4):
        X[i, 2:-2] = B[i: i - 4, 3:-3][np.diag_indices(n - 4)]
    X[1, 1] = B[0, 0]
    X[2, :2] = ((x[2] + x[1] - 2 * x[0]) * B[0, 0], B[1, 1] + B[1, 2])
    X[3, :2] = ((x[2] - x[0]) * B[1, 1], B[2, 2])
    X[1, -2:] = (B[-3, -3], (x[-1] - x[-3]) * B[-2, -2])
    X[2, -2:] = (B[-2, -3] + B[-2, -2], (2 * x[-1] - x[-2] - x[-3]) * B[-1, -1])
    X[3, -2] = B[-1, -1]
    wE = np.zeros((5, n))
    wE[2:, 0] = _divided_difference(x[:3]) / w[:3]
    wE[1:, 1] = _divided_difference(x[:4]) / w[:4]
    windows = np.lib.stride_tricks.sliding_window_view(x, 5)[: n - 4]  # x[j-2 : j+3], j = 2 .. n-3
    weights = np.lib.stride_tricks.sliding_window_view(w, 5)[: n - 4]
    wE[:, 2:n - 2] = ((windows[:, 4] - windows[:, 0])[:, None] * _divided_difference(windows) / weights).T
    wE[:-1, -2] = -_divided_difference(x[-4:]) / w[-4:]
    wE[:-2, -1] = _divided_difference(x[-3:]) / w[-3:]
    wE *= 6
    return X, wE


def _banded_xty(X: np.ndarray, w: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """The 4 unique bands of the symmetric product X^T W Y of two 5-banded matrices (W = diag(w))."""
    n = X.shape[1]
    Y = Y.copy()
    Y[2] *= w
    for i in range(2):
        Y[i, 2 - i:] *= w[:-2 + i]
        Y[3 + i, :-1 - i] *= w[1 + i:]
    res = np.zeros((4, n))
    for j in range(4):
        i = np.arange(n - j)
        acc = 0  # scipy's builtin sum starts from the integer 0
        for k in range(5 - j):
            acc = acc + X[j + k, i] * Y[k, i + j]
        res[-j - 1, j:] = acc
    return res


def _inverse_bands(A: np.ndarray) -> np.ndarray:
    """The 3 central bands of the inverse of the symmetric banded A (4 bands, upper storage):
    Hutchinson and de Hoog's recursion on its Cholesky factor, as scipy runs it."""
    U = cholesky_banded(A)
    for i in range(2, 5):
        U[-i, i - 1:] /= U[-1, :-i + 1]
    D = (1.0 / U[-1] ** 2).tolist()
    n = U.shape[1]
    u = [U[-k - 1].tolist() for k in range(4)]  # u[k][i + k]: U's entry (i, i + k)
    b = [[0.0] * n for _ in range(4)]  # b[d][i + d]: the inverse's entry (i, i + d)
    for i in range(n - 1, max(n - 4, -1), -1):  # the last rows, fewer than 3 after them
        rng = n - i - 1
        for j in range(rng, -1, -1):
            s = 0.0
            for k in range(1, rng + 1):
                d = abs(k - j) if j else k
                s -= u[k][i + k] * b[d][i + min(k, j) + d if j else i + k]
            b[j][i + j] = s + D[i] if j == 0 else s
    u1, u2, u3 = u[1], u[2], u[3]
    b0, b1, b2, b3 = b
    for i in range(n - 4, -1, -1):  # the same sums written out for rows with 3 after them
        b3[i + 3] = 0.0 - u1[i + 1] * b2[i + 3] - u2[i + 2] * b1[i + 3] - u3[i + 3] * b0[i + 3]
        b2[i + 2] = 0.0 - u1[i + 1] * b1[i + 2] - u2[i + 2] * b0[i + 2] - u3[i + 3] * b1[i + 3]
        b1[i + 1] = 0.0 - u1[i + 1] * b0[i + 1] - u2[i + 2] * b1[i + 2] - u3[i + 3] * b2[i + 3]
        b0[i] = 0.0 - u1[i + 1] * b1[i + 1] - u2[i + 2] * b2[i + 2] - u3[i + 3] * b3[i + 3] + D[i]
    out = np.array([b[3], b[2], b[1], b[0]])
    out[0] = 0.0
    return out


def _gcv(lam: float, X: np.ndarray, XtX: np.ndarray, wE: np.ndarray, XtE: np.ndarray, y: np.ndarray) -> float:
    """scipy's GCV criterion at level lam: mean squared residual over (1 - tr(A) / n)^2."""
    n = X.shape[1]
    c = solve_banded((2, 2), X + lam * wE, y)
    tmp = wE * c
    res = np.zeros(n)
    for j in range(5):  # res[i] += tmp[j, i + 2 - j], j ascending, where that index is inside
        lo, hi = max(0, j - 2), min(n, n + j - 2)
        res[lo:hi] += tmp[j, lo + 2 - j: hi + 2 - j]
    numer = np.linalg.norm(lam * res) ** 2 / n
    try:
        tr = _inverse_bands(XtX + lam * XtE) * XtX
    except np.linalg.LinAlgError:
        raise ValueError("Seems like the problem is ill-posed") from None
    tr[:-1] *= 2
    return numer / (1 - sum(sum(tr)) / n) ** 2
