"""Simulator speed: simulated cycles per second for each shipped scenario.

For every ``configs/scenarios/*.yaml`` whose map is present, prints the cycles per
second of the world alone (``World.step``) and end to end with the log written through
``fusion.logio.LogWriter`` (``simulate_to_file``), the real-time factor, and the
projected wall time of a 10-minute 30 Hz match (18,000 cycles). Target: a 10-minute
match in a few seconds (<= 10 s end to end on this 2-core machine). The reference
measured in the same run is the ``odometry-only`` variant of each scenario (no sensors,
no other robots): the ratio shows what the sensor models cost.

Then the closed loop (``fusion simulate --policy``) on a 10 Hz, 6 s unknown-start RoboCup
match, for seeds 1-6 with the default rules: the time of the first fix (the first estimate
that no longer asks to look around) and the final position / heading error, with the robot
looking around on request (closed loop) and, as the reference in the same run, with the
same policy fed the open-loop world (the robot keeps driving); and the closed loop's
cycles per second.

Run: ``.venv/bin/python -m bench sim``.
"""

from __future__ import annotations

import dataclasses
import math
import tempfile
import time
from pathlib import Path

from bench.paths import F2000, SCENARIOS, TEST_DATA
from fusion.errors import InputError
from fusion.policies import default_rules_path, make_policy
from fusion.sim.closedloop import ClosedLoop, cycle_of
from fusion.sim.scenario import (
    LoadedScenario,
    OtherRobotsSpec,
    SensorsSpec,
    load_scenario,
)
from fusion.sim.simulate import load_world, simulate_to_file
from fusion.sim.world import World
from fusion.types import Estimate

MATCH_CYCLES = 18_000
SEEDS = range(1, 7)
CLOSED_LOOP = TEST_DATA / "closed-loop-unknown-start.yaml"
"""The closed-loop tests' short unknown-start match, run here 6 s long with pauses."""


def _closed_loop_scenario() -> LoadedScenario:
    loaded = load_scenario(CLOSED_LOOP)
    sc = loaded.scenario
    behaviour = sc.behaviour.model_copy(update={"pause_s": (0.0, 1.0)})
    return dataclasses.replace(
        loaded, scenario=sc.model_copy(update={"duration_s": 6.0, "behaviour": behaviour})
    )


def _outcome(world: World, estimates: list[Estimate]) -> tuple[str, float, float]:
    fix = next((e.t for e in estimates if e.extra.get("request") is None), None)
    last = estimates[-1].pose
    err = math.hypot(last.x - world.pose[0], last.y - world.pose[1])
    err_deg = math.degrees(abs(math.remainder(last.theta - world.pose[2], math.tau)))
    return ("never" if fix is None else f"{fix:.1f}"), err, err_deg


def _closed_loop(scenario: LoadedScenario) -> None:
    print()
    print("closed loop, default rules, 10 Hz unknown start (first fix s, final error m / deg)")
    print(f"{'seed':>4s} {'open fix':>8s} {'open err':>14s} {'closed fix':>10s} "
          f"{'closed err':>14s} {'closed c/s':>10s}")
    rules = str(default_rules_path())
    good = {"open": 0, "closed": 0}
    for seed in SEEDS:
        world = load_world(scenario, seed)
        policy = make_policy(rules, world.map)
        policy.reset()
        est = []
        while not world.done:
            est.append(policy.step(cycle_of(world.step(), world.k)))
        o_fix, o_err, o_deg = _outcome(world, est)
        world = load_world(scenario, seed)
        loop = ClosedLoop(world, make_policy(rules, world.map))
        start = time.perf_counter()
        est = [step.estimate for step in loop]
        rate = len(est) / (time.perf_counter() - start)
        c_fix, c_err, c_deg = _outcome(world, est)
        good["open"] += o_err < 0.3 and o_deg < 5.0
        good["closed"] += c_err < 0.3 and c_deg < 5.0
        print(f"{seed:4d} {o_fix:>8s} {o_err:7.2f}/{o_deg:6.1f} {c_fix:>10s} "
              f"{c_err:7.2f}/{c_deg:6.1f} {rate:10.0f}")
    print(f"final error within 0.3 m / 5 deg: open loop {good['open']}/{len(SEEDS)}, "
          f"closed loop {good['closed']}/{len(SEEDS)}")


def _rate(world: World) -> float:
    start = time.perf_counter()
    while not world.done:
        world.step()
    return world.n_cycles / (time.perf_counter() - start)


def main() -> None:
    """Print the figures."""
    paths = sorted(SCENARIOS.glob("*.yaml"))
    header = (
        f"{'scenario':32s} {'cycles':>7s} {'world c/s':>10s} {'file c/s':>9s} "
        f"{'x real':>7s} {'10-min s':>9s} {'bare c/s':>9s} {'ratio':>6s}"
    )
    print(header)
    with tempfile.TemporaryDirectory() as tmp:
        for path in paths:
            try:
                loaded = load_scenario(path)
            except InputError as exc:
                print(f"{path.stem:32s} skipped: {str(exc).splitlines()[0]}")
                continue
            world = load_world(loaded)
            world_rate = _rate(world)
            out = Path(tmp) / f"{path.stem}.jsonl"
            start = time.perf_counter()
            summary = simulate_to_file(path, out)
            file_rate = summary.cycles / (time.perf_counter() - start)
            bare = loaded.scenario.model_copy(
                update={"sensors": SensorsSpec(), "other_robots": OtherRobotsSpec()}
            )
            bare_rate = _rate(load_world(bare, field_map=world.map))
            real = file_rate / loaded.scenario.rate_hz
            print(
                f"{path.stem:32s} {summary.cycles:7d} {world_rate:10.0f} {file_rate:9.0f} "
                f"{real:7.1f} {MATCH_CYCLES / file_rate:9.1f} {bare_rate:9.0f} "
                f"{world_rate / bare_rate:6.2f}"
            )
    print("target: a 10-minute 30 Hz match (18,000 cycles) end to end in <= 10 s")
    if F2000.is_file():
        _closed_loop(_closed_loop_scenario())


if __name__ == "__main__":
    main()
