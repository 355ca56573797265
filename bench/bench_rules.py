"""Benchmark: evaluating a 30-rule file per control cycle (issue 5).

Target: median <= 20 us, p99 <= 60 us per :meth:`rules.interpreter.Interpreter.evaluate`
call on this machine, over a realistic stream of namespaces (reports present or missing,
a moving nearest robot, task changes, crashes). Reference in the same run: a hand-written
Python function doing the same 30 checks (same missing-value rules, same temporal state)
and the same conflict resolution, without building a Decision or a trace.

Run: ``.venv/bin/python bench/bench_rules.py`` (prints figures and PASS/FAIL).
"""

from __future__ import annotations

import gc
import math
import statistics
import time
from collections.abc import Callable, Mapping
from typing import TypeVar

import numpy as np

from fusion.policies import standard_schema
from rules.interpreter import Interpreter
from rules.loader import load_rules_text
from rules.schema import Value

# Ten templates x three parameter sets = 30 rules.
P_LINES = [(2, 0.05), (3, 0.08), (4, 0.12)]
P_NEAR = [0.8, 1.0, 1.5]
P_KICK = [0.05, 0.10, 0.15]
P_CRASH = [1.0, 2.0, 3.0]
P_COMPASS = [(30.0, 5.0), (45.0, 10.0), (60.0, 15.0)]
P_LMS = [(2, 3.0), (3, 4.0), (4, 6.0)]
P_DRIFT = [(1.0, 2.0), (2.0, 4.0), (3.0, 6.0)]
P_HELD = [(3.0, 0.5), (5.0, 1.0), (8.0, 2.0)]
P_CORR = [1.5, 2.0, 3.0]
P_CYCLE = [10, 100, 1000]


def rule_file() -> str:
    """The 30-rule file, as YAML text."""
    out = ["name: bench30", "rules:"]

    def add(name: str, when: str, then: str) -> None:
        out.append(f"  - name: {name}\n    when: \"{when}\"\n    then: {then}")

    for i, (k, r) in enumerate(P_LINES):
        add(f"lines-{i}", f"hough.valid and hough.lines >= {k} and hough.residual_m < {r}",
            "{merge: {hough: {pose: replace}}}")
    for i, d in enumerate(P_NEAR):
        add(f"near-{i}", f"nearest_robot_m < {d} or compass.disturbed",
            "{ignore: [compass]}")
    for i, g in enumerate(P_KICK):
        add(f"kick-{i}", "task in ['kick_positioning', 'penalty'] and "
            f"estimate.sigma_pos_m < max(hough.residual_m, {g})", "{strategy: hold}")
    for i, s in enumerate(P_CRASH):
        add(f"crash-{i}", f"within(crash, {s})", "{strategy: active}")
    for i, (a, b) in enumerate(P_COMPASS):
        add(f"compass-{i}", f"abs(compass.disagreement_deg) > {a} and "
            f"estimate.sigma_theta_deg < {b}", "{ignore: [compass]}")
    for i, (n, g) in enumerate(P_LMS):
        add(f"lms-{i}", f"landmarks.used >= {n} and landmarks.gdop < {g}",
            "{use: [landmarks]}")
    for i, (d, s) in enumerate(P_DRIFT):
        add(f"drift-{i}", f"odometry.dist_since_fix_m > {d} and since(hough.valid) > {s}",
            "{strategy: active}")
    for i, (s, d) in enumerate(P_HELD):
        add(f"held-{i}", f"held(not hough.valid, {s}) and "
            f"odometry.dist_since_fix_m > {d}", "{gates: {hough: {confirmations: 1}}}")
    for i, c in enumerate(P_CORR):
        add(f"corr-{i}", f"hough.correction_m > {c} * estimate.sigma_pos_m + 0.1",
            "{ignore: [hough]}")
    for i, n in enumerate(P_CYCLE):
        add(f"cycle-{i}", f"estimate.lost or mode == 'active' and cycle > {n}",
            "{strategy: active}")
    return "\n".join(out) + "\n"


