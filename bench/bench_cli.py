"""Bench: whole-process times of the `hopplan` command line, what a user waits for (issue 13).

Each command runs as its own process, several times; the best wall time counts (the
machine is shared, so the slower runs measure the neighbours) and the CPU time
(user + system) of that process is shown beside it. Targets:

    hopplan --help                                      under 0.15 s
    hopplan simulate (20 s NPS hop, figures included)   within 2x the MuJoCo peer, bench/peer_mujoco.py
                                                        (the same hop, 1 ms step, a Python PD servo loop)
    hopplan plan (the paper's NPS hop)                  at most 1.0 s

`hopplan plan` is timed as a user's later plans of a problem run: with IPOPT's derivatives
loaded compiled from the user's cache (hopplan.plan.compiled; the warm-up run starts the
compile, which is awaited before the timed runs), and once more as the first plan of a problem
runs, with the cache off (HOPPLAN_CACHE_DIR=, the solver built in the process).

The header line gives the load and the scheduling priority the runs had: on a machine shared
with other work, `echo -19 > /proc/self/autogroup` in the shell that runs the bench (Linux
autogroup scheduling) gives its runs most of the CPU, close to a quiet machine (the peer's
time, measured in the same run, shows how close).

The console script is the one installed beside this interpreter (a version manager's shim,
such as pyenv's, adds its own start-up of about 0.1 s in front of it and is not counted).
`--imports` also prints where each command's import time goes (python -X importtime).

Run: python bench/bench_cli.py [--repeat N] [--imports]
"""

from __future__ import annotations

import argparse
import contextlib
import os
import re
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
NPS = "problems/nps_fss_s3.toml"
PEER = ROOT / "bench" / "peer_mujoco.py"
HELP_TARGET_S = 0.15
PLAN_TARGET_S = 1.0
SIMULATE_RATIO_TARGET = 2.0
NO_CACHE = {"HOPPLAN_CACHE_DIR": ""}  # a plan process that builds its solver (hopplan.plan.compiled off)


def conditions() -> str:
    """The machine's cores and load, and this process's scheduling priority (its nice value, and on
    Linux with autogroup scheduling its session group's, which is what weighs against other sessions)."""
    out = f"{os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}, nice {os.nice(0)}"
    with contextlib.suppress(OSError, ValueError, IndexError):
        out += f", autogroup nice {int(Path('/proc/self/autogroup').read_text().split()[-1])}"
    return out


def hopplan() -> list[str]:
    """The installed console script run by this interpreter, else `python -m hopplan`."""
    script = Path(sys.executable).parent / "hopplan"
    return [sys.executable, str(script)] if script.exists() else [sys.executable, "-m", "hopplan"]


def run_once(argv: list[str], env: dict[str, str] | None = None) -> tuple[float, float]:
    """Wall and CPU (user + system) seconds of one process (`env`: variables set for it); its output
    is discarded, a failure raised."""
    wall, usage = run_usage(argv, env)
    return wall, usage.ru_utime + usage.ru_stime


