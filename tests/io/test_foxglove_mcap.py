"""MCAP files for Foxglove (``fusion export mcap``, ``fusion run --mcap``), read back with
the official mcap reader and protobuf decoder."""

from __future__ import annotations

import json
import math
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory
from paths import F2000_MAP

from fusion.cli import main
from fusion.foxglove_mcap import ELLIPSE_SIGMAS, TOPICS, ellipse, lift_covariance, state_of
from fusion.types import Estimate, Mode, Pose

F2000 = str(F2000_MAP)
CYCLES = 6
POINTS = [[1.0, 0.5], [2.0, -0.25], [3.0, 0.0]]


def _log(tmp_path: Path) -> str:
    """A short log: a start pose, a context that fires a rule, odometry, ground truth
    every cycle, range points every other cycle, one landmark sighting."""
    recs: list[dict[str, Any]] = [
        {"t": 0.0, "type": "initial_pose", "pose": [0.5, -0.25, 0.3]},
        {"t": 0.0, "type": "context", "values": {"nearest_robot_m": 0.5}},
    ]
    for i in range(CYCLES):
        t = 0.1 * i
        recs.append({"t": t, "type": "odometry", "pose": [0.02 * i, 0.0, 0.0]})
        recs.append({"t": t, "type": "ground_truth", "pose": [0.5 + 0.02 * i, -0.25, 0.3]})
        if i % 2 == 0:
            recs.append({"t": t, "type": "range_points", "points": POINTS})
    recs.append({"t": 0.3, "type": "landmarks",
                 "observations": [{"kind": "goal_post", "bearing": 0.5, "range": 3.0}]})
    recs.sort(key=lambda r: r["t"])
    path = tmp_path / "log.jsonl"
    path.write_text("".join(json.dumps(r) + "\n" for r in recs))
    return str(path)


def _read(path: Path) -> tuple[dict[str, str], Counter[str], list[tuple[str, int, Any, bytes]]]:
    """Schemas by topic, message counts by topic (the summary's statistics), and every
    message decoded: (topic, log time ns, decoded, raw data)."""
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None
        assert summary.statistics is not None
        schemas = {c.topic: summary.schemas[c.schema_id].name
                   for c in summary.channels.values()}
        counts = Counter({summary.channels[cid].topic: n for cid, n in
                          summary.statistics.channel_message_counts.items()})
        msgs = [(ch.topic, m.log_time, dec, m.data)
                for _, ch, m, dec in reader.iter_decoded_messages(log_time_order=True)]
    return schemas, counts, msgs


@pytest.fixture(scope="module")
def replay_files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    tmp = tmp_path_factory.mktemp("mcap")
    log = _log(tmp)
    est, trace, run_mcap, exp_mcap = (tmp / n for n in ("e.jsonl", "t.jsonl", "run.mcap",
                                                         "export.mcap"))
    assert main(["run", "--map", F2000, "--log", log, "--out", str(est), "--trace",
                 str(trace), "--mcap", str(run_mcap), "--quiet"]) == 0
    assert main(["export", "mcap", "--map", F2000, "--log", log, "--estimates", str(est),
                 "--trace", str(trace), "--out", str(exp_mcap)]) == 0
    return {"log": Path(log), "est": est, "trace": trace, "run": run_mcap,
            "export": exp_mcap}


def test_topics_schemas_and_counts(replay_files: dict[str, Path]) -> None:
    schemas, counts, _ = _read(replay_files["export"])
    assert schemas == TOPICS  # every topic has data in this log
    n_reports = len(json.loads(replay_files["trace"].read_text().splitlines()[0])["reports"])
    assert n_reports == 4
    assert counts == {"/map": 1, "/tf": CYCLES, "/estimate": CYCLES, "/estimate/pose": CYCLES,
                      "/estimate/ellipse": CYCLES, "/ground_truth": CYCLES,
                      "/range_points": CYCLES // 2, "/landmarks": 1,
                      "/reports": CYCLES * n_reports, "/decision": CYCLES}


