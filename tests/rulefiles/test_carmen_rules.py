"""The shipped CARMEN rules relocalize when the scans explain far less than usual on the
log (``scans-below-usual``), whatever the building's usual figure is."""

from __future__ import annotations

from paths import RULES

from fusion.types import Mode
from rules.interpreter import Interpreter
from rules.schema import Value

CARMEN = RULES / "carmen.yaml"


def decide(scans: list[tuple[float, float, float | None]]) -> list[tuple[Mode, tuple[str, ...]]]:
    """The decisions for scans ``(t, explained, explained_usual)``, the pose known."""
    it = Interpreter.from_file(CARMEN, localizers=["hough", "odometry"])
    out = []
    for t, explained, usual in scans:
        values: dict[str, Value] = {"t": t, "hough.valid": True, "estimate.lost": False,
                                    "hough.explained": explained,
                                    "hough.explained_usual": usual}
        d = it.evaluate(t, values)
        out.append((d.strategy, d.fired))
    return out


def test_far_below_usual_relocalizes_where_a_fixed_threshold_would_not() -> None:
    # a clean office (usual 0.85): 0.3 is 2 m off, though far above the fixed 15 %
    got = decide([(0.0, 0.9, 0.85), (0.5, 0.3, 0.85), (1.0, 0.3, 0.85), (1.6, 0.3, 0.85)])
    assert [m for m, _ in got[:3]] == [Mode.PASSIVE] * 3  # within a second of a good scan
    assert got[3] == (Mode.ACTIVE, ("scans-below-usual",))


def test_a_cluttered_building_that_usually_explains_little_keeps_tracking() -> None:
    # usual 0.35: 0.3 is an ordinary scan there, not a lost track
    got = decide([(0.0, 0.35, 0.35), (2.0, 0.3, 0.35), (4.0, 0.3, 0.35)])
    assert [m for m, _ in got] == [Mode.PASSIVE] * 3


def test_before_the_usual_figure_is_learned_the_fixed_threshold_stands_in() -> None:
    # 0.3 is not under the fixed 15 %; 0.1, two seconds after the last scan over it, is
    got = decide([(0.0, 0.5, None), (2.0, 0.3, None), (4.0, 0.1, None)])
    assert [m for m, _ in got[:2]] == [Mode.PASSIVE] * 2
    assert got[2] == (Mode.ACTIVE, ("scans-unexplained",))
