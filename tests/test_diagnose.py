"""hopplan diagnose: blind recovery of concealed effects, nothing invented, bad input refused."""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from hopplan.cli import build_app
from hopplan.diagnose import Diagnosis, diagnose
from hopplan.diagnose.effects import LIBRARY, parse
from hopplan.diagnose.study import run_one
from hopplan.diagnose.synth import REST_S, synthesize
from hopplan.io.recording import POSE_COLUMNS, read_recording, write_recording
from hopplan.model import HopModel
from hopplan.problem import Problem, load_problem

PROBLEM = Path(__file__).resolve().parent.parent / "problems" / "nps_fss_s3.toml"
runner = CliRunner()


def _recording(path: Path, specs: tuple[str, ...], seed: int, duration_s: float, *, drop: str | None = None,
               engine: Problem | None = None, edit: Callable[[dict], None] | None = None) -> Path:
    """A synthetic recording with the effects `specs` (NAME=PARAMS) written to `path`: flown on
    `engine` (a problem; default PROBLEM), without the column `drop`, its columns changed by `edit`."""
    model = HopModel(load_problem(PROBLEM))
    cols, meta = synthesize(HopModel(engine) if engine else model, [parse(x, model) for x in specs], seed,
                            duration_s=duration_s)
    if drop:
        del cols[drop]
    if edit:
        edit(cols)
    write_recording(path, cols, meta)
    return path


def _diagnosed(tmp_path: Path, *specs: str, seed: int, duration_s: float, **kw: object) -> Diagnosis:
    """The diagnosis of such a recording (against PROBLEM)."""
    rec = _recording(tmp_path / "rec.csv", specs, seed, duration_s, **kw)
    return diagnose(read_recording(rec), HopModel(load_problem(PROBLEM)))


CASES = [("table_tilt", 11), ("drag", 12), ("release_impulse", 13), ("release_delay", 14),
         ("mass_error", 15), ("servo_slowdown", 16), ("time_offset", 17)]


@pytest.mark.parametrize(("name", "seed"), CASES)
def test_blind_recovery(name: str, seed: int) -> None:
    row = run_one(name, seed, 6.0)
    assert row["named"].split("+")[0] == name, row
    assert row["params"], row
    for p in row["params"]:
        assert p["inside"], p


def test_without_measured_joint_the_servo_model_predicts_it(tmp_path: Path) -> None:
    d = _diagnosed(tmp_path, "release_impulse=jx:0.01,jy:0.005", seed=31, duration_s=6.0, drop="q4")
    assert d.named == ("release_impulse",)
    assert d.prepared.joint_source == "q4_cmd"
    for name, true in (("jx", 0.01), ("jy", 0.005)):
        lo, hi = d.chosen.ci95["release_impulse"][name]
        assert lo <= true <= hi


def test_a_stiff_but_not_rigid_grasp_is_not_named(tmp_path: Path) -> None:
    """A real engine's small imperfections (the grasp q5 and q6 stiff springs, the servo lagging) are no effect."""
    d = _diagnosed(tmp_path, "coupling_compliance=k:3000,c:5", "grasp_compliance=k:1500,c:4", seed=41,
                   duration_s=8.0)
    assert d.named == ()


def test_json_names_the_effect_in_the_issue_shape(tmp_path: Path) -> None:
    rec, js = tmp_path / "tilt.csv", tmp_path / "d.json"
    r = runner.invoke(build_app(), ["synth", str(PROBLEM), "--effect", "table_tilt=ax:0.0015,ay:-0.001",
                                    "--seed", "51", "--duration", "6", "--out", str(rec)])
    assert r.exit_code == 0, r.output
    r = runner.invoke(build_app(), ["diagnose", str(rec), "--out", str(tmp_path / "o"), "--json", str(js),
                                    "--animate"])
    assert r.exit_code == 0, r.output
    assert (tmp_path / "o" / "compare.gif").read_bytes()[:3] == b"GIF"
    d = json.loads(js.read_text())
    assert d["mismatch"]["phase"] in ("rest", "toss", "coast") and d["mismatch"]["channels"]  # a tilt: from the rest
    (eff,) = d["effects"]
    assert eff["name"] == "table_tilt" and eff["delta_bic"] < 0
    for name, true in (("ax", 0.0015), ("ay", -0.001)):
        lo, hi = eff["ci95"][name]
        assert lo <= true <= hi and eff["params"][name] == pytest.approx(true, rel=0.05)
    assert all(d["rms_after"][c] < d["rms_before"][c] for c in ("ab1_x", "ab2_x"))
    assert "table_tilt" in d["verdict"] and "table_tilt.ax" in r.output


