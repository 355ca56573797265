"""Make the map previews of docs/real-data.md section 2 and docs/maps.md from the nine logs.

Run from the repository root: ``.venv/bin/python docs/img/make_mapbuild_figures.py``.
Each ``../shared/data/carmen/LOG-corrected.log.gz`` is imported with
``fusion import carmen --poses-are-truth`` (``read_carmen``), its map built with the
defaults of :func:`fusion.mapbuild.build_map`, and ``docs/img/mapbuild-LOG.png`` written
(60 dpi, under 150 KB); one table row a log is printed. It does nothing (and says so)
when the data are absent.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from fusion.importers.carmen import CarmenOptions, read_carmen
from fusion.mapbuild import build_map, save_preview

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT.parent / "shared" / "data" / "carmen"
LOGS = ("freiburg-079", "intel", "seattle", "csail", "edmonton",
        "acapulco", "belgioioso", "fhw", "orebro")


def main() -> None:
    if not DATA.is_dir():
        print(f"{DATA} not found: no figures made")
        return
    print("| log | scans | segments | >= 1 m | longest | tolerance cm | coverage | all points "
          "| seen through | build |")
    for log in LOGS:
        records = list(read_carmen(DATA / f"{log}-corrected.log.gz",
                                   CarmenOptions(poses_are_truth=True)))
        start = time.perf_counter()
        res = build_map(records, name=log)
        seconds = time.perf_counter() - start
        cov = res.coverage
        assert cov is not None
        assert res.tolerance is not None
        length = np.array([s.length for s in res.field_map.segments])
        save_preview(res, ROOT / "docs" / "img" / f"mapbuild-{log}.png", dpi=60)
        print(f"| {log} | {res.scans_used} | {len(length)} | {int((length >= 1.0).sum())} | "
              f"{length.max():.1f} m | {100 * res.tolerance:.1f} | {100 * cov.fraction:.1f} % | "
              f"{100 * cov.fraction_all:.1f} % | {res.seen_through} | {seconds:.0f} s |",
              flush=True)


if __name__ == "__main__":
    main()
