"""The sweep of logs x policies: plan the runs, execute them, pool the results.

:func:`plan` expands the log globs and finds each log's map (``--map``, else the log's
sidecar, see :mod:`fusion.compare.sidecar`); :func:`run_jobs` replays every log under
every policy and computes the metrics (:mod:`fusion.compare.metrics`); :func:`summarize`
pools them. :func:`fusion.compare.run.compare` joins these to the report
(:mod:`fusion.compare.report`), which this module does not import.

Executors
---------
``local`` with ``jobs == 1`` runs in this process; with ``jobs > 1`` in a
:class:`concurrent.futures.ProcessPoolExecutor`. ``dask`` sends the same runs to a
dask.distributed scheduler (the optional extra ``[dask]``). Every run is a pure function
of its :class:`Job` (:func:`run_job`), and results are put back in plan order, so every
executor gives the same estimates files and the same metrics; only the timing
(``cycles_per_s``) differs.
"""

from __future__ import annotations

import glob as globlib
import multiprocessing
from collections import Counter
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from fusion.compare.floor import FLOOR, FloorPlayback, tracking_floor
from fusion.compare.metrics import (
    ErrorStats,
    Metrics,
    Thresholds,
    compute_metrics,
    error_series,
    error_stats,
    read_trajectory,
    read_truth,
)
from fusion.compare.policy import (
    build_policy,
    cached_map,
    cached_robot,
    policy_label,
    resolve_spec,
)
from fusion.compare.rulestats import RuleStats, pool_rule_stats, rule_stats
from fusion.compare.sidecar import read_sidecar
from fusion.errors import UsageError
from fusion.logio import read_cycles
from fusion.policies import policy_files
from fusion.progress import count_cycles, cycle_bar, wants_bar
from fusion.provenance import Provenance, provenance
from fusion.replay import CycleHook, Policy, replay
from fusion.types import Cycle, Estimate, EventRecord, FloatArray

__all__ = [
    "Comparison",
    "Executor",
    "Job",
    "LogDone",
    "RunResult",
    "expand_logs",
    "plan",
    "run_job",
    "run_jobs",
    "run_local",
    "summarize",
]

Executor = Literal["local", "dask"]



@dataclass(frozen=True, slots=True, eq=False)
class Job:
    """One replay: a log under a policy (every path absolute, so a worker anywhere on a
    shared file system can run it).

    Attributes
    ----------
    log, log_label : str
        The log file, and its name in the report (the file name without extensions).
    policy, policy_label : str
        The policy spec (built-in name or absolute rule-file path) and its name.
    map : str
        The map file.
    robot : str or None
        The robot configuration file (None: the shipped default).
    estimates : str
        The estimates file to write.
    events : tuple of EventRecord or None
        Events from the sidecar, used when the log holds no ``event`` records.
    thresholds : Thresholds
    seed : int or None
        The simulator's seed of the log (its sidecar's ``seed``), for provenance.
    """

    log: str
    log_label: str
    policy: str
    policy_label: str
    map: str
    robot: str | None
    estimates: str
    events: tuple[EventRecord, ...] | None = None
    thresholds: Thresholds = field(default_factory=Thresholds)
    seed: int | None = None


@dataclass(frozen=True, slots=True, eq=False)
class RunResult:
    """The outcome of one :class:`Job`.

    Attributes
    ----------
    job : Job
    metrics : Metrics
    seconds : float
        Wall time of the replay alone.
    bad_lines : int
        Log lines the replay skipped.
    pos_err, head_err : ndarray, shape (N,)
        Per-estimate errors (metres, radians; NaN where unmatched), for pooling.
    events : tuple of EventRecord
        The events the metrics used (the log's, else the sidecar's).
    rules : RuleStats
        How often each rule fired, and the time in each mode.
    provenance : Provenance
        The version, the map, log, rule and robot files' sha256, the seed.
    """

    job: Job
    metrics: Metrics
    seconds: float
    bad_lines: int
    pos_err: FloatArray
    head_err: FloatArray
    events: tuple[EventRecord, ...]
    rules: RuleStats = field(default_factory=RuleStats)
    provenance: Provenance = field(default_factory=lambda: Provenance("unknown"))


