"""The comparison's plots (matplotlib), each drawn into Axes the caller gives, as evo does.

``plot_*`` functions draw into given :class:`matplotlib.axes.Axes` and return nothing, so
they compose into any figure; ``save_*`` functions make a figure (without pyplot: no
display, safe in workers) and write a PNG. Poses are in the ``field`` frame (metres,
radians); errors are plotted in metres and degrees.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from fusion.compare.metrics import DISPLACEMENT_KINDS, ErrorSeries, Trajectory, Truth
from fusion.types import EventRecord, FieldMap

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = [
    "MODE_COLORS",
    "plot_cdf",
    "plot_error",
    "plot_map",
    "plot_strip",
    "plot_trajectories",
    "save_cdf",
    "save_errors",
    "save_trajectories",
]

MODE_COLORS: Mapping[str, str] = {"passive": "#4c9f70", "active": "#d1495b", "hold": "#8d99ae"}
"""Colour of each mode in the strip (other modes: grey)."""

_EVENT_COLORS = {"crash": "#d1495b", "kidnap": "#7b2cbf", "kick_restart": "#f4a259"}


def _colors(n: int) -> list[Any]:
    from matplotlib import colormaps

    cmap = colormaps["tab10"]
    return [cmap(i % 10) for i in range(n)]


def plot_map(ax: Axes, field_map: FieldMap) -> None:
    """Draw the map's segments (walls thick dark, lines thin grey) and landmarks."""
    for seg in field_map.segments:
        wall = seg.kind == "wall"
        ax.plot([seg.start[0], seg.end[0]], [seg.start[1], seg.end[1]],
                color="#333333" if wall else "#aaaaaa", lw=2.0 if wall else 1.0,
                zorder=1, solid_capstyle="butt")
    if len(field_map.lm_position):
        ax.scatter(field_map.lm_position[:, 0], field_map.lm_position[:, 1], marker="s",
                   s=14, color="#555555", zorder=2)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


def plot_trajectories(
    ax: Axes, field_map: FieldMap | None, truth: Truth, trajectories: Mapping[str, Trajectory]
) -> None:
    """The map, the true path (black) and each policy's estimated path (``field`` frame)."""
    if field_map is not None:
        plot_map(ax, field_map)
    ax.plot(truth.pose[:, 0], truth.pose[:, 1], color="black", lw=1.4, label="ground truth",
            zorder=4)
    for color, (label, traj) in zip(_colors(len(trajectories)), trajectories.items(),
                                    strict=True):
        ax.plot(traj.pose[:, 0], traj.pose[:, 1], color=color, lw=0.9, alpha=0.85,
                label=label, zorder=3)
    if len(truth.pose):
        ax.plot(truth.pose[0, 0], truth.pose[0, 1], "o", color="black", ms=4, zorder=5)
    ax.legend(loc="upper right", fontsize="small", framealpha=0.8)


def _mark_events(ax: Axes, events: Sequence[EventRecord]) -> None:
    for ev in events:
        if ev.kind in DISPLACEMENT_KINDS:
            ax.axvline(ev.t, color=_EVENT_COLORS.get(ev.kind, "grey"), lw=0.8, ls="--")


def plot_error(
    ax: Axes, err: ErrorSeries, events: Sequence[EventRecord] = (), title: str = ""
) -> None:
    """Position error (m, left axis) and heading error (deg, right axis) over time, with
    the displacement events as dashed lines."""
    ax.plot(err.t, err.pos, color="#1f77b4", lw=0.9, label="position (m)")
    ax.set_ylabel("position error (m)", color="#1f77b4")
    ax.set_ylim(bottom=0.0)
    tw = ax.twinx()
    tw.plot(err.t, np.degrees(err.head), color="#ff7f0e", lw=0.7, alpha=0.8)
    tw.set_ylabel("heading error (deg)", color="#ff7f0e")
    tw.set_ylim(bottom=0.0)
    _mark_events(ax, events)
    if title:
        ax.set_title(title, fontsize="medium", loc="left")


def _runs(values: Sequence[str]) -> list[tuple[int, int, str]]:
    """Runs of equal values: (start index, end index exclusive, value)."""
    out: list[tuple[int, int, str]] = []
    start = 0
    for i in range(1, len(values) + 1):
        if i == len(values) or values[i] != values[start]:
            out.append((start, i, values[start]))
            start = i
    return out


