"""The command line as users and outside tools call it: outputs, messages, exit codes."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import pytest
from fresh import modules_after
from paths import F2000_MAP, RULES, TEST_DATA

from fusion.cli import COMMANDS, main

F2000 = str(F2000_MAP)


def write_log(path: Path, lines: list[str]) -> str:
    path.write_text("\n".join(lines) + "\n")
    return str(path)


def odo(t: float, x: float) -> str:
    return json.dumps({"t": t, "type": "odometry", "pose": [x, 0.0, 0.0]})


@pytest.fixture
def small_log(tmp_path: Path) -> str:
    lines = [json.dumps({"t": 0.0, "type": "initial_pose", "pose": [1.0, 2.0, 0.0]})]
    lines += [odo(i * 0.1, i * 0.05) for i in range(10)]
    return write_log(tmp_path / "log.jsonl", lines)


def estimates(path: Path) -> list[dict[str, object]]:
    return [json.loads(line) for line in path.read_text().splitlines()]


def test_run_odometry_writes_one_estimate_per_odometry_record(
        small_log: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "est.jsonl"
    rc = main(["run", "--map", F2000, "--log", small_log, "--out", str(out),
               "--policy", "odometry"])
    assert rc == 0
    rows = estimates(out)
    assert len(rows) == 10
    assert rows[-1]["pose"] == pytest.approx([1.45, 2.0, 0.0])
    assert rows[0]["mode"] == "hold"
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("fusion run: policy odometry: 10 cycles, 0 skipped lines, "
                              "0 unknown records, 0 late records (0 used, 0 dropped), ")


def test_run_skips_bad_lines_with_warnings_and_strict_fails(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    log = write_log(tmp_path / "log.jsonl", [odo(0.0, 0.0), '{"t": 0.05, "type": "odom',
                                             '{"t": "x", "type": "compass"}', odo(0.1, 0.1)])
    out = tmp_path / "est.jsonl"
    assert main(["run", "--map", F2000, "--log", log, "--out", str(out),
                 "--policy", "odometry"]) == 0
    captured = capsys.readouterr().err
    assert f"warning: {log}:2: (line): invalid JSON" in captured
    assert f"warning: {log}:3: compass.t: expected a number, got a string" in captured
    assert "2 skipped lines" in captured
    assert len(estimates(out)) == 2
    assert all(math.isfinite(v) for row in estimates(out) for v in row["pose"])  # type: ignore[attr-defined]
    rc = main(["run", "--map", F2000, "--log", log, "--out", str(out), "--policy", "odometry",
               "--strict"])
    assert rc == 1
    assert capsys.readouterr().err.startswith(f"{log}:2:")


def test_run_unknown_policy_is_bad_usage(small_log: str, tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["run", "--map", F2000, "--log", small_log, "--out", str(tmp_path / "e"),
               "--policy", "hogh"])
    assert rc == 2
    assert capsys.readouterr().err == (
        "fusion run: error: unknown policy 'hogh' (built-in: odometry, hough, ekf; or a rule "
        "file); did you mean 'hough'?\n")


def test_run_invalid_map_names_file_line_and_key(small_log: str, tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "map.yaml"
    bad.write_text("name: x\nsegments:\n  - {id: a, kind: wall, strat: [0, 0], end: [1, 0]}\n")
    rc = main(["run", "--map", str(bad), "--log", small_log, "--out", str(tmp_path / "e")])
    assert rc == 2
    err = capsys.readouterr().err
    assert f"{bad}:3:5: segments[0].start: missing key" in err
    assert f"{bad}:3:25: segments[0].strat: unknown key" in err


def test_run_missing_log_is_a_failure(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    missing = str(tmp_path / "nope.jsonl")
    rc = main(["run", "--map", F2000, "--log", missing, "--out", str(tmp_path / "e"),
               "--policy", "odometry"])
    assert rc == 1
    assert capsys.readouterr().err == f"{missing}:0:0: (file): no such file\n"


def test_missing_required_argument_is_bad_usage(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["run", "--map", F2000])
    assert exc.value.code == 2
    assert "the following arguments are required: --log, --out" in capsys.readouterr().err


def test_check_reports_every_problem_and_exits_2(tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "rules.yaml"
    bad.write_text("name: r\nrules:\n  - name: a\n    when: hough.valdi\n    then: {}\n")
    rc = main(["check", str(bad), F2000])
    assert rc == 2
    out = capsys.readouterr().out
    assert out.startswith(f"{bad}:4:11: rules[0].when: unknown name 'hough.valdi'")
    assert "did you mean 'hough.valid'?" in out
    assert main(["check", F2000, str(RULES / "robocup.yaml")]) == 0


def test_check_tells_unknown_files(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    f = tmp_path / "what.yaml"
    f.write_text("colour: green\n")
    assert main(["check", str(f)]) == 2
    assert capsys.readouterr().out == (
        f"{f}:1:1: (document): cannot tell what this file is: expected a top-level "
        "'segments' (map), 'rules' (rules), 'localizers' (robot), 'duration_s' (scenario), "
        "'focal_length_mm' (camera)\n")


def test_explain_says_which_rule_fired_and_why(tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    lines = [json.dumps({"t": 0.0, "type": "initial_pose", "pose": [0.0, 0.0, 0.0]}),
             json.dumps({"t": 0.0, "type": "context", "values": {"nearest_robot_m": 0.5}})]
    lines += [odo(i * 0.1, 0.0) for i in range(5)]
    log = write_log(tmp_path / "log.jsonl", lines)
    assert main(["explain", "--log", log, "--map", F2000, "--at", "0.21"]) == 0
    out = capsys.readouterr().out
    assert out.splitlines()[0] == "cycle 2 at t = 0.200 s, policy robocup"
    assert "rule no-compass-near-robots fired because nearest_robot_m = 0.5" in out
    assert "ignore compass" in out


def test_explain_refuses_dead_reckoning(small_log: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["explain", "--log", small_log, "--map", F2000, "--at", "0",
                 "--policy", "odometry"]) == 2
    assert capsys.readouterr().err == (
        "fusion explain: error: policy 'odometry' makes no decisions to explain\n")


def test_debug_shows_the_traceback(tmp_path: Path) -> None:
    from fusion.errors import InputError

    with pytest.raises(InputError, match="no such file"):
        main(["--debug", "run", "--map", F2000, "--log", str(tmp_path / "x"),
              "--out", str(tmp_path / "e"), "--policy", "odometry"])


def test_import_carmen_beam_offset_turns_every_beam(tmp_path: Path) -> None:
    src = str(TEST_DATA / "carmen" / "freiburg-079-head.log")
    plain, turned = tmp_path / "a.jsonl", tmp_path / "b.jsonl"
    assert main(["import", "carmen", src, "--out", str(plain)]) == 0
    assert main(["import", "carmen", src, "--out", str(turned), "--beam-offset", "0.25"]) == 0

    def first_scan(p: Path) -> list[list[float]]:
        for line in p.read_text().splitlines():
            rec = json.loads(line)
            if rec["type"] == "range_points":
                return rec["points"]  # type: ignore[no-any-return]
        raise AssertionError("no scan")

    a, b = first_scan(plain), first_scan(turned)
    assert len(a) == len(b) > 100
    for (x0, y0), (x1, y1) in zip(a, b, strict=True):
        turn = math.degrees(math.atan2(y1, x1) - math.atan2(y0, x0))
        assert turn == pytest.approx(0.25, abs=1e-6)
        assert math.hypot(x0, y0) == pytest.approx(math.hypot(x1, y1), abs=1e-9)


def test_run_trace_writes_every_cycles_decision(tmp_path: Path) -> None:
    lines = [json.dumps({"t": 0.0, "type": "initial_pose", "pose": [0.0, 0.0, 0.0]}),
             json.dumps({"t": 0.0, "type": "context", "values": {"nearest_robot_m": 0.5}})]
    lines += [odo(i * 0.1, 0.0) for i in range(4)]
    log = write_log(tmp_path / "log.jsonl", lines)
    trace = tmp_path / "trace.jsonl"
    assert main(["run", "--map", F2000, "--log", log, "--out", str(tmp_path / "e.jsonl"),
                 "--trace", str(trace)]) == 0
    recs = [json.loads(x) for x in trace.read_text().splitlines()]
    assert len(recs) == 4
    first = recs[0]
    assert first["strategy"] == "passive"
    assert "no-compass-near-robots" in first["fired"]
    fired = next(f for f in first["trace"] if f["rule"] == "no-compass-near-robots")
    assert fired["values"]["nearest_robot_m"] == 0.5
    assert set(first["reports"]) == {"odometry", "hough", "landmarks", "compass"}
    assert first["reports"]["hough"]["status"] == "none"
    assert first["pose"] == [0.0, 0.0, 0.0]


def _sub_parsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


def test_command_names_are_what_the_modules_register() -> None:
    from fusion import cli

    assert set(cli.COMMAND_NAMES.values()) == set(cli.COMMANDS)
    full = _sub_parsers(cli.build_parser())
    assert list(full) == [next(n for n, m in cli.COMMAND_NAMES.items() if m == mod)
                          for mod in cli.COMMANDS]
    for name, parser in full.items():
        alone = _sub_parsers(cli.build_parser(name))
        assert list(alone) == [name]
        # the same parser: the same help, the same usage in its error messages
        assert alone[name].format_help() == parser.format_help()
        assert alone[name].prog == parser.prog == f"fusion {name}"


@pytest.mark.parametrize(("argv", "command"), [
    (["run", "--log", "x"], "run"),
    (["--debug", "run", "--help"], "run"),
    (["--deb", "import", "carmen"], "import"),
    (["--help", "run"], None),
    (["-h"], None),
    (["--he", "run"], None),
    (["--", "run"], None),
    ([], None),
    (["bogus"], "bogus"),
])
def test_command_of_finds_the_sub_command(argv: list[str], command: str | None) -> None:
    from fusion.cli import _command_of

    assert _command_of(argv) == command


def test_help_and_errors_are_those_of_the_full_parser(
        capsys: pytest.CaptureFixture[str]) -> None:
    from fusion.cli import build_parser

    with pytest.raises(SystemExit) as stop:
        main(["--help"])
    assert stop.value.code == 0
    assert capsys.readouterr().out == build_parser().format_help()
    with pytest.raises(SystemExit) as stop:
        main(["bogus"])
    assert stop.value.code == 2
    assert "argument COMMAND: invalid choice: 'bogus' (choose from 'run', 'check'," in (
        capsys.readouterr().err)


def test_a_commands_description_is_its_entrys_docstring() -> None:
    """One text for ``fusion NAME --help`` and the reader of the code: the entry's
    docstring; and a parse sets that entry."""
    import importlib
    import inspect

    from fusion import cli

    for name, parser in _sub_parsers(cli.build_parser()).items():
        module = importlib.import_module(f"fusion.commands.{cli.COMMAND_NAMES[name]}")
        doc = inspect.getdoc(module.run)
        assert doc is not None
        assert parser.description == doc
        assert doc.split()[:3] == parser.format_help().split("\n\n")[1].split()[:3]
        assert parser.get_default("run") is module.run


def test_a_command_without_a_docstring_is_refused() -> None:
    from fusion.commands.common import add_command

    def run(args: argparse.Namespace) -> int:
        return 0

    sub = argparse.ArgumentParser().add_subparsers()
    with pytest.raises(ValueError, match="the entry of fusion bare needs a docstring"):
        add_command(sub, "bare", run, "no description")


def test_usage_errors_of_a_command_exit_2_with_its_name(
        capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["demo", "--duration", "0"]) == 2
    assert capsys.readouterr().err == "fusion demo: error: --duration must be > 0\n"


def test_run_imports_no_other_command() -> None:
    # fusion.commands.common, what every command's parser is built with, is no command
    loaded = modules_after(
        "from fusion.cli import main\n"
        "try:\n    main(['run', '--help'])\nexcept SystemExit:\n    pass\n"
    )
    commands = {m for m in loaded
                if m.startswith("fusion.commands.") and m.rpartition(".")[2] in COMMANDS}
    assert commands == {"fusion.commands.run"}
