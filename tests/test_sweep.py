"""Sweeps: rows per (start, release) pair, their physics, parallel and Dask runs, files, CLI."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from hopplan import sweep as sw
from hopplan.cli import build_app
from hopplan.cli._sweeping import degrees_list, degrees_range
from hopplan.commands import make_command
from hopplan.errors import InputError
from hopplan.model import HopModel, model_of
from hopplan.plan import fastest_toss
from hopplan.problem import load_problem
from hopplan.servo import make_servo
from hopplan.simulate import launch

PROBLEMS = Path(__file__).resolve().parents[1] / "problems"
NPS = PROBLEMS / "nps_fss_s3.toml"
FIXED = ("start_angle_deg", "release_angle_deg", "stack_heading_deg", "release_rate_deg_s", "toss_time_s",
         "ab1_vx", "ab1_vy", "ab1_speed", "ab1_direction_deg", "ab1_spin_deg_s",
         "ab2_vx", "ab2_vy", "ab2_speed", "ab2_direction_deg", "ab2_spin_deg_s", "relative_speed", "status")
rad = math.radians


@pytest.fixture(scope="module")
def nps():
    return load_problem(NPS)


@pytest.fixture(scope="module")
def points():
    """Two start angles, two good release angles, and three pairs that cannot be flown."""
    good = sw.grid([rad(90), rad(80)], [rad(60), rad(30)])
    bad = [sw.SweepPoint(rad(90), rad(100)),   # outside the q4 joint limits
           sw.SweepPoint(rad(60), rad(60)),    # no toss
           sw.SweepPoint(rad(-100), rad(89))]  # the brake would stop past the upper limit
    return [*good[:2], *bad, *good[2:]]


@pytest.fixture(scope="module")
def serial_rows(nps, points):
    return sw.run_sweep(sw.PairFlyer(model_of(nps), "servo"), points, workers=1)


def _mass(problem, links):
    return sum(getattr(problem.links, n).mass_kg for n in links)


def test_servo_row_is_the_launch_of_the_problems_nominal_command(nps):
    point = sw.SweepPoint(rad(90), rad(45))
    row = sw.PairFlyer(model_of(nps), "servo")(point)
    rate = rad(nps.defaults.simulate.release_rate_deg_s)
    command = make_command(nps, point.start_rad, point.release_rad, rate)
    release = launch(HopModel(nps), command, servo=make_servo(nps), rtol=sw.ROW_RTOL)
    c = row.columns()
    assert c["status"] == "ok"
    assert c["start_angle_deg"] == pytest.approx(90.0) and c["release_angle_deg"] == pytest.approx(45.0)
    assert c["stack_heading_deg"] == pytest.approx(nps.initial_pose.theta_deg)
    assert c["toss_time_s"] == pytest.approx(release.time_s, rel=1e-9)
    assert c["release_rate_deg_s"] == pytest.approx(math.degrees(release.rate_rad_s), rel=1e-9)
    assert c["command_rate_deg_s"] == pytest.approx(-nps.defaults.simulate.release_rate_deg_s)
    assert (c["ab1_vx"], c["ab1_vy"]) == pytest.approx(release.ab1.velocity_m_s, rel=1e-9)
    assert c["ab1_direction_deg"] == pytest.approx(math.degrees(math.atan2(c["ab1_vy"], c["ab1_vx"])))
    assert c["ab2_spin_deg_s"] == pytest.approx(math.degrees(release.ab2.spin_rad_s), rel=1e-9)
    relative = math.hypot(c["ab1_vx"] - c["ab2_vx"], c["ab1_vy"] - c["ab2_vy"])
    assert c["relative_speed"] == pytest.approx(relative)
    # The toss is from 90 deg down to 45 deg: q4 runs backwards at release.
    assert c["release_rate_deg_s"] < 0


def test_rows_conserve_linear_momentum(nps, serial_rows):
    """The stack starts at rest with no external force: m1 v1 + m2 v2 = 0, so AB2 leaves
    exactly opposite AB1 at m1/m2 of its speed."""
    m1, m2 = _mass(nps, ("L1", "L2")), _mass(nps, ("L3", "L4"))
    flown = [r for r in serial_rows if r.ok]
    assert len(flown) == 4
    for row in flown:
        c = row.columns()
        assert m1 * c["ab1_vx"] + m2 * c["ab2_vx"] == pytest.approx(0.0, abs=1e-9)
        assert m1 * c["ab1_vy"] + m2 * c["ab2_vy"] == pytest.approx(0.0, abs=1e-9)
        assert (c["ab2_direction_deg"] - c["ab1_direction_deg"]) % 360 == pytest.approx(180.0)
        assert c["relative_speed"] == pytest.approx(c["ab1_speed"] * (1 + m1 / m2))
        assert c["ab1_speed"] > 0.005


def test_rows_match_the_zero_momentum_launch_map(nps, serial_rows):
    """Independent of the simulator: at zero momentum the launch is a map of q4, its rate and
    AB1's heading at release (hopplan.symbolic, CasADi), which each flown row must agree with."""

    maps = model_of(nps).toss_maps
    for row in (r for r in serial_rows if r.ok):
        c = row.columns()
        out = maps.launch(row.release.angle_rad, row.release.rate_rad_s, rad(c["ab1_release_heading_deg"]))
        v1, w1, v2, w2 = (np.asarray(x).ravel() for x in out)
        assert [c["ab1_vx"], c["ab1_vy"]] == pytest.approx(v1, rel=1e-6, abs=1e-9)
        assert [c["ab2_vx"], c["ab2_vy"]] == pytest.approx(v2, rel=1e-6, abs=1e-9)
        assert c["ab1_spin_deg_s"] == pytest.approx(math.degrees(w1[0]), rel=1e-6)
        assert c["ab2_spin_deg_s"] == pytest.approx(math.degrees(w2[0]), rel=1e-6)
        assert c["release_angle_deg"] == pytest.approx(math.degrees(row.release.angle_rad), abs=1e-6)


