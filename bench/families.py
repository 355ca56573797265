"""Random scenario families under the default set-up (issue 19), for ``bench engine``.

Each family (:mod:`fusion.sim.families`) is drawn on the tuning seeds and on the held-out
seeds; every world is simulated and replayed as a user would first run it — ``fusion run
--map --log --out``, the default robot and rules, nothing else — and scored against its
ground truth. The held-out seeds were never looked at while choosing any figure of the
project; their rows are the result, the tuning rows are for comparison.

Targets per run (issue 19, the matching conditions): the fields 2.5 cm / 0.5 deg / 10 cm
(other robots, outliers: the "crowded" row), the rooms with a 360-degree laser 0.3 cm /
0.1 deg / 1 cm (the office laser with defaults); with crashes and a kidnap, every flagged
crash recovered within 0.5 s and the silent kidnap within 1 s (to within 20 cm / 10 deg,
:mod:`fusion.compare.metrics`).

A recovery missed is also judged against its data (:mod:`fusion.compare.identifiable`):
whether the range points and landmarks of its target's window, with the true motion
between them, single out the true pose in the search region (a crash's: 1.5 m, 60 deg
around the pose before it moved with odometry; a silent kidnap's: the whole map). A miss
the data could not tell is a limit of the data, not of the policy; the families' ceiling
counts the runs with no miss the data could not tell.
"""

from __future__ import annotations

import math
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import yaml

from fusion.compare.floor import floor_stats
from fusion.compare.identifiable import (
    Identifiability,
    IdentifyParams,
    identifiability,
    window_views,
)
from fusion.compare.metrics import ErrorStats, Metrics, metrics_from_files
from fusion.logio import read_cycles, read_records
from fusion.maps import load_map
from fusion.policies import make_policy
from fusion.replay import replay
from fusion.sim.families import FAMILIES, HELD_OUT_SEEDS, TUNING_SEEDS, Family, draw
from fusion.sim.simulate import simulate_to_file
from fusion.types import EventRecord, FieldMap, Record

TARGETS: dict[Family, tuple[float, float, float]] = {
    "field": (0.025, 0.5, 0.10),
    "symmetric-field": (0.025, 0.5, 0.10),
    "field-crashes": (0.025, 0.5, 9.0),  # not a target: the run is judged on recovery
    "room-laser": (0.003, 0.1, 0.01),
    "f2000-crashes": (0.025, 0.5, 9.0),  # as field-crashes
    "field-rates": (0.025, 0.5, 0.10),
}
"""Position RMSE (m), heading RMSE (deg), worst position error (m), per family."""

RECOVERY: tuple[Family, ...] = ("field-crashes", "f2000-crashes")
"""The families judged on their recoveries (their RMSE includes the displacements)."""


@dataclass(frozen=True)
class Run:
    family: Family
    seed: int
    summary: str
    pos_m: float
    head_deg: float
    worst_m: float
    rate: float
    recovered: tuple[tuple[str, float | None, float | None], ...] = ()
    told: tuple[Identifiability | None, ...] = ()
    """Per recovery of ``recovered``: None when it met its target (or has none), else
    what its window's data say of the true pose (:func:`could_tell`)."""
    floor: ErrorStats | None = None
    """The tracking floor of a family judged on accuracy
    (:func:`~fusion.compare.floor.floor_stats`: the errors of an oracle that knows the
    true pose at every absolute sensor's record and dead-reckons between them; no policy
    does better on the log)."""

    @property
    def reachable(self) -> bool:
        """As far as the yardsticks tell, the run's data let a policy meet its targets: it
        passes, or no missed recovery is one its data could not tell and the tracking
        floor's RMSEs are within the accuracy targets (the floor's worst error bounds
        nothing: one noisy run is not another)."""
        if self.passed:
            return True
        if self.floor is not None:
            p, h, _ = TARGETS[self.family]
            f = self.floor
            if (f.pos_rmse_m or 0.0) > p or (f.head_rmse_deg or 0.0) > h:
                return False
        return all(t is None or t.identified for t in self.told)

    @property
    def passed(self) -> bool:
        p, h, w = TARGETS[self.family]
        if self.family in RECOVERY:
            return all(s is not None and s <= t for _, s, t in self.recovered
                       if t is not None)
        return self.pos_m <= p and self.head_deg <= h and self.worst_m <= w


def recoveries(m: Metrics, log: Path) -> list[tuple[str, float | None, float | None]]:
    """Each crash and kidnap of ``log``: what it was, seconds to recover (None: never) and
    its target (None for an unflagged crash, which has none)."""
    flagged = {e.t: bool(e.values.get("flagged")) for e in read_records(log)
               if isinstance(e, EventRecord)}
    out: list[tuple[str, float | None, float | None]] = []
    for rec in m.recoveries:
        if rec.kind == "crash" and not flagged.get(rec.t, False):
            out.append((f"crash at {rec.t:5.1f} s without a flag:", rec.seconds, None))
        elif rec.kind == "kidnap":
            out.append((f"silent kidnap at {rec.t:5.1f} s:", rec.seconds, 1.0))
        else:
            out.append((f"flagged crash at {rec.t:5.1f} s:", rec.seconds, 0.5))
    return out


CRASH_SEARCH = IdentifyParams()
"""A crash's search region and grid (1.5 m, 60 deg around the pose before it; 10 cm, 2 deg)."""
KIDNAP_SEARCH = IdentifyParams(step_m=0.2, step_deg=4.0)
"""A silent kidnap's grid over the whole map (20 cm, 4 deg; the best rivals refined)."""