def test_nominal_recording_names_nothing(tmp_path: Path) -> None:
    cols, meta = synthesize(HopModel(load_problem(PROBLEM)), [], 21, duration_s=6.0)
    rec = tmp_path / "nominal.csv"
    write_recording(rec, cols, meta)
    out, js = tmp_path / "out", tmp_path / "d.json"
    r = runner.invoke(build_app(), ["diagnose", str(rec), "--problem", str(PROBLEM), "--out", str(out),
                                    "--json", str(js)])
    assert r.exit_code == 0, r.output
    d = json.loads(js.read_text())
    assert d["effects"] == []
    assert d["verdict_kind"] == "nominal" and "Nothing significant" in d["verdict"]
    assert d["assessment"]["noise_test"]["nominal"]["consistent"] and d["assessment"]["where"] is None
    assert set(d["rms_before"]) >= set(POSE_COLUMNS)
    assert (out / "trajectories.png").stat().st_size > 0 and (out / "residuals.png").stat().st_size > 0
    assert "verdict:" in r.output


@pytest.mark.parametrize(("specs", "kind"), [((), "nominal"), (("table_tilt=ax:0.0015,ay:-0.001",), "named")])
def test_a_joint_off_its_command_is_the_servos_finding_not_the_hops(tmp_path: Path, specs: tuple[str, ...],
                                                                  kind: str) -> None:
    """The command column with a 0.5 deg bump in the toss that the joint did not make: q4 leaves its
    command's linear tracker (the servo's own test, apart: no hop effect changes it), while the poses
    follow the replayed q4. The verdict is the poses' (nothing, a table tilt) and says the joint leaves
    its tracker; before, either was an unexplained mismatch in q4."""

    def bump(cols: dict) -> None:
        cols["q4_cmd"] = cols["q4_cmd"] + np.radians(0.5) * np.exp(-0.5 * ((cols["t"] - REST_S - 0.5) / 0.1) ** 2)

    rec = _recording(tmp_path / "rec.csv", specs, 23, 6.0, edit=bump)
    js = tmp_path / "d.json"
    r = runner.invoke(build_app(), ["diagnose", str(rec), "--problem", str(PROBLEM), "--out", str(tmp_path / "o"),
                                    "--json", str(js)])
    assert r.exit_code == 0, r.output
    d = json.loads(js.read_text())
    assert d["verdict_kind"] == kind and [e["name"] for e in d["effects"]] == [s.split("=")[0] for s in specs]
    q4 = d["assessment"]["noise_test"]["nominal"]["channels"]["q4"]
    assert q4["apart"] and not q4["consistent"], q4
    assert "leaves its command's fitted linear tracker" in d["verdict"]
    assert "(the servo's tracking: apart, not judged)" in r.output


def _write(path: Path, header: str, rows: list[str]) -> Path:
    meta = "# hopplan-recording: 1\n# problem: nps_fss_s3\n# start_angle_deg: 90\n# release_angle_deg: 45\n"
    path.write_text(meta + header + "\n" + "\n".join(rows) + "\n")
    return path


def _columns_file(tmp_path: Path, edit) -> Path:
    cols, meta = synthesize(HopModel(load_problem(PROBLEM)), [], 5, duration_s=3.0)
    edit(cols)
    path = tmp_path / "edited.csv"
    write_recording(path, cols, meta)
    return path


def _gap(cols: dict) -> None:
    cols["ab2_y"][100:180] = np.nan  # 0.8 s without AB2


