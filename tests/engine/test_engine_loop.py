"""The control-loop kit of the engine: warm-up, per-step timing, the threading rule."""

from __future__ import annotations

import itertools
import json
import subprocess
import sys
import threading
from collections.abc import Mapping
from pathlib import Path

import pytest
from paths import F2000_MAP, GOLDEN, ROOT

from fusion.commands.warmup import WARMUP_SETUPS
from fusion.engine import Engine, FixedDecider
from fusion.logio import read_cycles
from fusion.maps import load_map
from fusion.policies import build_engine
from fusion.robot import build_localizers, default_robot_path, load_robot
from fusion.types import Cycle, Estimate, FieldMap, Pose
from fusion.warmup import VARIANTS, warmup_cycles
from rules.decision import Decision, MergeSpec
from rules.schema import Value


@pytest.fixture(scope="module")
def field_map() -> FieldMap:
    return load_map(F2000_MAP)


def cycles(name: str, n: int) -> list[Cycle]:
    return list(itertools.islice(read_cycles(GOLDEN / f"{name}.jsonl.gz"), n))


def summary(estimates: list[Estimate]) -> list[tuple[object, ...]]:
    return [(e.t, e.pose.to_list(), e.cov.tolist(), e.mode, e.applied, e.rules, dict(e.extra))
            for e in estimates]


# --------------------------------------------------------------------------- warm-up


@pytest.mark.parametrize(("log", "initial", "mode"), [
    ("nominal", None, "passive"),  # the log's initial_pose record
    ("unknown-start", None, "active"),  # global localization from the first cycle
    ("unknown-start", Pose(-3.0, 1.0, 0.5), "passive"),  # given to reset() before warmup()
])
def test_estimates_are_the_same_with_and_without_warmup(
    field_map: FieldMap, log: str, initial: Pose | None, mode: str
) -> None:
    data = cycles(log, 150)
    runs = []
    for warm in (False, True):
        engine = build_engine(None, field_map)
        engine.reset(initial_pose=initial)
        if warm:
            assert engine.warmup() > 0.0
            assert engine.info.reports == {}  # the warm-up's cycles leave no account
        runs.append(summary([engine.step(c) for c in data]))
    assert runs[0] == runs[1]
    assert runs[0][0][3] == mode


def test_warmup_after_a_step_is_refused_and_changes_nothing(field_map: FieldMap) -> None:
    data = cycles("nominal", 40)
    engine = build_engine(None, field_map)
    ref = build_engine(None, field_map)
    first = [engine.step(c) for c in data[:20]]
    with pytest.raises(RuntimeError, match=r"before the first step"):
        engine.warmup()
    rest = [engine.step(c) for c in data[20:]]
    assert summary(first + rest) == summary([ref.step(c) for c in data])
    engine.reset()
    engine.warmup()  # right after reset(): allowed again


def test_warmup_cycles_have_each_scan_variant(field_map: FieldMap) -> None:
    scene = warmup_cycles(field_map)
    assert len(scene.cycles) == VARIANTS
    scans = [r.points for c in scene.cycles for r in c.records if r.type == "range_points"]
    assert sorted({len(p) > 255 for p in scans}) == [False, True]
    assert sorted({p.flags.writeable for p in scans}) == [False, True]
    assert len(scans[0]) <= 255  # a global search's first window holds one scan
    assert [c.index for c in scene.cycles] == list(range(VARIANTS))
    with pytest.raises(ValueError, match="at least 1 cycle"):
        warmup_cycles(field_map, 0)


KERNEL_PROBE = """
import json
import sys
import numba
from fusion.logio import read_cycles
from fusion.maps import load_map
from fusion.policies import make_policy
from fusion.robot import load_robot
from localizers.hough import _kernels as hk
from localizers.hough import _track_kernels as tk
from localizers.hough import _point_kernels as pk

def dispatchers():
    return {f"{m.__name__}.{n}": f for m in (hk, tk, pk) for n in dir(m)
            if isinstance(f := getattr(m, n), numba.core.registry.CPUDispatcher)}

def loaded():
    return {(n, str(s)) for n, f in dispatchers().items() for s in f.signatures}

mp, rules, robot, log = sys.argv[1:5]
policy = make_policy(rules, load_map(mp), load_robot(robot) if robot != "-" else None)
policy.warmup()
warm = loaded()
for cycle in read_cycles(log):
    policy.step(cycle)
print(json.dumps({"warm": len(warm), "missing": sorted(map(list, loaded() - warm)),
                  "signatures": {n: len(f.signatures) for n, f in dispatchers().items()}}))
"""