def run_job(job: Job, on_cycle: CycleHook | None = None) -> RunResult:
    """Replay ``job.log`` under its policy, write the estimates, compute the metrics.

    A pure function of the job (apart from the timing): what every executor runs.
    ``on_cycle`` is called after each cycle (a progress bar's tick).
    """
    if job.policy == FLOOR:
        policy: Policy = _floor(job)
        rules_file, robot_file = None, None
    else:
        field_map = cached_map(job.map)
        robot = cached_robot(job.robot) if job.robot else None
        policy = build_policy(job.policy, field_map, robot)
        rules_file, robot_file = policy_files(job.policy, job.robot)
    Path(job.estimates).parent.mkdir(parents=True, exist_ok=True)
    if on_cycle is None and _TICKS is not None:
        on_cycle = _tick_shared
    summary = replay(job.log, job.estimates, policy, on_cycle=on_cycle)
    truth, log_events = read_truth(job.log)
    # plain dicts: the reader's read-only mappings do not pickle (pool and dask results)
    events = tuple(EventRecord(e.t, e.kind, dict(e.values), e.line)
                   for e in (log_events or job.events or ()))
    traj = read_trajectory(job.estimates)
    rate = summary.cycles / summary.seconds if summary.seconds > 0 else None
    metrics = compute_metrics(traj, truth, events, job.thresholds, cycles_per_s=rate)
    err = error_series(traj, truth, job.thresholds.tolerance_s)
    prov = provenance(map_path=job.map, log=job.log, rules=rules_file, robot=robot_file,
                      policy=job.policy,
                      seeds={"simulator": job.seed} if job.seed is not None else None)
    return RunResult(job, metrics, summary.seconds, summary.stats.bad_lines,
                     err.pos, err.head, events, rule_stats(traj), prov)


def _floor(job: Job) -> FloorPlayback:
    """The tracking floor of ``job.log`` as a policy (the sidecar's events added to the
    log's, so that a displacement is not fitted as odometry error)."""
    traj, _ = tracking_floor(read_cycles(job.log), events=job.events or (),
                             tolerance_s=job.thresholds.tolerance_s)
    if len(traj) == 0:
        raise UsageError(f"{job.log}: the tracking floor needs ground_truth records at the "
                         "odometry's cycles; this log has none")
    return FloorPlayback(traj)


# --------------------------------------------------------------------------- planning


def _label(path: Path) -> str:
    name = path.name
    if name.endswith(".gz"):
        name = name[:-3]
    return name.rsplit(".", 1)[0] if "." in name else name


def expand_logs(patterns: Iterable[str]) -> list[Path]:
    """The log files matching the glob patterns (``**`` recursive), sorted, without
    sidecars (``*.meta.json``) and duplicates.

    Raises
    ------
    UsageError
        When a pattern matches no log.
    """
    out: list[Path] = []
    seen: set[Path] = set()
    for pat in patterns:
        hits = sorted(
            Path(p) for p in globlib.glob(pat, recursive=True)
            if Path(p).is_file() and not p.endswith(".meta.json")
        )
        if not hits:
            raise UsageError(f"no log file matches {pat!r}")
        for h in hits:
            r = h.resolve()
            if r not in seen:
                seen.add(r)
                out.append(h)
    return out


def plan(
    logs: Sequence[str | Path],
    policies: Sequence[str],
    out: str | Path,
    map_path: str | Path | None = None,
    robot: str | Path | None = None,
    thresholds: Thresholds | None = None,
) -> list[Job]:
    """The jobs of a comparison, log-major (every policy of the first log, then the next).

    Each log's map is ``map_path`` when given, else its sidecar's ``map``. Estimates go to
    ``OUT/estimates/LOG/POLICY.jsonl``. Every policy is built once here with the first
    log's map, so a bad policy fails before any run starts. The name
    :data:`~fusion.compare.floor.FLOOR` among ``policies`` is each log's tracking floor
    (:mod:`fusion.compare.floor`), not a policy built from a name or a file.

    Raises
    ------
    UsageError
        No logs or no policies, a log without a map, two logs or two policies with the
        same name, an unknown policy name.
    InputError
        An invalid sidecar, map, robot or rule file.
    """
    if not logs:
        raise UsageError("no logs to compare")
    if not policies:
        raise UsageError("give at least one --policy")
    th = thresholds or Thresholds()
    out_dir = Path(out).resolve()
    specs = [p if p == FLOOR else resolve_spec(p) for p in policies]
    plabels = [policy_label(p) for p in specs]
    _unique(plabels, "policies")
    llabels = [_label(Path(p)) for p in logs]
    _unique(llabels, "logs")
    robot_s = str(Path(robot).resolve()) if robot is not None else None
    jobs: list[Job] = []
    for log, llabel in zip(logs, llabels, strict=True):
        meta = read_sidecar(log)
        if map_path is not None:
            m = Path(map_path)
        elif meta.map is not None:
            m = meta.map
        else:
            raise UsageError(
                f"{log}: no map for this log: give --map MAP, or write its sidecar "
                f"{_label(Path(log))}.meta.json with a \"map\" key (docs/compare.md)"
            )
        for spec, plabel in zip(specs, plabels, strict=True):
            jobs.append(Job(
                log=str(Path(log).resolve()), log_label=llabel, policy=spec,
                policy_label=plabel, map=str(m.resolve()), robot=robot_s,
                estimates=str(out_dir / "estimates" / llabel / f"{plabel}.jsonl"),
                events=meta.events, thresholds=th, seed=meta.seed,
            ))
    first_map = cached_map(jobs[0].map)
    robot_cfg = cached_robot(robot_s) if robot_s else None
    for spec in specs:
        if spec != FLOOR:
            build_policy(spec, first_map, robot_cfg)
    return jobs