def test_max_mode_is_the_fastest_toss_and_scales_the_servo_launch(nps):
    """A pair fixes the release configuration, so the launch velocity is its map times the joint
    rate: the fastest toss leaves in the same direction, faster in the ratio of the rates."""
    point = sw.SweepPoint(rad(90), rad(45))
    slow = sw.PairFlyer(model_of(nps), "servo")(point).columns()
    fast = sw.PairFlyer(model_of(nps), "max")(point).columns()
    toss = fastest_toss(model_of(nps), point.start_rad, point.release_rad)
    assert fast["status"] == "ok" and fast["binding_limit"] == toss.binding
    assert fast["release_rate_deg_s"] == pytest.approx(math.degrees(toss.release_rate_rad_s), rel=1e-6)
    assert fast["toss_time_s"] == pytest.approx(toss.toss_time_s, rel=1e-6)
    assert abs(fast["release_rate_deg_s"]) > abs(slow["release_rate_deg_s"])
    for v in ("ab1", "ab2"):
        assert fast[f"{v}_direction_deg"] == pytest.approx(slow[f"{v}_direction_deg"], abs=1e-4)
        ratio = fast[f"{v}_speed"] / slow[f"{v}_speed"]
        assert ratio == pytest.approx(fast["release_rate_deg_s"] / slow["release_rate_deg_s"], rel=1e-4)


def test_pairs_that_cannot_be_flown_are_rows_with_their_reason(serial_rows, points):
    assert [r.point for r in serial_rows] == points  # input order, failures in place
    status = [r.status for r in serial_rows]
    assert status[0] == status[1] == status[5] == status[6] == "ok"
    assert "outside the q4 joint limits" in status[2] and "release angle 100" in status[2]
    assert "no toss" in status[3]
    assert "past the q4 joint limits" in status[4]
    for row in serial_rows[2:5]:
        c = row.columns()
        assert not row.ok and c["ab1_speed"] is None and c["toss_time_s"] is None
        assert c["start_angle_deg"] == pytest.approx(math.degrees(row.point.start_rad))


def test_a_simulation_that_fails_is_a_row_and_the_sweep_goes_on(nps, monkeypatch):
    from hopplan.simulate import SimulationError

    def flaky(problem, command, **kw):
        if math.isclose(command.release_rad, rad(50)):
            raise SimulationError("q4 never reached the release angle 50 deg")
        if math.isclose(command.release_rad, rad(40)):
            raise np.linalg.LinAlgError("Singular matrix")
        return launch(problem, command, **kw)

    monkeypatch.setattr(sw, "launch", flaky)
    rows = sw.run_sweep(sw.PairFlyer(model_of(nps), "servo", "ideal"), sw.grid([rad(90)], [rad(60), rad(50), rad(40)]),
                        workers=1)
    assert [r.status for r in rows] == ["ok", "q4 never reached the release angle 50 deg",
                                        "the simulation failed: Singular matrix"]


