"""Segment maps from a synthetic log and from a synthetic map_server grid with known walls."""

from __future__ import annotations

import argparse
import math
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from paths import TEST_DATA

from fusion.commands import importcmd, mapcmd
from fusion.errors import InputError
from fusion.geometry import transform_points
from fusion.logio import LogWriter, read_records
from fusion.mapbuild import (
    BuildResult,
    ExtractParams,
    Grid,
    build_map,
    build_map_from_log,
    extract_segments,
    import_grid,
    merge_collinear,
    read_image,
    save_preview,
)
from fusion.mapbuild.coverage import coverage, distance_to_segments, scan_coverage
from fusion.maps import load_map
from fusion.types import GroundTruthRecord, OdometryRecord, Pose, RangePointsRecord, Record

# A 10 x 6 m room with a door (1 m gap) in its top wall and a slanted inner wall.
WALLS = np.array([
    [0.0, 0.0, 10.0, 0.0],
    [10.0, 0.0, 10.0, 6.0],
    [10.0, 6.0, 6.0, 6.0],
    [5.0, 6.0, 0.0, 6.0],
    [0.0, 6.0, 0.0, 0.0],
    [3.0, 1.5, 5.5, 3.0],  # about 30.96 deg
])


def _match(true: np.ndarray, found: np.ndarray) -> tuple[float, float]:
    """Recall of the true segments and mean end-point error of the matched ones (m)."""
    hits, errs = 0, []
    for s in true:
        best = math.inf
        for f in found:
            e = max(
                min(np.hypot(*(f[0:2] - s[0:2])), np.hypot(*(f[2:4] - s[0:2]))),
                min(np.hypot(*(f[0:2] - s[2:4])), np.hypot(*(f[2:4] - s[2:4]))),
            )
            best = min(best, e)
        if best <= 0.15:
            hits += 1
            errs.append(best)
    return hits / len(true), float(np.mean(errs)) if errs else math.inf


def _raycast(pose: np.ndarray, walls: np.ndarray, n: int = 360) -> np.ndarray:
    """Points where n beams over 360 deg first hit a wall, robot frame."""
    ang = pose[2] + np.linspace(-math.pi, math.pi, n, endpoint=False)
    d = np.column_stack([np.cos(ang), np.sin(ang)])
    a, b = walls[:, 0:2], walls[:, 2:4]
    e = b - a
    denom = d[:, None, 0] * e[None, :, 1] - d[:, None, 1] * e[None, :, 0]
    w = a[None, :, :] - pose[None, None, 0:2]
    with np.errstate(divide="ignore", invalid="ignore"):
        r = (w[..., 0] * e[None, :, 1] - w[..., 1] * e[None, :, 0]) / denom
        s = (w[..., 0] * d[:, None, 1] - w[..., 1] * d[:, None, 0]) / denom
    ok = (r > 0) & (s >= 0) & (s <= 1) & np.isfinite(r)
    r = np.where(ok, r, np.inf).min(axis=1)
    keep = np.isfinite(r)
    world = pose[None, 0:2] + r[keep, None] * d[keep]
    c, si = math.cos(pose[2]), math.sin(pose[2])
    rel = world - pose[0:2]
    return np.column_stack([c * rel[:, 0] + si * rel[:, 1], -si * rel[:, 0] + c * rel[:, 1]])


def _synthetic_log(noise: float = 0.01, seed: int = 0) -> list[Record]:
    rng = np.random.default_rng(seed)
    recs: list[Record] = []
    for k in range(60):
        t = 0.1 * k
        pose = np.array([1.0 + 7.5 * k / 59, 0.8 + 0.6 * math.sin(k / 9), 0.3 * k])
        pts = _raycast(pose, WALLS)
        pts = pts + rng.normal(0.0, noise, pts.shape)
        recs.append(OdometryRecord(t=t, pose=Pose(0, 0, 0)))
        recs.append(RangePointsRecord(t=t, points=pts))
        recs.append(GroundTruthRecord(t=t, pose=Pose.from_array(pose)))
    return recs


def test_build_from_synthetic_log_recovers_the_walls() -> None:
    res = build_map(_synthetic_log(), name="room", min_hits=3)
    found = np.column_stack([res.field_map.seg_start, res.field_map.seg_end])
    recall, err = _match(WALLS, found)
    assert recall == 1.0
    assert err < 0.06
    assert len(found) <= len(WALLS) + 1  # merged: no pile of fragments
    assert res.scans_used == 60
    assert res.scans_without_pose == 0
    assert all(s.kind == "wall" for s in res.field_map.segments)


def test_door_gap_is_kept() -> None:
    res = build_map(_synthetic_log(), min_hits=3)
    top = [s for s in res.field_map.segments if abs(s.start[1] - 6.0) < 0.1
           and abs(s.end[1] - 6.0) < 0.1]
    assert len(top) == 2
    xs = sorted(round(x, 1) for s in top for x in (s.start[0], s.end[0]))
    assert xs[1] == pytest.approx(5.0, abs=0.1)
    assert xs[2] == pytest.approx(6.0, abs=0.1)