def run_usage(argv: list[str], env: dict[str, str] | None = None) -> tuple[float, resource.struct_rusage]:
    """Wall seconds of one process and its resource usage (with its waited-for children's: CPU
    summed, peak memory the largest), as `run_once` runs it."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            env=None if env is None else {**os.environ, **env})
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    err = proc.stderr.read().decode() if proc.stderr else ""
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(argv)}: exit {proc.returncode}\n{err}")
    return wall, usage


def best(argv: list[str], repeat: int, env: dict[str, str] | None = None) -> tuple[float, float]:
    """(wall, cpu) of the fastest of `repeat` runs, after one run that warms the file caches (and for
    `plan` starts the compile of its solver, awaited here: the timed runs then load it)."""
    run_once(argv, env)
    if "plan" in argv:
        from hopplan.plan import compiled

        compiled.wait()
    return min(run_once(argv, env) for _ in range(repeat))


def imports(argv: list[str], top: int = 8) -> str:
    """The `top` slowest first-level imports of one run, from python -X importtime."""
    cmd = [argv[0], "-X", "importtime", *argv[1:]]
    err = subprocess.run(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True).stderr
    rows = []
    for line in err.splitlines():
        m = re.match(r"import time:\s+\d+ \|\s+(\d+) \|( *)(\S+)", line)
        if m and len(m.group(2)) <= 3:  # the script's own imports and the ones right under them
            rows.append((int(m.group(1)), len(m.group(2)) // 2, m.group(3)))
    rows.sort(reverse=True)
    return "\n".join(f"      {us / 1e6:6.3f} s  {'  ' * depth}{name}" for us, depth, name in rows[:top])


def line(label: str, wall: float, cpu: float, verdict: str) -> str:
    """One row of the table: the command, its best wall and CPU seconds, the verdict on its target."""
    return f"{label:<46} {wall:7.3f} s wall {cpu:7.3f} s cpu   {verdict}"


def main() -> None:
    """Time each command (and the peer) and print the table, and with --imports the slowest imports."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5, help="runs per command; the best counts (default 5)")
    ap.add_argument("--imports", action="store_true", help="also show where the import time goes")
    args = ap.parse_args()
    cli = hopplan()
    out = Path(tempfile.mkdtemp(prefix="bench_cli_"))
    try:
        cases = {
            "hopplan --help": [*cli, "--help"],
            "hopplan --version": [*cli, "--version"],
            "hopplan simulate (20 s NPS hop, SA 90, RA 45)": [
                *cli, "simulate", NPS, "--start-angle", "90", "--release-angle", "45", "--out", str(out / "sim")],
            "hopplan plan (NPS, -127.5 deg at 0.035 m/s)": [
                *cli, "plan", NPS, "--direction", "-127.5", "--speed", "0.035", "--start-angle", "90",
                "--out", str(out / "plan")],
            "hopplan plan (the same, solver not compiled)": [
                *cli, "plan", NPS, "--direction", "-127.5", "--speed", "0.035", "--start-angle", "90",
                "--out", str(out / "plan_built")],
            "hopplan plan (NPS, 30 deg at 0.05 m/s, SA chosen)": [
                *cli, "plan", NPS, "--direction", "30", "--speed", "0.05", "--out", str(out / "plan_free")],
        }
        peer = None
        if PEER.exists():
            try:
                import mujoco  # noqa: F401
            except ImportError:
                print("(no MuJoCo here: pip install -e '.[validation]' for the peer)")
            else:
                peer = [sys.executable, str(PEER), NPS, "--mjcf", str(out / "nps_fss_s3.xml")]
        else:
            print(f"(no {PEER.relative_to(ROOT)}: the simulate target has no peer to compare with)")
        print(f"{cli[-1] if cli[-1] != 'hopplan' else 'python -m hopplan'}; best of {args.repeat} runs; "
              f"{conditions()}")
        times = {label: best(argv, args.repeat, NO_CACHE if "not compiled" in label else None)
                 for label, argv in cases.items()}
        if peer is not None:
            times["peer: MuJoCo, the same hop (bench/peer_mujoco.py)"] = best(peer, args.repeat)
        for label, (wall, cpu) in times.items():
            verdict = ""
            if label.endswith("--help"):
                verdict = f"target < {HELP_TARGET_S} s: {'met' if wall < HELP_TARGET_S else 'NOT MET'}"
            elif label.startswith("hopplan plan (NPS, -127.5"):
                verdict = f"target <= {PLAN_TARGET_S} s: {'met' if wall <= PLAN_TARGET_S else 'NOT MET'}"
            elif label.startswith("hopplan simulate") and peer is not None:
                peer_wall, peer_cpu = times["peer: MuJoCo, the same hop (bench/peer_mujoco.py)"]
                ratio = wall / peer_wall
                verdict = (f"{ratio:.2f}x the peer's wall ({cpu / peer_cpu:.2f}x its cpu); target <= "
                           f"{SIMULATE_RATIO_TARGET:g}x: {'met' if ratio <= SIMULATE_RATIO_TARGET else 'NOT MET'}")
            print(line(label, wall, cpu, verdict))
        print(f"load at the end {os.getloadavg()[0]:.1f} (on {os.cpu_count()} cores: a load above it slows the walls, "
              f"and the figure worker's overlap needs a free core; cpu counts the command's worker processes too)")
        if args.imports:
            for label, argv in (*cases.items(), *((("peer", peer),) if peer else ())):
                print(f"  imports of {label}:\n{imports(argv)}")
    finally:
        shutil.rmtree(out, ignore_errors=True)


if __name__ == "__main__":
    main()
