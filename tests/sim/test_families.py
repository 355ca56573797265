"""The random scenario families draw valid, reproducible worlds of the stated kinds."""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from fusion.maps import load_map
from fusion.sim.families import FAMILIES, HELD_OUT_SEEDS, TUNING_SEEDS, Family, draw
from fusion.sim.simulate import simulate
from fusion.types import FieldMap, GroundTruthRecord, RangePointsRecord


def loaded(family: Family, seed: int) -> FieldMap:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "map.yaml"
        path.write_text(yaml.safe_dump(draw(family, seed).map_doc))
        return load_map(path)  # the contract's checks: ids, lengths, kinds


def test_the_held_out_seeds_are_not_tuning_seeds() -> None:
    assert not set(TUNING_SEEDS) & set(HELD_OUT_SEEDS)


@settings(max_examples=25, deadline=None)
@given(st.sampled_from(FAMILIES), st.integers(0, 10_000))
def test_every_drawn_map_is_valid_and_the_same_seed_gives_the_same_world(
        family: Family, seed: int) -> None:
    fm = loaded(family, seed)
    assert draw(family, seed) == draw(family, seed)
    lo, hi = fm.seg_start.min(axis=0), fm.seg_start.max(axis=0)
    inner = [s for s in fm.segments if not s.id.startswith(("board", "wall"))]
    assert inner  # something inside the hull to match against
    for s in inner:  # inside the hull's bounding box
        for p in (s.start, s.end):
            assert np.all(np.asarray(p) >= lo - 1e-6)
            assert np.all(np.asarray(p) <= hi + 1e-6)


@settings(max_examples=15, deadline=None)
@given(st.integers(0, 10_000))
def test_a_symmetric_field_is_its_own_mirror_image_and_its_posts_one_colour(seed: int) -> None:
    fm = loaded("symmetric-field", seed)
    ends = {tuple(np.round(np.sort(np.array([s.start, s.end]), axis=0), 3).ravel())
            for s in fm.segments}
    for s in fm.segments:
        mirror = np.round(np.sort(-np.array([s.start, s.end]), axis=0), 3).ravel()
        assert tuple(mirror) in ends
    assert {lm.color for lm in fm.landmarks if lm.kind == "goal_post"} == {"white"}


@settings(max_examples=15, deadline=None)
@given(st.integers(0, 10_000))
def test_a_room_has_a_cut_corner_and_inner_walls_at_office_angles(seed: int) -> None:
    fm = loaded("room-laser", seed)
    angles = {round(math.degrees(math.atan2(s.end[1] - s.start[1], s.end[0] - s.start[0]))
                    % 180.0) % 180 for s in fm.segments if s.id.startswith("inner")}
    assert angles <= {0, 30, 45, 90, 135}
    hull = [s for s in fm.segments if s.id.startswith("wall")]
    tilts = [math.degrees(math.atan2(abs(s.end[1] - s.start[1]), abs(s.end[0] - s.start[0])))
             for s in hull]
    assert any(5.0 < t < 85.0 for t in tilts)  # the cut corner: neither along x nor y


@pytest.mark.parametrize("family", FAMILIES)
def test_a_drawn_world_simulates_with_its_range_sensor(family: Family) -> None:
    drawn = draw(family, 1)
    fm = loaded(family, 1)
    recs = list(simulate(drawn.scenario.model_copy(update={"duration_s": 2.0}), field_map=fm))
    scans = [r for r in recs if isinstance(r, RangePointsRecord)]
    truth = [r for r in recs if isinstance(r, GroundTruthRecord)]
    assert len(truth) == round(2.0 * drawn.scenario.rate_hz) + 1  # 2 s, both ends
    assert scans
    assert sum(len(r.points) for r in scans) > 20 * len(scans)


@pytest.mark.parametrize("family", ["field-crashes", "f2000-crashes"])
def test_a_crash_family_holds_two_flagged_crashes_and_a_silent_kidnap(family: Family) -> None:
    for seed in (1, 101):
        events = draw(family, seed).scenario.events
        kinds = sorted((e.kind, getattr(e, "flagged", None)) for e in events)
        assert kinds == [("crash", True), ("crash", True), ("kidnap", None)]


@settings(max_examples=15, deadline=None)
@given(st.integers(0, 10_000))
def test_an_f2000_field_is_8_to_10_m_long_with_its_inner_lines_across_or_along_it(
        seed: int) -> None:
    fm = loaded("f2000-crashes", seed)
    lo, hi = fm.seg_start.min(axis=0), fm.seg_start.max(axis=0)
    assert 8.0 - 1e-6 <= hi[0] - lo[0] <= 10.0 + 1e-6
    assert 4.5 - 1e-6 <= hi[1] - lo[1] <= 6.0 + 1e-6
    inner = [s for s in fm.segments if s.kind == "line"]
    assert 2 <= len(inner) <= 4
    for s in inner:
        d = np.abs(np.asarray(s.end) - np.asarray(s.start))
        assert min(d) < 1e-6  # along x or along y, nothing slanted


def test_a_familys_worlds_do_not_depend_on_the_list_of_families(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Each family has its own random stream: adding a family, or reordering them, leaves
    the others' worlds (and so their published figures) as they were."""
    import fusion.sim.families as fam

    before = {f: draw(f, 7) for f in FAMILIES}
    monkeypatch.setattr(fam, "FAMILIES", tuple(reversed(FAMILIES)))
    assert {f: draw(f, 7) for f in FAMILIES} == before


def test_field_rates_draws_its_clocks_and_no_sensor_outruns_the_cycle() -> None:
    """``field-rates`` varies the cycle and the sensors' rates (the other families keep
    the shipped 30 Hz), never a sensor faster than the cycle (a scenario file refuses
    one: ``fusion.sim.scenario``)."""
    rates = set()
    for seed in range(60):
        sc = draw("field-rates", seed).scenario
        rates.add(sc.rate_hz)
        sensors = [sc.sensors.camera, sc.sensors.compass, sc.sensors.landmarks]
        assert all(x is not None and x.rate_hz <= sc.rate_hz for x in sensors)
    assert rates == {20.0, 50.0, 100.0}
    assert draw("field", 1).scenario.rate_hz == 30.0
