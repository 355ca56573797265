"""The calibration report: one PNG per figure (its residuals against the fitted model) and
a ``report.md`` table of every figure beside the base robot file's value."""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from fusion.calibrate.figures import Curve, Figure, Histogram

__all__ = ["plot_name", "summary", "write_report"]


def plot_name(fig: Figure) -> str:
    """The PNG file name of a figure: its name with every run of other characters than
    letters, digits, ``.``, ``_`` and ``-`` made one ``_``."""
    return re.sub(r"[^A-Za-z0-9._-]+", "_", fig.name).strip("_") + ".png"


def _draw(fig: Figure, path: Path) -> None:
    from matplotlib.figure import Figure as MplFigure

    plot = fig.plot
    # fixed margins: a layout engine would lay the figure out on every draw, at twice the
    # cost of the drawing, for plots whose labels always have the same size
    canvas = MplFigure(figsize=(6.0, 4.0), dpi=90)
    canvas.subplots_adjust(left=0.13, right=0.97, bottom=0.13, top=0.91)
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


def summary(figures: Sequence[Figure], cycles: int, source: str, robot_out: str) -> str:
    """The command's one summary line: what was written, and which figures kept the base's
    value, and why."""
    keyed = [f for f in figures if f.key]
    kept = [f for f in keyed if not f.identified and f.base is not None]
    others = [f for f in figures if not f.key and not f.identified]
    line = (f"fusion calibrate: {len(keyed)} robot-file figures and "
            f"{len(figures) - len(keyed)} others from {source} ({cycles} cycles) -> {robot_out}")
    if kept:
        line += (f"; {len(kept)} kept at the base's value, not identifiable from {source}: "
                 + "; ".join(f"{f.name}: {f.not_identifiable}" for f in kept))
    else:
        line += "; every robot-file figure identified"
    if others:
        line += (f"; {len(others)} others not identifiable (comments): "
                 + ", ".join(f.name for f in others))
    return line


def _written(f: Figure) -> str:
    """What the robot file holds: the estimate, the base's value, or (a figure without a
    key) a comment."""
    if not f.key:
        return "comment" if f.identified else "comment: not identifiable"
    if f.identified:
        return "estimate"
    return f"base ({f.written:.4g}): not identifiable" if f.base is not None else "estimate"


def write_report(folder: str | Path, figures: Sequence[Figure], base: Mapping[str, str],
                 source: str, robot_out: str) -> Path:
    """Write ``report.md`` and the plots into ``folder`` (created); returns the report.

    The table says, per figure, what the robot file holds; a section lists the figures
    the log does not identify and why.

    ``base`` maps a figure's name to the base robot file's value, as text.
    """
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    rows = ["| figure | calibrated | base file | written | method | readings | plot |",
            "|---|---|---|---|---|---|---|"]
    for f in figures:
        png = ""
        if f.plot is not None:
            png = plot_name(f)
            _draw(f, out / png)
            png = f"[{png}]({png})"
        rows.append(f"| `{f.name}` | {f.text()} | {base.get(f.name, '')} | {_written(f)} | "
                    f"{f.method} | {f.samples} | {png} |")
    flagged = [f for f in figures if not f.identified]
    why = [f"- `{f.name}`: {'base value kept' if f.key and f.base is not None else 'no value'}"
           f"; {f.not_identifiable}" for f in flagged]
    text = "\n".join([
        f"# Calibration of {source}", "",
        f"Robot file written: `{robot_out}`. Uncertainties are one standard deviation.", "",
        *rows, "",
        f"## Not identifiable from the log ({len(flagged)} figures)", "",
        *(why or ["None: the log determines every figure."]), ""])
    report = out / "report.md"
    report.write_text(text, encoding="utf-8")
    return report
