"""Engine benchmark (issue 6): accuracy, recovery and speed on simulated RoboCup matches.

Every log is simulated here with a fixed seed from a shipped scenario, replayed under the
policies named below, and scored with ``fusion.compare.metrics`` (the same definitions as
``fusion compare``). Reference measured in the same run: the ``odometry`` policy (dead
reckoning, no localizer), for both error and speed.

Run: ``python -m bench engine`` (part of ``make bench``).
"""

from __future__ import annotations

import compileall
import dataclasses
import math
import random
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from bench import families
from bench.families import recoveries
from fusion.compare.metrics import Metrics, metrics_from_files
from fusion.logio import read_cycles
from fusion.maps import load_map
from fusion.policies import build_engine, make_policy
from fusion.replay import replay
from fusion.robot import load_robot
from fusion.sim.scenario import load_scenario
from fusion.sim.simulate import simulate_to_file

ROOT = Path(__file__).resolve().parent.parent
SCEN = ROOT / "configs" / "scenarios"
RULES = ROOT / "configs" / "rules"
ROBOTS = ROOT / "configs" / "robots"
F2000 = ROOT / "configs" / "maps" / "robocup-f2000-1999.yaml"
OFFICE = ROOT / "configs" / "maps" / "office.yaml"


def verdict(ok: bool) -> str:
    return "PASS" if ok else "FAIL"


def run_policy(log: Path, map_path: Path, policy: str, robot: Path | None,
               out: Path) -> tuple[Metrics, float]:
    field_map = load_map(map_path)
    pol = make_policy(policy, field_map, load_robot(robot) if robot else None)
    summary = replay(log, out, pol)
    rate = summary.cycles / summary.seconds
    return metrics_from_files(out, log), rate


def line(name: str, m: Metrics, rate: float) -> str:
    s = m.stats
    return (f"  {name:<34} pos RMSE {100 * (s.pos_rmse_m or 0):6.2f} cm  max "
            f"{100 * (s.pos_max_m or 0):6.1f} cm  heading RMSE {s.head_rmse_deg or 0:5.2f} deg  "
            f"{rate:6.0f} cycles/s")


