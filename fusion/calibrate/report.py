"""The calibration report: one PNG per figure (its residuals against the fitted model) and
a ``report.md`` table of every figure beside the base robot file's value."""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from fusion.calibrate.figures import Curve, Figure, Histogram

__all__ = ["plot_name", "write_report"]


def plot_name(fig: Figure) -> str:
    """The PNG file name of a figure: its name with every run of other characters than
    letters, digits, ``.``, ``_`` and ``-`` made one ``_``."""
    return re.sub(r"[^A-Za-z0-9._-]+", "_", fig.name).strip("_") + ".png"


def _draw(fig: Figure, path: Path) -> None:
    from matplotlib.figure import Figure as MplFigure

    plot = fig.plot
    canvas = MplFigure(figsize=(6.0, 4.0), dpi=90, layout="constrained")
    ax = canvas.add_subplot()
    if isinstance(plot, Histogram):
        v = plot.values[np.isfinite(plot.values)]
        sigma = plot.sigma if plot.sigma > 0.0 else max(float(np.std(v)) if len(v) else 0.0,
                                                        1e-9)
        lo, hi = plot.mean - 5 * sigma, plot.mean + 5 * sigma
        inside = v[(v >= lo) & (v <= hi)]
        if len(inside):
            ax.hist(inside, bins=50, range=(lo, hi), density=True, color="#8fb3d9",
                    label=f"residuals ({len(inside)} of {len(v)} within 5 sigma)")
        x = np.linspace(lo, hi, 300)
        pdf = np.exp(-0.5 * ((x - plot.mean) / sigma) ** 2) / (sigma * math.sqrt(2 * math.pi))
        # the histogram holds only the residuals within 5 sigma: scale the model alike
        ax.plot(x, pdf * (len(inside) / max(len(v), 1)), color="#c0392b",
                label=f"fitted model N({plot.mean:.3g}, {sigma:.3g}^2)")
        ax.set_xlabel(f"residual, {plot.unit}")
        ax.set_ylabel("density")
    elif isinstance(plot, Curve):
        ax.scatter(plot.x, plot.y, s=4, alpha=0.4, color="#2c7fb8", label="readings")
        ax.plot(plot.model_x, plot.model_y, color="#c0392b", label="fitted model")
        ax.set_xlabel(plot.x_label)
        ax.set_ylabel(plot.y_label)
    ax.set_title(f"{fig.name} = {fig.text()}", fontsize=9)
    ax.legend(fontsize=8)
    canvas.savefig(path)


def write_report(folder: str | Path, figures: Sequence[Figure], base: Mapping[str, str],
                 source: str, robot_out: str) -> Path:
    """Write ``report.md`` and the plots into ``folder`` (created); returns the report.

    ``base`` maps a figure's name to the base robot file's value, as text.
    """
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    rows = ["| figure | calibrated | base file | method | readings | plot |",
            "|---|---|---|---|---|---|"]
    for f in figures:
        png = ""
        if f.plot is not None:
            png = plot_name(f)
            _draw(f, out / png)
            png = f"[{png}]({png})"
        rows.append(f"| `{f.name}` | {f.text()} | {base.get(f.name, '')} | {f.method} | "
                    f"{f.samples} | {png} |")
    text = "\n".join([
        f"# Calibration of {source}", "",
        f"Robot file written: `{robot_out}`. Uncertainties are one standard deviation.", "",
        *rows, ""])
    report = out / "report.md"
    report.write_text(text, encoding="utf-8")
    return report