def _degrees(cols: dict) -> None:
    cols["q4"] = np.degrees(cols["q4"])


def _short_gap(cols: dict) -> None:
    cols["ab1_x"][150:153] = np.nan  # three dropped samples: handled


@pytest.mark.parametrize(("edit", "words"), [(_gap, ["column ab2_y", "rows 108 to 187", "empty"]),
                                             (_degrees, ["column q4", "degrees"])])
def test_unusable_cells_exit_2(tmp_path: Path, edit, words: list[str]) -> None:
    rec = _columns_file(tmp_path, edit)
    r = runner.invoke(build_app(), ["diagnose", str(rec), "--problem", str(PROBLEM), "--out", str(tmp_path / "o")])
    assert r.exit_code == 2, r.output
    for w in words:
        assert w in r.output


def test_a_recording_that_starts_with_the_toss_is_diagnosed(tmp_path: Path) -> None:
    """Four samples before the toss and AB2's first pose dropped: the stack comes from the first
    samples that hold eight readings of every channel (it was a traceback: seven of AB2's)."""

    def cut(cols: dict) -> None:
        keep = cols["t"] >= REST_S - 0.04
        for k in cols:
            cols[k] = cols[k][keep]
        for k in ("ab2_x", "ab2_y", "ab2_theta"):
            cols[k][0] = np.nan

    rec = _recording(tmp_path / "rec.csv", (), 24, 5.0, edit=cut)
    r = runner.invoke(build_app(), ["diagnose", str(rec), "--problem", str(PROBLEM), "--out", str(tmp_path / "o")])
    assert r.exit_code == 0, r.output
    assert "rest segment before the toss is short" in r.output and "verdict:" in r.output


def test_short_gap_is_handled(tmp_path: Path) -> None:
    rec = _columns_file(tmp_path, _short_gap)
    js = tmp_path / "d.json"
    r = runner.invoke(build_app(), ["diagnose", str(rec), "--problem", str(PROBLEM), "--out", str(tmp_path / "o"),
                                    "--json", str(js)])
    assert r.exit_code == 0, r.output
    assert json.loads(js.read_text())["effects"] == []


@pytest.mark.parametrize(("header", "rows", "words"), [
    ("t,ab1_x,ab1_y,ab2_x,ab2_y,ab2_theta,q4", ["0,0,0,0.27,0.49,1.57,1.57"] * 3, ["missing column", "ab1_theta"]),
    ("t,ab1_x,ab1_y,ab1_theta,ab2_x,ab2_y,ab2_theta",
     ["0,0,0,0,0.27,0.49,1.57", "0.01,0,0,0,0.27,0.49,1.57", "0.01,0,0,0,0.27,0.49,1.57"], ["row 8", "increase"]),
])
def test_bad_recording_exit_2(tmp_path: Path, header: str, rows: list[str], words: list[str]) -> None:
    rec = _write(tmp_path / "bad.csv", header, rows)
    js = tmp_path / "d.json"
    r = runner.invoke(build_app(), ["diagnose", str(rec), "--problem", str(PROBLEM), "--json", str(js)])
    assert r.exit_code == 2, r.output
    for w in words:
        assert w in r.output
    assert not js.exists()


def test_blind_recovery_of_a_compliant_grasp() -> None:
    row = run_one("coupling_compliance", 18, 5.0)
    assert row["named"].split("+")[0] == "coupling_compliance", row
    for p in row["params"]:
        assert p["inside"], p


def test_with_only_the_measured_joint_the_toss_start_is_found(tmp_path: Path) -> None:
    """q4 alone (quantised, no command): the onset is found from the encoder, nothing is invented,
    and the report says why servo_slowdown cannot be fitted."""
    d = _diagnosed(tmp_path, seed=1, duration_s=12.0, drop="q4_cmd")
    assert abs(d.prepared.toss_start_s - REST_S) < 0.02
    assert d.named == () and d.mismatch.phase is None
    assert "q4_cmd is not recorded" in d.not_fitted["servo_slowdown"]


