"""Simulator speed: simulated cycles per second for each shipped scenario.

For every ``configs/scenarios/*.yaml`` whose map is present, prints the cycles per
second of the world alone (``World.step``) and end to end with the log written through
``fusion.logio.LogWriter`` (``simulate_to_file``), the real-time factor, and the
projected wall time of a 10-minute 30 Hz match (18,000 cycles). Target: a 10-minute
match in a few seconds (<= 10 s end to end on this 2-core machine). The reference
measured in the same run is the ``odometry-only`` variant of each scenario (no sensors,
no other robots): the ratio shows what the sensor models cost.

Run: ``.venv/bin/python -m bench sim``.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

from fusion.errors import InputError
from fusion.sim.scenario import REPO_ROOT, OtherRobotsSpec, SensorsSpec, load_scenario
from fusion.sim.simulate import load_world, simulate_to_file
from fusion.sim.world import World

MATCH_CYCLES = 18_000


def _rate(world: World) -> float:
    start = time.perf_counter()
    while not world.done:
        world.step()
    return world.n_cycles / (time.perf_counter() - start)


def main() -> None:
    """Print the figures."""
    paths = sorted((REPO_ROOT / "configs" / "scenarios").glob("*.yaml"))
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


if __name__ == "__main__":
    main()