def could_tell(field_map: FieldMap, records: list[Record], t: float, crash: bool,
               target: float) -> Identifiability:
    """What the data of ``[t, t + target]`` say of the true pose after the crash (else the
    silent kidnap) at ``t``; a window without data tells nothing (margin -inf)."""
    views, truth, centre = window_views(records, t, t + target)
    if truth is None:
        return Identifiability(-math.inf, 0.0, 0.0, 0, 0, identified=False)
    return identifiability(field_map, views, truth, centre if crash else None,
                           CRASH_SEARCH if crash else KIDNAP_SEARCH)


def verdict(r: Identifiability) -> str:
    """``yes`` / ``no`` (the data single out the true pose), the margin and where the
    best other pose is."""
    return (f"{'yes' if r.identified else 'no'}: margin {r.margin:+.1f}, best other pose "
            f"{r.rival_m:.2f} m / {r.rival_deg:+.0f} deg off")


def floor_verdict(floor: ErrorStats, run: Run) -> str:
    """The floor's figures and whether the run's targets are within them."""
    return (f"tracking floor (the true pose at every sensor record, odometry between): "
            f"{100 * (floor.pos_rmse_m or 0.0):.2f} cm {floor.head_rmse_deg or 0.0:.3f} deg "
            f"worst {100 * (floor.pos_max_m or 0.0):.2f} cm, "
            + ("its RMSEs within the target (a bound, not a proof that it can be met)"
               if run.reachable else
               "above the target: out of every policy's reach on average"))


def run_one(family: Family, seed: int) -> Run:
    """Draw, simulate and replay one world with the default set-up."""
    drawn = draw(family, seed)
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        map_path = tmp / "map.yaml"
        map_path.write_text(yaml.safe_dump(drawn.map_doc, sort_keys=False))
        field_map = load_map(map_path)
        log, out = tmp / "log.jsonl", tmp / "est.jsonl"
        simulate_to_file(drawn.scenario, log, field_map=field_map)
        summary = replay(log, out, make_policy(None, field_map, None))
        metrics = metrics_from_files(out, log)
        recovered = tuple(recoveries(metrics, log))
        records = list(read_records(log))
        told = tuple(
            None if target is None or (secs is not None and secs <= target)
            else could_tell(field_map, records, ev.t, ev.kind == "crash", target)
            for (_, secs, target), ev in zip(recovered, metrics.recoveries, strict=True))
        floor = None if family in RECOVERY else floor_stats(read_cycles(log))
    stats = metrics.stats
    return Run(family, seed, drawn.summary, stats.pos_rmse_m or 9.0,
               stats.head_rmse_deg or 99.0, stats.pos_max_m or 9.0,
               summary.cycles / summary.seconds if summary.seconds > 0 else 0.0, recovered,
               told, floor)


def main(jobs: int = 2) -> None:
    """Print one row a world and a verdict a family and role."""
    print("random scenario families, default set-up (fusion run --map --log --out); "
          f"tuning seeds {', '.join(map(str, TUNING_SEEDS))}, held-out seeds "
          f"{', '.join(map(str, HELD_OUT_SEEDS))} (never tuned on)")
    start = time.perf_counter()
    work = [(f, s) for f in FAMILIES for s in (*TUNING_SEEDS, *HELD_OUT_SEEDS)]
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        runs = list(pool.map(run_one, *zip(*work, strict=True)))
    for fam in FAMILIES:
        p, h, w = TARGETS[fam]
        goal = ("flagged crashes <= 0.5 s, silent kidnap <= 1 s" if fam in RECOVERY
                else f"{100 * p:g} cm / {h:g} deg / worst {100 * w:g} cm")
        print(f"  {fam} (target {goal}):")
        for r in (r for r in runs if r.family == fam):
            role = "tuning  " if r.seed in TUNING_SEEDS else "held out"
            print(f"    {role} seed {r.seed:3d}: {100 * r.pos_m:5.2f} cm {r.head_deg:5.2f} deg "
                  f"worst {100 * r.worst_m:5.1f} cm  {'PASS' if r.passed else 'FAIL'}  "
                  f"({r.summary})")
            if r.recovered:
                print("      recovered: " + "; ".join(
                    f"{what.rstrip(':')} {'never' if s is None else f'{s:.2f} s'}"
                    for what, s, _ in r.recovered))
            if r.floor is not None and not r.passed:
                print(f"      {floor_verdict(r.floor, r)}")
            for (what, _, target), told in zip(r.recovered, r.told, strict=True):
                if told is not None and target is not None:
                    print(f"      could the data of its first {target:g} s tell the "
                          f"{what.rstrip(':')}? {verdict(told)}")
        held = [r for r in runs if r.family == fam and r.seed in HELD_OUT_SEEDS]
        if fam in RECOVERY:
            missed = [t for r in held for t in r.told if t is not None]
            print(f"    held out: {len(missed)} recoveries missed, "
                  f"{sum(t.identified for t in missed)} of them ones the data could tell; "
                  f"{sum(r.reachable for r in held)} of {len(held)} runs could pass on their "
                  "data (the others miss one it could not)")
        else:
            print(f"    held out: {sum(r.reachable for r in held)} of {len(held)} runs have "
                  "a tracking floor within the target (the others cannot pass on their "
                  "data)")
        print(f"    held out: {sum(r.passed for r in held)} of {len(held)} pass; median "
              f"{100 * sorted(r.pos_m for r in held)[len(held) // 2]:.2f} cm "
              f"{sorted(r.head_deg for r in held)[len(held) // 2]:.2f} deg")
    print(f"  ({len(runs)} worlds in {time.perf_counter() - start:.0f} s)")
