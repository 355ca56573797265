"""Benchmark of the Hough map-matching localizer (issue 3): accuracy and speed.

Every figure is printed with its target and PASS/FAIL. Seeded: every run draws the same
poses and scans. Scans come from :func:`fusion.sim.hough_scans.simulate_scan`:

- tracking, on the shipped maps ``spl-2020`` and ``robocup-f2000-1999`` (vision-like: 360
  points uniform along the segments in sight within 6 m), point noise sigma = 2 cm, 20 %
  outliers, 30 % of the segments in sight hidden; prior within 20 cm / 10 deg of the truth
  (uniform), prior covariance sigma 0.15 m / 7 deg. Errors over the POSE reports; the
  PARTIAL (only parallel lines left in view) and NONE reports are counted. A reference
  point-to-line least-squares matcher (nearest-segment ICP, Gauss-Newton) runs on the same
  scans from the same priors;
- global mode, on ``configs/maps/office.yaml``: a 360-beam laser (the Hough settings of
  the shipped laser robot, ``configs/robots/laser-office.yaml``), same noise, outliers and
  hiding, random poses at least 0.3 m from every wall; the true pose (within 10 cm and
  3 deg) must be the top candidate, or within the top 3. Trials whose unhidden walls in
  view are all parallel are counted and also excluded in a second figure, for reference
  only: such a scan is not unobservable, the walls' ends, door gaps and short walls across
  them still fix the position along them (the search scores the shifts along the walls);
- the symmetric SPL field: both mirror poses among the candidates and ``ambiguous``;
- speed: one tracking localization of 360 points at 1 deg x 2 cm; voting alone (the compiled
  kernel the localizer runs) against ``cv2.HoughLinesPointSet`` on the same points and
  grid, in the same run; global mode;
  line detection per scan on the recorded golden nominal RoboCup log
  (``tests/golden/nominal.jsonl.gz``), the per-cycle path against the full-grid path
  (informational).

Run: ``.venv/bin/python bench/bench_hough.py`` (or ``make bench``).
"""

from __future__ import annotations

import math
import time

import cv2
import numpy as np

from bench.paths import GOLDEN, MAPS, ROBOTS
from fusion.geometry import transform_points, wrap_angle
from fusion.maps import load_map
from fusion.robot import load_robot
from fusion.sim.hough_scans import simulate_scan
from fusion.types import FieldMap, FloatArray, ReportStatus
from localizers.hough import HoughConfig, HoughLocalizer, ReferenceMap, visible_segments
from localizers.hough._kernels import vote_kernel

PRIOR_COV = np.diag([0.15**2, 0.15**2, math.radians(7.0) ** 2])


def cv2_lines(
    points: FloatArray,
    d_theta: float,
    d_rho: float,
    k_rho: int,
    threshold: int,
    lines_max: int = 100,
) -> FloatArray:
    """The maxima of ``cv2.HoughLinesPointSet`` on the same grid, for comparison.

    Parameters
    ----------
    points : ndarray, shape (N, 2)
        Metres.
    d_theta : float
        Theta step, radians (use :attr:`HoughTransform.d_theta`).
    d_rho : float
        Rho step, metres.
    k_rho : int
        Half width of the rho grid in cells (:attr:`Accumulator.k_rho`).
    threshold : int
        OpenCV returns cells with strictly more votes than this.
    lines_max : int
        At most this many lines.

    Returns
    -------
    ndarray, shape (K, 3)
        ``(votes, rho, theta)`` per line, strongest first (OpenCV's order and layout).
    """
    pts = np.ascontiguousarray(np.asarray(points, dtype=np.float32).reshape(-1, 1, 2))
    if len(pts) == 0:
        return np.zeros((0, 3))
    half = k_rho * d_rho
    out = cv2.HoughLinesPointSet(
        pts, int(lines_max), int(threshold), -half, half, d_rho, 0.0, math.pi, d_theta
    )
    if out is None:
        return np.zeros((0, 3))
    return np.asarray(out, dtype=np.float64).reshape(-1, 3)


