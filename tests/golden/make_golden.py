"""Regenerate the golden replays: ``python tests/golden/make_golden.py``.

Each golden case is a small log (simulated once, then kept: later changes to the simulator
do not change it) and, per policy, the estimates the engine wrote for it. Regenerate the
expected estimates only after checking that a change of behaviour is intended
(``--estimates-only`` keeps the logs).
"""

from __future__ import annotations

import argparse
import gzip
import io
import shutil
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent.parent

# (name, scenario, seed, duration s, map)
CASES: tuple[tuple[str, str, int, float, str], ...] = (
    ("nominal", "robocup-nominal.yaml", 4, 4.0, "robocup-f2000-1999.yaml"),
    ("crash", "robocup-crashes.yaml", 4, 12.5, "robocup-f2000-1999.yaml"),
    ("unknown-start", "robocup-unknown-start.yaml", 4, 3.0, "robocup-f2000-1999.yaml"),
    ("office-laser", "office-laser.yaml", 4, 4.0, "office.yaml"),
)
POLICIES: dict[str, tuple[str, ...]] = {
    "nominal": ("robocup", "ekf", "hough", "odometry"),
    "crash": ("robocup",),
    "unknown-start": ("robocup", "ekf"),
    "office-laser": ("office",),
}
ROBOTS = {"office-laser": "laser-office.yaml"}


def policy_spec(name: str) -> str:
    """A golden policy label to a ``--policy`` value."""
    if name in ("robocup", "office"):
        return str(ROOT / "configs" / "rules" / f"{name}.yaml")
    return name


def write_log(name: str, scenario: str, seed: int, duration: float) -> None:
    from fusion.logio import LogWriter
    from fusion.sim.scenario import LoadedScenario, load_scenario
    from fusion.sim.simulate import simulate

    loaded = load_scenario(ROOT / "configs" / "scenarios" / scenario)
    sc = loaded.scenario.model_copy(update={
        "duration_s": duration, "seed": seed,
        "events": [e for e in loaded.scenario.events if e.t <= duration]})
    buf = io.StringIO()
    with LogWriter(buf) as w:
        for rec in simulate(LoadedScenario(sc, loaded.path, loaded.map_path)):
            w.write(rec)
    with gzip.open(HERE / f"{name}.jsonl.gz", "wt", encoding="utf-8") as f:
        f.write(buf.getvalue())


def write_estimates(name: str, map_name: str) -> None:
    from fusion.maps import load_map
    from fusion.policies import make_policy
    from fusion.replay import replay
    from fusion.robot import load_robot

    field_map = load_map(ROOT / "configs" / "maps" / map_name)
    robot = ROBOTS.get(name)
    for pol in POLICIES[name]:
        policy = make_policy(policy_spec(pol), field_map,
                             load_robot(ROOT / "configs" / "robots" / robot) if robot else None)
        out = HERE / f"{name}.{pol}.estimates.jsonl"
        replay(HERE / f"{name}.jsonl.gz", out, policy)
        with out.open("rb") as src, gzip.open(f"{out}.gz", "wb") as dst:
            shutil.copyfileobj(src, dst)
        out.unlink()


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(
        description="Regenerate the golden replays' expected estimates (and their logs).")
    parser.add_argument("--estimates-only", action="store_true",
                        help="keep the logs; write only the estimates replayed from them")
    args = parser.parse_args(argv)
    for name, scenario, seed, duration, map_name in CASES:
        if not args.estimates_only:
            write_log(name, scenario, seed, duration)
        write_estimates(name, map_name)
        print(f"golden {name}: {', '.join(POLICIES[name])}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
