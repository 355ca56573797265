"""Live mode: ``fusion run --log - --out -`` over pipes, and the C++ example of docs/api.md."""

from __future__ import annotations

import gzip
import itertools
import os
import queue
import shutil
import subprocess
import sys
import threading
from pathlib import Path
from typing import IO, Any

import orjson
import pytest
from paths import DOCS, F2000_MAP, GOLDEN, ROOT

from fusion.maps import load_map
from fusion.policies import make_policy
from fusion.replay import replay

FUSION = [sys.executable, "-m", "fusion.cli"]
WAIT_S = 300.0
"""For the first estimate (the process starts and warms up) and the end of the process."""

NEXT_S = 20.0
"""For each later estimate: a cycle takes milliseconds."""

ENV = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}
"""The commands' environment: stdout buffered as by default, so that a missing flush shows."""


def golden_cycles(name: str, n: int) -> list[list[bytes]]:
    """The first ``n`` cycles of a simulated log, each its lines (they share one ``t``)."""
    with gzip.open(GOLDEN / f"{name}.jsonl.gz", "rb") as f:
        lines = [ln for ln in f if ln.strip()]
    groups = [list(g) for _, g in itertools.groupby(lines, key=lambda ln: orjson.loads(ln)["t"])]
    return groups[:n]


def file_replay(tmp_path: Path, lines: list[bytes], name: str) -> list[dict[str, Any]]:
    log = tmp_path / f"{name}.jsonl"
    log.write_bytes(b"".join(lines))
    out = tmp_path / f"{name}.estimates.jsonl"
    replay(log, out, make_policy(None, load_map(F2000_MAP)))
    return [orjson.loads(ln) for ln in out.read_bytes().splitlines()]


class Live:
    """``fusion run --log - --out -`` with a thread reading its stdout into a queue."""

    def __init__(self, *extra: str) -> None:
        self.proc = subprocess.Popen(
            [*FUSION, "run", "--map", str(F2000_MAP), "--log", "-", "--out", "-", *extra],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=ROOT,
            env=ENV)
        self.lines: queue.Queue[bytes] = queue.Queue()
        self._reader = threading.Thread(target=self._read, args=(self.proc.stdout,),
                                        daemon=True)
        self._reader.start()

    def _read(self, stream: IO[bytes]) -> None:
        for line in stream:
            self.lines.put(line)
        self.lines.put(b"")

    def send(self, lines: list[bytes]) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.write(b"".join(lines))
        self.proc.stdin.flush()

    def estimate(self, timeout: float = NEXT_S) -> dict[str, Any]:
        line = self.lines.get(timeout=timeout)
        assert line, "fusion run ended early"
        return dict(orjson.loads(line))

    def pending(self) -> int:
        return self.lines.qsize()

    def close(self) -> tuple[int, str]:
        assert self.proc.stdin is not None
        self.proc.stdin.close()
        rest = self.proc.wait(timeout=WAIT_S)
        assert self.proc.stderr is not None
        return rest, self.proc.stderr.read().decode()


@pytest.mark.parametrize("close_by", ["sync", "next record"])
def test_each_estimate_comes_as_soon_as_its_cycle_is_complete(tmp_path: Path,
                                                              close_by: str) -> None:
    cycles = golden_cycles("nominal", 40)
    live = Live()
    got: list[dict[str, Any]] = []
    sent: list[bytes] = []
    try:
        for k, cycle in enumerate(cycles):
            t = orjson.loads(cycle[0])["t"]
            if close_by == "sync":
                lines = [*cycle, orjson.dumps({"t": t, "type": "sync"}) + b"\n"]
            else:
                # the cycle's lines and the next cycle's first one, which closes it
                lines = cycle[1:] if k else cycle
                if k + 1 < len(cycles):
                    lines = [*lines, cycles[k + 1][0]]
            live.send(lines)
            sent += lines
            if close_by == "next record" and k + 1 == len(cycles):
                break  # the last cycle is complete at the end of the input only
            est = live.estimate(WAIT_S if k == 0 else NEXT_S)
            assert est["t"] == t  # this cycle's estimate, before the next cycle is sent
            assert live.pending() == 0
            got.append(est)
        code, stderr = live.close()
    finally:
        live.proc.kill()
    if close_by == "next record":
        got.append(live.estimate())  # written at the end of the input
    assert code == 0
    assert "40 cycles" in stderr
    assert len(got) == len(cycles)
    # the same records from a file: the same estimates (syncs included or not)
    assert got == file_replay(tmp_path, sent, "with-syncs")
    assert got == file_replay(tmp_path, [ln for c in cycles for ln in c], "plain")


def test_bad_and_backward_lines_are_skipped_live_as_from_a_file(tmp_path: Path) -> None:
    cycles = golden_cycles("nominal", 6)
    lines = [ln for c in cycles for ln in c]
    lines.insert(3, b'{"t": 0.0, "type": "odometry"}\n')  # no pose: a bad line
    lines.append(b'{"t": 0.01, "type": "odometry", "pose": [0, 0, 0]}\n')  # back in time
    live = Live()
    try:
        live.send(lines)
        code, stderr = live.close()
    finally:
        live.proc.kill()
    got = []
    while (line := live.lines.get(timeout=WAIT_S)) != b"":
        got.append(orjson.loads(line))
    assert code == 0
    assert "<stdin>:4: odometry: missing key 'pose'" in stderr
    assert "is earlier than the previous odometry record's" in stderr
    assert "2 skipped lines" in stderr
    assert got == file_replay(tmp_path, lines, "bad")


def test_strict_live_stops_at_the_first_bad_line() -> None:
    cycles = golden_cycles("nominal", 3)
    live = Live("--strict")
    try:
        live.send([*cycles[0], *cycles[1], b"{broken\n", *cycles[2]])
        code, stderr = live.close()
    finally:
        live.proc.kill()
    assert code == 1
    assert "<stdin>:" in stderr
    assert "invalid JSON" in stderr


@pytest.mark.skipif(shutil.which("g++") is None, reason="g++ is not installed")
def test_the_cpp_example_drives_fusion_run_over_pipes(tmp_path: Path) -> None:
    exe = tmp_path / "control_loop"
    subprocess.run(["g++", "-std=c++17", "-O1", "-Wall", "-Wextra", "-Werror", "-o", str(exe),
                    str(DOCS / "examples" / "control_loop.cpp")],
                   check=True, capture_output=True, timeout=300)
    cycles = golden_cycles("unknown-start", 60)
    log = tmp_path / "robot.jsonl"
    log.write_bytes(b"".join(ln for c in cycles for ln in c))
    run = subprocess.run(
        [str(exe), str(log), *FUSION, "run", "--map", str(F2000_MAP), "--log", "-", "--out", "-"],
        capture_output=True, text=True, timeout=600, cwd=ROOT, env=ENV)
    assert run.returncode == 0, run.stderr
    rows = [ln.split() for ln in run.stdout.splitlines()]
    expected = file_replay(tmp_path, [ln for c in cycles for ln in c], "cpp")
    assert len(rows) == len(expected) == 60
    assert {row[5] for row in rows} == {"turn", "go"}  # it looked around, then went on
    for row, est in zip(rows, expected, strict=True):
        assert [float(v) for v in row[:4]] == [est["t"], *est["pose"]]  # printed with %.17g
        assert row[4] == est["mode"]
        assert row[5] == ("turn" if est.get("request") == "look_around" else "go")
    assert "round trip" in run.stderr
