"""hopplan.native: a CasADi function compiled to C computes what CasADi's virtual machine does,
is kept on disk once, and is not made where the cache is off."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from hopplan import native, predict
from hopplan.model import HopModel
from hopplan.problem import load_problem
from tests.conftest import NPS

needs_compiler = pytest.mark.skipif(native.compiler() is None, reason="no C compiler: the virtual machine is used")


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv(native.CACHE_ENV, str(tmp_path))
    return tmp_path / "native"


@needs_compiler
def test_the_compiled_toss_step_computes_what_the_virtual_machine_does(cache) -> None:
    model = HopModel(load_problem(NPS))
    step = predict._toss_step(model).fn
    fast = native.compiled(step)
    assert fast is not None
    rng = np.random.default_rng(3)
    for _ in range(5):
        args = [rng.normal(0, 0.3, 3), rng.uniform(1e-4, 1e-3), rng.normal(0, 1, 8),
                [rng.uniform(2, 500), rng.uniform(0, 5), 0.3, 0.2,
                 *(rng.uniform(0.8, 1.2) * m for m in model.mass.values())]]
        for a, b in zip(step(*args), fast(*args), strict=True):
            np.testing.assert_allclose(np.array(b), np.array(a), rtol=1e-13, atol=1e-15)


@needs_compiler
def test_a_compiled_function_is_kept_once_and_reused(cache) -> None:
    x = ca.SX.sym("x", 2)
    fn = ca.Function("hopplan_test_square", [x], [x * x])
    first = native.compiled(fn)
    libs = list(cache.glob("hopplan_test_square-*.so"))
    assert first is not None and len(libs) == 1
    stamp = libs[0].stat().st_mtime_ns
    assert native.compiled(fn) is not None and libs[0].stat().st_mtime_ns == stamp
    assert list(cache.glob("*")) == libs  # no source or half-written library left beside it


def test_with_the_cache_off_the_virtual_machine_is_used(cache, monkeypatch) -> None:
    monkeypatch.setenv(native.CACHE_ENV, "")
    x = ca.SX.sym("x")
    fn = ca.Function("hopplan_test_twice", [x], [2 * x])
    assert native.compiled(fn) is None
    steps = native.Native(fn)
    for _ in range(native.NATIVE_AFTER + 2):
        assert float(steps.mapaccum(3)(1.0)[-1]) == 8.0
    assert steps.compiled is None and not cache.exists()


@needs_compiler
def test_a_function_on_disk_is_loaded_at_once_and_another_compiled_after_some_calls(cache) -> None:
    x = ca.SX.sym("x")
    kept, fresh = (ca.Function(name, [x], [3 * x]) for name in ("hopplan_test_kept", "hopplan_test_fresh"))
    assert native.compiled(kept) is not None
    on_disk, new = native.Native(kept), native.Native(fresh)
    on_disk.mapaccum(2)
    new.mapaccum(2)
    assert on_disk.compiled is not None and new.compiled is None
    for _ in range(native.NATIVE_AFTER):
        assert float(new.mapaccum(2)(1.0)[-1]) == 9.0
    assert new.compiled is not None
