"""The diagnosis's GCV smoothing spline is scipy's: the same level, the same spline."""

import numpy as np
import pytest
from scipy.interpolate import make_smoothing_spline

from hopplan.diagnose.smoothing import gcv_spline


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("weighted", [False, True])
def test_gcv_spline_is_scipys(seed: int, weighted: bool) -> None:
    """Seeded jittered samples of a smooth motion with noise (with scipy's weights too: some weighed
    as far better known): the same knots and coefficients (to rounding)."""
    rng = np.random.default_rng(seed)
    n = 400
    t = np.arange(n) * 0.01 + rng.uniform(-1e-3, 1e-3, n)
    q = np.sin(2.0 * t) * np.exp(-0.3 * t) + rng.normal(scale=10.0 ** -rng.uniform(2, 5), size=n)
    w = np.where(t < 0.5, 1e4, 1.0) if weighted else None
    ours, scipys = gcv_spline(t, q, w), make_smoothing_spline(t, q, w)
    np.testing.assert_array_equal(ours.t, scipys.t)
    np.testing.assert_allclose(ours.c, scipys.c, rtol=1e-9, atol=0.0)