def verdict(ok: bool) -> str:
    return "PASS" if ok else "FAIL"


def line(name: str, value: str, target: str, ok: bool) -> None:
    print(f"  {name:<52} {value:>16}   target {target:<14} {verdict(ok)}")


# --------------------------------------------------------------------------- reference


def icp_point_to_line(
    fm: FieldMap, points: FloatArray, prior: FloatArray, iterations: int = 15
) -> FloatArray:
    """Reference matcher: each point to its nearest segment, Gauss-Newton on distances.

    ``points`` (N, 2) ``base`` frame; ``prior`` and the result (3,) ``field`` frame.
    The gate shrinks from 0.4 m to 0.06 m over the iterations.
    """
    a = fm.seg_start
    e = fm.seg_end - a
    ee = np.einsum("sk,sk->s", e, e)
    nrm = np.stack([-e[:, 1], e[:, 0]], axis=1) / np.sqrt(ee)[:, None]
    x = np.asarray(prior, dtype=np.float64).copy()
    for it in range(iterations):
        gate = max(0.06, 0.4 * (0.7**it))
        pf = transform_points(x, points)
        rel = pf[:, None, :] - a[None, :, :]
        t = np.clip(np.einsum("nsk,sk->ns", rel, e) / ee, 0.0, 1.0)
        diff = rel - t[:, :, None] * e[None, :, :]
        d2 = np.einsum("nsk,nsk->ns", diff, diff)
        s = np.argmin(d2, axis=1)
        keep = d2[np.arange(len(pf)), s] <= gate**2
        if np.count_nonzero(keep) < 3:
            break
        n = nrm[s[keep]]
        p = pf[keep]
        r = np.einsum("nk,nk->n", n, p - a[s[keep]])
        # d(pf)/d(theta) = perp(pf - t)
        dp = np.stack([-(p[:, 1] - x[1]), p[:, 0] - x[0]], axis=1)
        J = np.column_stack([n[:, 0], n[:, 1], np.einsum("nk,nk->n", n, dp)])
        dx = np.linalg.lstsq(J, -r, rcond=None)[0]
        x = x + dx
        x[2] = wrap_angle(float(x[2]))
        if np.max(np.abs(dx)) < 1e-7:
            break
    return x


# --------------------------------------------------------------------------- helpers


def random_pose(fm: FieldMap, rng: np.random.Generator, margin: float) -> FloatArray:
    x0, y0, x1, y1 = fm.bounds()
    return np.array(
        [
            rng.uniform(x0 + margin, x1 - margin),
            rng.uniform(y0 + margin, y1 - margin),
            rng.uniform(-math.pi, math.pi),
        ]
    )


def wall_distance(fm: FieldMap, p: FloatArray) -> float:
    a = fm.seg_start
    e = fm.seg_end - a
    t = np.clip(np.einsum("sk,sk->s", p[:2] - a, e) / np.einsum("sk,sk->s", e, e), 0, 1)
    d = p[:2] - a - t[:, None] * e
    return float(np.sqrt(np.min(np.einsum("sk,sk->s", d, d))))


def inside_closed(ref: ReferenceMap, p: FloatArray) -> bool:
    """Every beam of an ideal laser hits a wall: the pose is inside the building."""
    pts = simulate_scan(
        ref, p, np.random.default_rng(0), 360, 0.0, 0.0, 0.0, max_range=50.0, laser=True
    )
    return len(pts) == 360


def errors(est: FloatArray, true: FloatArray) -> tuple[float, float]:
    return (
        math.hypot(float(est[0] - true[0]), float(est[1] - true[1])),
        abs(math.degrees(wrap_angle(float(est[2] - true[2])))),
    )


# --------------------------------------------------------------------------- parts