def stream(n: int, seed: int = 7) -> list[tuple[float, dict[str, Value]]]:
    """``n`` cycles of namespaces at 30 Hz, from a seeded random process."""
    rng = np.random.default_rng(seed)
    out: list[tuple[float, dict[str, Value]]] = []
    near = 3.0
    sigma = 0.1
    dist = 0.0
    task = "attack"
    tasks = ["attack", "defend", "kick_positioning", "penalty", "idle"]
    for i in range(n):
        t = i / 30.0
        near = float(np.clip(near + rng.normal(0, 0.1), 0.2, 6.0))
        sigma = float(np.clip(sigma + rng.normal(0, 0.01), 0.02, 1.0))
        if rng.random() < 0.005:
            task = tasks[int(rng.integers(len(tasks)))]
        ns: dict[str, Value] = {
            "t": t, "cycle": i, "task": task, "nearest_robot_m": near,
            "crash": bool(rng.random() < 0.002), "estimate.lost": bool(rng.random() < 0.001),
            "estimate.sigma_pos_m": sigma, "estimate.sigma_theta_deg": sigma * 40,
            "mode": "passive",
        }
        if rng.random() < 0.75:
            dist = 0.0
            ns.update({"hough.valid": True, "hough.lines": int(rng.integers(1, 6)),
                       "hough.residual_m": float(rng.uniform(0.01, 0.2)),
                       "hough.correction_m": float(abs(rng.normal(0, 0.3)))})
        else:
            dist += 0.03
        ns["odometry.dist_since_fix_m"] = dist
        if rng.random() < 0.9:
            ns.update({"compass.valid": True, "compass.disturbed": bool(rng.random() < 0.05),
                       "compass.disagreement_deg": float(rng.normal(0, 20))})
        if rng.random() < 0.4:
            ns.update({"landmarks.valid": True, "landmarks.used": int(rng.integers(0, 5)),
                       "landmarks.gdop": float(rng.uniform(1, 8))})
        out.append((t, ns))
    return out


class Reference:
    """The same 30 checks, written by hand in Python (missing = false, same temporals)."""

    def __init__(self) -> None:
        self.crash_last: float | None = None
        self.hough_last: float | None = None
        self.run_start: float | None = None

    def __call__(self, t: float, ns: Mapping[str, Value]) -> dict[str, object]:
        g = ns.get
        valid = g("hough.valid") is True
        lines, res, corr = g("hough.lines"), g("hough.residual_m"), g("hough.correction_m")
        near, disturbed = g("nearest_robot_m"), g("compass.disturbed") is True
        task, sig, sig_th = g("task"), g("estimate.sigma_pos_m"), g("estimate.sigma_theta_deg")
        dis, used, gdop = g("compass.disagreement_deg"), g("landmarks.used"), g("landmarks.gdop")
        dist, lost, mode, cycle = (g("odometry.dist_since_fix_m"), g("estimate.lost") is True,
                                   g("mode"), g("cycle"))
        if g("crash") is True:
            self.crash_last = t
        if valid:
            self.hough_last = t
            self.run_start = None
        elif self.run_start is None:
            self.run_start = t
        since_crash = math.inf if self.crash_last is None else t - self.crash_last
        since_hough = math.inf if self.hough_last is None else t - self.hough_last
        fired: list[str] = []
        strat: list[str] = []
        ignore: set[str] = set()
        use: set[str] = set()
        for i, (k, r) in enumerate(P_LINES):
            if valid and lines is not None and lines >= k and res is not None and res < r:  # type: ignore[operator]
                fired.append(f"lines-{i}")
        for i, d in enumerate(P_NEAR):
            if (near is not None and near < d) or disturbed:  # type: ignore[operator]
                fired.append(f"near-{i}")
                ignore.add("compass")
        for i, gg in enumerate(P_KICK):
            if task in ("kick_positioning", "penalty") and sig is not None and \
                    res is not None and sig < max(res, gg):  # type: ignore[operator]
                fired.append(f"kick-{i}")
                strat.append("hold")
        for i, s in enumerate(P_CRASH):
            if since_crash <= s + 1e-9:
                fired.append(f"crash-{i}")
                strat.append("active")
        for i, (a, b) in enumerate(P_COMPASS):
            if dis is not None and abs(dis) > a and sig_th is not None and sig_th < b:  # type: ignore[arg-type,operator]
                fired.append(f"compass-{i}")
                ignore.add("compass")
        for i, (n, gd) in enumerate(P_LMS):
            if used is not None and used >= n and gdop is not None and gdop < gd:  # type: ignore[operator]
                fired.append(f"lms-{i}")
                use.add("landmarks")
        for i, (d, s) in enumerate(P_DRIFT):
            if dist is not None and dist > d and since_hough > s:  # type: ignore[operator]
                fired.append(f"drift-{i}")
                strat.append("active")
        for i, (s, d) in enumerate(P_HELD):
            held = self.run_start is not None and t - self.run_start >= s - 1e-9
            if held and dist is not None and dist > d:  # type: ignore[operator]
                fired.append(f"held-{i}")
        for i, c in enumerate(P_CORR):
            if corr is not None and sig is not None and corr > c * sig + 0.1:  # type: ignore[operator]
                fired.append(f"corr-{i}")
                ignore.add("hough")
        for i, n in enumerate(P_CYCLE):
            if lost or (mode == "active" and cycle is not None and cycle > n):  # type: ignore[operator]
                fired.append(f"cycle-{i}")
                strat.append("active")
        strategy = ("active" if "active" in strat else "hold" if "hold" in strat
                    else "passive")
        all_locs = {"compass", "hough", "landmarks", "odometry"}
        return {"strategy": strategy, "fired": fired, "ignore": sorted(ignore),
                "use": sorted((all_locs | use) - ignore)}


