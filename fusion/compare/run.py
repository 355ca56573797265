"""``compare``: replay every log under every policy, summarize, write the report.

The one entry point of :mod:`fusion.compare` for the ``fusion compare`` and ``fusion demo``
commands and for Python users. It sits above both halves it joins: the runner
(:mod:`fusion.compare.runner`: jobs, replays, metrics) and the report
(:mod:`fusion.compare.report`, which reads the runner's results), so neither imports the
other's caller.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from functools import partial
from pathlib import Path
from typing import Any

from fusion.compare.metrics import Thresholds
from fusion.compare.report import LogPlots, log_plots, write_report
from fusion.compare.runner import (
    Comparison,
    Executor,
    expand_logs,
    plan,
    run_jobs,
    run_local,
    summarize,
)

__all__ = ["compare"]


def compare(
    logs: Sequence[str],
    policies: Sequence[str],
    out: str | Path,
    map_path: str | Path | None = None,
    robot: str | Path | None = None,
    n_jobs: int = 1,
    executor: Executor | tuple[Executor, Any] = "local",
    progress: bool = True,
    plots: bool = True,
    thresholds: Thresholds | None = None,
) -> Comparison:
    """Replay every log matching the globs ``logs`` under every policy and write the
    report in ``out`` (see docs/compare.md for the files).

    ``executor`` is ``"local"`` (``n_jobs`` processes) or ``("dask", scheduler)`` with the
    dask.distributed scheduler's address or client (:func:`fusion.compare.runner.run_jobs`).
    The name ``floor`` (:data:`fusion.compare.floor.FLOOR`) among ``policies`` adds each
    log's tracking floor (:mod:`fusion.compare.floor`): what no policy can beat on the log.

    Returns
    -------
    Comparison

    Raises
    ------
    UsageError, InputError
        See :func:`plan` and :func:`run_jobs`.
    """
    paths = expand_logs(logs)
    jobs = plan(paths, policies, out, map_path, robot, thresholds)
    start = time.perf_counter()
    kind, scheduler = (executor, None) if isinstance(executor, str) else executor
    drawn: dict[str, LogPlots] = {}
    if kind == "local" and plots and n_jobs > 1:
        # each log's plots are drawn by the pool as soon as its replays are done
        results, drawn = run_local(jobs, n_jobs, partial(log_plots, Path(out).resolve() /
                                                         "plots"), progress)
    else:
        results = run_jobs(jobs, kind, n_jobs, scheduler, progress)
    wall = time.perf_counter() - start
    cmp = Comparison(results, summarize(results), Path(out), wall)
    write_report(cmp, plots=plots, n_jobs=n_jobs if kind == "local" else 1, drawn=drawn)
    return cmp