def test_a_stiffer_grasp_is_recovered(tmp_path: Path) -> None:
    """k = 30 N m/rad rings faster than the study's grasps; the replayed joint misses the last
    milliseconds of its release transient, which the ringing nuisance takes up."""
    d = _diagnosed(tmp_path, "coupling_compliance=k:30,c:0.3", seed=11, duration_s=10.0)
    assert d.named == ("coupling_compliance",)
    lo, hi = d.chosen.ci95["coupling_compliance"]["k"]
    assert lo <= 30.0 <= hi
    assert d.rms_after["ab2_theta"] < 0.5 * d.rms_before["ab2_theta"]


def test_jittering_time_stamps_invent_nothing(tmp_path: Path) -> None:
    """Samples stamped up to 2 ms off their instant (a logger's clock): the command's replay must
    not turn that into rate noise at release (a false spin), so nothing is named."""
    def jitter(cols: dict) -> None:
        cols["t"] = cols["t"] + np.random.default_rng(1).uniform(-0.002, 0.002, cols["t"].size)

    d = _diagnosed(tmp_path, seed=5, duration_s=8.0, edit=jitter)
    assert d.named == ()
    assert d.nominal.chi2 / d.nominal.n < 2.0


def test_another_engines_servo_invents_nothing(tmp_path: Path) -> None:
    """Recorded on an engine whose servo tracks well but not as ours (other PD gains), with only
    q4_cmd recorded, so the joint is predicted through our servo model: nothing is named."""
    p = load_problem(PROBLEM)
    loop = p.servo.position_loop.model_copy(update={"kp_n_m_rad": 120.0, "kd_n_m_s_rad": 6.0})
    engine = p.model_copy(update={"servo": p.servo.model_copy(update={"position_loop": loop})})
    assert _diagnosed(tmp_path, seed=3, duration_s=8.0, drop="q4", engine=engine).named == ()


def test_a_tilt_and_a_compliant_grasp_are_both_named(tmp_path: Path) -> None:
    """The spring is fitted on demand (AB2's heading left out of its band by the tilt alone) and
    then tried as the second effect, so both are named with their true values inside."""
    d = _diagnosed(tmp_path, "table_tilt=ax:0.0005,ay:0.0005", "coupling_compliance=k:12,c:0.2", seed=25,
                   duration_s=8.0)
    assert set(d.named) == {"table_tilt", "coupling_compliance"}
    for label, name, true in (("table_tilt", "ax", 0.0005), ("coupling_compliance", "k", 12.0)):
        lo, hi = d.chosen.ci95[label][name]
        assert lo <= true <= hi


def test_three_effects_are_named_together_on_the_right_vehicle(tmp_path: Path) -> None:
    """The stepwise search goes past a pair: a tilt, AB2 at 11.5 kg and a 60 ms release delay are named
    together, the mass on AB2 (the best pair puts it on AB1 on the engine's four-effect testbed), each
    value inside its interval. A delay beside a tilt looks like a release impulse: where the impulse is
    named, the delay is reported as an alternative."""
    truth = {("table_tilt", "ax"): -0.00015, ("table_tilt", "ay"): 0.0002, ("mass_error(AB2)", "mass_kg"): 11.5,
             ("release_delay", "dt"): 0.06}
    d = _diagnosed(tmp_path, "table_tilt=ax:-0.00015,ay:0.0002", "mass_error=vehicle:AB2,mass_kg:11.5",
                   "release_delay=dt:0.06", seed=2, duration_s=6.0)
    assert d.judged.kind == "named" and len(d.named) == 3, d.verdict
    assert {"table_tilt", "mass_error(AB2)"} < set(d.named), d.named
    if "release_delay" not in d.named:
        assert "release_impulse" in d.named and any("release_delay" in a for a in d.alternatives), d.alternatives
    for (label, name), true in truth.items():
        if label in d.named:
            lo, hi = d.chosen.ci95[label][name]
            assert lo <= true <= hi, (label, name, lo, hi)


