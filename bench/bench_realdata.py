"""Benchmark of the Hough localizer on the real CARMEN logs (issue 9).

For each shared log (``../shared/data/carmen``: Freiburg 079 and Intel, corrected):

1. **Import** with :mod:`fusion.importers.carmen`: scans to ``range_points``, the corrected
   poses as ``ground_truth``, and synthetic odometry from those poses (the logs hold no raw
   odometry) with the importer's stated, seeded four-alpha model (alphas 0.01, 0.0005,
   0.01, 0.0001 and a 1 % scale error), one seed per run.
2. **Build the map** from the log with :func:`fusion.mapbuild.build_map` (once per log:
   the map uses the corrected poses, not the odometry).
3. **Replay** with :func:`fusion.replay.replay` from the log's ``initial_pose`` under the
   tuned set-up: the ``configs/rules/carmen.yaml`` rules (every gated Hough fix an EKF
   update) with the ``configs/robots/carmen-laser.yaml`` robot; and, as the reference, the
   previous set-up: ``--policy hough`` (every fix applied as it is) with the
   ``laser-office`` robot. The estimates are compared with the corrected poses at the same
   times: position and heading RMSE, the worst error, cycles/s (replay wall time, the
   whole engine). The targets are judged on the tuned set-up.
4. **Global localization** from single real scans with :func:`fusion.locate.locate` (no
   guess): the fraction of scans whose top candidate lies within 30 cm / 10 deg of the
   corrected pose, on evenly spaced scans.

Sub-sampling, to keep the runtime reasonable: the replays cover the first
``REPLAY_CYCLES`` cycles of each log (Freiburg has 4,791 scans, Intel 910), for
``len(SEEDS)`` odometry seeds; the global test takes ``GLOBAL_SCANS`` evenly spaced scans.
Set ``BENCH_REALDATA_FULL=1`` in the environment to replay every cycle and test every
20th scan.

Beam calibration: the Freiburg log is imported with ``beam_offset`` 0.25 deg (its 360
beams fit the corrected poses half a beam counter-clockwise of the stated convention:
docs/real-data.md), the Intel log with 0.

Targets (issue 9): freiburg-079 RMSE <= 5 cm and <= 1 deg with every cycle within 50 cm;
intel RMSE <= 8 cm and <= 1.5 deg. The global fraction has no target.

Run: ``.venv/bin/python bench/bench_realdata.py`` (or ``make bench``). Prints a message and
returns when ``../shared/data/carmen`` is absent.
"""

from __future__ import annotations

import math
import os
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fusion.geometry import wrap_angle_array
from fusion.importers.carmen import CarmenOptions, read_carmen
from fusion.importers.common import SyntheticOdometryModel
from fusion.locate import locate
from fusion.logio import LogWriter, read_estimates
from fusion.mapbuild import build_map
from fusion.policies import make_policy
from fusion.replay import replay
from fusion.robot import load_robot
from fusion.types import FieldMap, GroundTruthRecord, RangePointsRecord, Record

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT.parent / "shared" / "data" / "carmen"
ROBOT = ROOT / "configs" / "robots" / "carmen-laser.yaml"
RULES = ROOT / "configs" / "rules" / "carmen.yaml"
REF_ROBOT = ROOT / "configs" / "robots" / "laser-office.yaml"
REF_POLICY = "hough"
FULL = os.environ.get("BENCH_REALDATA_FULL", "") not in ("", "0")
SEEDS = (1, 2, 3)
REPLAY_CYCLES: int | None = None if FULL else 700
GLOBAL_SCANS = 0 if FULL else 20


@dataclass(frozen=True)
class LogSpec:
    name: str
    file: str
    min_hits: int
    rmse_m: float
    rmse_deg: float
    worst_m: float | None
    beam_offset_deg: float


LOGS = (
    LogSpec("freiburg-079", "freiburg-079-corrected.log.gz", 10, 0.05, 1.0, 0.5, 0.25),
    LogSpec("intel", "intel-corrected.log.gz", 3, 0.08, 1.5, None, 0.0),
)


def verdict(ok: bool) -> str:
    return "PASS" if ok else "FAIL"


def line(name: str, value: str, target: str, ok: bool | None) -> None:
    tail = "" if ok is None else verdict(ok)
    print(f"  {name:<46} {value:>18}   target {target:<10} {tail}")


