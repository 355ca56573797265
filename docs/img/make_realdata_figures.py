"""Make the figures of docs/real-data.md from the shared CARMEN logs.

Run from the repository root: ``.venv/bin/python docs/img/make_realdata_figures.py``.
It imports ../shared/data/carmen/{freiburg-079,intel}-corrected.log.gz, builds their
segment maps with the default parameters, writes ``docs/img/realdata-*.png`` and prints
the figures quoted in the doc. It does nothing (and says so) when the data are absent.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from fusion.importers.carmen import CarmenOptions, read_carmen
from fusion.mapbuild import build_map, save_preview

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT.parent / "shared" / "data" / "carmen"
OUT = Path(__file__).resolve().parent


def main() -> None:
    if not DATA.is_dir():
        print(f"no data in {DATA}: nothing made", file=sys.stderr)
        return
    # Intel has 910 scans (Freiburg 4,791): its walls collect fewer hits, hence min_hits 3.
    for name, min_hits in (("freiburg-079", 10), ("intel", 3)):
        t0 = time.perf_counter()
        reader = read_carmen(DATA / f"{name}-corrected.log.gz", CarmenOptions(poses_are_truth=True))
        recs = list(reader)
        t1 = time.perf_counter()
        res = build_map(recs, name=f"{name} (built from the corrected log)", min_hits=min_hits)
        t2 = time.perf_counter()
        lengths = np.array([s.length for s in res.field_map.segments])
        print(
            f"{name} (min_hits {min_hits}): {res.scans_used} scans, "
            f"grid {res.grid.occupied.shape[1]} x "
            f"{res.grid.occupied.shape[0]} cells, {int(res.grid.occupied.sum())} occupied; "
            f"{len(lengths)} segments, {lengths.sum():.0f} m in all, "
            f"{int((lengths >= 1.0).sum())} of them >= 1 m, longest {lengths.max():.1f} m; "
            f"import {t1 - t0:.1f} s, build {t2 - t1:.1f} s"
        )
        save_preview(res, OUT / f"realdata-{name}.png")


if __name__ == "__main__":
    main()
