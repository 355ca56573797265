"""The comparison report: tables (markdown, CSV, JSON), plots (PNG) and an HTML page.

Files written in the report folder ``OUT`` (docs/compare.md describes each column):

- ``summary.csv``: one row per policy, pooled over the logs;
- ``metrics.csv``: one row per log and policy;
- ``recovery.csv``: one row per crash or kidnap and policy;
- ``rules.csv``: per log and policy, the cycles each rule fired in, and the cycles and
  seconds in each mode;
- ``metrics.json``: all of it, with the thresholds used and each run's provenance (the
  version, the sha256 of its map, log, rule and robot files, the seed);
- ``report.md``: the tables in markdown, with the rules and modes and the provenance;
- ``plots/trajectories-LOG.png``, ``plots/errors-LOG.png``, ``plots/cdf.png``;
- ``index.html``: the tables and the plots (relative paths) on one page.

Numbers in CSV and JSON are unrounded (JSON ``null`` for a value that does not exist, such
as an RMSE without ground truth); markdown and HTML round them for reading.
"""

from __future__ import annotations

import csv
import html
import io
import json
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict
from pathlib import Path
from typing import Any, Final

from fusion.compare.metrics import (
    ErrorSeries,
    Metrics,
    Trajectory,
    error_series,
    read_trajectory,
    read_truth,
)
from fusion.compare.rulestats import RuleStats
from fusion.compare.runner import Comparison, RunResult, iter_runs
from fusion.provenance import project_version

__all__ = ["COLUMNS", "LogPlots", "log_plots", "rule_rows", "rules_markdown",
           "summary_markdown", "table_rows", "write_report"]


def _f(digits: int) -> Callable[[Any], str]:
    def fmt(v: Any) -> str:
        return "-" if v is None else f"{v:.{digits}f}"
    return fmt


def _pct(v: Any) -> str:
    return "-" if v is None else f"{100.0 * v:.1f} %"


def _int(v: Any) -> str:
    return "-" if v is None else str(int(v))


COLUMNS: Final[tuple[tuple[str, str, Callable[[Any], str]], ...]] = (
    ("pos_rmse_m", "pos RMSE (m)", _f(3)),
    ("pos_p95_m", "pos p95 (m)", _f(3)),
    ("pos_max_m", "pos max (m)", _f(3)),
    ("head_rmse_deg", "head RMSE (deg)", _f(2)),
    ("head_p95_deg", "head p95 (deg)", _f(2)),
    ("head_max_deg", "head max (deg)", _f(1)),
    ("within_10cm_5deg", "<=10cm/5deg", _pct),
    ("within_20cm_10deg", "<=20cm/10deg", _pct),
    ("jumps_over_1m", "jumps >1m", _int),
    ("wrong_fixes", "wrong fixes", _int),
    ("mean_recovery_s", "recovery (s)", _f(2)),
    ("not_recovered", "not recovered", _int),
    ("cycles_per_s", "cycles/s", _f(0)),
)
"""The metric columns of every table: key in metrics.json / CSV, header, display format."""


def table_rows(cmp: Comparison) -> tuple[list[dict[str, Any]], list[dict[str, Any]],
                                         list[dict[str, Any]]]:
    """The report's three tables as rows of plain values: (summary, per run, recovery)."""
    summary = [{"policy": label, **_flat(m)} for label, m in cmp.summary.items()]
    runs = [{"log": r.job.log_label, "policy": r.job.policy_label, **_flat(r.metrics)}
            for r in cmp.results]
    rec = [{"log": r.job.log_label, "policy": r.job.policy_label, "t": x.t,
            "kind": x.kind, "recovery_s": x.seconds}
           for r in cmp.results for x in r.metrics.recoveries]
    return summary, runs, rec


def _flat(m: Metrics) -> dict[str, Any]:
    d = m.to_dict()
    d.pop("recoveries")
    return d


def _csv(path: Path, rows: Sequence[dict[str, Any]], fields: Sequence[str]) -> None:
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(fields), extrasaction="ignore")
        w.writeheader()
        for row in rows:
            w.writerow({k: ("" if row.get(k) is None else row.get(k)) for k in fields})


def _md_table(rows: Sequence[dict[str, Any]], keys: Sequence[str]) -> str:
    heads, fmts = [], []
    for k in keys:
        col = next((c for c in COLUMNS if c[0] == k), None)
        heads.append(col[1] if col else k)
        fmts.append(col[2] if col else (lambda v: "-" if v is None else str(v)))
    align = ["---:" if any(c[0] == k for c in COLUMNS) else "---" for k in keys]
    lines = ["| " + " | ".join(heads) + " |", "|" + "|".join(align) + "|"]
    for row in rows:
        lines.append("| " + " | ".join(f(row.get(k)) for k, f in zip(keys, fmts, strict=True))
                     + " |")
    return "\n".join(lines)


