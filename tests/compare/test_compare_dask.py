"""The dask executor gives the local run's results (fusion.compare.runner)."""

from __future__ import annotations

import builtins
from pathlib import Path
from typing import Any

import pytest
from paths import F2000_MAP

from fusion.compare.run import compare
from fusion.compare.runner import run_jobs
from fusion.compare.sidecar import write_sidecar
from fusion.errors import UsageError
from fusion.logio import LogWriter
from fusion.types import EventRecord, GroundTruthRecord, InitialPoseRecord, OdometryRecord, Pose


def write_log(path: Path, n: int, push_at: int | None = None) -> None:
    """Driving along x at 0.5 m/s, 10 Hz, odometry 5 % long; pushed 0.6 m at ``push_at``."""
    with LogWriter(path) as w:
        w.write(InitialPoseRecord(0.0, Pose(-2.0, 0.0, 0.0)))
        y = 0.0
        for i in range(n):
            if i == push_at:
                y += 0.6
                w.write(EventRecord(i * 0.1, "crash"))
            w.write(OdometryRecord(i * 0.1, Pose(0.05 * i * 1.05, 0.0, 0.0)))
            w.write(GroundTruthRecord(i * 0.1, Pose(-2.0 + 0.05 * i, y, 0.0)))


@pytest.fixture
def two_logs(tmp_path: Path) -> str:
    d = tmp_path / "logs"
    d.mkdir()
    write_log(d / "a.jsonl", n=30)
    write_log(d / "b.jsonl", n=30, push_at=10)
    for name in ("a", "b"):
        write_sidecar(d / f"{name}.jsonl", map_path=F2000_MAP)
    return str(d / "*.jsonl")


@pytest.mark.parametrize("processes", [False, True])
def test_dask_equals_local(tmp_path: Path, two_logs: str, processes: bool) -> None:
    distributed = pytest.importorskip("dask.distributed")
    local = compare([two_logs], ["odometry", "hough"], tmp_path / "local", progress=False,
                    plots=False)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=processes,
                                  dashboard_address=None) as cluster:
        remote = compare([two_logs], ["odometry", "hough"], tmp_path / "dask",
                         executor=("dask", cluster.scheduler_address),
                         progress=False, plots=False)
    assert [(r.job.log_label, r.job.policy_label) for r in remote.results] == \
        [(r.job.log_label, r.job.policy_label) for r in local.results]
    assert [r.metrics.to_dict(False) for r in remote.results] == \
        [r.metrics.to_dict(False) for r in local.results]
    for a, b in zip(local.results, remote.results, strict=True):
        assert Path(a.job.estimates).read_bytes() == Path(b.job.estimates).read_bytes()
    assert {k: v.to_dict(False) for k, v in remote.summary.items()} == \
        {k: v.to_dict(False) for k, v in local.summary.items()}
    a_csv = (tmp_path / "local" / "recovery.csv").read_text()
    assert (tmp_path / "dask" / "recovery.csv").read_text() == a_csv


def test_dask_missing_is_a_clear_error(monkeypatch: pytest.MonkeyPatch) -> None:
    real_import = builtins.__import__

    def no_dask(name: str, *args: Any, **kwargs: Any) -> Any:
        if name == "dask" or name.startswith("dask."):
            raise ImportError(name)
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_dask)
    with pytest.raises(UsageError) as err:
        run_jobs([], executor="dask", scheduler="tcp://127.0.0.1:1")
    assert str(err.value) == (
        "--executor dask needs dask.distributed, which is not installed: "
        "pip install 'hough-fusion[dask]' (or pip install 'dask[distributed]')")


def test_dask_needs_a_scheduler() -> None:
    pytest.importorskip("dask.distributed")
    with pytest.raises(UsageError, match=r"^--executor dask needs --scheduler ADDR"):
        run_jobs([], executor="dask", scheduler=None)


def test_unknown_executor() -> None:
    with pytest.raises(UsageError, match=r"^unknown executor 'ray' \(local or dask\)$"):
        run_jobs([], executor="ray")  # type: ignore[arg-type]