def bench_tracking(name: str, fm: FieldMap, trials: int, rng: np.random.Generator) -> bool:
    loc = HoughLocalizer("hough", HoughConfig(), fm)
    e_xy: list[float] = []
    e_th: list[float] = []
    r_xy: list[float] = []
    r_th: list[float] = []
    status = dict.fromkeys(ReportStatus, 0)
    done = 0
    while done < trials:
        true = random_pose(fm, rng, 0.3)
        pts = simulate_scan(loc.ref, true, rng, 360, 0.02, 0.2, 0.3, max_range=6.0)
        if len(pts) < 50:
            continue
        done += 1
        r = rng.uniform(0.0, 0.2)
        a = rng.uniform(-math.pi, math.pi)
        prior = true + np.array(
            [r * math.cos(a), r * math.sin(a), math.radians(rng.uniform(-10.0, 10.0))]
        )
        rep = loc.track(pts, prior, PRIOR_COV, 0.0)
        status[rep.status] += 1
        if rep.status is ReportStatus.POSE and rep.pose is not None:
            exy, eth = errors(rep.pose.to_array(), true)
            e_xy.append(exy)
            e_th.append(eth)
            rxy, rth = errors(icp_point_to_line(fm, pts, prior), true)
            r_xy.append(rxy)
            r_th.append(rth)
    ex = 100 * np.array(e_xy)
    et = np.array(e_th)
    rx = 100 * np.array(r_xy)
    rt = np.array(r_th)
    print(
        f" tracking on {name}: {trials} scans; POSE {status[ReportStatus.POSE]}, "
        f"PARTIAL {status[ReportStatus.PARTIAL]}, NONE {status[ReportStatus.NONE]}"
    )
    m_x, p_x = float(np.median(ex)), float(np.percentile(ex, 95))
    m_t, p_t = float(np.median(et)), float(np.percentile(et, 95))
    oks = [m_x <= 0.5, m_t <= 0.1, p_x <= 1.0, p_t <= 0.3]
    line("median position error", f"{m_x:.3f} cm", "<= 0.5 cm", oks[0])
    line("median heading error", f"{m_t:.4f} deg", "<= 0.1 deg", oks[1])
    line("95th percentile position error", f"{p_x:.3f} cm", "<= 1 cm", oks[2])
    line("95th percentile heading error", f"{p_t:.4f} deg", "<= 0.3 deg", oks[3])
    print(
        f"  reference point-to-line LS (same scans): median {np.median(rx):.3f} cm / "
        f"{np.median(rt):.4f} deg, p95 {np.percentile(rx, 95):.3f} cm / "
        f"{np.percentile(rt, 95):.4f} deg; Hough/reference median ratio "
        f"{m_x / max(float(np.median(rx)), 1e-9):.2f} (position), "
        f"{m_t / max(float(np.median(rt)), 1e-9):.2f} (heading)"
    )
    return all(oks)


def laser_config() -> HoughConfig:
    """The Hough settings of the shipped 360-degree laser robot (``laser-office.yaml``)."""
    robot = load_robot(ROBOTS / "laser-office.yaml")
    (spec,) = [s for s in robot.localizers if s.kind == "hough"]
    assert isinstance(spec.config, HoughConfig)
    return spec.config