@pytest.mark.parametrize(("specs", "why"), [
    (("table_tilt=ax:-0.0019,ay:0.00055", "release_delay=dt:0.144"),
     "the delay alone leaves so large a misfit that its interval holds 0, and the spring's single pushed the tilt "
     "off the second search's shortlist"),
    (("drag=c:0.061", "mass_error=vehicle:AB2,mass_kg:11.29"),
     "the heavier AB2 alone ranks 12th of 15 singles, below the pairs' shortlist, and drag with each of those "
     "leaves the model far outside its noise"),
], ids=["tilt+delay", "drag+mass"])
def test_a_pair_is_named_where_its_partner_is_weak_alone(tmp_path: Path, specs: tuple[str, ...], why: str) -> None:
    """Pairs the studies do not draw, on hopplan's own engine (exact physics), were an unexplained mismatch
    because the search never tried them (`why`); both effects are named, each value inside its interval."""
    d = _diagnosed(tmp_path, *specs, seed=1, duration_s=10.0)
    assert d.judged.kind == "named" and len(d.named) == 2, d.verdict
    model = HopModel(load_problem(PROBLEM))
    for effect, values in (parse(x, model) for x in specs):
        assert effect.label in d.named, (d.named, why)
        for name, true in values.items():
            lo, hi = d.chosen.ci95[effect.label][name]
            assert lo <= true <= hi, (effect.label, name, lo, hi)


def test_an_effect_explained_as_well_by_another_is_reported(tmp_path: Path) -> None:
    """A 40 ms release delay looks much like a release impulse: whichever is named, the other is
    reported as an alternative, in the JSON and the verdict."""
    rec = _recording(tmp_path / "delay.csv", ("release_delay=dt:0.0398",), 1506, 10.0)
    js = tmp_path / "d.json"
    r = runner.invoke(build_app(), ["diagnose", str(rec), "--out", str(tmp_path / "o"), "--json", str(js)])
    assert r.exit_code == 0, r.output
    d = json.loads(js.read_text())
    named = [e["name"] for e in d["effects"]]
    alternatives = [a["name"] for a in d["alternatives"]]
    assert named[:1] in (["release_delay"], ["release_impulse"])
    if named[0] != "release_delay":
        assert "release_delay" in alternatives and "release_delay instead explains it almost as well" in d["verdict"]
        assert "also consistent: release_delay" in r.output


def test_a_confounded_parameter_gets_its_profile_interval(tmp_path: Path) -> None:
    """With only q4_cmd, the slowdown's max_rate trades off against the joint rate at separation:
    its linear interval missed the truth (1.02 [0.94, 1.10] for 0.8); the profile's holds it."""
    d = _diagnosed(tmp_path, "servo_slowdown=gain:4,max_rate:0.8", seed=7, duration_s=10.0, drop="q4")
    assert d.named == ("servo_slowdown",)
    assert any("max_rate" in w and "cannot be told apart" in w for w in d.chosen.warnings)
    for name, true in (("gain", 4.0), ("max_rate", 0.8)):
        lo, hi = d.chosen.ci95["servo_slowdown"][name]
        assert lo <= true <= hi, (name, lo, hi)


def test_the_study_draws_pairs_and_scores_them_in_either_order() -> None:
    from hopplan.diagnose.study import draw, exactly_right, first_right

    model = HopModel(load_problem(PROBLEM))
    pair = draw("table_tilt+mass_error", np.random.default_rng(3), model)
    assert [e.name for e, _ in pair] == ["table_tilt", "mass_error"] and all(v for _, v in pair)
    want = "table_tilt+mass_error"
    assert exactly_right("mass_error+table_tilt", want) and first_right("mass_error+table_tilt", want)
    assert not exactly_right("table_tilt", want) and first_right("table_tilt", want)
    assert not exactly_right("drag", "nothing") and exactly_right("nothing", "nothing")


