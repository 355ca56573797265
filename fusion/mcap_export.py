"""``fusion export mcap``: the MCAP file of a log, with the estimates and the trace a run
of it left, written by :class:`fusion.foxglove_mcap.McapReplayWriter` (the messages
``fusion run --mcap`` writes during the run, docs/foxglove.md)."""

from __future__ import annotations

import os
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fusion.errors import InputError
from fusion.foxglove_mcap import McapReplayWriter, check_output, state_of
from fusion.logio import EstimateRow, read_cycles, read_estimates, read_json_objects
from fusion.maps import load_map
from fusion.types import Cycle, FieldMap

__all__ = ["ExportSummary", "export_mcap"]


@dataclass(frozen=True)
class ExportSummary:
    """What :func:`export_mcap` wrote: cycles, and messages per topic."""

    cycles: int
    counts: Mapping[str, int]
    skipped_lines: int


def _trace_rows(path: str | Path) -> Iterator[tuple[int, Mapping[str, Any]]]:
    """The trace file's objects with their 1-based line numbers (blank lines skipped)."""
    for n, obj in read_json_objects(path):
        if not isinstance(obj.get("t"), int | float):
            raise InputError.single(str(path), n, 0, "t",
                                    "expected a trace object with a number 't'")
        yield n, obj


def _aligned(name: str, line: int, t_file: float, t_cycle: float) -> None:
    if abs(t_file - t_cycle) > 1e-6 * max(1.0, abs(t_cycle)):
        raise InputError.single(name, line, 0, "t", f"{t_file} is not the log's cycle at "
                                f"t = {t_cycle}: the file belongs to another log")


def export_mcap(map_path: str | Path, log: str | Path, out: str | Path, *,
                estimates: str | Path | None = None, trace: str | Path | None = None,
                metadata: Mapping[str, str] | None = None) -> ExportSummary:
    """Write the MCAP file ``out`` of a log, with an estimates file and a trace of the
    same log when given (``fusion export mcap``).

    The estimates and trace files hold one line per cycle of the log, in order (as
    ``fusion run`` writes them); a line whose ``t`` is not its cycle's, or a file with more
    or fewer lines than the log has cycles, is an :class:`InputError` naming the file and
    line. Bad log lines are skipped (and counted) as in a replay.

    Raises
    ------
    UsageError
        When ``out`` names one of the inputs.
    InputError
        For an invalid map, estimates or trace file, or files that do not belong together.
    """
    check_output(out, [map_path, log, estimates, trace])
    field_map = load_map(map_path)
    est_rows = iter(read_estimates(estimates)) if estimates is not None else None
    trace_rows = _trace_rows(trace) if trace is not None else None
    # written next to the output and moved over it at the end: a failed export leaves
    # no half-written file and an earlier export untouched
    tmp = Path(out).with_name(Path(out).name + ".part")
    with read_cycles(log) as reader:  # closed on a failed export too
        try:
            cycles, counts = _export(field_map, reader, est_rows, trace_rows, tmp, metadata,
                                     (str(estimates), str(trace)))
            if cycles == 0:
                raise InputError.single(str(log), 0, 0, "(file)",
                                        "the log has no valid cycle")
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
    os.replace(tmp, out)
    return ExportSummary(cycles, counts, reader.stats.skipped)


def _export(field_map: FieldMap, cycles_in: Iterator[Cycle],
            est_rows: Iterator[EstimateRow] | None,
            trace_rows: Iterator[tuple[int, Mapping[str, Any]]] | None, tmp: Path,
            metadata: Mapping[str, str] | None,
            names: tuple[str, str]) -> tuple[int, dict[str, int]]:
    est_name, trace_name = names
    cycles = 0
    with McapReplayWriter(tmp, field_map, metadata) as writer:
        for cycle in cycles_in:
            state = None
            if est_rows is not None:
                row = next(est_rows, None)
                if row is None:
                    raise _ends_early(est_name, cycle)
                _aligned(est_name, row.line, row.t, cycle.t)
                state = state_of(row)
            tr = None
            if trace_rows is not None:
                got = next(trace_rows, None)
                if got is None:
                    raise _ends_early(trace_name, cycle)
                _aligned(trace_name, got[0], float(got[1]["t"]), cycle.t)
                tr = got[1]
            writer.write_cycle(cycle, state, tr)
            cycles += 1
        counts = dict(writer.counts)
    more_est = next(est_rows, None) if est_rows is not None else None
    if more_est is not None:
        raise _too_long(est_name, more_est.line, cycles)
    more_trace = next(trace_rows, None) if trace_rows is not None else None
    if more_trace is not None:
        raise _too_long(trace_name, more_trace[0], cycles)
    return cycles, counts


def _ends_early(name: str, cycle: Cycle) -> InputError:
    return InputError.single(name, 0, 0, "(file)",
                             f"ends before the log's cycle {cycle.index} at t = {cycle.t}")


def _too_long(name: str, line: int, cycles: int) -> InputError:
    return InputError.single(name, line, 0, "(file)",
                             f"more lines than the log's {cycles} cycles")