def bench_global(fm: FieldMap, trials: int, rng: np.random.Generator) -> tuple[bool, list[float]]:
    loc = HoughLocalizer("hough", laser_config(), fm)
    top1 = top3 = 0
    parallel = top1_obs = top3_obs = 0
    times: list[float] = []
    done = 0
    while done < trials:
        true = random_pose(fm, rng, 0.3)
        if wall_distance(fm, true) < 0.3 or not inside_closed(loc.ref, true):
            continue
        done += 1
        # the same hiding draw as simulate_scan, to tell unobservable scans
        state = rng.bit_generator.state
        pts = simulate_scan(loc.ref, true, rng, 360, 0.02, 0.2, 0.3, max_range=10.0, laser=True)
        after = rng.bit_generator.state
        rng.bit_generator.state = state
        vis = visible_segments(loc.ref, true[:2], 10.0) & fm.seg_is_wall
        seen = np.flatnonzero(vis)
        n_hide = round(0.3 * len(seen))
        hidden = np.zeros(len(vis), dtype=bool)
        if n_hide:
            hidden[rng.choice(seen, size=n_hide, replace=False)] = True
        rng.bit_generator.state = after
        left = loc.ref.seg_alpha[vis & ~hidden]
        spread = bool(
            len(left) >= 2
            and np.max(np.abs(np.sin(left[:, None] - left[None, :]))) > math.sin(math.radians(15))
        )
        parallel += not spread
        t0 = time.perf_counter()
        rep = loc.search(pts, 0.0, top_k=3)
        times.append(time.perf_counter() - t0)
        hits = [
            math.hypot(p.x - true[0], p.y - true[1]) < 0.1
            and abs(wrap_angle(p.theta - true[2])) < math.radians(3)
            for p, _ in rep.candidates
        ]
        t1 = bool(hits[:1] == [True])
        t3 = any(hits[:3])
        top1 += t1
        top3 += t3
        top1_obs += t1 and spread
        top3_obs += t3 and spread
    n_obs = trials - parallel
    print(
        f" global mode on office ({trials} random poses, 360-beam laser; {parallel} scans "
        "have only parallel walls left in view, their ends fixing the position along them):"
    )
    ok1 = top1 / trials >= 0.98
    ok3 = top3 / trials >= 0.995
    line("true pose is the top candidate", f"{100 * top1 / trials:.1f} %", ">= 98 %", ok1)
    line("true pose within the top 3", f"{100 * top3 / trials:.1f} %", ">= 99.5 %", ok3)
    if n_obs:
        print(
            f"  (excluding the {parallel} parallel-wall scans: top 1 "
            f"{100 * top1_obs / n_obs:.1f} %, top 3 {100 * top3_obs / n_obs:.1f} %)"
        )
    return ok1 and ok3, times


def bench_symmetric(fm: FieldMap, trials: int, rng: np.random.Generator) -> bool:
    loc = HoughLocalizer("hough", HoughConfig(), fm)
    good = 0
    for _ in range(trials):
        true = random_pose(fm, rng, 0.5)
        pts = simulate_scan(loc.ref, true, rng, 360, 0.02, 0.2, 0.0, max_range=12.0)
        rep = loc.search(pts, 0.0, top_k=4)
        mirror = np.array([-true[0], -true[1], wrap_angle(float(true[2]) + math.pi)])
        found = [
            any(
                math.hypot(p.x - q[0], p.y - q[1]) < 0.1
                and abs(wrap_angle(p.theta - q[2])) < math.radians(3)
                for p, _ in rep.candidates
            )
            for q in (true, mirror)
        ]
        good += all(found) and rep.quality.get("ambiguous") is True
    ok = good == trials
    print(f" symmetric SPL field ({trials} poses, 360 points, no hiding):")
    line("both mirror poses returned and ambiguous", f"{good}/{trials}", "all", ok)
    return ok