R = TypeVar("R")


def timed(fn: Callable[[float, dict[str, Value]], R],
          cycles: list[tuple[float, dict[str, Value]]]) -> tuple[list[float], list[R]]:
    """Per-call times in microseconds, and the results."""
    times: list[float] = []
    results: list[R] = []
    clock = time.perf_counter_ns
    for t, ns in cycles:
        t0 = clock()
        r = fn(t, ns)
        t1 = clock()
        times.append((t1 - t0) / 1000.0)
        results.append(r)
    return times, results


def pct(xs: list[float], q: float) -> float:
    s = sorted(xs)
    return s[min(len(s) - 1, int(q * len(s)))]


def main() -> None:
    text = rule_file()
    schema = standard_schema()  # outside the timing: the backends' declarations
    t0 = time.perf_counter()
    rs = load_rules_text(text, "bench30.yaml", schema)
    load_ms = (time.perf_counter() - t0) * 1e3
    assert len(rs.rules) == 30
    cycles = stream(6000)
    interp = Interpreter(rs)
    ref = Reference()
    timed(interp.evaluate, cycles[:1000])  # warm-up
    timed(ref, cycles[:1000])
    interp.reset()
    ref = Reference()
    gc.collect()
    t_rules, decisions = timed(interp.evaluate, cycles)
    t_ref, refs = timed(ref, cycles)
    # the two agree on every cycle: the benchmark measures the same work
    mismatches = 0
    for d, r in zip(decisions, refs, strict=True):
        if (d.strategy.value, list(d.fired), list(d.ignore), list(d.use)) != (
                r["strategy"], r["fired"], r["ignore"], r["use"]):
            mismatches += 1
    fired_per_cycle = statistics.mean(len(d.fired) for d in decisions)
    med, p99 = statistics.median(t_rules), pct(t_rules, 0.99)
    rmed, rp99 = statistics.median(t_ref), pct(t_ref, 0.99)
    print(f"rule file: 30 rules, {len(rs.slots.names)} names, "
          f"{len(rs.slots.temporals)} temporal predicates; load+check {load_ms:.1f} ms")
    print(f"stream: {len(cycles)} cycles, {fired_per_cycle:.1f} rules fired per cycle on "
          f"average; decisions equal to the reference on {len(cycles) - mismatches}/"
          f"{len(cycles)} cycles")
    print(f"interpreter (Decision + trace): median {med:6.2f} us   p99 {p99:6.2f} us   "
          f"max {max(t_rules):7.1f} us")
    print(f"hand-written Python reference:  median {rmed:6.2f} us   p99 {rp99:6.2f} us   "
          f"max {max(t_ref):7.1f} us")
    print(f"ratio interpreter / reference: median {med / rmed:.2f}x   p99 {p99 / rp99:.2f}x")
    ok = med <= 20.0 and p99 <= 60.0 and mismatches == 0
    print(f"target median <= 20 us, p99 <= 60 us, same decisions: {'PASS' if ok else 'FAIL'}")


if __name__ == "__main__":
    main()