def import_log(path: Path, seed: int, beam_offset_deg: float) -> list[Record]:
    """The log's records with synthetic odometry of ``seed`` (corrected poses as truth)."""
    opts = CarmenOptions(
        poses_are_truth=True, synthetic=SyntheticOdometryModel(seed=seed), initial_pose=True,
        beam_offset=math.radians(beam_offset_deg),
    )
    return list(read_carmen(path, opts))


def first_cycles(records: list[Record], n: int | None) -> list[Record]:
    """The records up to (not including) the ``n + 1``-th odometry record."""
    if n is None:
        return records
    seen = 0
    for i, r in enumerate(records):
        if r.type == "odometry":
            seen += 1
            if seen > n:
                return records[:i]
    return records


def truth_of(records: list[Record]) -> dict[float, np.ndarray]:
    return {r.t: r.pose.to_array() for r in records if isinstance(r, GroundTruthRecord)}


def replay_errors(
    records: list[Record], field_map: FieldMap, tmp: Path, policy_name: str, robot: Path
) -> tuple[np.ndarray, np.ndarray, float, int]:
    """Replay under ``policy_name`` (a built-in policy or a rule file) with ``robot``;
    position (m) and heading (rad) errors per cycle with a corrected pose at its time, the
    cycles/s, and the cycles."""
    log = tmp / "log.jsonl"
    with LogWriter(log) as w:
        for r in records:
            w.write(r)
    policy = make_policy(policy_name, field_map, load_robot(robot))
    out = tmp / "est.jsonl"
    summary = replay(log, out, policy)
    truth = truth_of(records)
    e_xy: list[float] = []
    e_th: list[float] = []
    for row in read_estimates(out):
        gt = truth.get(row.t)
        if gt is None:
            continue
        e_xy.append(math.hypot(float(row.pose[0] - gt[0]), float(row.pose[1] - gt[1])))
        e_th.append(float(wrap_angle_array(np.array(row.pose[2] - gt[2]))))
    rate = summary.cycles / summary.seconds if summary.seconds > 0 else float("inf")
    return np.array(e_xy), np.array(e_th), rate, summary.cycles


