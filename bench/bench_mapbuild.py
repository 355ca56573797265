"""Benchmark of the map builder on the nine CARMEN logs (issue 17).

For each log of ``../shared/data/carmen``: import it with :mod:`fusion.importers.carmen`
(``poses_are_truth``: the corrected poses as ``ground_truth``; no odometry options, the
builder does not read it), build the map with :func:`fusion.mapbuild.build_map` under its
defaults (the same for every log: tolerance and gaps come from the data), and print one
row: scans placed, segments, the wall tolerance it measured, the coverage (the fraction of
the points within the reliable range, 20 m, that lie within 5 cm of a segment; the
points of every scan, or of every k-th when there are more than 400,000), the coverage of
all points, the build time (placing the scans, the grid, the extraction, the coverage)
and PASS/FAIL against the target, coverage >= 85 %.

The parameters were chosen on five logs (``TUNED``); the other four were held out and
are marked so. The fit of the segments to the scan points (:mod:`fusion.mapbuild.fit`:
its band, bend and stretch) was chosen on the same five; FHW's near misses were looked at
(a histogram of the points' distances to its map) before that fit was written, so FHW is
held out from the choice of the numbers but not from the diagnosis (``DIAGNOSED``, marked
``held-out*``); acapulco, belgioioso and orebro were only measured. A log that cannot be
imported or built is a FAIL row with the error.

``rows()`` returns the figures for another benchmark to print (``bench/bench_realdata.py``
may call it); ``main()`` prints the table. Run: ``python -m bench mapbuild``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

from bench import paths
from fusion.importers.carmen import CarmenOptions, read_carmen
from fusion.mapbuild import build_map

DATA = paths.DATA / "carmen"
LOGS = ("freiburg-079", "intel", "seattle", "csail", "edmonton",
        "acapulco", "belgioioso", "fhw", "orebro")
#: The logs the builder's parameters were chosen on; the others are held out.
TUNED = ("freiburg-079", "intel", "seattle", "csail", "edmonton")
#: Held-out logs whose misses were looked at while the method was written.
DIAGNOSED = ("fhw",)
TARGET_COVERAGE = 0.85


@dataclass(frozen=True, slots=True)
class Row:
    """One log's figures; ``error`` is set when the log could not be built."""

    log: str
    tuned: bool
    scans: int
    segments: int
    tolerance_m: float
    coverage: float
    coverage_all: float
    seconds: float
    error: str = ""

    @property
    def passed(self) -> bool:
        return not self.error and self.coverage >= TARGET_COVERAGE


def measure(log: str, data: Path = DATA) -> Row:
    """Import ``data/LOG-corrected.log.gz``, build its map and measure it."""
    tuned = log in TUNED
    path = data / f"{log}-corrected.log.gz"
    try:
        records = list(read_carmen(path, CarmenOptions(poses_are_truth=True)))
        start = time.perf_counter()
        result = build_map(records, name=log)
        seconds = time.perf_counter() - start
    except Exception as exc:  # a row says what failed; the other logs go on
        return Row(log, tuned, 0, 0, 0.0, 0.0, 0.0, 0.0, f"{type(exc).__name__}: {exc}")
    cov = result.coverage
    assert cov is not None
    return Row(log, tuned, result.scans_used, len(result.field_map.segments),
               result.tolerance or 0.0, cov.fraction, cov.fraction_all, seconds)


def rows(logs: tuple[str, ...] = LOGS, data: Path = DATA) -> list[Row]:
    """The figures of every log in ``logs`` found in ``data``."""
    return [measure(log, data) for log in logs if (data / f"{log}-corrected.log.gz").is_file()]


def print_rows(table: list[Row]) -> None:
    """The table, tuned logs first, then the held-out ones."""
    print(f"  parameters chosen on {', '.join(TUNED)}; held out: "
          f"{', '.join(r.log for r in table if not r.tuned)} "
          f"(* looked at while the method was written: {', '.join(DIAGNOSED)})")
    print(f"  {'log':<13} {'set':<9} {'scans':>6} {'segments':>8} {'tol cm':>6} "
          f"{'coverage':>8} {'all pts':>8} {'build s':>7}   target >= "
          f"{100 * TARGET_COVERAGE:.0f} %")
    for group in (True, False):
        for r in (r for r in table if r.tuned == group):
            kind = "tuned" if r.tuned else "held-out*" if r.log in DIAGNOSED else "held-out"
            if r.error:
                print(f"  {r.log:<13} {kind:<9} FAIL  {r.error}")
                continue
            print(f"  {r.log:<13} {kind:<9} {r.scans:>6} {r.segments:>8} "
                  f"{100 * r.tolerance_m:>6.1f} {100 * r.coverage:>7.1f}% "
                  f"{100 * r.coverage_all:>7.1f}% {r.seconds:>7.1f}   "
                  f"{'PASS' if r.passed else 'FAIL'}")


def main() -> None:
    if not DATA.is_dir():
        print(f"  {DATA} not found: nothing to measure")
        return
    print_rows(rows())


if __name__ == "__main__":
    main()