def test_scans_without_a_pose_are_counted() -> None:
    recs = _synthetic_log()
    recs.append(RangePointsRecord(t=100.0, points=np.array([[1.0, 0.0]])))
    res = build_map(recs, min_hits=3)
    assert res.scans_without_pose == 1
    with pytest.raises(ValueError, match=r"^no scan could be placed: the log needs "
                       r"range_points and ground_truth records at the same times \(1 scans"):
        build_map([RangePointsRecord(t=1.0, points=np.array([[1.0, 0.0]]))])


def _rasterize(walls: np.ndarray, res: float, shape: tuple[int, int],
               origin: tuple[float, float, float]) -> np.ndarray:
    """Occupied cells (row 0 at the bottom) under walls given in the field frame."""
    occ = np.zeros(shape, dtype=bool)
    inv_c, inv_s = math.cos(-origin[2]), math.sin(-origin[2])
    for w in walls:
        n = int(np.hypot(w[2] - w[0], w[3] - w[1]) / (res / 4)) + 1
        p = np.column_stack([np.linspace(w[0], w[2], n), np.linspace(w[1], w[3], n)])
        q = p - np.array(origin[0:2])
        local = np.column_stack([inv_c * q[:, 0] - inv_s * q[:, 1],
                                 inv_s * q[:, 0] + inv_c * q[:, 1]])
        ij = np.floor(local / res).astype(int)
        occ[ij[:, 1], ij[:, 0]] = True
    return occ


def _write_grid(tmp: Path, origin: tuple[float, float, float], *, fmt: str = "P5",
                extra: str = "", negate: int = 0) -> Path:
    res = 0.05
    occ = _rasterize(WALLS, res, (160, 260), origin)
    img = np.where(occ, 0, 254).astype(np.uint8)  # black = occupied
    if negate:
        img = 255 - img
    img = np.flipud(img)  # row 0 at the top, as an image
    h, w = img.shape
    if fmt == "P5":
        (tmp / "room.pgm").write_bytes(b"P5\n# made by a test\n%d %d\n255\n" % (w, h)
                                       + img.tobytes())
        name = "room.pgm"
    elif fmt == "P2":
        body = "\n".join(" ".join(str(v) for v in row) for row in img)
        (tmp / "room.pgm").write_text(f"P2\n{w} {h}\n255\n{body}\n")
        name = "room.pgm"
    else:
        import matplotlib.image as mpimg

        mpimg.imsave(str(tmp / "room.png"), img, cmap="gray", vmin=0, vmax=255)
        name = "room.png"
    y = tmp / "room.yaml"
    y.write_text(
        f"image: {name}\nresolution: 0.05\norigin: [{origin[0]}, {origin[1]}, {origin[2]}]\n"
        f"negate: {negate}\noccupied_thresh: 0.65\nfree_thresh: 0.196\n{extra}"
    )
    return y


@pytest.mark.parametrize(
    ("fmt", "origin", "negate"),
    [("P5", (-1.0, -1.5, 0.0), 0), ("P2", (-2.0, -1.0, 0.0), 1),
     ("png", (-1.0, -1.5, 0.0), 0), ("P5", (-0.5, -2.0, 0.1), 0)],
)
def test_import_grid_recovers_the_walls(tmp_path: Path, fmt: str,
                                        origin: tuple[float, float, float], negate: int) -> None:
    y = _write_grid(tmp_path, origin, fmt=fmt, negate=negate)
    res = import_grid(y)
    found = np.column_stack([res.field_map.seg_start, res.field_map.seg_end])
    recall, err = _match(WALLS, found)
    assert recall == 1.0
    assert err < 0.06
    assert len(found) == len(WALLS)


def test_grid_yaml_errors_are_located(tmp_path: Path) -> None:
    y = _write_grid(tmp_path, (0.0, 0.0, 0.0))
    text = y.read_text()
    bad = tmp_path / "bad.yaml"
    bad.write_text(text.replace("resolution: 0.05\n", ""))
    with pytest.raises(InputError) as err:
        import_grid(bad)
    assert str(err.value) == f"{bad}:1:1: resolution: missing key"
    bad.write_text(text + "colour: blue\n")
    with pytest.raises(InputError) as err:
        import_grid(bad)
    assert str(err.value) == f"{bad}:7:1: colour: unknown key"
    bad.write_text(text.replace("negate: 0", "negate: 2"))
    with pytest.raises(InputError) as err:
        import_grid(bad)
    assert str(err.value) == f"{bad}:4:1: negate: Input should be 0 or 1, got 2"
    bad.write_text(text.replace("room.pgm", "nope.pgm"))
    with pytest.raises(InputError) as err:
        import_grid(bad)
    assert str(err.value) == f"{bad}:1:1: image: no such image file: {tmp_path / 'nope.pgm'}"