def damage(src: Path, dst: Path, seed: int) -> int:
    """A copy of ``src`` with 3 % of its lines damaged: truncated, NaN, garbage, blank."""
    rng = random.Random(seed)
    lines = src.read_text().splitlines()
    out, damaged = [], 0
    for ln in lines:
        r = rng.random()
        if r < 0.03 and '"odometry"' not in ln and '"ground_truth"' not in ln:
            damaged += 1
            kind = rng.randrange(4)
            if kind == 0:
                out.append(ln[: len(ln) // 2])
            elif kind == 1:
                out.append(ln.replace("]", ", NaN]", 1))
            elif kind == 2:
                out.append("garbage \x00 line")
            else:
                out.append("")
        else:
            out.append(ln)
    dst.write_text("\n".join(out) + "\n")
    return damaged


def step_latency(log: Path) -> tuple[float, float]:
    """Median and p99 of Engine.step in a running control loop, milliseconds (the default
    rules, the paper robot). The log is stepped through once to warm up (the first step of
    a process loads the compiled Hough kernels), then again, measured."""
    engine = build_engine(None, load_map(F2000))
    cycles = list(read_cycles(log))
    engine.reset()
    for c in cycles:
        engine.step(c)
    engine.reset()
    times = []
    for c in cycles:
        t0 = time.perf_counter()
        engine.step(c)
        times.append(time.perf_counter() - t0)
    times.sort()
    return 1e3 * statistics.median(times), 1e3 * times[int(0.99 * (len(times) - 1))]


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        logs = {}
        for name in ("robocup-nominal", "robocup-crowded", "robocup-compass-interference",
                     "robocup-crashes", "robocup-unknown-start", "office-laser"):
            logs[name] = tmp / f"{name}.jsonl"
            simulate_to_file(SCEN / f"{name}.yaml", logs[name], seed=11)
        rules = str(RULES / "robocup.yaml")

        print("tracking (robocup-nominal, seed 11):")
        odo, odo_rate = run_policy(logs["robocup-nominal"], F2000, "odometry", None,
                                   tmp / "o.jsonl")
        print(line("odometry (reference)", odo, odo_rate))
        results = {}
        for pol in ("hough", "ekf", rules):
            m, rate = run_policy(logs["robocup-nominal"], F2000, pol, None, tmp / "e.jsonl")
            results[pol] = (m, rate)
            print(line(Path(pol).stem, m, rate))
        m, rate = results[rules]
        s = m.stats
        print(f"  target rules: pos RMSE <= 2 cm: {100 * (s.pos_rmse_m or 9):.2f} cm "
              f"{verdict((s.pos_rmse_m or 9) <= 0.02)}; heading RMSE <= 0.4 deg: "
              f"{s.head_rmse_deg or 99:.2f} {verdict((s.head_rmse_deg or 99) <= 0.4)}; "
              f"max <= 8 cm: {100 * (s.pos_max_m or 9):.1f} cm "
              f"{verdict((s.pos_max_m or 9) <= 0.08)}")
        print(f"  throughput: {rate:.0f} cycles/s (target >= 3000: {verdict(rate >= 3000)}); "
              f"{rate / odo_rate:.2f} x the dead-reckoning replay ({odo_rate:.0f} cycles/s)")
        load = one_time_load(logs["robocup-nominal"])
        print(f"  steady state vs the one-time load: the replays above run in one process after "
              f"the hough policy's replay loaded the compiled kernels; a fresh process pays "
              f"{load.imports_s:.2f} s of imports and {load.first_step_s:.2f} s in its first "
              f"Engine.step (numba's set-up and the cached kernels' loading; "
              f"{load.numba_setup_s:.2f} s of it numba's set-up alone), then "
              f"{load.next_ms:.2f} ms per step (median of the next {load.steps})")
        ten, ten_rate, wall = ten_minutes(tmp)
        print(f"  a 10-minute match ({ten} cycles): `fusion run` {wall:.1f} s end to end, "
              f"process start included ({ten_rate:.0f} cycles/s in the replay; target 6 s: "
              f"{verdict(wall <= 6.0)})")

        print("crowded (six robots, 25 % outliers):")
        m, rate = run_policy(logs["robocup-crowded"], F2000, rules, None, tmp / "c.jsonl")
        print(line("robocup rules", m, rate))
        s = m.stats
        print(f"  target: <= 2.5 cm / 0.5 deg: {100 * (s.pos_rmse_m or 9):.2f} cm, "
              f"{s.head_rmse_deg or 99:.2f} deg "
              f"{verdict((s.pos_rmse_m or 9) <= 0.025 and (s.head_rmse_deg or 99) <= 0.5)}")

        print("compass interference:")
        naive, nrate = run_policy(logs["robocup-compass-interference"], F2000,
                                  str(RULES / "trust-all.yaml"), None, tmp / "n.jsonl")
        print(line("trust-all (naive compass fusion)", naive, nrate))
        m, rate = run_policy(logs["robocup-compass-interference"], F2000, rules, None,
                             tmp / "ci.jsonl")
        print(line("robocup rules", m, rate))
        h = m.stats.head_rmse_deg or 99
        print(f"  target: heading RMSE <= 0.5 deg with the default rules: {h:.2f} deg "
              f"{verdict(h <= 0.5)} (naive: {naive.stats.head_rmse_deg or 99:.2f} deg)")

        print("crashes, kidnap, unknown start (recovery to within 20 cm / 10 deg):")
        m, rate = run_policy(logs["robocup-crashes"], F2000, rules, None, tmp / "k.jsonl")
        print(line("robocup rules, crashes log", m, rate))
        for what, secs, target in recoveries(m, logs["robocup-crashes"]):
            shown = "not recovered" if secs is None else f"{secs:.2f} s"
            if target is None:
                print(f"    {what:<26} {shown} (no target)")
            else:
                ok = secs is not None and secs <= target
                print(f"    {what:<26} {shown:<14} (target <= {target} s) {verdict(ok)}")
        # the same on more seeds: one seed's crashes say little (a crash seen with one line
        # in view recovers when the landmarks come into view)
        pooled: dict[str, list[float | None]] = {"flagged crash": [], "silent kidnap": []}
        for seed in MORE_SEEDS:
            log = tmp / f"crashes-{seed}.jsonl"
            simulate_to_file(SCEN / "robocup-crashes.yaml", log, seed=seed)
            m_s, _ = run_policy(log, F2000, rules, None, tmp / "ks.jsonl")
            for what, secs, target in recoveries(m_s, log):
                if target is not None:
                    pooled[what.split(" at")[0]].append(secs)
        for what, plural, target in (("flagged crash", "flagged crashes", 0.5),
                                     ("silent kidnap", "silent kidnaps", 1.0)):
            got = pooled[what]
            within = sum(1 for x in got if x is not None and x <= target)
            finite = sorted(x for x in got if x is not None)
            worst_s = "never" if len(finite) < len(got) else f"{finite[-1]:.2f} s"
            median_s = f"{statistics.median(finite):.2f} s" if finite else "-"
            print(f"    {plural}, seeds {', '.join(map(str, MORE_SEEDS))}: {within}/{len(got)} "
                  f"within {target} s, median {median_s}, worst {worst_s} "
                  f"(target all) {verdict(within == len(got))}")
        m, rate = run_policy(logs["robocup-unknown-start"], F2000, rules, None,
                             tmp / "u.jsonl")
        first = _first_within(tmp / "u.jsonl", logs["robocup-unknown-start"])
        print(line("robocup rules, unknown start", m, rate))
        print(f"    no initial pose: within 20 cm / 10 deg after {first:.2f} s "
              f"(target <= 1 s) {verdict(first <= 1.0)}")

        print("360-degree laser, office map:")
        m, rate = run_policy(logs["office-laser"], OFFICE, str(RULES / "office.yaml"),
                             ROBOTS / "laser-office.yaml", tmp / "l.jsonl")
        print(line("office rules, laser robot", m, rate))
        s = m.stats
        rmse, head, worst = s.pos_rmse_m or 9.0, s.head_rmse_deg or 99.0, s.pos_max_m or 9.0
        ok = rmse <= 0.003 and head <= 0.1 and worst <= 0.01
        print(f"  target: RMSE <= 0.3 cm, <= 0.1 deg, worst 1 cm: {100 * rmse:.2f} cm, "
              f"{head:.3f} deg, {100 * worst:.2f} cm {verdict(ok)}")

        print("damaged log (3 % of the sensor lines broken):")
        broken = tmp / "damaged.jsonl"
        n = damage(logs["robocup-nominal"], broken, seed=5)
        m_bad, rate = run_policy(broken, F2000, rules, None, tmp / "d.jsonl")
        clean = results[rules][0]
        print(line(f"robocup rules, {n} lines damaged", m_bad, rate))
        ratio = (m_bad.stats.pos_rmse_m or 9) / (clean.stats.pos_rmse_m or 1e-9)
        print(f"  RMSE damaged / clean = {ratio:.2f} (target: the same accuracy, <= 1.2: "
              f"{verdict(ratio <= 1.2)})")

        print("Engine.step latency (default rules, nominal log):")
        med, p99 = step_latency(logs["robocup-nominal"])
        print(f"  median {med:.3f} ms (target <= 0.2: {verdict(med <= 0.2)}), "
              f"p99 {p99:.3f} ms (target <= 1: {verdict(p99 <= 1.0)})")

        dense_log = tmp / "robocup-dense.jsonl"
        dense = simulate_to_file(SCEN / "robocup-dense.yaml", dense_log, seed=11)
        with_context = sum(1 for c in read_cycles(dense_log)
                           if any(r.type == "context" for r in c.records))
        print(f"dense log (robocup-dense, seed 11: {dense.cycles} cycles, a context record in "
              f"{100 * with_context / dense.cycles:.0f} % of them, compass 10 Hz, landmarks "
              f"5 Hz, camera 15 Hz):")
        m, rate = run_policy(dense_log, F2000, rules, None, tmp / "dense.est.jsonl")
        print(line("robocup rules", m, rate))
        med, p99 = step_latency(dense_log)
        print(f"  throughput: {rate:.0f} cycles/s (target >= 3000: {verdict(rate >= 3000)}); "
              f"Engine.step median {med:.3f} ms (target <= 0.2: {verdict(med <= 0.2)}), "
              f"p99 {p99:.3f} ms")

    families.main()


def ten_minutes(tmp: Path) -> tuple[int, float, float]:
    """The nominal scenario for 10 minutes, replayed by a ``fusion run`` process with the
    default rules: cycles, the replay's cycles/s (its summary line) and the wall time of
    the whole process (JSON parsing, imports and the kernels' loading included).

    The project's bytecode is compiled first, as an installed package's is: with
    ``PYTHONDONTWRITEBYTECODE`` set (as on the machines this project is built on) an
    editable install would otherwise compile every module from source in each process,
    about 0.2 s of the start."""
    loaded = load_scenario(SCEN / "robocup-nominal.yaml")
    scenario = loaded.scenario.model_copy(update={"duration_s": 600.0})
    log = tmp / "ten-minutes.jsonl"
    summary = simulate_to_file(dataclasses.replace(loaded, scenario=scenario), log, seed=11)
    for package in ("fusion", "localizers", "rules"):
        compileall.compile_dir(ROOT / package, quiet=1)
    t0 = time.perf_counter()
    done = subprocess.run(
        [sys.executable, "-m", "fusion.cli", "run", "--log", str(log), "--map", str(F2000),
         "--out", str(tmp / "ten-minutes.est.jsonl")],
        capture_output=True, text=True, check=True)
    wall = time.perf_counter() - t0
    # the summary line; the run's provenance may follow the rate after a "; "
    found = re.search(r"^fusion run: .* \(([0-9.]+) cycles/s\)(;.*)?$", done.stderr,
                      re.MULTILINE)
    if found is None:
        raise RuntimeError(f"no summary line in the output of fusion run: {done.stderr!r}")
    return summary.cycles, float(found.group(1)), wall


@dataclasses.dataclass(frozen=True)
class OneTimeLoad:
    """What a fresh process pays before its steps run at the steady rate, seconds."""

    imports_s: float
    """Importing the engine, the policies and the localizers."""
    first_step_s: float
    """The first Engine.step: numba's set-up and the cached kernels' loading."""
    numba_setup_s: float
    """Of it, numba's own set-up for the first compiled call of a process (its typing and
    lowering registries, with the import of scipy.linalg that numba makes to look for a
    BLAS), measured in another fresh process: a one-line kernel's first call less a
    second one's (its compilation)."""
    next_ms: float
    """The median of the next steps, milliseconds."""
    steps: int


_FIRST_STEP = """
import statistics, sys, time
t0 = time.perf_counter()
from fusion.logio import read_cycles
from fusion.maps import load_map
from fusion.policies import build_engine
t1 = time.perf_counter()
engine = build_engine(None, load_map(sys.argv[2]))
cycles = list(read_cycles(sys.argv[1]))[: int(sys.argv[3]) + 1]
a = time.perf_counter()
engine.step(cycles[0])
first = time.perf_counter() - a
times = []
for c in cycles[1:]:
    a = time.perf_counter()
    engine.step(c)
    times.append(time.perf_counter() - a)
print(t1 - t0, first, 1e3 * statistics.median(times))
"""

_NUMBA_SETUP = """
import time
import numba
import numpy as np
a = np.zeros(1)
first, second = numba.njit(lambda a: a[0] + 1.0), numba.njit(lambda a: a[0] + 2.0)
t0 = time.perf_counter()
first(a)
t1 = time.perf_counter()
second(a)
print((t1 - t0) - (time.perf_counter() - t1))
"""


def one_time_load(log: Path, steps: int = 200) -> OneTimeLoad:
    """The one-time cost of a fresh process (imports, the first step) and the steady
    step after it, measured in subprocesses (this one has the kernels loaded already)."""
    done = subprocess.run([sys.executable, "-c", _FIRST_STEP, str(log), str(F2000),
                           str(steps)], capture_output=True, text=True, check=True)
    imports, first, nxt = (float(v) for v in done.stdout.split())
    setup = subprocess.run([sys.executable, "-c", _NUMBA_SETUP], capture_output=True,
                           text=True, check=True)
    return OneTimeLoad(imports, first, float(setup.stdout), nxt, steps)


MORE_SEEDS = (3, 4, 7, 19, 23)
"""Further seeds of the crashes scenario for the recovery figures."""


def _first_within(est: Path, log: Path, hold_s: float = 1.0) -> float:
    """Seconds from the first cycle until the estimate is within 20 cm / 10 deg and stays
    so for ``hold_s`` (the recovery definition of fusion.compare.metrics)."""
    from fusion.compare.metrics import error_series, read_trajectory, read_truth

    truth, _ = read_truth(log)
    err = error_series(read_trajectory(est), truth, 0.02)
    ok = (err.pos <= 0.2) & (err.head <= math.radians(10))
    for i in np.flatnonzero(ok):
        window = (err.t >= err.t[i]) & (err.t <= err.t[i] + hold_s)
        if bool(np.all(ok[window])):
            return float(err.t[i] - err.t[0])
    return math.inf


if __name__ == "__main__":
    main()
