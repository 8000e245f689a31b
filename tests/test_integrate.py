"""The simulator's own integrator (hopplan.integrate) against closed forms: a stiff system, an
event, a dense output, and the running Simpson integral."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hopplan.integrate import cumulative_simpson, solve


def test_stiff_linear_system_to_its_closed_form_in_few_evaluations() -> None:
    """y1' = -2000 (y1 - cos t), y2' = y1: stiff (an explicit method would need about 2000 t1 / 3
    steps for stability alone); the solution is within the tolerance with a few hundred evaluations."""
    lam = 2000.0

    def f(t: float, y: np.ndarray) -> np.ndarray:
        return np.array([-lam * (y[0] - math.cos(t)), y[0]])

    def exact(t: float) -> np.ndarray:
        # y1 = (lam^2 cos t + lam sin t) / (lam^2 + 1) + c e^(-lam t), y1(0) = 0
        c = -lam**2 / (lam**2 + 1)
        y1 = (lam**2 * math.cos(t) + lam * math.sin(t)) / (lam**2 + 1) + c * math.exp(-lam * t)
        y2 = (lam**2 * math.sin(t) - lam * math.cos(t) + lam) / (lam**2 + 1) + c * (1 - math.exp(-lam * t)) / lam
        return np.array([y1, y2])

    sol = solve(f, 0.0, 10.0, np.zeros(2), rtol=1e-9, atol=1e-11)
    assert sol.event_time is None and sol.t[-1] == 10.0
    for t in (0.003, 0.5, 3.3, 10.0):  # dense output inside steps, and the end
        assert np.allclose(sol(t), exact(t), rtol=0, atol=2e-7)
    assert sol.nfev < 1500


@pytest.mark.parametrize("direction, root", [(0, 1.0), (-1, 1.0), (1, 3.0)])
def test_event_is_located_on_the_dense_output(direction: int, root: float) -> None:
    """y = cos(pi t / 2) (from y'' = -(pi/2)^2 y): it crosses zero downward at t = 1 and upward at t = 3;
    the run stops at the first crossing in the asked direction, found to the tolerance."""
    w = math.pi / 2

    def f(t: float, y: np.ndarray) -> np.ndarray:
        return np.array([y[1], -w * w * y[0]])

    sol = solve(f, 0.0, 10.0, np.array([1.0, 0.0]), rtol=1e-10, atol=1e-12,
                event=lambda t, y: y[0], direction=direction)
    assert sol.event_time == pytest.approx(root, abs=1e-8)
    assert sol.t[-1] == sol.event_time
    assert abs(sol(sol.event_time)[0]) < 1e-8


def test_cumulative_simpson_is_exact_for_a_parabola_on_an_uneven_grid() -> None:
    x = np.cumsum(np.r_[0.0, np.random.default_rng(3).uniform(0.01, 0.3, 40)])
    y = 3 * x**2 - x + 2
    assert np.allclose(cumulative_simpson(y, x), x**3 - x**2 / 2 + 2 * x, rtol=0, atol=1e-12)
    assert cumulative_simpson(y[:2], x[:2])[-1] == pytest.approx((x[1] - x[0]) * (y[0] + y[1]) / 2)
