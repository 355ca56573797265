"""A PNG of a built map: its segments over the grid, with the trajectory."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fusion.mapbuild.builder import BuildResult
from fusion.types import (
    FloatArray,
)

__all__ = ["save_preview"]


def save_preview(result: BuildResult, path: str | Path, title: str | None = None,
                 trajectory: FloatArray | None = None, dpi: int = 110) -> None:
    """Write a PNG of the segments (red; orange where ``see_through``) over the grid (grey),
    with the trajectory (blue).

    Parameters
    ----------
    result : BuildResult
    path : str or Path
        The PNG to write.
    title : str or None
    trajectory : ndarray, shape (K, 3), or None
        Poses to draw (``field`` frame); default: ``result.trajectory``.
    dpi : int
        Resolution of the 10-inch-wide figure.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection

    g = result.grid
    traj = result.trajectory if trajectory is None else trajectory
    x0, x1, y0, y1 = g.extent()
    aspect = (y1 - y0) / max(x1 - x0, 1e-9)
    fig, ax = plt.subplots(figsize=(10, max(3.0, min(14.0, 10 * aspect))), dpi=dpi)
    shown = np.log1p(g.counts) if g.counts.max(initial=0.0) > 1.0 else g.counts
    ax.imshow(shown, origin="lower", extent=(x0, x1, y0, y1), cmap="Greys",
              interpolation="nearest", alpha=0.8)
    if len(traj):
        ax.plot(traj[:, 0], traj[:, 1], "-", color="tab:blue", lw=0.8, label="trajectory")
    fm = result.field_map
    lines = np.stack([fm.seg_start, fm.seg_end], axis=1)  # (M, 2, 2)
    seen = fm.seg_is_wall & ~fm.seg_blocks_sight
    for part, colour, label in ((~seen, "tab:red", "segments"),
                                (seen, "tab:orange", "seen through")):
        if part.any():
            ax.add_collection(LineCollection(list(lines[part]), colors=colour, linewidths=1.4,
                                             label=label))
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    cov = result.coverage
    ax.set_title(title or f"{fm.name}: {len(fm.segments)} segments" + (
        "" if cov is None else f", coverage {100.0 * cov.fraction:.1f} %"))
    if len(traj) or len(fm.segments):
        ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(str(path))
    plt.close(fig)
