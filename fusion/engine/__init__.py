"""The fusion engine: one control cycle at a time, predict, localize, decide, merge, explain.

Each call to :meth:`Engine.step` takes one :class:`~fusion.types.Cycle` (an odometry record
and the records that belong to it) and returns the :class:`~fusion.types.Estimate` of that
cycle:

1. **predict** with the odometry increment and the four-alpha error model (an odometry
   jump, a motion faster than the robot can move, is not integrated: the covariance grows
   by the largest plausible motion instead);
2. take the cycle's ``initial_pose`` (reset) and ``context`` records (each value holds until
   changed); late sensor records are dropped, late ``context`` and ``initial_pose`` records
   are used;
3. run every localizer (tracking mode around the prediction, or global mode while active);
4. build the rules' namespace (context, each localizer's quality figures, the engine's own
   figures) and ask the **decider** (the rule file's interpreter, or a built-in policy);
5. apply the decision: ``hold`` keeps estimating as ``passive`` does but shows the
   estimate dead-reckoned from the hold's start, holding the correction back, and applies
   that at the rule file's rate once the hold ends (``hold:``); ``passive`` merges each
   allowed, valid
   report after its gates (large corrections wait for confirmations); ``active`` stops
   trusting the prior, gathers observations over a window, runs global matching, tracks
   several pose hypotheses and returns to passive when one is confirmed;
6. emit the estimate with ``mode``, ``applied``, ``rules``, and — while it is localizing
   actively — ``request: "look_around"`` for a closed-loop robot.

The state lives in an extended Kalman filter (:class:`~fusion.ekf.PoseEKF`): the ``ekf``
merge method is its gated update, through filterpy (imported by the first such update);
``replace``, ``blend`` and ``inverse_covariance`` are computed by
:func:`fusion.merge.merge` and written back.

Same inputs, same outputs, bit for bit: nothing here draws random numbers or depends on
the wall clock (``time_ms`` quality figures are excluded from the decision).

The package's modules: :mod:`~fusion.engine.core` (the :class:`Engine`),
:mod:`~fusion.engine.options` (its settings and the deciders),
:mod:`~fusion.engine.info` (what a step did), :mod:`~fusion.engine.hypotheses` (active
localization's hypotheses), :mod:`~fusion.engine.apply` (merging per the decision's
spec), :mod:`~fusion.engine.contradictions` (what counts towards being lost) and
:mod:`~fusion.engine.hold` (the estimate shown while a rule holds).
"""

from fusion.engine.core import LOOK_AROUND, Engine
from fusion.engine.hypotheses import Hypothesis
from fusion.engine.info import Contradiction, StepInfo, StepTiming
from fusion.engine.options import Decider, EngineOptions, FixedDecider

__all__ = [
    "LOOK_AROUND",
    "Contradiction",
    "Decider",
    "Engine",
    "EngineOptions",
    "FixedDecider",
    "Hypothesis",
    "StepInfo",
    "StepTiming",
]
