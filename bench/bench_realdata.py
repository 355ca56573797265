"""The whole pipeline on every real CARMEN log, with one shipped configuration (issue 17).

For each log of ``../shared/data/carmen`` (nine corrected Radish logs; see its
``PROVENANCE.md``):

1. **Import** (:mod:`fusion.importers.carmen`, no per-log option: the judge imports without
   any) with the drift odometry model of :mod:`fusion.importers.odometry_model`: one
   odometry record per ``ODOM`` line, made from the corrected poses with a translation
   scale error within 3 %, a rotation scale error within 2 % and a heading drift within
   0.02 rad/m, drawn per seed, plus a little noise per step. Several seeds per log.
2. **Build the map** (:func:`fusion.mapbuild.build_map`, the same parameters for every
   log: the builder's defaults) from the corrected poses, once per log; its **coverage**
   is the builder's own figure (:func:`fusion.mapbuild.coverage.scan_coverage`): the fraction of
   scan points within the sensor's reliable range that lie within 5 cm of a built segment.
3. **Replay** (:func:`fusion.replay.replay`) with ``configs/robots/carmen-laser.yaml`` and
   ``configs/rules/carmen.yaml`` from the log's ``initial_pose``. Every estimate is compared
   with the corrected pose interpolated at its time (the path the odometry was made from):
   position and heading RMSE, the worst position error, the seconds lost (cycles more than
   50 cm off, each counted for the time to the next cycle), the cycles/s (replay wall
   time, the whole engine); and what the lost tests see on this tracked replay: the
   lowest ratio ``hough.explained / hough.explained_usual`` of a scan whose estimate is
   within 30 cm / 10 deg (``min ratio``: the rules go active under 0.5, the challenger
   looks under 0.8) and how many times the challenger replaced the estimate
   (``switch``: on a tracked replay, every one is a false switch).
4. **Global localization from an unknown start**: the first seed replayed again without
   the ``initial_pose``, from the scan a third into the log (the logs start at the origin,
   where the engine's unknown estimate begins) for at most two minutes of the log; the
   time from that scan to the first estimate within 30 cm / 10 deg of the corrected pose.
5. **Never lost for good**: the first seed replayed with the estimate set 2 m off (a
   confident ``initial_pose`` record a third into the log); the seconds until the track
   is back (``shift s``: every estimate of the next 10 s within 30 cm / 10 deg).

One table, one row a log; a log that cannot be imported, mapped or replayed shows the
error in its row. The targets (issue 17), on every log: RMSE <= 5 cm and <= 1 deg, no
cycle beyond 50 cm, coverage >= 85 %; replay speed >= 1,000 cycles/s (median over the
logs). The ``role`` column says which logs the shipped configuration was tuned on
(:data:`TUNED_ON`) and which were held out.

Fast mode for iteration (environment): ``BENCH_REALDATA_CYCLES=N`` replays the first
``N`` cycles only; ``BENCH_REALDATA_LOGS=fhw,seattle`` picks logs;
``BENCH_REALDATA_SEEDS=1,2`` picks seeds. Run: ``python -m bench realdata``. Prints a
message and returns when ``../shared/data/carmen`` is absent.
"""

from __future__ import annotations

import math
import os
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bench.paths import DATA, ROBOTS, ROOT, RULES
from fusion.engine import Engine
from fusion.errors import InputError
from fusion.importers.carmen import CarmenOptions, read_carmen
from fusion.importers.odometry_model import DriftModel, ModelOdometry
from fusion.logio import LogWriter, read_estimates
from fusion.mapbuild import build_map
from fusion.policies import make_policy
from fusion.replay import Policy, replay
from fusion.robot import load_robot
from fusion.types import (
    Cycle,
    Estimate,
    FieldMap,
    GroundTruthRecord,
    InitialPoseRecord,
    Pose,
    RangePointsRecord,
    Record,
)
from localizers.hough import HoughConfig, refine_pose, segment_field
from localizers.hough.refine import explained_count

CARMEN = DATA / "carmen"
ROBOT = ROBOTS / "carmen-laser.yaml"
CARMEN_RULES = RULES / "carmen.yaml"
LOGS = ("freiburg-079", "intel", "fhw", "seattle", "csail", "edmonton", "orebro",
        "belgioioso", "acapulco")