def test_parallel_rows_equal_the_serial_rows_in_order(nps, points, serial_rows):
    seen = []
    rows = sw.run_sweep(sw.PairFlyer(model_of(nps), "servo"), points, workers=2, on_row=seen.append)
    assert [r.columns() for r in rows] == [r.columns() for r in serial_rows]
    assert len(seen) == len(points)


def test_dask_local_cluster_gives_the_same_rows_in_the_same_order(nps, points, serial_rows):
    from distributed import LocalCluster

    with LocalCluster(n_workers=1, threads_per_worker=2, processes=False, dashboard_address=None) as cluster:
        rows = sw.run_sweep(sw.PairFlyer(model_of(nps), "servo"), points, scheduler=cluster.scheduler_address)
    assert [r.columns() for r in rows] == [r.columns() for r in serial_rows]


def test_a_flyer_whose_model_holds_solvers_tokenizes_for_dask(nps):
    """Dask names tasks by tokenizing the flyer: its model's caches (CasADi, Pinocchio) must not enter."""
    from dask.base import tokenize

    model = model_of(nps)
    fastest_toss(model, rad(90), rad(45))  # the model now holds CasADi functions
    a, b = (tokenize(sw.PairFlyer(model, "max"), ensure_deterministic=True) for _ in range(2))
    assert a == b != tokenize(sw.PairFlyer(model, "servo"), ensure_deterministic=True)


def test_cli_scheduler_writes_the_same_table_as_a_local_run(tmp_path):
    from distributed import LocalCluster

    args = ["sweep", str(NPS), "--release-angles", "60,30,95", "--servo", "ideal"]
    local = CliRunner().invoke(build_app(), [*args, "--workers", "2", "--out", str(tmp_path / "local")])
    with LocalCluster(n_workers=1, threads_per_worker=2, processes=False, dashboard_address=None) as cluster:
        remote = CliRunner().invoke(build_app(), [*args, "--scheduler", cluster.scheduler_address,
                                                  "--out", str(tmp_path / "dask")])
    assert local.exit_code == remote.exit_code == 0, remote.output
    csv_local = (tmp_path / "local" / "sweep.csv").read_text()
    assert csv_local == (tmp_path / "dask" / "sweep.csv").read_text()
    assert csv_local.count("\n") == 4


def test_an_unreachable_scheduler_is_one_input_error(nps, monkeypatch):
    monkeypatch.setattr(sw, "CONNECT_TIMEOUT_S", 0.5)
    with pytest.raises(InputError, match=r"--scheduler tcp://127.0.0.1:9: cannot connect"):
        sw.run_sweep(sw.PairFlyer(model_of(nps)), [sw.SweepPoint(rad(90), rad(45))], scheduler="tcp://127.0.0.1:9")


def test_bad_options_fail_before_any_row(nps):
    with pytest.raises(InputError, match="--mode: unknown mode 'fast'"):
        sw.PairFlyer(model_of(nps), "fast")
    with pytest.raises(InputError, match="--servo: unknown servo model"):
        sw.PairFlyer(model_of(nps), "servo", "stepper")
    with pytest.raises(InputError, match=r"--release-rate 0 deg/s must be above 0"):
        sw.PairFlyer(model_of(nps), "servo", release_rate_rad_s=0.0)
    with pytest.raises(InputError, match=r"at most the command limit 85.94 deg/s \(\[command\] max_velocity_rad_s"):
        sw.PairFlyer(model_of(nps), "servo", release_rate_rad_s=rad(100))
    with pytest.raises(InputError, match="--mode servo only"):
        sw.PairFlyer(model_of(nps), "max", "ideal")
    with pytest.raises(InputError, match="--workers must be at least 1"):
        sw.run_sweep(sw.PairFlyer(model_of(nps)), [], workers=0)
    with pytest.raises(InputError, match="give --workers or --scheduler, not both"):
        sw.run_sweep(sw.PairFlyer(model_of(nps)), [], workers=2, scheduler="tcp://127.0.0.1:9")


def test_csv_and_markdown_hold_every_row(serial_rows, tmp_path):
    sw.write_csv(serial_rows, tmp_path / "sweep.csv")
    sw.write_markdown(serial_rows, tmp_path / "sweep.md", title="t")
    with (tmp_path / "sweep.csv").open() as f:
        table = list(csv.DictReader(f))
    header = (tmp_path / "sweep.csv").read_text().splitlines()[0].split(",")
    assert [h for h in header if h in FIXED] == list(FIXED)
    assert len(table) == len(serial_rows)
    for line, row in zip(table, serial_rows, strict=True):
        assert line["status"] == row.status
        if row.ok:
            assert float(line["ab1_vx"]) == pytest.approx(row.columns()["ab1_vx"], rel=1e-9)
        else:
            assert line["ab1_vx"] == "" and line["relative_speed"] == ""
    md = (tmp_path / "sweep.md").read_text().splitlines()
    body = [x for x in md if x.startswith("| ") and "start_angle_deg" not in x]
    assert len(body) == len(serial_rows)
    assert all(x.count(" | ") == len(sw.COLUMNS) - 1 for x in body)
    assert not list(tmp_path.glob(".*part*"))


