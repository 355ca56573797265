"""Small maps the tests build scans in (one definition each)."""

from __future__ import annotations

from fusion.types import FieldMap, Segment


def room(cupboard: bool = True) -> FieldMap:
    """An 8 m x 5 m room with a pillar (and, with ``cupboard``, a slanted cupboard): no
    symmetry, so one pose explains a scan."""
    s = [
        Segment("s", "wall", (0.0, 0.0), (8.0, 0.0)),
        Segment("e", "wall", (8.0, 0.0), (8.0, 5.0)),
        Segment("n", "wall", (8.0, 5.0), (0.0, 5.0)),
        Segment("w", "wall", (0.0, 5.0), (0.0, 0.0)),
        Segment("p1", "wall", (5.0, 2.0), (5.6, 2.0)),
        Segment("p2", "wall", (5.6, 2.0), (5.6, 2.5)),
    ]
    if cupboard:
        s.append(Segment("c", "wall", (1.0, 4.2), (2.5, 4.6)))
    return FieldMap("room", tuple(s))