def test_run_writes_the_same_messages_as_the_export(replay_files: dict[str, Path]) -> None:
    _, run_counts, run_msgs = _read(replay_files["run"])
    _, exp_counts, exp_msgs = _read(replay_files["export"])
    assert run_counts == exp_counts
    assert [(t, ns, data) for t, ns, _, data in run_msgs] == \
        [(t, ns, data) for t, ns, _, data in exp_msgs]


def test_decoded_values(replay_files: dict[str, Path]) -> None:
    _, _, msgs = _read(replay_files["export"])
    rows = [json.loads(x) for x in replay_files["est"].read_text().splitlines()]
    odo = [d for t, _, d, _ in msgs if t == "/estimate"]
    for row, m in zip(rows, odo, strict=True):
        x, y, theta = row["pose"]
        assert m.frame_id == "field"
        assert m.body_frame_id == "base"
        assert m.pose.position.x == pytest.approx(x)
        assert m.pose.position.y == pytest.approx(y)
        assert m.pose.orientation.z == pytest.approx(math.sin(theta / 2))
        assert m.pose.orientation.w == pytest.approx(math.cos(theta / 2))
        cov6 = np.array(m.pose_covariance).reshape(6, 6)
        np.testing.assert_allclose(cov6[np.ix_([0, 1, 5], [0, 1, 5])], row["cov"])
        assert m.timestamp.seconds * 10**9 + m.timestamp.nanos == round(row["t"] * 1e9)
    tf = [d for t, _, d, _ in msgs if t == "/tf"][-1]
    assert (tf.parent_frame_id, tf.child_frame_id) == ("field", "base")
    assert tf.translation.x == pytest.approx(rows[-1]["pose"][0])

    cloud = next(d for t, _, d, _ in msgs if t == "/range_points")
    assert cloud.frame_id == "base"
    assert cloud.point_stride == 12
    pts = np.frombuffer(cloud.data, dtype=np.float32).reshape(-1, 3)
    np.testing.assert_allclose(pts[:, :2], POINTS)
    assert not pts[:, 2].any()

    truth = [d for t, _, d, _ in msgs if t == "/ground_truth"]
    assert truth[2].pose.position.x == pytest.approx(0.54)

    scene = next(d for t, _, d, _ in msgs if t == "/map")
    ids = {e.id for e in scene.entities}
    n_seg = sum(1 for i in ids if i.startswith("segment/"))
    n_lm = sum(1 for i in ids if i.startswith("landmark/"))
    from fusion.maps import load_map

    fmap = load_map(F2000)
    assert (n_seg, n_lm) == (len(fmap.segments), len(fmap.landmarks))

    decisions = [d for t, _, d, _ in msgs if t == "/decision"]
    assert "rules no-compass-near-robots [nearest_robot_m = 0.5" in decisions[0].message
    assert decisions[0].message.startswith(f"mode {rows[0]['mode']}")
    reports = [d for t, _, d, _ in msgs if t == "/reports"]
    assert {r.name for r in reports} == {"odometry", "hough", "landmarks", "compass"}


def test_export_without_estimates_has_the_log_only(replay_files: dict[str, Path],
                                                   tmp_path: Path) -> None:
    out = tmp_path / "log-only.mcap"
    assert main(["export", "mcap", "--map", F2000, "--log", str(replay_files["log"]),
                 "--out", str(out)]) == 0
    schemas, counts, _ = _read(out)
    assert set(schemas) == {"/map", "/ground_truth", "/range_points", "/landmarks"}
    assert counts["/ground_truth"] == CYCLES