def _unique(labels: Sequence[str], what: str) -> None:
    seen: set[str] = set()
    for lab in labels:
        if lab in seen:
            raise UsageError(f"two {what} are named {lab!r}: names must differ "
                             "(they name the report's rows and files)")
        seen.add(lab)


# --------------------------------------------------------------------------- executing


_TICKS: Any = None
"""In a local pool's worker: the shared count of cycles done (a ``multiprocessing.Value``
set by :func:`_init_worker`), which the parent's progress bar polls."""


def _init_worker(ticks: Any) -> None:
    global _TICKS
    _TICKS = ticks


def _tick_shared(cycle: Cycle, est: Estimate, policy: Policy) -> None:
    # one counter for every worker: += is a read and a write
    with _TICKS.get_lock():
        _TICKS.value += 1


LogDone = Callable[[list["RunResult"]], Any]
"""What :func:`run_local` runs, in the same pool, on each log's runs once they are all
done (a picklable callable of the log's results in job order)."""


def _local_pool(jobs: Sequence[Job], n: int, bar: Any, then: LogDone | None = None
                ) -> tuple[list[RunResult], dict[str, Any]]:
    results: list[RunResult | None] = [None] * len(jobs)
    left = Counter(job.log_label for job in jobs)
    after: dict[Future[Any], str] = {}
    outputs: dict[str, Any] = {}
    ticks = multiprocessing.Value("q", 0)
    shown = 0
    with ProcessPoolExecutor(max_workers=n, initializer=_init_worker,
                             initargs=(ticks,)) as pool:
        futures: dict[Future[RunResult], int] = {
            pool.submit(run_job, job): i for i, job in enumerate(jobs)
        }
        pending: set[Future[Any]] = set(futures)
        while pending:
            done, pending = wait(pending, timeout=0.25, return_when=FIRST_COMPLETED)
            for fut in done:
                if fut in after:
                    outputs[after[fut]] = fut.result()
                    continue
                i = futures[fut]
                results[i] = fut.result()
                log = jobs[i].log_label
                left[log] -= 1
                if then is not None and left[log] == 0:
                    # the log's follow-up fills a worker that would idle at the end
                    runs = [r for j, r in zip(jobs, results, strict=True)
                            if r is not None and j.log_label == log]
                    follow = pool.submit(then, runs)
                    after[follow] = log
                    pending.add(follow)
            now = int(ticks.value)
            bar.update(now - shown)
            shown = now
    return [r for r in results if r is not None], outputs


def run_local(jobs: Sequence[Job], n_jobs: int, then: LogDone, progress: bool = True
              ) -> tuple[list[RunResult], dict[str, Any]]:
    """Run the jobs in ``n_jobs`` local processes and, in the same pool, ``then`` on each
    log's runs as soon as they are all done (the report's plots of that log, drawn while
    other logs still replay).

    Returns
    -------
    results : list of RunResult
        In the order of ``jobs``.
    outputs : dict
        ``then``'s result by log label.

    Raises
    ------
    UsageError
        ``n_jobs < 1``.
    """
    if n_jobs < 1:
        raise UsageError(f"--jobs must be at least 1, got {n_jobs}")
    with _progress(jobs, progress) as bar:
        if n_jobs > 1 and len(jobs) > 1:
            return _local_pool(jobs, min(n_jobs, len(jobs)), bar, then)
        results = [run_job(job, lambda c, e, p: bar.update(1)) for job in jobs]
    logs = dict.fromkeys(j.log_label for j in jobs)
    return results, {log: then([r for r in results if r.job.log_label == log]) for log in logs}


@contextmanager
def _progress(jobs: Sequence[Job], progress: bool) -> Iterator[Any]:
    """The comparison's progress bar on stderr (when it is a terminal), in cycles."""
    show = wants_bar(not progress)
    total = sum(count_cycles(j.log) or 0 for j in jobs) if show else None
    bar = cycle_bar(total, "fusion compare", show)
    try:
        yield bar
    finally:
        bar.close()


def _import_dask() -> Any:
    try:
        from dask import distributed
    except ImportError:
        raise UsageError(
            "--executor dask needs dask.distributed, which is not installed: "
            "pip install 'hough-fusion[dask]' (or pip install 'dask[distributed]')"
        ) from None
    return distributed


