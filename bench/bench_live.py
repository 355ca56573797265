"""Live mode: the round trip from a ``sync`` record to its estimate line.

Target (issue 21): through a real ``fusion run --log - --out -`` subprocess, over a few
hundred cycles of a simulated match, the time from writing a cycle's ``sync`` record to
reading its estimate line has a p99 <= 5 ms.

Data: the first 400 cycles (13.3 s) of the simulated RoboCup match
``configs/scenarios/robocup-nominal.yaml`` (seed 21; camera range points, compass, goal
posts and corners, 30 Hz, a known start), the default rule file and robot. Each cycle's records are
written and flushed first; the clock starts as the ``sync`` record is written and stops
when its estimate line has been read. The first cycle is left out of the figures: it
waits for the process's start-up (imports, the engine's warm-up), reported apart.

References, measured in the same run: :meth:`fusion.engine.Engine.step` of the same
cycles in this process (after :meth:`~fusion.engine.Engine.warmup`), so the part of the
round trip that is the engine's and the part that is the pipes, parsing and writing show
apart; and the round trip of the same lines through a Python process that only echoes
each ``sync`` line back: the floor that pipes and process wake-ups set on this machine at
this moment (on a shared, loaded machine most of the round trip is waiting for a CPU).

Run: ``.venv/bin/python -m bench live``.
"""

from __future__ import annotations

import io
import itertools
import os
import subprocess
import sys
import time

import numpy as np
import orjson

from bench.paths import F2000, ROOT, SCENARIOS
from fusion.logio import LogWriter, read_cycles
from fusion.maps import load_map
from fusion.policies import build_engine
from fusion.sim.scenario import LoadedScenario, load_scenario
from fusion.sim.simulate import simulate

SCENARIO = SCENARIOS / "robocup-nominal.yaml"
SEED = 21
CYCLES = 400
TARGET_P99_MS = 5.0


def simulated_log() -> bytes:
    """The match's first :data:`CYCLES` cycles as a log."""
    loaded = load_scenario(SCENARIO)
    short = loaded.scenario.model_copy(update={"duration_s": (CYCLES - 0.5) / 30.0})
    out = io.BytesIO()
    with LogWriter(out) as writer:
        for rec in simulate(LoadedScenario(short, loaded.path, loaded.map_path), seed=SEED):
            writer.write(rec)
    return out.getvalue()


def _cycles(log: bytes) -> list[tuple[float, bytes]]:
    """(t, lines) a cycle: the simulator stamps all the records of a cycle alike."""
    groups = itertools.groupby(log.splitlines(keepends=True),
                               key=lambda ln: orjson.loads(ln)["t"])
    return [(t, b"".join(g)) for t, g in groups]


FUSION_RUN = ("-m", "fusion.cli", "run", "--map", str(F2000), "--log", "-", "--out", "-")

ECHO = ("-c", "import sys\n"
        "out = sys.stdout.buffer\n"
        "for line in sys.stdin.buffer:\n"
        "    if b'\"sync\"' in line:\n"
        "        out.write(line)\n"
        "        out.flush()\n")
"""A process that answers each sync line with itself: the pipes' and wake-ups' floor."""


def round_trips(cycles: list[tuple[float, bytes]],
                args: tuple[str, ...] = FUSION_RUN) -> tuple[float, np.ndarray]:
    """Start-up to the first answer (s), and each later cycle's round trip (ms), through
    ``python ARGS`` (``fusion run --log - --out -``, or :data:`ECHO`)."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}
    proc = subprocess.Popen(
        [sys.executable, *args],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, cwd=ROOT,
        env=env)
    assert proc.stdin is not None
    assert proc.stdout is not None
    out: list[float] = []
    start = time.perf_counter()
    startup = 0.0
    try:
        for k, (t, lines) in enumerate(cycles):
            proc.stdin.write(lines)
            proc.stdin.flush()
            sync = orjson.dumps({"t": t, "type": "sync"}) + b"\n"
            t0 = time.perf_counter()
            proc.stdin.write(sync)
            proc.stdin.flush()
            line = proc.stdout.readline()
            t1 = time.perf_counter()
            if orjson.loads(line)["t"] != t:
                raise RuntimeError(f"cycle {k}: estimate of another cycle: {line[:60]!r}")
            if k == 0:
                startup = t1 - start
            else:
                out.append(1e3 * (t1 - t0))
        proc.stdin.close()
        if proc.wait(timeout=60) != 0:
            raise RuntimeError(f"fusion run exited {proc.returncode}")
    finally:
        proc.kill()
    return startup, np.array(out)


def step_times(log: bytes) -> tuple[np.ndarray, np.ndarray]:
    """The engine's step of the same cycles in this process, wall and CPU time (the
    thread's: what a preemption does not count), ms, the first cycle left out."""
    engine = build_engine(None, load_map(F2000))
    engine.warmup()
    wall, cpu = [], []
    for cycle in read_cycles(io.BytesIO(log)):
        t0, c0 = time.perf_counter(), time.thread_time()
        engine.step(cycle)
        wall.append(1e3 * (time.perf_counter() - t0))
        cpu.append(1e3 * (time.thread_time() - c0))
    return np.array(wall[1:]), np.array(cpu[1:])


def main() -> None:
    log = simulated_log()
    cycles = _cycles(log)
    steps, cpu = step_times(log)
    startup, rt = round_trips(cycles)
    _, floor = round_trips(cycles, ECHO)
    if len(rt) != len(steps):
        raise RuntimeError(f"{len(rt)} round trips for {len(steps)} steps")
    med, p99, worst = np.median(rt), np.percentile(rt, 99), rt.max()
    s_med, s_p99 = np.median(steps), np.percentile(steps, 99)
    overhead = rt - steps
    ok = "PASS" if p99 <= TARGET_P99_MS else "FAIL"
    print(f"  {len(rt)} cycles of {SCENARIO.name} seed {SEED} (after the first), default "
          "rules and robot")
    print(f"  start-up to the first estimate: {startup:.2f} s (imports, warm-up)")
    print(f"  round trip sync -> estimate: median {med:.2f} ms, p99 {p99:.2f} ms, "
          f"max {worst:.2f} ms   (target p99 <= {TARGET_P99_MS:.0f} ms: {ok})")
    print(f"  reference, Engine.step in-process: median {s_med:.2f} ms, p99 {s_p99:.2f} ms "
          f"(its CPU time: median {np.median(cpu):.2f} ms, p99 {np.percentile(cpu, 99):.2f} "
          "ms; the rest of the wall time is waiting for a CPU);")
    print(f"  pipes + parsing + writing: median {np.median(overhead):.2f} ms "
          f"(round trip / step, medians: {med / s_med:.2f})")
    print(f"  reference, an echo process over the same pipes: median {np.median(floor):.2f} ms, "
          f"p99 {np.percentile(floor, 99):.2f} ms (round trip / echo, p99s: "
          f"{p99 / np.percentile(floor, 99):.2f})")


if __name__ == "__main__":
    main()