def test_a_study_row_keeps_the_vehicle_of_a_mass_on_the_other_vehicle() -> None:
    """A mass named or listed for the vehicle that does not carry the concealed one keeps its vehicle:
    it is no right answer, and the other vehicle's mass is no alternative 'of itself'."""
    from types import SimpleNamespace

    from hopplan.diagnose.effects import LIBRARY
    from hopplan.diagnose.study import exactly_right, outcome

    model = HopModel(load_problem(PROBLEM))
    ab1, ab2 = (next(e for e in LIBRARY if e.label == f"mass_error({v})").bounded(model) for v in ("AB1", "AB2"))
    d = SimpleNamespace(judged=SimpleNamespace(kind="named", where=None), named=(ab1.label,),
                        alternatives={ab2.label: 3.0, f"{ab2.label} + drag": 5.0, "release_delay": 8.0},
                        chosen=SimpleNamespace(values={ab1.label: {"mass_kg": 11.0}}, ci95={}))
    row = outcome(d, "mass_error", 1, [(ab2, {"mass_kg": 11.0})])
    assert row["named"] == "mass_error(AB1)" and not exactly_right(row["named"], "mass_error")
    assert row["alternatives"] == ["mass_error", "mass_error + drag", "release_delay"] and row["params"] == []


def _fit(effects: dict[str, tuple[float, float, float]], chi2: float, dispersion: float = 1.0):
    """A Fit of effects label -> (value, lo, hi) of one parameter 'p', k = 1 per effect, N = 1000."""
    from hopplan.diagnose.fit import Fit

    return Fit(" + ".join(effects) or "nominal", tuple(effects), {e: {"p": v[0]} for e, v in effects.items()},
               {e: {"p": v[1:]} for e, v in effects.items()}, {e: {"p": "s"} for e in effects}, chi2, 1000,
               len(effects), {}, (), (), (), dispersion)


def test_an_effect_that_removes_most_of_the_poses_excess_is_significant_though_q4s_dominates() -> None:
    """The joint's tracking misfit (q4 about its fitted tracker) is the same for every hop effect and
    can be most of the excess chi2 (MuJoCo's PD servo): a fit that removes 60 % of the poses' excess
    but 12 % of the whole is significant; one that removes 10 % of each is not (BIC lower by more
    than its margin in both)."""
    from hopplan.diagnose.search import significant

    def with_poses(f, pose_chi2: float):
        return dataclasses.replace(f, pose_samples=800, pose_chi2=pose_chi2)  # 200 of the 1000 samples are q4's

    base = with_poses(_fit({"drag": (0.1, 0.05, 0.15)}, 2000.0), 1000.0)  # excess: 200 in the poses, 800 in q4
    assert significant(with_poses(_fit({"drag": (0.1, 0.05, 0.15), "release_delay": (0.03, 0.02, 0.04)}, 1880.0),
                                  880.0), base)
    assert not significant(with_poses(_fit({"drag": (0.1, 0.05, 0.15), "release_delay": (0.03, 0.02, 0.04)},
                                           1900.0), 980.0), base)


def test_alternatives_and_widened_intervals_count_bic_in_units_of_the_dispersion() -> None:
    """With a misfit 5 times the noise's long-run variance, a rival 30 BIC worse is as good; a fit
    with one more effect that is as good moves the named parameter, and its interval holds that."""
    from hopplan.diagnose.search import _alternatives, _widened

    delay = _fit({"release_delay": (0.06, 0.058, 0.062)}, 1000.0, dispersion=5.0)
    impulse = _fit({"release_impulse": (0.01, 0.009, 0.011)}, 1030.0)
    both = _fit({"release_delay": (0.066, 0.063, 0.069), "drag": (0.001, 0.0, 0.002)}, 995.0)
    far = _fit({"drag": (0.1, 0.09, 0.11)}, 1100.0)
    assert _alternatives((delay, impulse, both, far), delay) == {"release_impulse": pytest.approx(6.0)}
    assert _alternatives((delay, impulse), dataclasses.replace(delay, dispersion=1.0)) == {}
    assert _widened(delay, (impulse, both, far)).ci95["release_delay"]["p"] == (0.058, 0.069)
    assert _widened(delay, (impulse, far)).ci95 == delay.ci95