def _dask(jobs: Sequence[Job], scheduler: Any, bar: Any) -> list[RunResult]:
    distributed = _import_dask()
    if scheduler is None:
        raise UsageError("--executor dask needs --scheduler ADDR (e.g. tcp://host:8786)")
    with distributed.Client(scheduler) as client:
        futures = client.map(run_job, list(jobs), pure=False)
        # a remote worker's cycles are counted when its run ends
        for fut in distributed.as_completed(futures):
            bar.update(fut.result().metrics.cycles)
        results: list[RunResult] = client.gather(futures)
    return results


def run_jobs(
    jobs: Sequence[Job],
    executor: Executor = "local",
    n_jobs: int = 1,
    scheduler: Any = None,
    progress: bool = True,
) -> list[RunResult]:
    """Run the jobs; results in the order of ``jobs``.

    Parameters
    ----------
    jobs : sequence of Job
    executor : {"local", "dask"}
    n_jobs : int
        Local worker processes (1: run here, in this process).
    scheduler : str or object
        For ``dask``: the scheduler address (``tcp://host:8786``), or anything
        ``dask.distributed.Client`` accepts (a ``LocalCluster``).
    progress : bool
        Show a progress bar on stderr (when it is a terminal), in cycles: ticked every
        cycle here and in local workers, at the end of each run with dask.

    Raises
    ------
    UsageError
        ``n_jobs < 1``, an unknown executor, dask missing or no scheduler.
    """
    if n_jobs < 1:
        raise UsageError(f"--jobs must be at least 1, got {n_jobs}")
    if executor not in ("local", "dask"):
        raise UsageError(f"unknown executor {executor!r} (local or dask)")
    if executor == "dask":
        _import_dask()
    with _progress(jobs, progress) as bar:
        if executor == "dask":
            return _dask(jobs, scheduler, bar)
        if n_jobs == 1 or len(jobs) <= 1:
            return [run_job(job, lambda c, e, p: bar.update(1)) for job in jobs]
        return _local_pool(jobs, min(n_jobs, len(jobs)), bar)[0]


# --------------------------------------------------------------------------- pooling


@dataclass(frozen=True, slots=True, eq=False)
class Comparison:
    """The results of a sweep.

    Attributes
    ----------
    results : list of RunResult
        Log-major, as planned.
    summary : dict of str to Metrics
        Per policy label (in ``--policy`` order), pooled over the logs (see
        :func:`summarize`).
    out : Path
        The report folder.
    wall_s : float
        Wall time of the runs (executing the jobs; with a local pool, the logs' plots
        that it draws beside them too; without the rest of the report).
    """

    results: list[RunResult]
    summary: dict[str, Metrics]
    out: Path
    wall_s: float = 0.0

    @property
    def policies(self) -> list[str]:
        """Policy labels in ``--policy`` order."""
        return list(self.summary)

    @property
    def logs(self) -> list[str]:
        """Log labels in plan order."""
        return list(dict.fromkeys(r.job.log_label for r in self.results))

    def rules_by_policy(self) -> dict[str, RuleStats]:
        """Each policy's rule and mode statistics, pooled over the logs (``--policy``
        order)."""
        return {p: pool_rule_stats(r.rules for r in self.results if r.job.policy_label == p)
                for p in self.policies}


def summarize(results: Sequence[RunResult]) -> dict[str, Metrics]:
    """Pool each policy's runs over the logs.

    The error statistics are computed (by :func:`~fusion.compare.metrics.error_stats`)
    over the matched estimates of all its logs together; ``cycles``, ``jumps`` and
    ``wrong_fixes`` are sums; ``recoveries`` are all its logs' events; ``cycles_per_s``
    is the total cycles over the total replay time.
    """
    by: dict[str, list[RunResult]] = {}
    for r in results:
        by.setdefault(r.job.policy_label, []).append(r)
    out: dict[str, Metrics] = {}
    for label, rs in by.items():
        th = rs[0].job.thresholds
        pos = np.concatenate([r.pos_err for r in rs])
        head = np.concatenate([r.head_err for r in rs])
        stats: ErrorStats = error_stats(pos, head, th)
        cycles = sum(r.metrics.cycles for r in rs)
        secs = sum(r.seconds for r in rs)
        out[label] = Metrics(
            cycles=cycles,
            stats=stats,
            jumps=sum(r.metrics.jumps for r in rs),
            wrong_fixes=sum(r.metrics.wrong_fixes for r in rs),
            recoveries=tuple(x for r in rs for x in r.metrics.recoveries),
            cycles_per_s=cycles / secs if secs > 0 else None,
        )
    return out


def iter_runs(cmp: Comparison, log_label: str) -> Iterator[RunResult]:
    """The runs of one log, in policy order."""
    return (r for r in cmp.results if r.job.log_label == log_label)
