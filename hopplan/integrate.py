"""Numerical integration for the reference simulator and the release map, in numpy alone.

- `solve`: an initial value problem y' = f(t, y) by the variable-order (1-5), quasi-constant
  step numerical differentiation formulas (NDF, the BDF family of Shampine and Reichelt,
  "The MATLAB ODE suite", SIAM J. Sci. Comput. 18, 1997; Klopfenstein's kappa), with a
  finite-difference Jacobian kept until the Newton iteration stalls, a dense output (each
  step's interpolating polynomial) and one terminal event located on it (Brent's method).
  The servo's position loop makes the toss stiff once a vehicle is free (a fast mode of about
  -kd / I, -1300 /s on the NPS arm): explicit methods needed 3.7 to 6 times more evaluations.
- `cumulative_simpson`: the running integral of samples (Simpson's rule on each interval).

Why not scipy.integrate: importing it costs 0.3-0.4 s, a third of a `hopplan plan` or
`hopplan simulate` process (it pulls in scipy.optimize, scipy.sparse and scipy.special);
the simulator needs only this. The algorithm is scipy's BDF method (same coefficients,
step and order control, Newton test), written lean for the small dense systems here.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial

import numpy as np

MAX_ORDER = 5
NEWTON_MAXITER = 4
NEWTON_TOL = 0.03  # of the local error tolerance, left in the Newton iterate
RATE_START = 0.7  # the Newton contraction assumed with a new Jacobian (LSODE's)
MIN_FACTOR = 0.2  # of a step size change after a rejected step
MAX_FACTOR = 10.0  # and after an accepted one
EPS = float(np.finfo(float).eps)
_KAPPA = np.array([0.0, -0.1850, -1 / 9, -0.0823, -0.0415, 0.0])
_GAMMA = np.concatenate(([0.0], np.cumsum(1.0 / np.arange(1, MAX_ORDER + 1))))
_ALPHA = (1.0 - _KAPPA) * _GAMMA
_ERROR_CONST = _KAPPA * _GAMMA + 1.0 / np.arange(1, MAX_ORDER + 2)
_PSI = [_GAMMA[1:k + 1] / _ALPHA[k] for k in range(MAX_ORDER + 1)]  # psi = _PSI[order] @ D[1:order + 1]

Fun = Callable[[float, np.ndarray], np.ndarray]
Event = Callable[[float, np.ndarray], float]


class IntegrationError(RuntimeError):
    """The step size fell below what the floating-point time can resolve."""


@dataclass(frozen=True, eq=False)
class Solution:
    """A dense solution on [t[0], t[-1]]: `sol(t)` is y at a time t [s] in that span.

    `event_time` is where the event stopped the run (then t[-1] == event_time), else None.
    """

    t: np.ndarray  # (steps + 1,) the step boundaries
    _steps: list[tuple[float, float, np.ndarray]]  # per step: its end, its size, D[:order + 1]
    event_time: float | None
    nfev: int  # evaluations of the right-hand side, the Jacobian's included

    def __call__(self, t: float) -> np.ndarray:
        """y at t, from the interpolating polynomial of the step that holds t."""
        k = min(max(bisect.bisect_left(self.t, t) - 1, 0), len(self._steps) - 1)
        return _interpolate(self._steps[k], t)


_RANGE = [np.arange(k, dtype=float) for k in range(MAX_ORDER + 1)]  # 0 .. order - 1


def _interpolate(step: tuple[float, float, np.ndarray], t: float) -> np.ndarray:
    """A step's interpolating polynomial at t: D[0] + sum_j D[j] prod_{i<j} (t - t_end + i h) / ((i + 1) h)."""
    t_end, h, D = step
    r = _RANGE[D.shape[0] - 1]
    return D[0] + np.cumprod(((t - t_end) / h + r) / (r + 1)) @ D[1:]


def _rms(x: np.ndarray) -> float:
    """Root mean square of a vector."""
    return math.sqrt(float(x @ x) / x.size)