def test_estimates_of_another_log_are_refused(replay_files: dict[str, Path], tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    lines = replay_files["est"].read_text().splitlines()
    shifted = tmp_path / "other.jsonl"
    row = json.loads(lines[3])
    row["t"] += 0.05
    shifted.write_text("\n".join([*lines[:3], json.dumps(row), *lines[4:]]) + "\n")
    out = tmp_path / "x.mcap"
    assert main(["export", "mcap", "--map", F2000, "--log", str(replay_files["log"]),
                 "--estimates", str(shifted), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"{shifted}:4:0: t: ")
    assert "another log" in err
    assert not out.exists()
    assert not Path(str(out) + ".part").exists()

    short = tmp_path / "short.jsonl"
    short.write_text("\n".join(lines[:-1]) + "\n")
    assert main(["export", "mcap", "--map", F2000, "--log", str(replay_files["log"]),
                 "--estimates", str(short), "--out", str(out)]) == 2
    assert "ends before the log's cycle 5" in capsys.readouterr().err


def test_an_output_over_an_input_is_refused(replay_files: dict[str, Path],
                                            capsys: pytest.CaptureFixture[str]) -> None:
    log = replay_files["log"]
    before = log.read_bytes()
    assert main(["export", "mcap", "--map", F2000, "--log", str(log), "--out", str(log)]) == 2
    assert "would replace the input" in capsys.readouterr().err
    assert log.read_bytes() == before
    est = replay_files["est"]
    est_before = est.read_bytes()
    assert main(["run", "--map", F2000, "--log", str(log), "--out", str(est.with_name("z")),
                 "--mcap", str(log), "--quiet"]) == 2
    assert log.read_bytes() == before
    assert est.read_bytes() == est_before


def test_lift_covariance_places_x_y_yaw() -> None:
    cov = np.array([[1.0, 0.1, 0.2], [0.1, 2.0, 0.3], [0.2, 0.3, 3.0]])
    six = np.array(lift_covariance(cov)).reshape(6, 6)
    assert six[0, 0] == 1.0
    assert six[1, 1] == 2.0
    assert six[5, 5] == 3.0
    assert six[0, 5] == 0.2
    assert six[5, 1] == 0.3
    assert six[0, 1] == 0.1
    assert not six[2:5, :].any()
    assert not six[:, 2:5].any()


@settings(max_examples=60, deadline=None)
@given(st.floats(0.01, 5.0), st.floats(0.01, 5.0), st.floats(-math.pi, math.pi))
def test_ellipse_recovers_the_covariance(s1: float, s2: float, angle: float) -> None:
    c, s = math.cos(angle), math.sin(angle)
    rot = np.array([[c, -s], [s, c]])
    cov = np.eye(3) * 0.01
    cov[:2, :2] = rot @ np.diag([s1**2, s2**2]) @ rot.T
    a, b, ang = ellipse(cov)
    assert a >= b
    c2, s2_ = math.cos(ang), math.sin(ang)
    r2 = np.array([[c2, -s2_], [s2_, c2]])
    back = r2 @ np.diag([(a / ELLIPSE_SIGMAS) ** 2, (b / ELLIPSE_SIGMAS) ** 2]) @ r2.T
    np.testing.assert_allclose(back, cov[:2, :2], atol=1e-9 * max(s1, s2) ** 2 + 1e-12)


def test_a_failed_run_leaves_no_mcap_file(tmp_path: Path) -> None:
    out = tmp_path / "run.mcap"
    assert main(["run", "--map", F2000, "--log", str(tmp_path / "missing.jsonl"),
                 "--out", str(tmp_path / "e.jsonl"), "--mcap", str(out), "--quiet"]) == 1
    assert not out.exists()


def test_an_engine_estimate_is_drawn_as_its_estimates_line() -> None:
    cov = np.diag([0.01, 0.02, 0.003])
    est = Estimate(2.5, Pose(1.0, -2.0, 0.5), cov, Mode.ACTIVE, ("hough",), ("relocalize",),
                   {"lost": True})
    row = state_of(est)
    assert (row.t, row.mode, row.applied, row.rules) == (2.5, "active", ("hough",),
                                                         ("relocalize",))
    assert row.pose.tolist() == [1.0, -2.0, 0.5]
    assert np.array_equal(row.cov, cov)
    assert row.extra["lost"] is True
    assert state_of(row) is row
