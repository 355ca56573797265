"""Benchmark of the MCAP writer (``fusion run --mcap``, ``fusion export mcap``).

Target (issue 21): writing the MCAP file during a run costs at most 25 % of the run's
time (about ten Foxglove messages a cycle, built in Python, encoded by the SDK). Measured
on the golden crash log (``tests/golden/crash.jsonl.gz``: 376 cycles with scans, ground
truth and four localizers) under the shipped rule file, best of ``REPEATS`` runs each, in CPU
time: the replay alone (the reference, in the same run), the replay with the MCAP writer on its
``on_cycle`` hook, and the export of the run's estimates and trace afterwards (cycles per
second).

Run: ``.venv/bin/python -m bench mcap``.
"""

from __future__ import annotations

import io
import tempfile
import time
from pathlib import Path

from bench.paths import F2000, GOLDEN
from fusion.foxglove_mcap import McapReplayWriter, replay_hook
from fusion.maps import load_map
from fusion.mcap_export import export_mcap
from fusion.policies import make_policy
from fusion.replay import replay

LOG = GOLDEN / "crash.jsonl.gz"
TARGET_OVERHEAD = 0.25
REPEATS = 3


def _replay(out: Path | None, trace: Path | None = None, est: Path | None = None) -> float:
    field_map = load_map(F2000)
    policy = make_policy(None, field_map)
    # CPU time of the process (the SDK's own threads included): a shared machine's load
    # moves wall-clock times by more than the writer costs
    start = time.process_time()
    if out is None:
        replay(LOG, est or io.StringIO(), policy, trace=trace)
    else:
        with McapReplayWriter(out, field_map) as writer:
            replay(LOG, est or io.StringIO(), policy, trace=trace,
                   on_cycle=replay_hook(writer))
    return time.process_time() - start


def main() -> None:
    with tempfile.TemporaryDirectory(prefix="bench-mcap-") as tmp:
        d = Path(tmp)
        _replay(None)  # warm: kernels loaded, caches filled
        plain_s, mcap_s = [], []
        for _ in range(REPEATS):  # interleaved, so that both see the same load
            plain_s.append(_replay(None))
            mcap_s.append(_replay(d / "run.mcap"))
        plain, with_mcap = min(plain_s), min(mcap_s)
        est, trace = d / "est.jsonl", d / "trace.jsonl"
        _replay(None, trace=trace, est=est)
        export_s = []
        cycles = 0
        for _ in range(REPEATS):
            start = time.process_time()
            cycles = export_mcap(F2000, LOG, d / "export.mcap", estimates=est,
                                 trace=trace).cycles
            export_s.append(time.process_time() - start)
        size = (d / "run.mcap").stat().st_size
    overhead = with_mcap / plain - 1.0
    verdict = "ok" if overhead <= TARGET_OVERHEAD else "OVER TARGET"
    print(f"replay of {LOG.name} (CPU): {plain:.2f} s alone, {with_mcap:.2f} s with --mcap: "
          f"overhead {100 * overhead:.1f} % (target <= {100 * TARGET_OVERHEAD:.0f} %) "
          f"{verdict}; file {size / 1e6:.2f} MB")
    print(f"export mcap: {cycles} cycles in {min(export_s):.2f} s "
          f"({cycles / min(export_s):.0f} cycles/s)")


if __name__ == "__main__":
    main()