TUNED_ON = ("freiburg-079", "intel", "fhw", "seattle")
"""The logs the shipped configuration was chosen on (Freiburg and Intel: the robot's Hough
and refinement keys, docs/real-data.md section 4; fhw, Seattle and Freiburg: the
``scans-unexplained`` threshold; these four: the self-calibration's default
``memory_m``, with the simulated families' tuning seeds); the others are held out."""
SEEDS = (1, 2, 3)
LOST_M = 0.5
GLOBAL_WINDOW_S = 120.0
RECOVERED_S = 10.0
FIX_M, FIX_DEG = 0.3, 10.0
TARGET_M, TARGET_DEG, TARGET_COVERAGE, TARGET_RATE = 0.05, 1.0, 0.85, 1000.0


def _env_list(name: str) -> list[str] | None:
    raw = os.environ.get(name, "").strip()
    return [v.strip() for v in raw.split(",") if v.strip()] if raw else None


def _env_int(name: str) -> int | None:
    raw = os.environ.get(name, "").strip()
    return int(raw) if raw else None


@dataclass
class Row:
    """One log's figures (None: not measured, with ``failure`` saying why)."""

    log: str
    segments: int | None = None
    coverage: float | None = None
    rmse_m: float | None = None
    rmse_deg: float | None = None
    worst_m: float | None = None
    lost_s: float | None = None
    first_fix_s: float | None = None
    shift_s: float | None = None
    rate: float | None = None
    min_ratio: float | None = None
    switches: int | None = None
    doubt: str = ""
    seeds: str = ""
    cycles: int = 0
    failure: str = ""

    def passed(self) -> bool:
        return (not self.failure and self.rmse_m is not None and self.rmse_deg is not None
                and self.worst_m is not None and self.coverage is not None
                and self.rmse_m <= TARGET_M and self.rmse_deg <= TARGET_DEG
                and self.worst_m <= LOST_M and self.coverage >= TARGET_COVERAGE)


def import_log(path: Path, seed: int) -> list[Record]:
    """The log's records: the corrected poses as truth, odometry of the drift model."""
    opts = CarmenOptions(poses_are_truth=True, initial_pose=True)
    return list(ModelOdometry(read_carmen(path, opts), DriftModel(seed)))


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


def truth_path(records: list[Record]) -> tuple[np.ndarray, np.ndarray]:
    """Times (K,) and corrected poses (K, 3), heading unwrapped, for interpolation."""
    gt = [(r.t, r.pose.to_array()) for r in records if isinstance(r, GroundTruthRecord)]
    ts = np.array([t for t, _ in gt])
    poses = np.array([p for _, p in gt]).reshape(-1, 3)
    poses[:, 2] = np.unwrap(poses[:, 2])
    return ts, poses


def errors(records: list[Record], est: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Times, position (m) and heading (rad) errors of every estimate within the truth's
    time span, against the corrected path interpolated at its time."""
    ts, poses = truth_path(records)
    rows = [r for r in read_estimates(est) if ts[0] <= r.t <= ts[-1]]
    t = np.array([r.t for r in rows])
    p = np.array([r.pose for r in rows], dtype=np.float64).reshape(-1, 3)
    gx, gy, gth = (np.interp(t, ts, poses[:, k]) for k in range(3))
    e_xy = np.hypot(p[:, 0] - gx, p[:, 1] - gy)
    e_th = np.angle(np.exp(1j * (p[:, 2] - gth)))
    return t, e_xy, e_th


DOUBT_TOL_M = 0.05
"""A scan's point is explained within this distance of a segment (the coverage's 5 cm)."""
DOUBT_MARGIN = 0.1
"""A reference pose is doubtful when it explains this much less of its scan than the
estimate does."""


def reference_doubt(records: list[Record], field_map: FieldMap, est: Path) -> str:
    """Scans at which the log's corrected pose explains its own scan clearly less
    (:data:`DOUBT_MARGIN`) than the replay's estimate does: there the reference, not the
    estimate, may be off. Informative, not a target: the count, and the heading RMSE
    without the cycles from each such scan to the next one."""
    truth = {r.t: r.pose.to_array() for r in records if isinstance(r, GroundTruthRecord)}
    scans = [r for r in records if isinstance(r, RangePointsRecord) and r.t in truth
             and len(r.points) > 0]
    rows = list(read_estimates(est))
    if not scans or not rows:
        return ""
    et = np.array([r.t for r in rows])
    ep = np.array([r.pose for r in rows], dtype=np.float64).reshape(-1, 3)
    fld = segment_field(field_map.seg_start, field_map.seg_end, DOUBT_TOL_M)
    doubtful: list[tuple[float, float]] = []
    for k, s in enumerate(scans):
        i = int(np.clip(np.searchsorted(et, s.t), 0, len(et) - 1))
        n = len(s.points)
        at_ref = explained_count(fld, s.points, truth[s.t], DOUBT_TOL_M) / n
        at_est = explained_count(fld, s.points, ep[i], DOUBT_TOL_M) / n
        if at_ref < at_est - DOUBT_MARGIN:
            end = scans[k + 1].t if k + 1 < len(scans) else math.inf
            doubtful.append((s.t, end))
    t, _, e_th = errors(records, est)
    keep = np.ones(len(t), dtype=bool)
    for a, b in doubtful:
        keep &= ~((t >= a) & (t < b))
    rms = math.degrees(math.sqrt(float(np.mean(e_th[keep] ** 2)))) if keep.any() else math.nan
    return (f"{len(doubtful)} of {len(scans)} scans explained {DOUBT_MARGIN:.1f} less at the "
            f"reference than at the estimate; heading RMSE without them {rms:.2f} deg")


@dataclass
class Watch:
    """What the lost tests saw on a replay, scan by scan: the time and the ratio
    ``explained / explained_usual`` of each scan tracked with the usual fraction learned,
    and the times at which the challenger replaced the estimate."""

    ratios: list[tuple[float, float]]
    switches: list[float]

    def hook(self, cycle: Cycle, _est: Estimate, policy: Policy) -> None:
        """:data:`fusion.replay.CycleHook`: read the engine's figures after each cycle."""
        if not isinstance(policy, Engine):
            return
        info = policy.info
        if any(c.kind == "challenged" for c in info.contradictions) and not policy.challengers:
            self.switches.append(cycle.t)  # a challenge that ends in a confirmed pose
        rep = info.reports.get("hough")
        usual = policy.usual.get("hough")
        value = usual.value() if usual is not None else None
        if rep is not None and rep.explained is not None and value and not info.hypotheses:
            self.ratios.append((cycle.t, rep.explained / value))

    def min_ratio(self, t: np.ndarray, good: np.ndarray) -> float | None:
        """The lowest ratio of a scan whose estimate is good (``good`` of the estimates
        at times ``t``); None without one."""
        ok = {round(float(x), 6) for x in t[good]}
        vals = [r for tt, r in self.ratios if round(tt, 6) in ok]
        return min(vals) if vals else None