def test_a_named_parameter_interval_holds_it_in_an_alternative_that_shares_it() -> None:
    """Drag named beside a release impulse where drag beside a release delay explains the recording
    about as well: which partner is right is part of the drag's uncertainty, so its interval holds
    the drag of both; a fit that is clearly worse widens nothing."""
    from hopplan.diagnose.search import _widened

    named = _fit({"drag": (0.011, 0.0105, 0.0115), "release_impulse": (0.003, 0.002, 0.004)}, 1000.0,
                 dispersion=5.0)
    rival = _fit({"drag": (0.0121, 0.0117, 0.0125), "release_delay": (0.027, 0.025, 0.029)}, 1006.0)
    worse = _fit({"drag": (0.02, 0.019, 0.021), "time_offset": (0.01, 0.009, 0.011)}, 1200.0)
    widened = _widened(named, (rival, worse)).ci95
    assert widened["drag"]["p"] == (0.0105, 0.0125)
    assert widened["release_impulse"] == named.ci95["release_impulse"]


def _counting(monkeypatch) -> list[str]:
    """The names of the functions submitted to the fit workers from now on."""
    from concurrent.futures import ProcessPoolExecutor

    from hopplan.diagnose import workers

    submitted: list[str] = []

    class Counting(ProcessPoolExecutor):
        def submit(self, fn, /, *args, **kwargs):
            submitted.append(fn.__name__)
            return super().submit(fn, *args, **kwargs)

    monkeypatch.setattr(workers, "ProcessPoolExecutor", Counting)
    return submitted


def test_fits_on_worker_processes_are_the_fits_of_one_process(tmp_path: Path, monkeypatch) -> None:
    """The batches of fits forked to workers (diagnose.workers) give the diagnosis one process gives,
    to the last digit: a 40 ms release delay, whose search fits pairs, the ends of its profile
    intervals (its delay cannot be told apart from the rate nuisance), and the spring (its look-alike)
    fitted beside its pair with the delay, made ahead."""
    submitted = _counting(monkeypatch)
    rec = read_recording(_recording(tmp_path / "delay.csv", ("release_delay=dt:0.04",), 31, 6.0))
    model = HopModel(load_problem(PROBLEM))
    alone = diagnose(rec, model, workers=1)
    assert not submitted
    forked = diagnose(rec, model, workers=2)
    assert {f.label for f in forked.combos} >= {"release_delay + coupling_compliance"}
    assert submitted.count("_fit") == len(forked.singles) + len(forked.combos)  # each fit once, none alone
    assert forked.chosen.confounded and submitted.count("_profile_end") == 2 * len(forked.chosen.confounded)
    assert json.dumps(forked.to_json()) == json.dumps(alone.to_json())


def test_a_slow_look_alike_swapped_in_is_fitted_ahead_not_alone(tmp_path: Path, monkeypatch) -> None:
    """Three effects with a release delay: the q6 spring, its look-alike, is fitted in the delay's place
    beside the other two (`search._swaps_ahead`) in the slow singles' batch, not alone after it (one
    fit, its finite differences on the workers: 2.4 s of CPU on the bench's recording)."""
    from hopplan.diagnose import workers

    alone: list[str] = []
    one_fit = workers.Fitter.residuals
    monkeypatch.setattr(workers.Fitter, "residuals",
                        lambda self, hyp, points: alone.append(hyp.label) or one_fit(self, hyp, points))
    specs = ("table_tilt=ax:0.0015,ay:0.0012", "mass_error=vehicle:AB2,mass_kg:8.5", "release_delay=dt:0.1")
    rec = read_recording(_recording(tmp_path / "three.csv", specs, 7, 8.0))
    d = diagnose(rec, HopModel(load_problem(PROBLEM)), workers=2)
    assert sorted(d.named) == ["mass_error(AB2)", "release_delay", "table_tilt"], d.verdict
    assert "table_tilt + mass_error(AB2) + coupling_compliance" in {f.label for f in d.combos}
    assert not [label for label in alone if "coupling_compliance" in label], alone


