"""fusion compare: wall time of the sweep against the sum of the single replays / jobs.

Simulates 8 seeds of the nominal RoboCup scenario, replays each under the 4 demo policies
one by one (the reference: the sum of the replays' times), then runs ``compare`` of the
same 32 runs with ``--jobs 2`` (tables only, then the plots alone) and prints
``wall / (sum / jobs)``: the target is at most 1.10 (no hidden serial overhead).

The issue's size is 8 one-minute logs; that takes several minutes with the engine
policies, so by default the logs are BENCH_COMPARE_SECONDS=10 s long (the ratio is what
is measured, and fixed costs weigh more on short logs). Set BENCH_COMPARE_SECONDS=60 for
the full size. Run: ``.venv/bin/python -m bench compare`` or
``.venv/bin/python bench/bench_compare.py``.
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

from bench.paths import RULES, SCENARIOS
from fusion.compare.policy import build_policy, cached_map
from fusion.compare.run import compare
from fusion.compare.sidecar import write_sidecar
from fusion.logio import LogWriter
from fusion.replay import replay
from fusion.sim.scenario import LoadedScenario, load_scenario
from fusion.sim.simulate import simulate

SCENARIO = SCENARIOS / "robocup-nominal.yaml"
POLICIES = [str(RULES / "robocup.yaml"), "ekf", "hough", "odometry"]
LOGS = 8
JOBS = 2


def _simulate(out: Path, seconds: float) -> list[str]:
    loaded = load_scenario(SCENARIO)
    sc = loaded.scenario.model_copy(update={"duration_s": seconds, "events": []})
    logs = []
    for seed in range(LOGS):
        log = out / f"nominal-{seed}.jsonl"
        with LogWriter(log) as w:
            for rec in simulate(LoadedScenario(sc, loaded.path, loaded.map_path), seed=seed):
                w.write(rec)
        write_sidecar(log, map_path=loaded.map_path)
        logs.append(str(log))
    return logs


def main() -> None:
    seconds = float(os.environ.get("BENCH_COMPARE_SECONDS", "10"))
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        logs = _simulate(d, seconds)
        field_map = cached_map(str(SCENARIO.parent.parent / "maps" / "robocup-f2000-1999.yaml"))
        single = 0.0
        cycles = 0
        for log in logs:
            for spec in POLICIES:
                s = replay(log, d / "single.jsonl", build_policy(spec, field_map, None))
                single += s.seconds
                cycles += s.cycles
        ref = single / JOBS
        c0 = os.times()
        t0 = time.perf_counter()
        compare(logs, POLICIES, d / "report", n_jobs=JOBS, progress=False, plots=False)
        wall = time.perf_counter() - t0
        c1 = os.times()
        cpu = sum(c1[i] - c0[i] for i in range(4))  # this process and its reaped workers
        t0 = time.perf_counter()
        compare(logs, ["odometry"], d / "plots-only", n_jobs=1, progress=False, plots=True)
        odo_plots = time.perf_counter() - t0
    print(f"bench compare: {LOGS} logs x {len(POLICIES)} policies, {seconds:g} s each, "
          f"{cycles} cycles, jobs {JOBS}")
    print(f"  sum of the single replays      {single:8.2f} s  ({cycles / single:.0f} cycles/s)")
    print(f"  sum / jobs (reference)         {ref:8.2f} s")
    print(f"  fusion compare --jobs {JOBS} (tables) {wall:8.2f} s")
    print(f"  ratio wall / reference         {wall / ref:8.3f}  (target <= 1.10)")
    print(f"  CPU time of the sweep          {cpu:8.2f} s  (ratio to the single replays "
          f"{cpu / single:.3f}; cores it got: {cpu / wall:.2f} of {JOBS})")
    print(f"  report with plots, 8 logs x odometry, serial: {odo_plots:.2f} s")


if __name__ == "__main__":
    main()
