"""Make the figure of docs/hough.md: a scan, its Hough domain, maxima and reference points.

Run from the repository root: ``.venv/bin/python docs/img/make_hough_figures.py``.
Writes ``docs/img/hough-matching.png`` (seeded: the same figure every time).
"""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from fusion.geometry import normalize_lines, transform_points
from fusion.maps import load_map
from fusion.sim.hough_scans import simulate_scan
from localizers.hough import (
    HoughConfig,
    HoughLocalizer,
    detect_lines,
    predict_lines,
    visible_segments,
)

ROOT = Path(__file__).resolve().parents[2]
OUT = ROOT / "docs" / "img" / "hough-matching.png"


def main() -> None:
    fm = load_map(ROOT / "configs" / "maps" / "robocup-f2000-1999.yaml")
    loc = HoughLocalizer("hough", HoughConfig(), fm)
    rng = np.random.default_rng(7)
    true = np.array([1.2, -0.8, 0.5])
    prior = true + np.array([0.15, 0.1, math.radians(6.0)])
    pts = simulate_scan(loc.ref, true, rng, 360, 0.02, 0.2, 0.0, max_range=6.0)
    lines, acc, _ = detect_lines(pts, loc.transform)
    rep = loc.track(pts, prior, np.diag([0.15**2, 0.15**2, math.radians(7) ** 2]), 0.0)
    assert rep.pose is not None

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(13, 5))
    for s in fm.segments:
        ax1.plot(
            [s.start[0], s.end[0]],
            [s.start[1], s.end[1]],
            color="k" if s.kind == "wall" else "0.6",
            lw=2 if s.kind == "wall" else 1,
        )
    pf_prior = transform_points(prior, pts)
    pf_fix = transform_points(rep.pose.to_array(), pts)
    ax1.scatter(pf_prior[:, 0], pf_prior[:, 1], s=4, c="tab:red", label="scan at the prior")
    ax1.scatter(pf_fix[:, 0], pf_fix[:, 1], s=4, c="tab:blue", label="scan at the Hough fix")
    for p, c, lab in ((prior, "tab:red", "prior"), (rep.pose.to_array(), "tab:blue", "fix")):
        ax1.arrow(
            p[0], p[1], 0.4 * math.cos(p[2]), 0.4 * math.sin(p[2]), width=0.03, color=c, label=lab
        )
    ax1.set_aspect("equal")
    ax1.set_title("robocup-f2000-1999: 360 points, sigma 2 cm, 20 % outliers")
    ax1.legend(loc="upper left", fontsize=8)

    ext = [0, 180, -acc.k_rho * acc.d_rho, acc.k_rho * acc.d_rho]
    ax2.imshow(np.log1p(acc.votes.T), origin="lower", aspect="auto", extent=ext, cmap="Greys")
    ax2.scatter(
        np.degrees(lines.theta),
        lines.rho,
        marker="x",
        s=80,
        c="tab:red",
        label="refined maxima (scan lines)",
    )
    vis = visible_segments(loc.ref, prior[:2], 6.0)
    seen = np.unique(loc.ref.seg_line[vis])
    th, rh = predict_lines(loc.ref, prior)
    th, rh = normalize_lines(th[seen], rh[seen])
    ax2.scatter(
        np.degrees(th),
        rh,
        marker="o",
        s=80,
        facecolors="none",
        edgecolors="tab:green",
        label="reference points (map, from the prior)",
    )
    ax2.set_xlabel("theta (deg)")
    ax2.set_ylabel("rho (m)")
    ax2.set_title("Hough domain, 1 deg x 2 cm grid")
    ax2.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(OUT, dpi=90)
    print(f"wrote {OUT.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