_METRIC_KEYS: Final = [c[0] for c in COLUMNS]


def summary_markdown(cmp: Comparison) -> str:
    """The per-policy summary table in markdown (what ``fusion compare`` prints)."""
    summary, _, _ = table_rows(cmp)
    return _md_table(summary, ["policy", *_METRIC_KEYS])


def _recovery_md(rec: Sequence[dict[str, Any]], policies: Sequence[str]) -> str:
    """Events down, policies across: recovery time in s, or "not recovered"."""
    events: dict[tuple[str, float, str], dict[str, Any]] = {}
    for row in rec:
        key = (row["log"], row["t"], row["kind"])
        events.setdefault(key, {})[row["policy"]] = row["recovery_s"]
    lines = ["| log | t (s) | event | " + " | ".join(policies) + " |",
             "|---|---:|---|" + "---:|" * len(policies)]
    for (log, t, kind), by in events.items():
        cells = ["never" if by.get(p) is None else f"{by[p]:.2f}" for p in policies]
        lines.append(f"| {log} | {t:.2f} | {kind} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


# --------------------------------------------------------------------------- rules, provenance


def rule_rows(cmp: Comparison) -> list[dict[str, Any]]:
    """``rules.csv``: one row per log, policy and rule (``what`` = ``rule``: the cycles
    it fired in) or mode (``what`` = ``mode``: its cycles and seconds)."""
    rows: list[dict[str, Any]] = []
    for r in cmp.results:
        base = {"log": r.job.log_label, "policy": r.job.policy_label}
        rows += [{**base, "what": "mode", "name": m, "cycles": r.rules.mode_cycles[m],
                  "seconds": sec} for m, sec in r.rules.mode_s.items()]
        rows += [{**base, "what": "rule", "name": k, "cycles": n, "seconds": None}
                 for k, n in r.rules.fired.items()]
    return rows


def _share(part: float, whole: float) -> str:
    return "-" if whole <= 0 else f"{100.0 * part / whole:.1f} %"


def rules_markdown(stats: dict[str, RuleStats]) -> str:
    """Per policy (pooled over the logs): time in each mode, then each rule's firings."""
    lines = ["| policy | mode / rule | cycles | share of cycles | time (s) | share of time |",
             "|---|---|---:|---:|---:|---:|"]
    for policy, st in stats.items():
        for m, sec in st.mode_s.items():
            n = st.mode_cycles[m]
            lines.append(f"| {policy} | mode {m} | {n} | {_share(n, st.cycles)} | "
                         f"{sec:.1f} | {_share(sec, st.duration_s)} |")
        for rule, n in st.fired.items():
            lines.append(f"| {policy} | rule {rule} | {n} | {_share(n, st.cycles)} | - | - |")
    return "\n".join(lines)


def _provenance_rows(cmp: Comparison) -> list[dict[str, Any]]:
    rows = []
    for r in cmp.results:
        files = r.provenance.files
        row: dict[str, Any] = {"log": r.job.log_label, "policy": r.job.policy_label}
        for role in ("log", "map", "rules", "robot"):
            fh = files.get(role)
            key = "log_file" if role == "log" else role
            row[key] = "-" if fh is None else f"{Path(fh.path).name} {fh.sha256[:12]}"
        row["seed"] = ", ".join(f"{k} {v}" for k, v in r.provenance.seeds.items()) or "-"
        rows.append(row)
    return rows


def _versions(cmp: Comparison) -> str:
    found = sorted({r.provenance.version for r in cmp.results}) or [project_version()]
    return ", ".join(found)


# --------------------------------------------------------------------------- plots


LogPlots = tuple[list[tuple[str, Path]], dict[str, ErrorSeries]]
"""One log's plots (caption, file) and its runs' error series by policy."""


def log_plots(plot_dir: Path, runs: Sequence[RunResult]) -> LogPlots:
    """One log's two plots in ``plot_dir`` (trajectories, errors over time) and its runs'
    error series by policy; ``runs`` are the log's runs in policy order.

    :func:`fusion.compare.run.compare` draws them in a worker as soon as the log's
    replays are done; :func:`write_report` takes them (``drawn``) or draws them."""
    from fusion.compare import plots
    from fusion.compare.policy import cached_map

    plot_dir.mkdir(parents=True, exist_ok=True)
    first = runs[0]
    log = first.job.log_label
    truth, _ = read_truth(first.job.log)
    field_map = cached_map(first.job.map)
    trajs: dict[str, Trajectory] = {}
    series: dict[str, tuple[ErrorSeries, Trajectory]] = {}
    for r in runs:
        traj = read_trajectory(r.job.estimates)
        err = error_series(traj, truth, r.job.thresholds.tolerance_s)
        trajs[r.job.policy_label] = traj
        series[r.job.policy_label] = (err, traj)
    p_traj = plots.save_trajectories(plot_dir / f"trajectories-{log}.png", field_map, truth,
                                     trajs, title=f"{log}: trajectories")
    p_err = plots.save_errors(plot_dir / f"errors-{log}.png", series, first.events,
                              title=f"{log}: error over time, mode, localizers applied "
                              "(+name) and rules fired")
    return ([(f"{log}: trajectories over the map", p_traj), (f"{log}: error over time", p_err)],
            {label: err for label, (err, _) in series.items()})


def _plots(cmp: Comparison, plot_dir: Path, n_jobs: int = 1,
           drawn: Mapping[str, LogPlots] | None = None) -> list[tuple[str, Path]]:
    """Every log's plots (those not ``drawn`` yet, in ``n_jobs`` processes when there
    are several logs: drawing is most of the report's time) and the error CDF over all
    logs."""
    from fusion.compare import plots

    plot_dir.mkdir(parents=True, exist_ok=True)
    done = dict(drawn or {})
    todo = [log for log in cmp.logs if log not in done]
    runs = [list(iter_runs(cmp, log)) for log in todo]
    dirs = [plot_dir] * len(runs)
    if n_jobs > 1 and len(runs) > 1:
        with ProcessPoolExecutor(max_workers=min(n_jobs, len(runs))) as pool:
            done.update(zip(todo, pool.map(log_plots, dirs, runs), strict=True))
    else:
        done.update(zip(todo, map(log_plots, dirs, runs), strict=True))
    out: list[tuple[str, Path]] = []
    all_err: dict[str, list[ErrorSeries]] = {p: [] for p in cmp.policies}
    for files, errors in (done[log] for log in cmp.logs):
        out += files
        for label, err in errors.items():
            all_err[label].append(err)
    p = plots.save_cdf(plot_dir / "cdf.png", all_err, title="error CDF over all logs")
    out.insert(0, ("error CDFs per policy, all logs", p))
    return out


# --------------------------------------------------------------------------- html


def _html_table(rows: Sequence[dict[str, Any]], keys: Sequence[str]) -> str:
    out = io.StringIO()
    out.write("<table>\n<tr>")
    for k in keys:
        col = next((c for c in COLUMNS if c[0] == k), None)
        out.write(f"<th>{html.escape(col[1] if col else k)}</th>")
    out.write("</tr>\n")
    for row in rows:
        out.write("<tr>")
        for k in keys:
            col = next((c for c in COLUMNS if c[0] == k), None)
            v = row.get(k)
            text = col[2](v) if col else ("-" if v is None else str(v))
            cls = ' class="num"' if col else ""
            out.write(f"<td{cls}>{html.escape(text)}</td>")
        out.write("</tr>\n")
    out.write("</table>\n")
    return out.getvalue()


_CSS: Final = """body{font-family:sans-serif;margin:2em;max-width:80em}
table{border-collapse:collapse;margin:1em 0;font-size:0.9em}
th,td{border:1px solid #ccc;padding:0.25em 0.6em}th{background:#f0f0f0}
td.num{text-align:right;font-variant-numeric:tabular-nums}
img{max-width:100%;border:1px solid #ddd;margin:0.5em 0}"""


def _html_rules(stats: dict[str, RuleStats]) -> str:
    rows = []
    for policy, st in stats.items():
        rows += [{"policy": policy, "mode / rule": f"mode {m}", "cycles": st.mode_cycles[m],
                  "share": _share(st.mode_cycles[m], st.cycles), "time (s)": f"{sec:.1f}",
                  "share of time": _share(sec, st.duration_s)}
                 for m, sec in st.mode_s.items()]
        rows += [{"policy": policy, "mode / rule": f"rule {k}", "cycles": n,
                  "share": _share(n, st.cycles)} for k, n in st.fired.items()]
    return _html_table(rows, ["policy", "mode / rule", "cycles", "share", "time (s)",
                              "share of time"])


def _html(cmp: Comparison, tables: tuple[list[dict[str, Any]], ...],
          plots: Sequence[tuple[str, Path]]) -> str:
    summary, runs, rec = tables
    parts = [
        "<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\">",
        "<title>fusion compare</title>", f"<style>{_CSS}</style></head><body>",
        "<h1>Fusion policy comparison</h1>",
        f"<p>{len(cmp.logs)} logs x {len(cmp.policies)} policies. Metric definitions: "
        "docs/compare.md. Tables as CSV: <a href=\"summary.csv\">summary.csv</a>, "
        "<a href=\"metrics.csv\">metrics.csv</a>, <a href=\"recovery.csv\">recovery.csv</a>; "
        "everything: <a href=\"metrics.json\">metrics.json</a>.</p>",
        "<h2>Summary (pooled over the logs)</h2>",
        _html_table(summary, ["policy", *_METRIC_KEYS]),
        "<h2>Per log</h2>",
        _html_table(runs, ["log", "policy", *_METRIC_KEYS]),
    ]
    if rec:
        parts += ["<h2>Recovery after crashes and kidnaps (s)</h2>",
                  _html_table(rec, ["log", "kind", "t", "policy", "recovery_s"])]
    parts += ["<h2>Rules fired and time in each mode (pooled over the logs)</h2>",
              _html_rules(cmp.rules_by_policy()),
              f"<h2>Provenance</h2><p>hough-fusion {html.escape(_versions(cmp))}; "
              "sha256 (first 12 digits; in full in metrics.json)</p>",
              _html_table(_provenance_rows(cmp),
                          ["log", "policy", "log_file", "map", "rules", "robot", "seed"])]
    if plots:
        parts.append("<h2>Plots</h2>")
        for caption, p in plots:
            rel = p.relative_to(cmp.out.resolve()).as_posix()
            parts.append(f"<h3>{html.escape(caption)}</h3>"
                         f"<img src=\"{html.escape(rel)}\" alt=\"{html.escape(caption)}\">")
    parts.append("</body></html>\n")
    return "\n".join(parts)


# --------------------------------------------------------------------------- all


def write_report(cmp: Comparison, plots: bool = True, n_jobs: int = 1,
                 drawn: Mapping[str, LogPlots] | None = None) -> list[Path]:
    """Write every report file into ``cmp.out``, the plots in ``n_jobs`` processes
    (the logs' plots already ``drawn`` by :func:`log_plots` into ``cmp.out / "plots"``
    are taken as they are); returns their paths."""
    out = cmp.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    tables = table_rows(cmp)
    summary, runs, rec = tables
    _csv(out / "summary.csv", summary, ["policy", "cycles", "matched", *_METRIC_KEYS,
                                        "recovered"])
    _csv(out / "metrics.csv", runs, ["log", "policy", "cycles", "matched", *_METRIC_KEYS,
                                     "recovered"])
    _csv(out / "recovery.csv", rec, ["log", "policy", "t", "kind", "recovery_s"])
    _csv(out / "rules.csv", rule_rows(cmp), ["log", "policy", "what", "name", "cycles",
                                             "seconds"])
    by_policy = cmp.rules_by_policy()
    th = cmp.results[0].job.thresholds if cmp.results else None
    doc = {
        "thresholds": asdict(th) if th else None,
        "version": _versions(cmp),
        "summary": [{"policy": k, **m.to_dict(), "rules": by_policy[k].to_dict()}
                    for k, m in cmp.summary.items()],
        "runs": [{"log": r.job.log_label, "policy": r.job.policy_label,
                  "log_file": r.job.log, "estimates": r.job.estimates,
                  "bad_lines": r.bad_lines, **r.metrics.to_dict(),
                  "rules": r.rules.to_dict(), "provenance": r.provenance.to_dict()}
                 for r in cmp.results],
    }
    (out / "metrics.json").write_text(json.dumps(doc, indent=1) + "\n")
    md = ["# Fusion policy comparison", "", "## Summary (pooled over the logs)", "",
          _md_table(summary, ["policy", *_METRIC_KEYS]), "", "## Per log", "",
          _md_table(runs, ["log", "policy", *_METRIC_KEYS]), ""]
    if rec:
        md += ["## Recovery after crashes and kidnaps (s)", "",
               _recovery_md(rec, cmp.policies), ""]
    md += ["## Rules fired and time in each mode (pooled over the logs)", "",
           rules_markdown(by_policy), "",
           "## Provenance", "", f"hough-fusion {_versions(cmp)}; sha256 (first 12 digits; "
           "in full in metrics.json):", "",
           _md_table(_provenance_rows(cmp), ["log", "policy", "log_file", "map", "rules",
                                             "robot", "seed"]), ""]
    made = [out / "summary.csv", out / "metrics.csv", out / "recovery.csv",
            out / "rules.csv", out / "metrics.json", out / "report.md"]
    plot_files = _plots(cmp, out / "plots", n_jobs, drawn) if plots and cmp.results else []
    if plot_files:
        md += ["## Plots", ""]
        md += [f"![{c}]({p.relative_to(out).as_posix()})" for c, p in plot_files]
        md.append("")
    (out / "report.md").write_text("\n".join(md))
    (out / "index.html").write_text(_html(cmp, tables, plot_files))
    return [*made, out / "index.html", *(p for _, p in plot_files)]