def test_truncated_pgm(tmp_path: Path) -> None:
    p = tmp_path / "cut.pgm"
    p.write_bytes(b"P5\n10 10\n255\n" + bytes(50))
    with pytest.raises(InputError) as err:
        read_image(p)
    assert str(err.value) == f"{p}:0:0: (file): PGM holds fewer than 10 x 10 pixels"


def test_merge_collinear() -> None:
    a = np.array([[0.0, 0.0, 2.0, 0.0], [2.2, 0.01, 4.0, 0.0]])
    m = merge_collinear(a, 3.0, 0.1, 0.3)
    assert m.shape == (1, 4)
    assert sorted([m[0, 0], m[0, 2]]) == pytest.approx([0.0, 4.0], abs=0.01)
    far = np.array([[0.0, 0.0, 2.0, 0.0], [2.5, 0.0, 4.0, 0.0]])  # gap 0.5 > 0.3: a door
    assert merge_collinear(far, 3.0, 0.1, 0.3).shape == (2, 4)
    parallel = np.array([[0.0, 0.0, 2.0, 0.0], [0.0, 0.3, 2.0, 0.3]])
    assert merge_collinear(parallel, 3.0, 0.1, 0.3).shape == (2, 4)
    crossing = np.array([[0.0, 0.0, 2.0, 0.0], [1.0, -1.0, 1.0, 1.0]])
    assert merge_collinear(crossing, 3.0, 0.1, 0.3).shape == (2, 4)
    reversed_ = np.array([[0.0, 0.0, 2.0, 0.0], [3.0, 0.0, 1.5, 0.0]])  # overlapping
    assert merge_collinear(reversed_, 3.0, 0.1, 0.3).shape == (1, 4)


def test_short_and_sparse_are_dropped() -> None:
    occ = np.zeros((40, 80), dtype=bool)
    occ[10, 5:13] = True  # 0.4 m: shorter than min_length
    occ[30, 5:75:4] = True  # dotted: gaps of 0.15 m, fill 25 %
    grid = Grid(occ, 0.05, (0.0, 0.0, 0.0), occ.astype(float))
    assert extract_segments(grid, ExtractParams()).shape == (0, 4)
    occ[20, 5:75] = True  # a 3.5 m wall
    segs = extract_segments(Grid(occ, 0.05, (0.0, 0.0, 0.0), occ.astype(float)))
    assert segs.shape == (1, 4)
    assert abs(segs[0, 2] - segs[0, 0]) == pytest.approx(3.5, abs=0.06)
    assert segs[0, 1] == pytest.approx(1.025, abs=0.01)


def test_extraction_frame_follows_the_origin_pose() -> None:
    occ = np.zeros((40, 80), dtype=bool)
    occ[20, 5:75] = True
    o = (1.0, 2.0, math.pi / 2)
    segs = extract_segments(Grid(occ, 0.05, o, occ.astype(float)))
    local = extract_segments(Grid(occ, 0.05, (0.0, 0.0, 0.0), occ.astype(float)))
    np.testing.assert_allclose(segs[0, 0:2], transform_points(np.array(o), local[:, 0:2])[0],
                               atol=1e-9)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="fusion")
    sub = p.add_subparsers(dest="command")
    importcmd.register(sub)
    mapcmd.register(sub)
    return p


