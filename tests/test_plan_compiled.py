"""The compiled-solver cache (hopplan.plan.compiled): `hopplan plan` starts the compile, a plan with the solver
loaded from the compiled library is the plan made without it, the key follows the problem (not the symbols'
names), and a broken library or no cache costs nothing but time."""

from __future__ import annotations

import math
import os
from pathlib import Path

import pytest

from hopplan import native
from hopplan.model import HopModel
from hopplan.plan import Target, compiled, plan
from hopplan.plan.collocation import toss_problem
from hopplan.problem import Problem, load_problem
from tests.conftest import NPS, run

TARGET = ("--direction", -127.5, "--speed", 0.035, "--start-angle", 90)
AIM, START = Target.from_degrees(-127.5, 0.035), math.radians(90.0)


@pytest.fixture
def cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """The cache turned on in a fresh folder; returns its folder of compiled solvers."""
    monkeypatch.setenv(native.CACHE_ENV, str(tmp_path / "cache"))
    monkeypatch.setattr(compiled, "_missed", {})
    return tmp_path / "cache" / compiled.SUBDIR


@pytest.fixture
def small(tmp_path: Path) -> Path:
    """The NPS problem file on the coarsest mesh, so that its solver compiles in a second or two."""
    path = tmp_path / "small.toml"
    path.write_text(NPS.read_text().replace("\nnodes = 30 ", "\nnodes = 4  "))
    return path


def _key(model: HopModel, free_start: bool) -> str:
    opti = toss_problem(model, free_start).opti
    return compiled.key(compiled.nlp_function({"x": opti.x, "p": opti.p, "f": opti.f, "g": opti.g}).serialize())


def test_cli_plan_compiles_and_the_compiled_solver_makes_the_same_plan(
        small: Path, cache: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    result = run("plan", small, *TARGET, "--out", tmp_path / "p")
    assert result.exit_code == 0, result.output
    assert (tmp_path / "p" / "plan.json").is_file()
    assert compiled.wait(120.0), "the background compile did not end"
    assert len(list(cache.glob("toss-*.so"))) == 1, "no library (is there a C compiler?)"
    assert not list(cache.glob("toss-*.lock")) and not list(cache.glob("toss-*.nlp"))

    problem = load_problem(small)
    loaded = plan(HopModel(problem), AIM, start_rad=START)
    assert not compiled._missed, "the compiled library was not used"
    monkeypatch.setenv(native.CACHE_ENV, "")
    built = plan(HopModel(problem), AIM, start_rad=START)
    assert loaded.iterations == built.iterations
    for a, b in ((loaded.command.release_rad, built.command.release_rad),
                 (loaded.command.release_rate_rad_s, built.command.release_rate_rad_s),
                 (loaded.command.release_time_s, built.command.release_time_s), *zip(loaded.errors, built.errors)):
        assert a == pytest.approx(b, rel=1e-9, abs=1e-12)


def test_key_follows_the_problem_not_the_symbol_names(nps: Problem) -> None:
    first = _key(HopModel(nps), False)
    toss_problem(HopModel(nps), True)  # more Opti problems made in between: other symbol names
    assert _key(HopModel(nps), False) == first
    assert _key(HopModel(nps.with_mass("L1", nps.links.L1.mass_kg * 1.01)), False) != first
    assert _key(HopModel(nps), True) != first


def test_broken_library_is_not_used_and_is_compiled_again(small: Path, cache: Path) -> None:
    problem = load_problem(small)
    k = _key(HopModel(problem), False)
    cache.mkdir(parents=True)
    (cache / f"toss-{k}.so").write_text("not a library")
    p = plan(HopModel(problem), AIM, start_rad=START)
    assert abs(p.errors[0]) <= problem.defaults.plan.speed_tolerance_frac
    assert not (cache / f"toss-{k}.so").exists() and k in compiled._missed


def test_cache_off(small: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(native.CACHE_ENV, "")
    monkeypatch.setattr(compiled, "_missed", {})
    assert compiled.folder() is None
    plan(HopModel(load_problem(small)), AIM, start_rad=START)
    assert compiled.compile_missed() == [] and not compiled._missed


def test_prune_keeps_the_most_recently_used(tmp_path: Path) -> None:
    for k in range(5):
        lib = tmp_path / f"toss-{k}.so"
        lib.write_text("x")
        os.utime(lib, (1000.0 + k, 1000.0 + k))
    compiled._prune(tmp_path, keep=2)
    assert sorted(p.name for p in tmp_path.glob("toss-*.so")) == ["toss-3.so", "toss-4.so"]