def global_fraction(
    records: list[Record], field_map: FieldMap, count: int
) -> tuple[int, int, float]:
    """Scans whose top global candidate is within 30 cm / 10 deg; tested; median seconds."""
    truth = truth_of(records)
    scans = [r for r in records if isinstance(r, RangePointsRecord) and r.t in truth]
    step = max(1, len(scans) // count) if count else 20
    picked = scans[step // 2 :: step][: count or None]
    good = 0
    times: list[float] = []
    for s in picked:
        t0 = time.perf_counter()
        res = locate(field_map, [s])
        times.append(time.perf_counter() - t0)
        gt = truth[s.t]
        if res.pose is None:
            continue
        p = res.pose.to_array()
        dth = abs(float(wrap_angle_array(np.array(p[2] - gt[2]))))
        dxy = math.hypot(float(p[0] - gt[0]), float(p[1] - gt[1]))
        good += dxy <= 0.3 and dth <= math.radians(10)
    return good, len(picked), float(np.median(times)) if times else 0.0


def run_setup(
    spec: LogSpec, path: Path, first: list[Record], fm: FieldMap, policy: str, robot: Path,
    seeds: tuple[int, ...] = SEEDS,
) -> tuple[np.ndarray, np.ndarray, list[float], int]:
    """Replay every seed under one set-up; per-seed lines printed; errors concatenated."""
    all_xy: list[np.ndarray] = []
    all_th: list[np.ndarray] = []
    rates: list[float] = []
    n_cycles = 0
    with tempfile.TemporaryDirectory() as tmp:
        for seed in seeds:
            recs = first if seed == SEEDS[0] else import_log(path, seed, spec.beam_offset_deg)
            recs = first_cycles(recs, REPLAY_CYCLES)
            e_xy, e_th, rate, n_cycles = replay_errors(recs, fm, Path(tmp), policy, robot)
            rmse = math.sqrt(float(np.mean(e_xy**2)))
            rmse_t = math.degrees(math.sqrt(float(np.mean(e_th**2))))
            print(
                f"   seed {seed}: {n_cycles} cycles, RMSE {100 * rmse:.1f} cm / {rmse_t:.2f} deg, "
                f"worst {100 * float(np.max(e_xy)):.1f} cm / "
                f"{math.degrees(float(np.max(np.abs(e_th)))):.2f} deg, {rate:.0f} cycles/s; "
                f"median {100 * float(np.median(e_xy)):.1f} cm, "
                f"{int(np.count_nonzero(e_xy > 0.2))} cycles beyond 20 cm"
            )
            all_xy.append(e_xy)
            all_th.append(e_th)
            rates.append(rate)
    return np.concatenate(all_xy), np.concatenate(all_th), rates, n_cycles


def bench_log(spec: LogSpec) -> bool:
    path = DATA / spec.file
    t0 = time.perf_counter()
    records = import_log(path, SEEDS[0], spec.beam_offset_deg)
    built = build_map(records, name=spec.name, min_hits=spec.min_hits)
    fm = built.field_map
    print(
        f" {spec.name}: {built.scans_used} scans, map of {len(fm.segments)} segments built in "
        f"{time.perf_counter() - t0:.1f} s (import + build, min_hits {spec.min_hits}, "
        f"beam offset {spec.beam_offset_deg:g} deg)"
    )
    scope = "all cycles" if REPLAY_CYCLES is None else f"first {REPLAY_CYCLES} cycles"
    rel = f"rules {RULES.relative_to(ROOT)}, robot {ROBOT.relative_to(ROOT)}"
    ref = f"policy {REF_POLICY}, robot {REF_ROBOT.relative_to(ROOT)}"
    print(f"  reference ({ref}; first seed only, to keep the benchmark short):")
    rx, rt, rrates, _ = run_setup(spec, path, records, fm, REF_POLICY, REF_ROBOT,
                                  seeds=SEEDS[:1])
    print(f"  tuned ({rel}):")
    exy, eth, rates, n_cycles = run_setup(spec, path, records, fm, str(RULES), ROBOT)
    rmse = math.sqrt(float(np.mean(exy**2)))
    rmse_t = math.degrees(math.sqrt(float(np.mean(eth**2))))
    worst = float(np.max(exy))
    ref_rmse = math.sqrt(float(np.mean(rx**2)))
    ref_rmse_t = math.degrees(math.sqrt(float(np.mean(rt**2))))
    print(f"  replay, {len(SEEDS)} odometry seeds, {scope}; tuned set-up "
          f"(reference: policy {REF_POLICY} with laser-office in brackets):")
    oks = [rmse <= spec.rmse_m, rmse_t <= spec.rmse_deg]
    line("position RMSE", f"{100 * rmse:.2f} cm ({100 * ref_rmse:.1f})",
         f"<= {100 * spec.rmse_m:.0f} cm", oks[0])
    line("heading RMSE", f"{rmse_t:.3f} deg ({ref_rmse_t:.2f})", f"<= {spec.rmse_deg} deg",
         oks[1])
    ref_worst = f"({100 * float(np.max(rx)):.1f})"
    if spec.worst_m is not None:
        oks.append(worst <= spec.worst_m)
        target = f"<= {100 * spec.worst_m:.0f} cm"
        line("worst position error", f"{100 * worst:.1f} cm {ref_worst}", target, oks[-1])
    else:
        line("worst position error", f"{100 * worst:.1f} cm {ref_worst}", "-", None)
    line("worst heading error",
         f"{math.degrees(float(np.max(np.abs(eth)))):.2f} deg "
         f"({math.degrees(float(np.max(np.abs(rt)))):.2f})", "-", None)
    line("replay speed (median over seeds)",
         f"{float(np.median(rates)):.0f} cycles/s ({float(np.median(rrates)):.0f})", "-", None)
    good, n, med = global_fraction(records, fm, GLOBAL_SCANS)
    line(
        f"global from one scan: top within 30 cm/10 deg ({n} scans)",
        f"{100 * good / max(n, 1):.1f} %",
        "-",
        None,
    )
    print(f"  (global localization: {1e3 * med:.0f} ms median per scan; {n_cycles} cycles/seed)")
    return all(oks)


def main() -> None:
    """Print the figures of issue 9's real-log benchmark with targets and PASS/FAIL."""
    print("Hough localizer on real CARMEN logs (issue 9)")
    if not DATA.is_dir():
        print(f" skipped: {DATA} is absent (the shared real data are not on this machine)")
        return
    results = [bench_log(spec) for spec in LOGS if (DATA / spec.file).is_file()]
    scope = ("on every cycle" if REPLAY_CYCLES is None else
             f"on the first {REPLAY_CYCLES} cycles (BENCH_REALDATA_FULL=1 judges every cycle)")
    print(f" overall: {sum(results)}/{len(results)} logs meet their targets {scope}")


if __name__ == "__main__":
    main()