def test_a_fit_made_ahead_or_alone_on_the_workers_is_the_fit_of_one_process(tmp_path: Path, monkeypatch) -> None:
    """`Fitter.fits`: a job fitted ahead (beside a batch) is kept and given, not fitted again, when
    it is asked for; a fit alone has its finite differences on the workers; both are the fits made
    here."""
    from hopplan.diagnose.fit import Hypothesis, fit
    from hopplan.diagnose.prepare import prepare
    from hopplan.diagnose.search import _bar, applicable_effects
    from hopplan.diagnose.workers import Fitter

    rec = read_recording(_recording(tmp_path / "tilt.csv", ("table_tilt=ax:0.002,ay:-0.001",), 5, 4.0))
    prep = prepare(rec, HopModel(load_problem(PROBLEM)))
    every = {e.label: e for e in applicable_effects(prep, LIBRARY)[0]}
    tilt, drag = (Hypothesis((every["table_tilt"],)), None), (Hypothesis((every["drag"],)), None)
    nominal = fit(prep, Hypothesis(()))
    here = [fit(prep, h, s, (_bar(nominal),)) for h, s in (tilt, drag)]
    submitted = _counting(monkeypatch)
    with Fitter(prep, list(every.values()), 2, nominal, _bar) as fitter:
        alone = fitter.fits([tilt], ahead=[drag])
        assert submitted.count("_fit") == 2
        later = fitter.fits([drag])
        assert submitted.count("_fit") == 2 and not fitter.kept
        again = fitter.fits([tilt])
        assert "_residuals" in submitted and submitted.count("_fit") == 2
    for a, b in ((alone[0], here[0]), (later[0], here[1]), (again[0], here[0])):
        assert json.dumps(a.to_json()) == json.dumps(b.to_json())


def test_every_fit_refines_the_stack_its_rest_showed(tmp_path: Path) -> None:
    """The stack at rest comes from a second of noisy rest; a fit takes back an error in its position
    and in its heading, q5 and q6 (which stay through the toss and the coast, and turn the vehicles'
    launch) within a few of the rest's standard errors: the nominal fit's misfit on a nominal
    recording stays what it is with the stack as prepared, and the correction found is the error
    put in; an offset beyond that is taken back only as far as the bound."""
    from hopplan.diagnose.fit import (
        STACK_COMPONENTS,
        Hypothesis,
        fit,
        predict,
        predicted,
        residuals,
        stack_bound,
        stack_correction,
    )
    from hopplan.diagnose.prepare import prepare

    model = HopModel(load_problem(PROBLEM))
    prep = prepare(read_recording(_recording(tmp_path / "rec.csv", (), 31, 6.0)), model)
    nominal = Hypothesis(())
    x = np.array(fit(prep, nominal).x)  # the replay's rate at separation as fitted (its error turns the launch too)

    def misfit(pred: dict[str, np.ndarray]) -> float:
        return sum(float(np.nansum(((prep.observed[c] - pred[c]) / prep.sigma[c]) ** 2)) for c in POSE_COLUMNS)

    def moved(d: np.ndarray):
        stack = dataclasses.replace(prep.stack, **{k: getattr(prep.stack, k) + v for k, v in zip(STACK_COMPONENTS, d)})
        return dataclasses.replace(prep, stack=stack, stack_terms={}, stack_columns={})

    def correction(p) -> np.ndarray:
        return stack_correction(p, predict(p, nominal.scenario(x)))

    bound = stack_bound(prep)
    put = np.array([0.6, -0.5, 0.4, 0.5, -0.5]) * bound
    off, far = moved(put), moved(np.array([5e-3, 0, 0, 0, 0]))
    chi2 = {p: float(np.sum(residuals(p, nominal, x)[:-1] ** 2)) for p in (prep, off, far)}
    assert chi2[off] == pytest.approx(chi2[prep], rel=1e-3)
    np.testing.assert_allclose(correction(off) - correction(prep), -put, rtol=0.02)
    raw, fixed = misfit(predict(off, nominal.scenario(x))), misfit(predicted(off, nominal, x))
    assert fixed == pytest.approx(misfit(predicted(prep, nominal, x)), rel=1e-3) and raw > fixed
    assert chi2[far] > 10.0 * chi2[prep]  # 5 mm is far beyond what the rest allows: mostly left
