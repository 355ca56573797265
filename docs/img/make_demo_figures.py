"""Copy the figures of a demo run into docs/img/demo-*.png (for docs/compare.md, README).

    .venv/bin/fusion demo --out out/demo        # or: make demo
    .venv/bin/python docs/img/make_demo_figures.py [out/demo]

Copies ``plots/cdf.png``, ``plots/errors-robocup-crashes.png`` and
``plots/trajectories-robocup-crashes.png`` of the demo's report folder.
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
FIGURES = {
    "cdf.png": "demo-cdf.png",
    "errors-robocup-crashes.png": "demo-errors-crashes.png",
    "trajectories-robocup-crashes.png": "demo-trajectories-crashes.png",
}


def main(argv: list[str]) -> int:
    out = Path(argv[0]) if argv else HERE.parent.parent / "out" / "demo"
    plots = out / "plots"
    missing = [name for name in FIGURES if not (plots / name).is_file()]
    if missing:
        print(f"{plots}: missing {', '.join(missing)}: run `fusion demo --out {out}` first",
              file=sys.stderr)
        return 1
    for src, dst in FIGURES.items():
        shutil.copyfile(plots / src, HERE / dst)
        print(f"{plots / src} -> {HERE / dst}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