def test_map_build_command_writes_map_and_preview(tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    log = tmp_path / "room.jsonl"
    with LogWriter(log) as w:
        for r in _synthetic_log():
            w.write(r)
    out = tmp_path / "room.yaml"
    args = _parser().parse_args(["map", "build", "--log", str(log), "--out", str(out),
                                 "--min-hits", "3"])
    assert args.run(args) == 0
    m = load_map(out)
    assert len(m.segments) >= len(WALLS)
    assert (tmp_path / "room.png").stat().st_size > 1000
    err = capsys.readouterr().err
    head = f"{out}: {len(m.segments)} segments from 60 scans (0 without a pose); coverage "
    assert err.startswith(head)
    assert err.endswith(f"; preview {tmp_path / 'room.png'}\n")
    cov = re.search(r"coverage ([0-9.]+) % of ([0-9]+) points within 20 m lie within 5 cm of "
                    r"a segment \(([0-9.]+) % of all points\); wall tolerance ([0-9.]+) cm", err)
    assert cov is not None, err
    assert float(cov[1]) >= 95.0  # 1-cm noise: nearly every point on a wall
    assert int(cov[2]) > 10000
    assert 1.0 <= float(cov[4]) <= 5.0  # 2.5 sigma of the 1-cm noise, about


def test_map_build_from_a_log_without_truth(tmp_path: Path) -> None:
    log = tmp_path / "nogt.jsonl"
    with LogWriter(log) as w:
        for r in _synthetic_log():
            if not isinstance(r, GroundTruthRecord):
                w.write(r)
    with pytest.raises(InputError) as err:
        build_map_from_log(log)
    assert str(err.value) == (
        f"{log}:0:0: (file): no scan could be placed: the log needs range_points and "
        "ground_truth records at the same times (60 scans had no ground_truth pose near them)"
    )


def test_import_grid_command(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    y = _write_grid(tmp_path, (-1.0, -1.5, 0.0))
    out = tmp_path / "map.yaml"
    args = _parser().parse_args(["map", "import-grid", str(y), "--out", str(out),
                                 "--no-preview"])
    assert args.run(args) == 0
    assert len(load_map(out).segments) == len(WALLS)
    assert capsys.readouterr().err.startswith(f"{out}: 6 segments from ")


def test_import_carmen_command(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    src = TEST_DATA / "carmen" / "freiburg-079-head.log"
    out = tmp_path / "f.jsonl"
    args = _parser().parse_args(["import", "carmen", str(src), "--out", str(out),
                                 "--poses-are-truth", "--synthetic-odometry", "5"])
    assert args.run(args) == 0
    recs = list(read_records(out))
    assert [r.type for r in recs[:4]] == ["context", "odometry", "range_points", "ground_truth"]
    assert len(recs) == 10
    err = capsys.readouterr().err
    assert err.startswith(f"{src}: read 19 lines; wrote 1 context, 3 ground_truth, "
                          "3 odometry, 3 range_points; skipped 0 malformed")


def test_preview_of_an_empty_map(tmp_path: Path) -> None:
    res = build_map(_synthetic_log(), min_hits=3)
    save_preview(res, tmp_path / "p.png", title="t")
    assert (tmp_path / "p.png").read_bytes()[:4] == b"\x89PNG"


def _wall_hits(y: float, rng: np.random.Generator, n: int = 4000,
               sigma: float = 0.01) -> np.ndarray:
    """Hits on the wall ``y = const`` for x in [1, 6] m, with ``sigma`` noise across it."""
    x = rng.uniform(1.0, 6.0, n)
    return np.column_stack([x, y + sigma * rng.standard_normal(n)])


@pytest.mark.parametrize("y", [2.013, 2.025, 2.037, 2.049])
def test_wall_between_cell_centres_is_fitted_to_the_hits(y: float) -> None:
    """A wall crossing cells off their centres, its hits spilling into the next row: the
    segment lies on the hits (within 3 mm), not on the cell centres (up to 2.5 cm off)."""
    from fusion.mapbuild import accumulate

    pts = _wall_hits(y, np.random.default_rng(3))
    grid = accumulate(pts, 0.05, 10)
    segs = extract_segments(grid)
    assert len(segs) == 1
    s = segs[0]
    assert abs(s[1] - y) < 0.003
    assert abs(s[3] - y) < 0.003
    # parallel to the wall (either direction)
    assert abs(math.remainder(math.atan2(s[3] - s[1], s[2] - s[0]), math.pi)) < math.radians(0.2)


def test_cells_are_indexed_by_their_corner_and_located_by_their_centre() -> None:
    from fusion.mapbuild import accumulate

    pts = np.array([[0.0, 0.0], [0.049, 0.0], [0.051, 0.099]])
    g = accumulate(pts, 0.05, 1, margin=0.0)
    # cell (i, j) covers [j res, (j+1) res) x [i res, (i+1) res) from the origin
    assert g.origin[:2] == (0.0, 0.0)
    assert g.counts[0, 0] == 2
    assert g.counts[1, 1] == 1
    np.testing.assert_allclose(g.cell_centres(), [[0.025, 0.025], [0.075, 0.075]])
    c, w = g.cell_points()
    np.testing.assert_allclose(c, [[0.0245, 0.0], [0.051, 0.099]])
    np.testing.assert_allclose(w, [2.0, 1.0])
    # an image grid has no hits: its cells are their centres, weight 1
    img = Grid(g.occupied, 0.05, (0.0, 0.0, 0.0), g.occupied.astype(float))
    c2, w2 = img.cell_points()
    np.testing.assert_allclose(c2, g.cell_centres())
    np.testing.assert_allclose(w2, [1.0, 1.0])


def test_refit_moves_a_segment_onto_its_points_and_keeps_its_extent() -> None:
    from fusion.mapbuild import refit_segments

    rng = np.random.default_rng(5)
    pts = _wall_hits(1.0, rng, 2000, 0.005)
    # 2 cm off and turned by 0.3 deg, 1..6 m long
    a = math.radians(0.3)
    seg = np.array([[1.0, 1.02, 1.0 + 5 * math.cos(a), 1.02 + 5 * math.sin(a)]])
    out = refit_segments(seg, pts, np.ones(len(pts)), 0.06)[0]
    assert abs(out[1] - 1.0) < 0.002
    assert abs(out[3] - 1.0) < 0.002
    assert math.hypot(out[2] - out[0], out[3] - out[1]) == pytest.approx(5.0, abs=1e-9)
    # too few points near it: left as it was
    lone = np.array([[20.0, 20.0, 21.0, 20.0]])
    np.testing.assert_array_equal(refit_segments(lone, pts, np.ones(len(pts)), 0.06), lone)


def _arm(rng: np.random.Generator, x0: float, x1: float, y0: float, deg: float,
         n: int = 6000) -> np.ndarray:
    """Hits on a straight wall from ``(x0, y0)`` at ``deg`` degrees until ``x = x1``."""
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    t = rng.uniform(0.0, (x1 - x0) / c, n)
    return np.column_stack([x0 + t * c, y0 + t * s]) + 0.008 * rng.standard_normal((n, 2))


def _directions(segs: np.ndarray) -> list[float]:
    """Directions of segments in degrees, modulo 180, in [-90, 90)."""
    return [math.degrees(math.remainder(math.atan2(s[3] - s[1], s[2] - s[0]), math.pi))
            for s in segs]


@pytest.mark.parametrize(("step", "bend"), [(0.08, 0.0), (0.0, 2.5)])
def test_a_stepped_or_bent_wall_is_split_into_straight_pieces(step: float, bend: float) -> None:
    """Two 4-m walls a step of 8 cm apart, or bent by 2.5 deg, are within the merge limits:
    merged, they give one segment on neither (0.85 or 1.3 deg off both); with ``max_bend``
    the segment is cut where the walls meet and each piece lies on its own wall."""
    from fusion.mapbuild import accumulate

    rng = np.random.default_rng(4)
    pts = np.vstack([_arm(rng, 1.0, 5.0, 1.0, 0.0), _arm(rng, 5.0, 9.0, 1.0 + step, bend)])
    grid = accumulate(pts, 0.05, 10)
    merged = extract_segments(grid)
    assert len(merged) == 1
    assert min(abs(_directions(merged)[0]), abs(_directions(merged)[0] - bend)) > 0.5
    segs = extract_segments(grid, ExtractParams(max_bend=0.03))
    assert len(segs) == 2
    segs = segs[np.argsort(np.minimum(segs[:, 0], segs[:, 2]))]
    d = _directions(segs)
    assert abs(d[0]) < 0.2
    assert abs(d[1] - bend) < 0.2
    # the cut is where the walls meet, each piece on its own wall's cells
    assert max(segs[0, 0], segs[0, 2]) == pytest.approx(5.0, abs=0.1)
    assert min(segs[1, 0], segs[1, 2]) == pytest.approx(5.0, abs=0.1)
    assert segs[0, 1] == pytest.approx(1.0, abs=0.01)
    assert segs[1, 3 if segs[1, 2] > segs[1, 0] else 1] == pytest.approx(
        1.0 + step + 4.0 * math.tan(math.radians(bend)), abs=0.02)


def test_a_straight_wall_is_not_split() -> None:
    from fusion.mapbuild import accumulate, split_bent

    rng = np.random.default_rng(6)
    pts = _arm(rng, 1.0, 9.0, 1.0, 0.7, 12000)
    grid = accumulate(pts, 0.05, 10)
    segs = extract_segments(grid, ExtractParams(max_bend=0.03))
    assert len(segs) == 1
    assert _directions(segs)[0] == pytest.approx(0.7, abs=0.1)
    # split_bent alone leaves a straight segment as it is
    p, w = grid.cell_points()
    local = np.array([[1.0, 1.0, 9.0, 1.0 + 8.0 * math.tan(math.radians(0.7))]])
    local -= np.array([grid.origin[0], grid.origin[1]] * 2)
    np.testing.assert_array_equal(split_bent(local, p, w, 0.06, 0.03, 0.5), local)


def _step_grid() -> Grid:
    """Two parallel walls 0.35 m apart (y = 1.025 for x < 3, y = 1.375 for x > 3) joined by
    their 0.35-m face at x = 3.025 (a recess's step), cells of 5 cm."""
    occ = np.zeros((60, 120), dtype=bool)
    occ[20, 10:61] = True  # y = 1.025, x 0.5 .. 3.05
    occ[27, 60:110] = True  # y = 1.375, x 3.0 .. 5.5
    occ[20:28, 60] = True  # the face, x = 3.025
    return Grid(occ, 0.05, (0.0, 0.0, 0.0), occ.astype(float))


def test_corner_step_between_offset_walls_is_added() -> None:
    def faces(segs: np.ndarray) -> np.ndarray:
        across = np.abs(segs[:, 2] - segs[:, 0]) < 0.05
        out: np.ndarray = segs[across]
        return out

    # without the step pass, the walls claim the face's cells and nothing is left of it
    assert len(faces(extract_segments(_step_grid(), ExtractParams(step_length=0.0)))) == 0
    segs = extract_segments(_step_grid())
    assert len(segs) == 3
    face = faces(segs)
    assert len(face) == 1
    ys = sorted([face[0, 1], face[0, 3]])
    # from one wall's line to the other's, at the face's cells
    assert ys == pytest.approx([1.025, 1.375], abs=0.03)
    assert face[0, 0] == pytest.approx(3.025, abs=0.02)
    assert face[0, 2] == pytest.approx(3.025, abs=0.02)


def test_corner_step_needs_walls_at_both_ends() -> None:
    occ = np.zeros((60, 120), dtype=bool)
    occ[20, 10:110] = True  # one wall, y = 1.025
    occ[21:27, 60] = True  # a stub sticking out of it (a post), free end at y = 1.3
    segs = extract_segments(Grid(occ, 0.05, (0.0, 0.0, 0.0), occ.astype(float)))
    assert len(segs) == 1


@pytest.mark.parametrize(("argv", "want"), [([], ExtractParams().step_length),
                                            (["--step-length", "0"], 0.0),
                                            (["--step-length", "0.25"], 0.25)])
def test_map_build_passes_the_step_length(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                          argv: list[str], want: float) -> None:
    seen: list[ExtractParams] = []

    def spy(*a: Any, **k: Any) -> Any:
        seen.append(k["extraction"].hough)
        return build_map_from_log(*a, **k)

    monkeypatch.setattr("fusion.commands.mapcmd.build_map_from_log", spy)
    log = tmp_path / "room.jsonl"
    with LogWriter(log) as w:
        for r in _synthetic_log():
            w.write(r)
    args = _parser().parse_args(["map", "build", "--log", str(log), "--out",
                                 str(tmp_path / "m.yaml"), "--no-preview", "--min-hits", "3",
                                 *argv])
    assert args.run(args) == 0
    assert [p.step_length for p in seen] == [want]


# --------------------------------------------------------------------------- line growing


def _sim_log(walls: np.ndarray, poses: np.ndarray, *, beams: int = 181, fov: float = math.pi,
             noise: float = 0.01, seed: int = 0, discs: np.ndarray | None = None,
             max_range: float = 50.0, t0: float = 0.0) -> list[Record]:
    """Scans of ``walls`` (and discs ``[x, y, r]``) from ``poses`` with the simulator's
    raycaster: ``beams`` beams over ``fov``, Gaussian range noise, robot frame."""
    from fusion.sim.raycast import cast_rays

    rng = np.random.default_rng(seed)
    d = np.zeros((0, 3)) if discs is None else discs
    rel = np.linspace(-fov / 2, fov / 2, beams)
    recs: list[Record] = []
    for k, pose in enumerate(poses):
        r = cast_rays(pose[0:2], pose[2] + rel, walls[:, 0:2], walls[:, 2:4], d[:, 0:2], d[:, 2])
        ok = np.isfinite(r) & (r < max_range)
        r = r[ok] + rng.normal(0.0, noise, int(ok.sum()))
        pts = np.column_stack([r * np.cos(rel[ok]), r * np.sin(rel[ok])])
        t = t0 + 0.1 * k
        recs.append(RangePointsRecord(t=t, points=pts))
        recs.append(GroundTruthRecord(t=t, pose=Pose.from_array(pose)))
    return recs


def _found(res: BuildResult) -> np.ndarray:
    out: np.ndarray = np.column_stack([res.field_map.seg_start, res.field_map.seg_end])
    return out


def _on_line(found: np.ndarray, a: np.ndarray, b: np.ndarray, off: float, deg: float
             ) -> np.ndarray:
    """The found segments lying along the wall a-b: both ends within ``off`` of its line,
    direction within ``deg``."""
    u = (b - a) / np.hypot(*(b - a))
    n = np.array([-u[1], u[0]])
    d0 = np.abs((found[:, 0:2] - a) @ n)
    d1 = np.abs((found[:, 2:4] - a) @ n)
    v = found[:, 2:4] - found[:, 0:2]
    cosang = np.abs(v @ u) / np.hypot(v[:, 0], v[:, 1])
    out: np.ndarray = found[(d0 <= off) & (d1 <= off) & (cosang >= math.cos(math.radians(deg)))]
    return out


def _length_covered(segs: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    """Length of the wall a-b that the projections of ``segs`` onto it cover, metres."""
    length = float(np.hypot(*(b - a)))
    u = (b - a) / length
    grid = np.linspace(0.0, length, 2001)
    hit = np.zeros(len(grid), dtype=bool)
    for s in segs:
        t0, t1 = sorted(((s[0:2] - a) @ u, (s[2:4] - a) @ u))
        hit |= (grid >= t0) & (grid <= t1)
    return float(hit.mean() * length)


# A 40 x 2 m corridor, closed at both ends; the robot drives along its middle.
CORRIDOR = np.array([
    [0.0, 0.0, 40.0, 0.0],
    [40.0, 0.0, 40.0, 2.0],
    [40.0, 2.0, 0.0, 2.0],
    [0.0, 2.0, 0.0, 0.0],
])


def test_a_40_m_corridor_seen_at_grazing_angles_is_two_long_walls() -> None:
    # 1-deg beams looking along the corridor (heading +x or -x, 180-deg field of view):
    # the side walls are seen at grazing angles, their hits up to 40 m away and sparse.
    x = np.linspace(1.0, 39.0, 40)
    poses = np.vstack([np.column_stack([x, np.full(40, 1.0), np.zeros(40)]),
                       np.column_stack([x[::-1], np.full(40, 1.0), np.full(40, math.pi)])])
    res = build_map(_sim_log(CORRIDOR, poses, noise=0.01), name="corridor")
    found = _found(res)
    for wall in (CORRIDOR[0], CORRIDOR[2]):
        a, b = wall[0:2], wall[2:4]
        along = _on_line(found, a, b, off=0.02, deg=0.2)
        assert _length_covered(along, a, b) >= 0.95 * 40.0  # recall of the wall's length
        longest = along[np.argmax(np.hypot(along[:, 2] - along[:, 0],
                                           along[:, 3] - along[:, 1]))]
        assert np.hypot(*(longest[2:4] - longest[0:2])) >= 30.0  # one wall, not fragments
    # the end walls too, and nothing across the corridor's inside
    for wall in (CORRIDOR[1], CORRIDOR[3]):
        assert len(_on_line(found, wall[0:2], wall[2:4], off=0.03, deg=3.0)) >= 1
    mid = (found[:, 0:2] + found[:, 2:4]) / 2
    assert np.all((mid[:, 1] < 0.1) | (mid[:, 1] > 1.9) | (mid[:, 0] < 0.1) | (mid[:, 0] > 39.9))
    assert res.coverage is not None
    assert res.coverage.fraction >= 0.97


def test_a_far_sparse_wall_is_one_segment_and_a_near_door_stays_open() -> None:
    # A wall 30 m away seen with 1-deg beams: hits 52 cm apart in one scan (a few scans,
    # a few cm apart, leave gaps of 40-50 cm); a 1-m door in a wall 2 m away.
    walls = np.array([
        [30.0, -8.0, 30.0, 8.0],          # far wall, facing the robot
        [-2.0, 2.0, 4.0, 2.0],            # near wall ...
        [5.0, 2.0, 12.0, 2.0],            # ... with a 1-m door between x = 4 and 5
    ])
    poses = np.column_stack([np.linspace(0.0, 0.1, 3), np.zeros(3), np.zeros(3)])
    res = build_map(_sim_log(walls, poses, noise=0.005), name="far")
    found = _found(res)
    far = _on_line(found, walls[0, 0:2], walls[0, 2:4], off=0.05, deg=1.0)
    assert len(far) >= 1
    assert max(np.hypot(*(s[2:4] - s[0:2])) for s in far) >= 10.0
    near = _on_line(found, np.array([-2.0, 2.0]), np.array([12.0, 2.0]), off=0.03, deg=1.0)
    xs = np.sort(np.concatenate([near[:, 0], near[:, 2]]))
    # no segment spans the door
    assert not np.any((np.minimum(near[:, 0], near[:, 2]) < 4.2)
                      & (np.maximum(near[:, 0], near[:, 2]) > 4.8)), xs


def test_a_curved_wall_becomes_a_chain_of_chords() -> None:
    # A quarter circle of radius 3 m (as 90 straight pieces, finer than the grid) seen
    # from inside; the builder's chords must stay within the tolerance of the arc.
    ang = np.linspace(0.0, math.pi / 2, 91)
    arc = np.column_stack([3 * np.cos(ang[:-1]), 3 * np.sin(ang[:-1]),
                           3 * np.cos(ang[1:]), 3 * np.sin(ang[1:])])
    k = np.arange(30)
    poses = np.column_stack([0.5 + 0.02 * k, 0.5 + 0.02 * k, np.radians(45.0) + 0.03 * k])
    res = build_map(_sim_log(arc, poses, noise=0.005, beams=361, fov=2 * math.pi),
                    name="arc")
    found = _found(res)
    assert len(found) >= 4  # chords, not one straight wall
    # every chord lies on the arc: its ends and middle within 4 cm of the circle
    for p in (found[:, 0:2], found[:, 2:4], (found[:, 0:2] + found[:, 2:4]) / 2):
        assert np.all(np.abs(np.hypot(p[:, 0], p[:, 1]) - 3.0) <= 0.04)
    # and the chords cover the arc: 90 % of its sample points within 5 cm of one
    sample = np.column_stack([3 * np.cos(ang), 3 * np.sin(ang)])
    assert coverage(sample, found, 0.05) >= 0.9


def test_clutter_is_left_out() -> None:
    # An 8 x 6 m room with chair legs (3-cm discs) and random outliers (7 a scan, between
    # 0.3 and 5 m): walls found, nothing else.
    room = np.array([[0.0, 0.0, 8.0, 0.0], [8.0, 0.0, 8.0, 6.0], [8.0, 6.0, 0.0, 6.0],
                     [0.0, 6.0, 0.0, 0.0]])
    legs = np.array([[x, y, 0.03] for x, y in ((3.0, 2.0), (3.4, 2.0), (3.0, 2.4),
                                               (3.4, 2.4), (5.5, 4.0), (5.9, 4.3))])
    k = np.arange(60)
    poses = np.column_stack([1.5 + 0.08 * k, 1.0 + 0.03 * k, 0.1 * k])
    recs: list[Record] = []
    rng = np.random.default_rng(3)
    for i in range(0, 60, 10):
        recs += _sim_log(room, poses[i:i + 10], discs=legs, beams=361, fov=2 * math.pi,
                         seed=i, t0=0.1 * i)
    noisy: list[Record] = []
    for r in recs:
        if isinstance(r, RangePointsRecord):
            junk = rng.uniform(0.3, 5.0, (7, 1)) * np.column_stack(
                [np.cos(a := rng.uniform(-math.pi, math.pi, 7)), np.sin(a)])
            r = RangePointsRecord(t=r.t, points=np.vstack([r.points, junk]))
        noisy.append(r)
    res = build_map(noisy, name="cluttered room")
    found = _found(res)
    for wall in room:
        along = _on_line(found, wall[0:2], wall[2:4], off=0.02, deg=0.5)
        assert _length_covered(along, wall[0:2], wall[2:4]) >= 0.95 * np.hypot(
            *(wall[2:4] - wall[0:2]))
    # every segment is on a wall: none at the chair legs or along chance alignments
    mid = (found[:, 0:2] + found[:, 2:4]) / 2
    inner = (mid[:, 0] > 0.2) & (mid[:, 0] < 7.8) & (mid[:, 1] > 0.2) & (mid[:, 1] < 5.8)
    assert not inner.any(), found[inner]


def test_the_tolerance_comes_from_the_walls_spread() -> None:
    walls = np.array([[0.0, 0.0, 10.0, 0.0], [10.0, 0.0, 10.0, 6.0], [10.0, 6.0, 0.0, 6.0],
                      [0.0, 6.0, 0.0, 0.0]])
    k = np.arange(40)
    poses = np.column_stack([2.0 + 0.15 * k, 2.0 + 0.05 * k, 0.2 * k])
    tols = []
    for noise in (0.012, 0.016, 0.02):
        res = build_map(_sim_log(walls, poses, noise=noise, beams=361, fov=2 * math.pi),
                        name="room")
        assert res.tolerance is not None
        tols.append(res.tolerance)
    # 2.5 sigma of the range noise (seen across the wall): 3, 4 and 5 cm
    assert tols[0] < tols[1] < tols[2]
    for tol, noise in zip(tols, (0.012, 0.016, 0.02), strict=True):
        assert tol == pytest.approx(2.5 * noise, rel=0.2)


# --------------------------------------------------------------------------- coverage


def _random_scene(seed: int) -> tuple[np.ndarray, np.ndarray]:
    """1-7 random segments (M, 4) in a 6 m square, degenerate ones dropped, and 300
    points (300, 2) around them."""
    rng = np.random.default_rng(seed)
    segs = rng.uniform(-3, 3, (int(rng.integers(1, 8)), 4))
    segs = segs[np.hypot(segs[:, 2] - segs[:, 0], segs[:, 3] - segs[:, 1]) > 1e-3]
    return segs, rng.uniform(-4, 4, (300, 2))


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10_000))
def test_distance_to_segments_matches_brute_force(seed: int) -> None:
    from fusion.geometry import point_segment_distance

    segs, pts = _random_scene(seed)
    if len(segs) == 0:
        return
    want = np.minimum(point_segment_distance(pts, segs[:, 0:2], segs[:, 2:4]).min(axis=1), 0.3)
    got = distance_to_segments(pts, segs, 0.3, spacing=0.01)
    # exact for the segment found; found by samples 1 cm apart: at most 0.25 mm too far
    # at the tolerance, never too near
    assert np.all(got >= want - 1e-12)
    assert np.all(got - want <= np.sqrt(want**2 + 0.005**2) - want + 1e-12)


def test_coverage_counts_points_within_the_tolerance_and_the_reliable_range() -> None:
    segs = np.array([[0.0, 0.0, 10.0, 0.0]])
    # points at 1, 4, 6 and 20 cm from the segment, and one beyond its end
    pts = np.array([[1.0, 0.01], [2.0, -0.04], [3.0, 0.06], [4.0, 0.2], [10.04, 0.0]])
    assert coverage(pts, segs, 0.05) == pytest.approx(3 / 5)
    ranges = np.array([1.0, 1.0, 1.0, 30.0, 30.0])
    cov = scan_coverage(pts, ranges, np.arange(5), segs, reliable_range=20.0)
    assert cov.fraction == pytest.approx(2 / 3)  # the two 30-m points do not count
    assert cov.fraction_all == pytest.approx(3 / 5)
    assert cov.points == 3
    assert coverage(np.zeros((0, 2)), segs) == 0.0
    assert coverage(pts, np.zeros((0, 4))) == 0.0