LOG_OF_MAP = {"robocup-f2000-1999.yaml": "crash", "office.yaml": "office-laser"}
"""A golden log of each shipped set-up's map (the crash: tracking, then global matching)."""


@pytest.mark.parametrize("setup", WARMUP_SETUPS, ids=lambda s: Path(s[1]).stem)
def test_warmup_loads_every_kernel_signature_a_replay_calls(
    tmp_path: Path, setup: tuple[str, str, str | None]
) -> None:
    """After the warm-up a replay compiles nothing, and each kernel has one signature
    (:mod:`localizers.hough._kernel_args`: scans read-only or not, of any size up to 65535
    points; inside the kernels, status codes are passed as ``int64``, not as literals)."""
    # a fresh interpreter: in this one other tests have called the kernels already; and
    # the set-ups of `fusion warmup` (make install), so that its cache holds them all
    mp, rules, robot = setup
    script = tmp_path / "probe.py"
    script.write_text(KERNEL_PROBE)
    args = [str(ROOT / mp), str(ROOT / rules), "-" if robot is None else str(ROOT / robot),
            str(GOLDEN / f"{LOG_OF_MAP[Path(mp).name]}.jsonl.gz")]
    out = subprocess.run([sys.executable, str(script), *args], capture_output=True,
                         text=True, check=True, cwd=ROOT, timeout=600)
    probe = json.loads(out.stdout)
    assert probe["warm"] >= 5
    assert probe["missing"] == []
    assert {n: k for n, k in probe["signatures"].items() if k > 1} == {}


# --------------------------------------------------------------------------- timing


def test_each_step_says_where_its_time_went(field_map: FieldMap) -> None:
    engine = build_engine(None, field_map)
    names = [n for n in engine.localizers if n != "odometry"]
    for cycle in cycles("nominal", 30):
        engine.step(cycle)
        tm = engine.info.timing
        parts = (tm.predict_ms, tm.localize_ms, tm.decide_ms, tm.apply_ms)
        assert min(parts) >= 0.0
        assert sum(parts) == pytest.approx(tm.total_ms, rel=1e-6, abs=1e-6)
        assert list(tm.localizers) == names
        assert sum(tm.localizers.values()) <= tm.localize_ms
    assert engine.info.timing.localizers["hough"] > 0.0


# --------------------------------------------------------------------------- threads


class Gate:
    """A decider that waits, inside step, until released (to hold one thread there)."""

    name = "gate"

    def __init__(self) -> None:
        self.inside = threading.Event()
        self.release = threading.Event()
        self.inner = FixedDecider("hough", ["hough"], MergeSpec("replace", "replace", "replace"))

    def reset(self) -> None:
        self.inner.reset()

    def decide(self, namespace: Mapping[str, Value], t: float) -> Decision:
        self.inside.set()
        assert self.release.wait(30.0)
        return self.inner.decide(namespace, t)


def test_a_second_thread_inside_one_engine_is_refused(field_map: FieldMap) -> None:
    robot = load_robot(default_robot_path())
    gate = Gate()
    engine = Engine(field_map, build_localizers(robot, field_map), gate)
    data = cycles("nominal", 2)
    results: list[Estimate] = []
    worker = threading.Thread(target=lambda: results.append(engine.step(data[0])))
    worker.start()
    assert gate.inside.wait(30.0)
    for call in (lambda: engine.step(data[1]), engine.reset, engine.warmup):
        with pytest.raises(RuntimeError, match="one engine per thread, or hold one lock"):
            call()
    gate.release.set()
    worker.join(30.0)
    assert len(results) == 1
    assert engine.step(data[1]).t == data[1].t  # free again once the first call returned


def test_one_engine_per_thread_gives_each_the_estimates_of_a_lone_engine(
    field_map: FieldMap,
) -> None:
    data = {log: cycles(log, 60) for log in ("nominal", "crash", "unknown-start")}
    alone = {log: _run(build_engine(None, field_map), cs) for log, cs in data.items()}
    together: dict[str, list[tuple[object, ...]]] = {}
    engines = {log: build_engine(None, field_map) for log in data}
    barrier = threading.Barrier(len(data))

    def work(log: str) -> None:
        barrier.wait()
        together[log] = _run(engines[log], data[log])

    threads = [threading.Thread(target=work, args=(log,)) for log in data]
    for th in threads:
        th.start()
    for th in threads:
        th.join(120.0)
    assert together == alone


def _run(engine: Engine, data: list[Cycle]) -> list[tuple[object, ...]]:
    return summary([engine.step(c) for c in data])