def run_replay(records: list[Record], field_map: FieldMap, tmp: Path,
               watch: Watch | None = None) -> tuple[Path, float, int]:
    """Replay under the shipped set-up; the estimates file, cycles/s and cycles."""
    log = tmp / "log.jsonl"
    with LogWriter(log) as w:
        for r in records:
            w.write(r)
    policy = make_policy(str(CARMEN_RULES), field_map, load_robot(ROBOT))
    out = tmp / "est.jsonl"
    summary = replay(log, out, policy, on_cycle=None if watch is None else watch.hook)
    rate = summary.cycles / summary.seconds if summary.seconds > 0 else math.inf
    return out, rate, summary.cycles


def first_fix(records: list[Record], field_map: FieldMap, tmp: Path) -> float:
    """Seconds to the first estimate within 30 cm / 10 deg of the corrected pose, replayed
    without the initial pose from the scan a third into ``records`` (the logs start at
    the origin, where an unknown start's estimate begins: starting there would be no
    test) for at most :data:`GLOBAL_WINDOW_S` seconds of the log (inf: never)."""
    scans = [r.t for r in records if isinstance(r, RangePointsRecord)]
    if not scans:
        return math.inf
    t_start = scans[len(scans) // 3]
    unknown: list[Record] = [
        r for r in records
        if not isinstance(r, InitialPoseRecord) and t_start <= r.t <= t_start + GLOBAL_WINDOW_S
    ]
    out, _, _ = run_replay(unknown, field_map, tmp)
    t, e_xy, e_th = errors(unknown, out)
    ok = (e_xy <= FIX_M) & (np.abs(e_th) <= math.radians(FIX_DEG))
    if not ok.any():
        return math.inf
    return float(t[int(np.argmax(ok))] - t_start)


def refine_speed(records: list[Record], field_map: FieldMap, count: int = 100) -> str:
    """The point refinement's cost per call on ``count`` scans of the log from their
    corrected poses moved by 5 cm / 2 deg (the robot's schedule and widths)."""
    c = HoughConfig()
    truth = {r.t: r.pose.to_array() for r in records if isinstance(r, GroundTruthRecord)}
    scans = [r for r in records if isinstance(r, RangePointsRecord) and r.t in truth]
    picked = scans[:: max(1, len(scans) // count)][:count]
    fld = segment_field(field_map.seg_start, field_map.seg_end, max(c.refine_schedule_m))
    starts = [truth[s.t] + np.array([0.05, 0.0, math.radians(2.0)]) for s in picked]
    per = math.inf
    for _ in range(2):  # the first run loads the compiled kernel
        t0 = time.perf_counter()
        for s, x in zip(picked, starts, strict=True):
            refine_pose(fld, s.points, x, c.refine_schedule_m, c.refine_huber_m,
                        c.refine_inlier_m)
        per = (time.perf_counter() - t0) / max(1, len(picked))
    return f"point refinement per call ({len(picked)} scans): {1e3 * per:.3f} ms"


def shift_recovery(records: list[Record], field_map: FieldMap, tmp: Path) -> float:
    """Seconds until the track is back (every estimate of the next 10 s within 30 cm /
    10 deg) after the estimate is set 2 m off, with a confident covariance (5 cm, 2 deg),
    by an ``initial_pose`` record at the corrected pose a third into ``records``; replayed
    for :data:`GLOBAL_WINDOW_S` seconds from there (inf: not back)."""
    gts = [r for r in records if isinstance(r, GroundTruthRecord)]
    if not gts:
        return math.inf
    g = gts[len(gts) // 3]
    wrong = g.pose.to_array() + np.array([1.6, 1.2, 0.0])  # 2 m
    cov = np.diag([0.05**2, 0.05**2, math.radians(2.0) ** 2])
    cut = next((k for k, r in enumerate(records) if r.t > g.t), len(records))
    if cut == len(records):
        return math.inf
    t_shift = records[cut].t
    shifted = [*records[:cut], InitialPoseRecord(t=t_shift, pose=Pose.from_array(wrong),
                                                 cov=cov)]
    shifted += [r for r in records[cut:] if r.t <= t_shift + GLOBAL_WINDOW_S]
    out, _, _ = run_replay(shifted, field_map, tmp)
    t, e_xy, e_th = errors(shifted, out)
    after = t >= t_shift
    ta = t[after]
    good = ((e_xy <= FIX_M) & (np.abs(e_th) <= math.radians(FIX_DEG)))[after]
    for k in np.flatnonzero(good):
        window = (ta >= ta[k]) & (ta <= ta[k] + RECOVERED_S)
        if ta[-1] >= ta[k] + RECOVERED_S and good[window].all():
            return float(ta[k] - t_shift)
    return math.inf


def bench_log(name: str, seeds: list[int], cycles: int | None) -> Row:
    row = Row(name)
    path = CARMEN / f"{name}-corrected.log.gz"
    stage = "import"
    try:
        records = import_log(path, seeds[0])
        stage = "map build"
        # the builder's defaults, as `fusion map build` has them: nothing per log
        built = build_map(records, name=name)
        fm = built.field_map
        row.segments = len(fm.segments)
        row.coverage = built.coverage.fraction if built.coverage is not None else None
        if name == LOGS[0]:
            print("  " + refine_speed(records, fm), flush=True)
        stage = "replay"
        all_xy, all_th, rates, per_seed = [], [], [], []
        with tempfile.TemporaryDirectory() as tmpdir:
            tmp = Path(tmpdir)
            for seed in seeds:
                recs = records if seed == seeds[0] else import_log(path, seed)
                recs = first_cycles(recs, cycles)
                watch = Watch([], [])
                out, rate, n = run_replay(recs, fm, tmp, watch)
                t, e_xy, e_th = errors(recs, out)
                good = (e_xy <= FIX_M) & (np.abs(e_th) <= math.radians(FIX_DEG))
                if seed == seeds[0]:
                    row.doubt = reference_doubt(recs, fm, out)
                low = watch.min_ratio(t, good)
                if low is not None:
                    row.min_ratio = low if row.min_ratio is None else min(row.min_ratio, low)
                row.switches = (row.switches or 0) + len(watch.switches)
                dt = np.diff(t, append=t[-1])
                lost = float(np.sum(dt[e_xy > LOST_M]))
                row.lost_s = lost + (row.lost_s or 0.0)
                all_xy.append(e_xy)
                all_th.append(e_th)
                rates.append(rate)
                row.cycles = n
                per_seed.append(
                    f"{seed}: {100 * math.sqrt(float(np.mean(e_xy**2))):.1f} cm "
                    f"{math.degrees(math.sqrt(float(np.mean(e_th**2)))):.2f} deg"
                )
            stage = "global start"
            row.first_fix_s = first_fix(first_cycles(records, cycles), fm, tmp)
            stage = "2-m shift"
            row.shift_s = shift_recovery(first_cycles(records, cycles), fm, tmp)
        exy, eth = np.concatenate(all_xy), np.concatenate(all_th)
        row.rmse_m = math.sqrt(float(np.mean(exy**2)))
        row.rmse_deg = math.degrees(math.sqrt(float(np.mean(eth**2))))
        row.worst_m = float(np.max(exy))
        row.rate = float(np.median(rates))
        row.seeds = "; ".join(per_seed)
    except (InputError, ValueError, OSError, IndexError) as exc:
        row.failure = f"{stage}: {str(exc).splitlines()[0][:90]}"
    return row


def _f(v: float | None, fmt: str) -> str:
    if v is None:
        return "-"
    return "never" if math.isinf(v) else format(v, fmt)


def print_table(rows: list[Row]) -> None:
    head = (f" {'log':<13} {'role':<8} {'segs':>5} {'cover':>6} {'RMSE cm':>8} {'deg':>6} "
            f"{'worst cm':>9} {'lost s':>7} {'1st fix s':>9} {'shift s':>7} {'cyc/s':>6} "
            f"{'min ratio':>9} {'switch':>6}  ok  seeds")
    print(head)
    for r in rows:
        role = "tuned" if r.log in TUNED_ON else "held out"
        cov = None if r.coverage is None else 100 * r.coverage
        rm = None if r.rmse_m is None else 100 * r.rmse_m
        wm = None if r.worst_m is None else 100 * r.worst_m
        tail = r.failure or r.seeds
        print(f" {r.log:<13} {role:<8} {_f(r.segments, 'd'):>5} {_f(cov, '.1f'):>6} "
              f"{_f(rm, '.2f'):>8} {_f(r.rmse_deg, '.2f'):>6} {_f(wm, '.1f'):>9} "
              f"{_f(r.lost_s, '.1f'):>7} {_f(r.first_fix_s, '.1f'):>9} {_f(r.shift_s, '.1f'):>7} "
              f"{_f(r.rate, '.0f'):>6} {_f(r.min_ratio, '.2f'):>9} {_f(r.switches, 'd'):>6}"
              f"  {'yes' if r.passed() else 'no ':<3} {tail}")
    print(" the reference checked against its own scans (informative, no target; the first "
          "seed):")
    for r in rows:
        if r.doubt:
            print(f"   {r.log:<13} {r.doubt}")


def main() -> None:
    """Print issue 17's one table over the real CARMEN logs, with the targets."""
    print("The whole pipeline on the real CARMEN logs (issue 17): drift odometry, one "
          "configuration")
    if not CARMEN.is_dir():
        print(f" skipped: {CARMEN} is absent (the shared real data are not on this machine)")
        return
    names = _env_list("BENCH_REALDATA_LOGS") or list(LOGS)
    seeds = [int(s) for s in (_env_list("BENCH_REALDATA_SEEDS") or SEEDS)]
    cycles = _env_int("BENCH_REALDATA_CYCLES")
    scope = "every cycle" if cycles is None else f"the first {cycles} cycles"
    print(f" seeds {', '.join(map(str, seeds))}; {scope}; the map builder's defaults; "
          f"robot {ROBOT.relative_to(ROOT)}, rules {CARMEN_RULES.relative_to(ROOT)}")
    rows = []
    for name in names:
        if not (CARMEN / f"{name}-corrected.log.gz").is_file():
            rows.append(Row(name, failure="log absent"))
            continue
        t0 = time.perf_counter()
        rows.append(bench_log(name, seeds, cycles))
        print(f"  ({name}: {time.perf_counter() - t0:.0f} s)", flush=True)
    print_table(rows)
    rates = [r.rate if r.rate is not None and not r.failure else 0.0 for r in rows]
    med = float(np.median(rates)) if rates else 0.0
    ok_rates = [r.rate for r in rows if r.rate is not None and r.rmse_m is not None
                and r.rmse_m <= TARGET_M]
    if ok_rates:
        print(f" speed median over the {len(ok_rates)} logs tracked within "
              f"{100 * TARGET_M:.0f} cm: {float(np.median(ok_rates)):.0f} cycles/s")
    print(f" targets: RMSE <= {100 * TARGET_M:.0f} cm and <= {TARGET_DEG:g} deg, worst <= "
          f"{100 * LOST_M:.0f} cm, coverage >= {100 * TARGET_COVERAGE:.0f} % on every log: "
          f"{sum(r.passed() for r in rows)}/{len(rows)} logs; speed median {med:.0f} "
          f"cycles/s (target {TARGET_RATE:.0f}): {'PASS' if med >= TARGET_RATE else 'FAIL'}")
    print(" tuned on: " + ", ".join(TUNED_ON) + "; held out: "
          + ", ".join(n for n in LOGS if n not in TUNED_ON))


if __name__ == "__main__":
    main()
