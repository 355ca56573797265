"""``fusion warmup`` (run by ``make install``) names only set-ups that exist and load, and
warms each of them."""

from __future__ import annotations

from pathlib import Path

import pytest

from fusion.commands.warmup import REPO, WARMUP_SETUPS, warm_up
from fusion.maps import load_map
from fusion.policies import make_policy
from fusion.robot import load_robot


@pytest.mark.parametrize("setup", WARMUP_SETUPS,
                         ids=lambda s: f"{Path(s[0]).stem}-{Path(s[1]).stem}")
def test_every_warmup_setup_loads(setup: tuple[str, str, str | None]) -> None:
    map_path, rules, robot = setup
    policy = make_policy(str(REPO / rules), load_map(REPO / map_path),
                         load_robot(REPO / robot) if robot is not None else None)
    assert callable(getattr(policy, "warmup", None))


def test_warm_up_warms_every_setup() -> None:
    assert warm_up(WARMUP_SETUPS[1:]) == len(WARMUP_SETUPS) - 1


PASSES_PROBE = """
import json
import numba
from fusion.commands.warmup import WARMUP_SETUPS, compile_lines, compile_passes, warm_up
from localizers.hough import _kernels as hk
from localizers.hough import _track_kernels as tk
from localizers.hough import _point_kernels as pk
from localizers.hough import _score_kernels as sk

def signatures():
    return {f"{m.__name__}.{n}": len(f.signatures) for m in (hk, tk, pk, sk) for n in dir(m)
            if isinstance(f := getattr(m, n), numba.core.registry.CPUDispatcher)
            and f.signatures}

done = compile_passes(WARMUP_SETUPS[-1])
passes = signatures()
compile_lines(WARMUP_SETUPS[-1])
halves = signatures()
warm_up(parallel=False)
warm = signatures()

# global matching's scoring on a map of many segments, as a user's building gives it
import numpy as np
from fusion.types import FieldMap, Segment
from localizers.hough.refmap import build_reference
from localizers.hough.scoring import SCORE_GRID_SEGMENTS, coarse_scores_at, near_grid, score_poses
segs = tuple(Segment(f"s{i}", "wall", (0.3 * i, 0.0), (0.3 * i + 0.25, 0.0))
             for i in range(SCORE_GRID_SEGMENTS + 10))
ref = build_reference(FieldMap("row", segs))
pts = np.random.default_rng(1).uniform(-2.0, 2.0, (40, 2))
poses = np.array([[1.0, 1.0, 0.0], [2.0, -1.0, 1.0]])
for p in (pts, pts[::2]):
    score_poses(ref, p, poses, 0.06)
    coarse_scores_at(ref, poses, p, 0.15, near_grid(ref, 0.15))
print(json.dumps({"done": done, "passes": passes, "halves": halves, "all": warm,
                  "big": signatures()}))
"""


def test_the_second_process_compiles_the_passes_as_the_tracking_kernel_calls_them(
    tmp_path: Path,
) -> None:
    """:func:`compile_passes` loads the passes' kernels (not the line kernel) with the
    types the fused tracking kernel gives them: the warm-up after it adds no second
    signature to any of them. A fresh interpreter: in this one other tests have called
    the kernels already."""
    import json
    import subprocess
    import sys

    script = tmp_path / "probe.py"
    script.write_text(PASSES_PROBE)
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                         check=True, cwd=REPO, timeout=600)
    probe = json.loads(out.stdout)
    assert probe["done"] == 1
    passes = probe["passes"]
    assert "localizers.hough._track_kernels.track_kernel" in passes
    assert "localizers.hough._kernels.lines_kernel" not in passes
    # the point refinement is the first process's, beside the line kernel: the passes
    # are the larger half
    assert "localizers.hough._point_kernels.refine_kernel" not in passes
    # the first process's half: the line kernel, with the types tracking gives it
    assert "localizers.hough._kernels.lines_kernel" in probe["halves"]
    assert "localizers.hough._point_kernels.refine_kernel" in probe["halves"]
    # the range noise's learning too: nothing is left for the end of the warm-up
    assert "localizers.hough._point_kernels.scale_fit_kernel" in probe["halves"]
    assert "localizers.hough._point_kernels.bins_kernel" in probe["halves"]
    assert {n: k for n, k in probe["all"].items() if k != 1} == {}
    # the scoring of maps of many segments is warmed too, though the shipped maps are
    # small: scoring a user's building afterwards compiles nothing
    assert "localizers.hough._score_kernels.score_kernel" in probe["all"]
    assert "localizers.hough._score_kernels.coarse_kernel" in probe["all"]
    assert probe["big"] == probe["all"]