def _change_D(D: np.ndarray, order: int, factor: float) -> None:
    """Rescale the backward differences in place to a step size `factor` times the current one."""
    a, b, U = _CHANGE[order]
    R = np.cumprod(a - factor * b, axis=0)
    D[:order + 1] = (R @ U).T @ D[:order + 1]


def _change_tables(order: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """R(factor) = cumprod(a - factor b) and U = R(1) of Shampine and Reichelt's step change."""
    i = np.arange(1, order + 1)[:, None]
    j = np.arange(1, order + 1)
    a, b = np.zeros((order + 1, order + 1)), np.zeros((order + 1, order + 1))
    a[0] = 1.0
    a[1:, 1:] = (i - 1) / i
    b[1:, 1:] = j / i
    return a, b, np.cumprod(a - b, axis=0)


_CHANGE = [_change_tables(k) for k in range(MAX_ORDER + 1)]


def _jacobian(fun: Fun, t: float, y: np.ndarray, f: np.ndarray, threshold: np.ndarray) -> np.ndarray:
    """Forward-difference Jacobian df/dy at (t, y), f = fun(t, y); each step at least sqrt(eps) * threshold."""
    n = y.size
    J = np.empty((n, n))
    yp = y.copy()
    for i in range(n):
        h = math.sqrt(EPS) * max(abs(y[i]), threshold[i])
        yp[i] = y[i] + h
        h = yp[i] - y[i]  # the step the floats actually took
        J[:, i] = (fun(t, yp) - f) / h
        yp[i] = y[i]
    return J


def _initial_step(fun: Fun, t0: float, y0: np.ndarray, f0: np.ndarray, span: float, rtol: float,
                  atol: float) -> float:
    """First step size for a first-order method (Hairer, Norsett and Wanner, Sec. II.4)."""
    scale = atol + np.abs(y0) * rtol
    d0, d1 = _rms(y0 / scale), _rms(f0 / scale)
    h0 = 1e-6 if d0 < 1e-5 or d1 < 1e-5 else 0.01 * d0 / d1
    h0 = min(h0, span)
    d2 = _rms((fun(t0 + h0, y0 + h0 * f0) - f0) / scale) / h0
    h1 = max(1e-6, h0 * 1e-3) if d1 <= 1e-15 and d2 <= 1e-15 else (0.01 / max(d1, d2)) ** 0.5
    return min(100 * h0, h1, span)


def _event_on(event: Event, step: tuple[float, float, np.ndarray], t: float) -> float:
    """The event function on a step's interpolating polynomial."""
    return event(t, _interpolate(step, t))


def _root(g: Callable[[float], float], a: float, b: float, ga: float, gb: float) -> float:
    """A root of g in [a, b] with g(a) and g(b) of opposite signs (or one zero): Brent's method,
    to 4 eps relative (the root of a jump is the jump)."""
    if ga == 0.0:
        return a
    if gb == 0.0:
        return b
    c, gc, e = a, ga, b - a
    d = e
    while True:
        if gb * gc > 0.0:
            c, gc, e = a, ga, b - a
            d = e
        if abs(gc) < abs(gb):
            a, b, c = b, c, b
            ga, gb, gc = gb, gc, gb
        tol = 4 * EPS * abs(b) + 2 * EPS
        m = 0.5 * (c - b)
        if abs(m) <= tol or gb == 0.0:
            return b
        if abs(e) >= tol and abs(ga) > abs(gb):
            s = gb / ga
            if a == c:  # secant
                p, q = 2 * m * s, 1 - s
            else:  # inverse quadratic
                q_, r = ga / gc, gb / gc
                p = s * (2 * m * q_ * (q_ - r) - (b - a) * (r - 1))
                q = (q_ - 1) * (r - 1) * (s - 1)
            if p > 0:
                q = -q
            p = abs(p)
            if 2 * p < min(3 * m * q - abs(tol * q), abs(e * q)):
                e, d = d, p / q
            else:
                d = e = m
        else:
            d = e = m
        a, ga = b, gb
        b += d if abs(d) > tol else math.copysign(tol, m)
        gb = g(b)


def solve(fun: Fun, t0: float, t1: float, y0: np.ndarray, *, rtol: float, atol: float,
          event: Event | None = None, direction: int = 0) -> Solution:
    """Integrate y' = fun(t, y) from t0 to t1 > t0 (or to the first root of `event`), densely.

    The event stops the run where event(t, y(t)) changes sign: from below to above for
    `direction` +1, from above to below for -1, either way for 0 (as scipy's solve_ivp).
    Errors are held to atol + rtol |y| per component (root mean square over the components).
    """
    y = np.array(y0, dtype=float)
    n = y.size
    nfev = 0

    def counted(t: float, yy: np.ndarray) -> np.ndarray:
        nonlocal nfev
        nfev += 1
        return fun(t, yy)

    f = counted(t0, y)
    threshold = np.full(n, atol / rtol)
    newton_tol = max(10 * EPS / rtol, NEWTON_TOL)
    rate = RATE_START
    h_abs = _initial_step(counted, t0, y, f, t1 - t0, rtol, atol)
    J = _jacobian(counted, t0, y, f, threshold)
    eye = np.eye(n)
    D = np.zeros((MAX_ORDER + 3, n))
    D[0], D[1] = y, f * h_abs
    order, n_equal = 1, 0
    inv: np.ndarray | None = None  # (I - c J)^-1 for the current step size and order
    ts, steps = [t0], []
    t = t0
    g_old = event(t0, y) if event is not None else 0.0
    event_time = None

    while t < t1:
        min_step = 10 * (math.nextafter(t, math.inf) - t)
        if h_abs < min_step:
            _change_D(D, order, min_step / h_abs)
            h_abs, n_equal, inv = min_step, 0, None
        weight = 1.0 / (atol + rtol * np.abs(D[0]))  # per component, held for the step (as LSODE's)
        current_jac = False
        while True:  # until a step is accepted
            if h_abs < min_step:
                raise IntegrationError(f"step size {h_abs:.3g} s too small at t = {t:.9g} s")
            t_new = t + h_abs
            if t_new > t1:
                t_new = t1
                _change_D(D, order, (t1 - t) / h_abs)
                n_equal, inv = 0, None
            h_abs = h = t_new - t
            y_pred = D[:order + 1].sum(axis=0)
            psi = _PSI[order] @ D[1:order + 1]
            c = h / _ALPHA[order]
            while True:  # Newton, refreshing the Jacobian once if it stalls
                if inv is None:
                    inv = np.linalg.inv(eye - c * J)
                converged, n_iter, d, rate = _newton(counted, t_new, y_pred, c, psi, inv, weight, newton_tol, rate)
                if converged or current_jac:
                    break
                J = _jacobian(counted, t_new, y_pred, counted(t_new, y_pred), threshold)
                inv, current_jac, rate = None, True, RATE_START
            if not converged:
                h_abs *= 0.5
                _change_D(D, order, 0.5)
                n_equal, inv = 0, None
                continue
            safety = 0.9 * (2 * NEWTON_MAXITER + 1) / (2 * NEWTON_MAXITER + n_iter)
            error_norm = _ERROR_CONST[order] * _rms(d * weight)
            if error_norm > 1:
                factor = max(MIN_FACTOR, safety * error_norm ** (-1 / (order + 1)))
                h_abs *= factor
                _change_D(D, order, factor)
                n_equal, inv = 0, None
                continue
            break

        n_equal += 1
        t_old, t = t, t_new
        D[order + 2] = d - D[order + 1]
        D[order + 1] = d
        D[order::-1] += D[order + 1:0:-1].cumsum(axis=0)  # D[i] += D[i + 1], from i = order down
        steps.append((t, h, D[:order + 1].copy()))
        ts.append(t)

        if event is not None:
            g_new = event(t, D[0])
            if (g_old <= 0 <= g_new and direction >= 0) or (g_old >= 0 >= g_new and direction <= 0):
                event_time = _root(partial(_event_on, event, steps[-1]), t_old, t, g_old, g_new)
                ts[-1] = event_time
                break
            g_old = g_new

        if n_equal < order + 1:
            continue
        # Order and size of the next steps, from the error estimates at the orders around this one.
        error_m = _ERROR_CONST[order - 1] * _rms(D[order] * weight) if order > 1 else math.inf
        error_p = _ERROR_CONST[order + 1] * _rms(D[order + 2] * weight) if order < MAX_ORDER else math.inf
        factors = [e ** (-1 / (order + k)) if e > 0 else math.inf for k, e in enumerate((error_m, error_norm, error_p))]
        best = max(range(3), key=factors.__getitem__)
        factor = min(MAX_FACTOR, safety * factors[best])
        order += best - 1
        h_abs *= factor
        _change_D(D, order, factor)
        n_equal, inv = 0, None

    return Solution(np.array(ts), steps, event_time, nfev)


def _newton(fun: Fun, t: float, y_pred: np.ndarray, c: float, psi: np.ndarray, inv: np.ndarray,
            weight: np.ndarray, tol: float, rate: float) -> tuple[bool, int, np.ndarray, float]:
    """The simplified Newton iteration of one NDF step: (converged, iterations, y - y_pred, rate).

    `rate` is the contraction seen before with this Jacobian, so that one iteration can
    suffice (as in Hindmarsh's LSODE); it is updated from the corrections made here.
    """
    d = None
    dy_norm_old = 0.0
    for k in range(NEWTON_MAXITER):
        f = fun(t, y_pred if d is None else y_pred + d)
        if not math.isfinite(float(f @ f)):
            return False, k + 1, y_pred * 0.0 if d is None else d, rate
        dy = inv @ (c * f - psi if d is None else c * f - psi - d)
        dy_norm = _rms(dy * weight)
        if k:
            rate = max(0.2 * rate, dy_norm / dy_norm_old)
            if rate >= 1 or rate ** (NEWTON_MAXITER - k) / (1 - rate) * dy_norm > tol:
                return False, k + 1, d, rate
        d = dy if d is None else d + dy
        if dy_norm * min(1.0, 1.5 * rate) < tol:
            return True, k + 1, d, rate
        dy_norm_old = dy_norm
    return False, NEWTON_MAXITER, d, rate


def cumulative_simpson(y: np.ndarray, x: np.ndarray) -> np.ndarray:
    """The running integral of samples y(x) from x[0], starting at 0 (len(x) values; x increasing).

    Composite Simpson: intervals 2k and 2k + 1 are integrated on the parabola through their three
    points, the last interval (of an odd number) on the parabola through it and the one before;
    trapezoids below three points. The same sums as scipy's cumulative_simpson.
    """
    y, x = np.asarray(y, dtype=float), np.asarray(x, dtype=float)
    dx = np.diff(x)
    if x.size < 3:
        return np.concatenate(([0.0], np.cumsum(0.5 * dx * (y[1:] + y[:-1]))))
    first = _parabola_first(y, dx)  # over interval i, through points i, i + 1, i + 2
    second = _parabola_first(y[::-1], dx[::-1])[::-1]  # over interval i + 1, through the same points
    pieces = np.empty(dx.size)
    pieces[:-1:2] = first[::2]
    pieces[1::2] = second[::2]
    pieces[-1] = second[-1]
    return np.concatenate(([0.0], np.cumsum(pieces)))


def _parabola_first(y: np.ndarray, dx: np.ndarray) -> np.ndarray:
    """Integral over the first of each two neighbouring intervals of the parabola through their points."""
    x21, x32 = dx[:-1], dx[1:]
    x31 = x21 + x32
    x21_x31 = x21 / x31
    x21x21_x31x32 = x21_x31 * (x21 / x32)
    return x21 / 6 * ((3 - x21_x31) * y[:-2] + (3 + x21x21_x31x32 + x21_x31) * y[1:-1] - x21x21_x31x32 * y[2:])
