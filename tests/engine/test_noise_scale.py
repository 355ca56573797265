"""The scale of the odometry's alphas learned from the fixes (fusion.engine.noise_scale)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from paths import GOLDEN, ROBOTS

from fusion.engine.noise_scale import NoiseScale
from fusion.policies import build_engine
from fusion.replay import replay
from fusion.robot import RobotConfig, load_robot
from fusion.types import Constraint, FieldMap
from localizers.motion import FourAlpha, NoiseScaleParams

ALPHA = FourAlpha(0.02, 0.001, 0.02, 0.0005)
MOVE = np.array([0.3, 0.0, 0.4])  # a step of 30 cm and 23 deg between two fixes


LEARN = NoiseScaleParams(enabled=True)


def _learn(q_true: float, fixes: int, seed: int = 3,
           params: NoiseScaleParams = LEARN) -> NoiseScale:
    """An estimator fed full-pose fixes whose innovations follow ``q_true`` times the
    alphas' noise: the prior the EKF would have at the estimator's own scale, the fixes
    drawn around the truth."""
    rng = np.random.default_rng(seed)
    est = NoiseScale(params, ALPHA)
    p_rest = np.diag([1e-4, 1e-4, 3e-5])  # the last fix's covariance, carried forward
    r = np.diag([4e-4, 4e-4, 1e-4])
    for _ in range(fixes):
        est.restart()
        est.predicted(np.zeros(3), MOVE)
        a = est._acc.cov  # the alphas' noise of the step, at scale 1
        truth = rng.multivariate_normal(np.zeros(3), p_rest + q_true * a)
        z = truth + rng.multivariate_normal(np.zeros(3), r)
        c = Constraint(np.eye(3), z, r, np.array([False, False, True]))
        # the EKF's prior: the mean at 0 (the truth is off it by the prior's error)
        s = est.sample(np.zeros(3), p_rest + est.scale * a, c)
        assert s is not None
        est.observe(s)
    return est


@pytest.mark.parametrize("q_true", [0.1, 0.4, 2.5])
def test_the_scale_the_innovations_follow_is_found(q_true: float) -> None:
    est = _learn(q_true, 3000)
    assert est.scale == pytest.approx(q_true, rel=0.2)


def test_the_scale_stays_within_its_bounds() -> None:
    params = NoiseScaleParams(enabled=True, min_scale=0.2, max_scale=2.0)
    assert _learn(0.01, 2000, params=params).scale == 0.2
    assert _learn(20.0, 2000, params=params).scale == 2.0


def test_few_fixes_move_the_scale_little_from_the_robot_files() -> None:
    """The robot file's alphas are worth ``prior_fixes`` fixes: after 2 fixes of a tenth of
    their noise, the scale is still near 1."""
    est = _learn(0.1, 2)
    assert 0.55 < est.scale < 1.5
    assert _learn(0.1, 400).scale < 0.2


def test_a_refused_fix_counts_at_the_gate() -> None:
    """A fix far beyond the gate pushes the scale up by a bounded step, however far."""
    near = NoiseScale(NoiseScaleParams(enabled=True), ALPHA)
    far = NoiseScale(NoiseScaleParams(enabled=True), ALPHA)
    for est, off in ((near, 1.0), (far, 1000.0)):
        est.predicted(np.zeros(3), MOVE)
        c = Constraint(np.eye(3), np.array([off, 0.0, 0.0]), np.eye(3) * 1e-4,
                       np.array([False, False, True]))
        s = est.sample(np.zeros(3), est._acc.cov + np.eye(3) * 1e-4, c)
        assert s is not None
        est.observe(s)
    assert near.scale == far.scale > 1.0


def _robot(factor: float) -> RobotConfig:
    robot = load_robot(ROBOTS / "paper-f2000.yaml")
    o = robot.odometry
    odo = o.model_copy(update={"a1": o.a1 * factor, "a2": o.a2 * factor, "a3": o.a3 * factor,
                               "a4": o.a4 * factor,
                               "learn_noise": o.learn_noise.model_copy(
                                   update={"enabled": True})})
    return dataclasses.replace(robot, odometry=odo)


def _learnt(robot: RobotConfig, field_map: FieldMap, tmp_path: Path) -> float:
    engine = build_engine(None, field_map, robot)
    replay(GOLDEN / "nominal.jsonl.gz", tmp_path / "est.jsonl", engine)
    assert engine.info.noise_scale is not None
    return engine.info.noise_scale


def test_the_learnt_noise_hardly_depends_on_the_robot_files_alphas(
        f2000_map: FieldMap, tmp_path: Path) -> None:
    """A minute of simulated play (the simulator's odometry noise is a tenth of the
    shipped robot file's alphas or less): from alphas a quarter and a twentieth of the
    file's, the engine ends at noises (scale times alphas) within a factor 3.5 of each
    other, both well under the file's. (Within 2.4 while a step of micrometres had a
    bearing anywhere and a heading variance of tens of square degrees from it: those
    overstated variances, refuted by the next fix, were much of what drove a too-large
    scale down; localizers.motion.noise_rotations.)"""
    quarter = 0.25 * _learnt(_robot(0.25), f2000_map, tmp_path)
    twentieth = 0.05 * _learnt(_robot(0.05), f2000_map, tmp_path)
    assert quarter < 0.7 * 0.25  # a too-large prior is learnt down
    assert 1 / 3.5 < quarter / twentieth < 3.5
    assert max(quarter, twentieth) < 0.2


def test_off_by_default_the_alphas_are_used_as_written(f2000_map: FieldMap,
                                                        tmp_path: Path) -> None:
    engine = build_engine(None, f2000_map, load_robot(ROBOTS / "paper-f2000.yaml"))
    replay(GOLDEN / "nominal.jsonl.gz", tmp_path / "est.jsonl", engine)
    assert engine.info.noise_scale is None