def plot_strip(ax: Axes, traj: Trajectory, events: Sequence[EventRecord] = ()) -> None:
    """A strip under the error plot: the mode as a coloured band (top row), then one row
    per localizer applied (blue ticks) and per rule fired (black ticks) at the cycles
    they did."""
    t = traj.t
    if len(t) == 0:
        return
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 1.0
    applied = sorted({a for row in traj.applied for a in row})
    rules = sorted({r for row in traj.rules for r in row})
    rows = ["mode", *[f"+{a}" for a in applied], *rules]
    ypos = {name: len(rows) - 1 - i for i, name in enumerate(rows)}
    for i0, i1, mode in _runs(traj.mode):
        t1 = t[i1] if i1 < len(t) else t[-1] + dt
        ax.broken_barh([(t[i0], t1 - t[i0])], (ypos["mode"] - 0.4, 0.8),
                       color=MODE_COLORS.get(mode, "#bbbbbb"))
    for names, prefix, color in ((traj.applied, "+", "#1f77b4"), (traj.rules, "", "black")):
        for name in (applied if prefix else rules):
            hit = np.array([name in row for row in names], dtype=bool)
            if np.any(hit):
                y = ypos[f"{prefix}{name}"]
                ax.vlines(t[hit], y - 0.35, y + 0.35, color=color, lw=0.6)
    ax.set_yticks(list(ypos.values()), list(ypos.keys()), fontsize="x-small")
    ax.set_ylim(-0.6, len(rows) - 0.4)
    _mark_events(ax, events)
    modes = list(dict.fromkeys(traj.mode))
    handles = [_patch(MODE_COLORS.get(m, "#bbbbbb"), m) for m in modes]
    ax.legend(handles=handles, loc="upper right", fontsize="x-small", ncol=len(handles),
              framealpha=0.8)


def _patch(color: str, label: str) -> Any:
    from matplotlib.patches import Patch

    return Patch(color=color, label=label)


def plot_cdf(ax_pos: Axes, ax_head: Axes, errors: Mapping[str, Sequence[ErrorSeries]]) -> None:
    """Empirical CDFs of the position (m) and heading (deg) errors of each policy, over
    the matched estimates of all its series."""
    for color, (label, series) in zip(_colors(len(errors)), errors.items(), strict=True):
        pos = np.concatenate([s.pos[s.matched] for s in series]) if series else np.zeros(0)
        head = np.concatenate([s.head[s.matched] for s in series]) if series else np.zeros(0)
        for ax, v in ((ax_pos, pos), (ax_head, np.degrees(head))):
            if len(v) == 0:
                continue
            x = np.sort(v)
            y = np.arange(1, len(x) + 1) / len(x)
            ax.step(x, y, where="post", color=color, label=label)
    for ax, unit, marks in ((ax_pos, "position error (m)", (0.1, 0.2)),
                            (ax_head, "heading error (deg)", (5.0, 10.0))):
        ax.set_xscale("symlog", linthresh=marks[0])
        for m in marks:
            ax.axvline(m, color="grey", lw=0.6, ls=":")
        ax.set_xlabel(unit)
        ax.set_ylabel("fraction of cycles")
        ax.set_ylim(0.0, 1.0)
        ax.grid(True, alpha=0.3)
    ax_pos.legend(loc="lower right", fontsize="small")


# --------------------------------------------------------------------------- saving


def _figure(w: float, h: float) -> Figure:
    from matplotlib.figure import Figure

    return Figure(figsize=(w, h), dpi=100, layout="constrained")


def save_trajectories(
    path: str | Path, field_map: FieldMap | None, truth: Truth,
    trajectories: Mapping[str, Trajectory], title: str = "",
) -> Path:
    """:func:`plot_trajectories` into a PNG file; returns its path."""
    fig = _figure(8.0, 5.5)
    ax = fig.add_subplot()
    plot_trajectories(ax, field_map, truth, trajectories)
    if title:
        ax.set_title(title)
    fig.savefig(path)
    return Path(path)


def save_errors(
    path: str | Path, series: Mapping[str, tuple[ErrorSeries, Trajectory]],
    events: Sequence[EventRecord] = (), title: str = "",
) -> Path:
    """For each policy, :func:`plot_error` above its :func:`plot_strip`; one PNG."""
    n = max(len(series), 1)
    heights = []
    for _, traj in series.values():
        rows = 1 + len({a for r in traj.applied for a in r}) + len({x for r in traj.rules
                                                                    for x in r})
        heights += [3.0, 0.35 * rows + 0.4]
    fig = _figure(10.0, 0.6 + sum(heights) * 0.75)
    axes = fig.subplots(2 * n, 1, sharex=True, height_ratios=heights or [1, 1])
    axes = np.atleast_1d(axes)
    for k, (label, (err, traj)) in enumerate(series.items()):
        plot_error(axes[2 * k], err, events, title=label)
        plot_strip(axes[2 * k + 1], traj, events)
    axes[-1].set_xlabel("time (s)")
    if title:
        fig.suptitle(title)
    fig.savefig(path)
    return Path(path)


def save_cdf(path: str | Path, errors: Mapping[str, Sequence[ErrorSeries]],
             title: str = "") -> Path:
    """:func:`plot_cdf` (position and heading side by side) into a PNG file."""
    fig = _figure(10.0, 4.0)
    ax_pos, ax_head = fig.subplots(1, 2)
    plot_cdf(ax_pos, ax_head, errors)
    if title:
        fig.suptitle(title)
    fig.savefig(path)
    return Path(path)