def bench_speed(fm: FieldMap, rng: np.random.Generator, global_times: list[float]) -> bool:
    loc = HoughLocalizer("hough", HoughConfig(), fm)
    scans: list[tuple[np.ndarray, np.ndarray]] = []
    while len(scans) < 40:
        true = random_pose(fm, rng, 0.3)
        pts = simulate_scan(loc.ref, true, rng, 360, 0.02, 0.2, 0.3, max_range=6.0)
        if len(pts) == 360:
            scans.append((true, pts))
    t_track: list[float] = []
    t_vote: list[float] = []
    t_cv: list[float] = []
    ht = loc.transform
    for rep_i in range(8):
        for true, pts in scans:
            prior = true + np.array([0.1, -0.1, math.radians(5.0)])
            t0 = time.perf_counter()
            loc.track(pts, prior, PRIOR_COV, 0.0)
            t_track.append(time.perf_counter() - t0)
            k = ht.k_rho_for(pts)
            t0 = time.perf_counter()
            vote_kernel(pts, ht.cos_over_d, ht.sin_over_d, k)
            t_vote.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            cv2_lines(pts, ht.d_theta, ht.d_rho, k, 10, 40)
            t_cv.append(time.perf_counter() - t0)
        del rep_i
    med = 1e3 * float(np.median(t_track))
    p99 = 1e3 * float(np.percentile(t_track, 99))
    v = 1e6 * float(np.median(t_vote))
    c = 1e6 * float(np.median(t_cv))
    g = 1e3 * float(np.median(global_times))
    print(" speed (360 points, 1 deg x 2 cm grid, SPL map):")
    oks = [med <= 1.0, p99 <= 2.0, v <= 1.5 * c, g <= 20.0]
    line("tracking localization, median", f"{med:.3f} ms", "<= 1 ms", oks[0])
    line("tracking localization, p99", f"{p99:.3f} ms", "<= 2 ms", oks[1])
    line(
        f"voting alone {v:.0f} us vs cv2.HoughLinesPointSet {c:.0f} us",
        f"ratio {v / c:.2f}",
        "<= 1.5",
        oks[2],
    )
    line("global mode (office, 360-beam laser), median", f"{g:.2f} ms", "<= 20 ms", oks[3])
    return all(oks)


def bench_cycle_lines(fm: FieldMap) -> None:
    """Line detection on the scans of the recorded golden nominal RoboCup log (the
    per-cycle path the localizer runs, against the full-grid compiled path in the same
    run): informational, no target."""
    from fusion.logio import read_cycles
    from fusion.types import RangePointsRecord
    from localizers.hough import detect_lines, find_lines

    loc = HoughLocalizer("hough", HoughConfig(), fm)
    ht, params = loc.transform, loc.line_params
    scans = [
        np.ascontiguousarray(loc.usable(np.asarray(r.points, dtype=np.float64).reshape(-1, 2)))
        for c in read_cycles(GOLDEN / "nominal.jsonl.gz")
        for r in c.records
        if isinstance(r, RangePointsRecord) and len(r.points)
    ]
    t_fast: list[float] = []
    t_full: list[float] = []
    for pts in scans[:3]:  # compile or load both paths first
        find_lines(pts, ht, params)
        detect_lines(pts, ht, params)
    for _ in range(5):
        for pts in scans:
            t0 = time.perf_counter()
            find_lines(pts, ht, params)
            t_fast.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            detect_lines(pts, ht, params)
            t_full.append(time.perf_counter() - t0)
    f = 1e6 * float(np.median(t_fast))
    g = 1e6 * float(np.median(t_full))
    n = float(np.median([len(p) for p in scans]))
    print(f" line detection per scan ({len(scans)} scans of tests/golden/nominal.jsonl.gz, "
          f"median {n:.0f} points):")
    print(f"  per-cycle path (find_lines) {f:.0f} us; full-grid compiled path (detect_lines) "
          f"{g:.0f} us; ratio {f / g:.2f}")


def main() -> None:
    """Print every target of issue 3 with the measured figure and PASS/FAIL."""
    spl = load_map(MAPS / "spl-2020.yaml")
    f2000 = load_map(MAPS / "robocup-f2000-1999.yaml")
    office = load_map(MAPS / "office.yaml")
    print("Hough map matching (issue 3); sigma 2 cm, 20 % outliers, 30 % of segments hidden")
    results = [
        bench_tracking("spl-2020", spl, 300, np.random.default_rng(1)),
        bench_tracking("robocup-f2000-1999", f2000, 300, np.random.default_rng(2)),
    ]
    ok_g, times = bench_global(office, 200, np.random.default_rng(3))
    results.append(ok_g)
    results.append(bench_symmetric(spl, 20, np.random.default_rng(4)))
    results.append(bench_speed(spl, np.random.default_rng(5), times))
    bench_cycle_lines(f2000)
    print(f" overall: {sum(results)}/{len(results)} groups of targets pass")


if __name__ == "__main__":
    main()