@pytest.mark.parametrize(("text", "expected"), [
    ("60:30:-15", [60.0, 45.0, 30.0]),
    ("30:60:15", [30.0, 45.0, 60.0]),
    ("0:1:0.3", [0.0, 0.3, 0.6, 0.9]),
    ("45:45:5", [45.0]),
])
def test_release_range(text, expected):
    assert [math.degrees(a) for a in degrees_range(text, "--release-range")] == pytest.approx(expected)


@pytest.mark.parametrize("text", ["60:30", "60:30:15", "60:30:0", "a:b:c", "60:30:-15:1"])
def test_bad_release_range_names_the_option(text):
    with pytest.raises(InputError, match="--release-range"):
        degrees_range(text, "--release-range")


def test_angle_list():
    angles = degrees_list("60, 45,30", "--release-angles")
    assert [math.degrees(a) for a in angles] == pytest.approx([60, 45, 30])
    with pytest.raises(InputError, match="--release-angles: '4x' is not an angle"):
        degrees_list("60,4x", "--release-angles")


def test_cli_sweep_writes_tables_and_figures(tmp_path):
    out = tmp_path / "out"
    result = CliRunner().invoke(build_app(), [
        "sweep", str(NPS), "--start-angle", "90", "--release-range", "60:30:-30", "--release-angles", "x",
        "--out", str(out)])
    assert result.exit_code == 2 and "not both" in result.output and not out.exists()
    result = CliRunner().invoke(build_app(), [
        "sweep", str(NPS), "--start-angle", "90", "--release-angles", "60,30,120", "--workers", "1",
        "--mode", "servo", "--servo", "ideal", "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert "SA 90 deg, RA 60 deg: AB1" in result.output
    assert "1 of 3 rows could not be flown" in result.output
    assert "Mode servo: the ideal servo model flies the nominal command" in (out / "sweep.md").read_text()
    for name in ("sweep.csv", "sweep.md", "launch_speed.png", "launch_direction.png"):
        assert (out / name).stat().st_size > 500, name
    assert (out / "launch_speed.png").read_bytes()[:4] == b"\x89PNG"
    with (out / "sweep.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert [float(r["release_angle_deg"]) for r in rows] == [60.0, 30.0, 120.0]
    assert [r["status"] == "ok" for r in rows] == [True, True, False]


def test_cli_sweep_where_no_pair_flies_still_writes_its_table(tmp_path):
    result = CliRunner().invoke(build_app(), ["sweep", str(NPS), "--start-angle", "90",
                                              "--release-angles", "100,90", "--out", str(tmp_path)])
    assert result.exit_code == 1, result.output  # the run failed (issue 12: it exited 0), its table says why
    assert "2 of 2 rows could not be flown" in result.output
    with (tmp_path / "sweep.csv").open() as f:
        assert [r["status"] for r in csv.DictReader(f)] == [
            f"release angle 100 deg is outside the q4 joint limits [-120, 90] deg of {NPS}",
            "start and release angle are the same: there is no toss"]
    assert (tmp_path / "launch_direction.png").stat().st_size > 500


@pytest.mark.parametrize(("args", "message"), [
    (["--start-angle", "90", "--start-angles", "90,80"], "give --start-angle or --start-angles, not both"),
    (["--release-range", "60:30"], "--release-range: '60:30' is not FROM:TO:STEP"),
    (["--mode", "fast"], "--mode: unknown mode 'fast'"),
    (["--workers", "0"], "--workers must be at least 1"),
])
def test_cli_sweep_bad_options_are_one_line_and_exit_2(tmp_path, args, message):
    out = tmp_path / "out"
    result = CliRunner().invoke(build_app(), ["sweep", str(NPS), *args, "--out", str(out)])
    assert result.exit_code == 2
    assert message in result.output
    assert "Traceback" not in result.output and not out.exists()


def test_cli_sweep_missing_problem_file(tmp_path):
    result = CliRunner().invoke(build_app(), ["sweep", str(tmp_path / "none.toml"), "--out", str(tmp_path)])
    assert result.exit_code == 2 and "no such problem file" in result.output
