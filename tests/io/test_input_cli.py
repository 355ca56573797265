"""Issue 18 as a new user meets it: every deliberate mistake gets a clear error and loses
nothing (outputs, YAML, logs, exit codes, the command line)."""

from __future__ import annotations

import gzip
import io
import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from paths import CONFIGS, F2000_MAP, GOLDEN, ROBOTS, SCENARIOS

import fusion.commands.run as run_command
from fusion.cli import main
from fusion.errors import InputError
from fusion.maps import load_map
from fusion.outputs import refuse_clobber, safe_outputs, same_file
from fusion.yamlio import MAP_LIMITS, YamlLimits, load_yaml, load_yaml_text

MAP = str(F2000_MAP)
LOG = GOLDEN / "nominal.jsonl.gz"


def _log(path: Path, lines: int = 120) -> Path:
    with gzip.open(LOG, "rb") as f:
        path.write_bytes(b"".join(f.readline() for _ in range(lines)))
    return path


def _run(*args: str) -> int:
    return main(["run", "--map", MAP, "--policy", "odometry", *args])


# ----------------------------------------------------------------- 1. outputs never clobber


@pytest.mark.parametrize("how", ["same", "dotdot", "symlink", "hardlink"])
def test_run_refuses_an_output_that_is_its_log(tmp_path: Path, how: str,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    log = _log(tmp_path / "x.jsonl")
    before = log.read_bytes()
    (tmp_path / "sub").mkdir()
    out = {"same": log, "dotdot": tmp_path / "sub" / ".." / "x.jsonl",
           "symlink": tmp_path / "link.jsonl", "hardlink": tmp_path / "hard.jsonl"}[how]
    if how == "symlink":
        out.symlink_to(log)
    if how == "hardlink":
        os.link(log, out)
    est = str(tmp_path / "est.jsonl")
    for option, args in (("--out", ["--out", str(out)]),
                         ("--trace", ["--out", est, "--trace", str(out)])):
        assert _run("--log", str(log), *args) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert err == [f"{out}:0:0: (file): {option} is the same file as --log ({log}): "
                       "refusing to write over an input"]
        assert log.read_bytes() == before
    assert not (tmp_path / "est.jsonl").exists()  # refused before anything was opened


def test_run_refuses_the_map_and_two_outputs_in_one_file(tmp_path: Path) -> None:
    log = _log(tmp_path / "x.jsonl")
    mp = tmp_path / "map.yaml"
    mp.write_text(Path(MAP).read_text())
    assert main(["run", "--map", str(mp), "--log", str(log), "--out", str(mp)]) == 2
    assert mp.read_text() == Path(MAP).read_text()
    est = tmp_path / "est.jsonl"
    assert _run("--log", str(log), "--out", str(est), "--trace", str(est)) == 2


def test_other_commands_refuse_to_write_over_their_input(tmp_path: Path) -> None:
    log = _log(tmp_path / "x.jsonl")
    before = log.read_bytes()
    assert main(["export", "tum", "--log", str(log), "--out", str(log)]) == 2
    scenario = tmp_path / "s.yaml"
    scenario.write_text((SCENARIOS / "robocup-nominal.yaml").read_text())
    assert main(["simulate", str(scenario), "--out", str(scenario)]) == 2
    assert main(["import", "carmen", str(log), "--out", str(log)]) == 2
    assert log.read_bytes() == before


def test_a_failed_run_leaves_the_previous_output(tmp_path: Path,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    log = _log(tmp_path / "x.jsonl")
    out = tmp_path / "est.jsonl"
    out.write_text("the previous estimates\n")

    def interrupted(log: Any, out_path: str, *args: Any, **kw: Any) -> Any:
        Path(out_path).write_text("half")  # the temporary file, not OUT
        raise KeyboardInterrupt

    monkeypatch.setattr(run_command, "replay", interrupted)
    assert _run("--log", str(log), "--out", str(out)) == 1
    assert out.read_text() == "the previous estimates\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["est.jsonl", "x.jsonl"]


def test_a_successful_run_replaces_the_output_whole(tmp_path: Path) -> None:
    log = _log(tmp_path / "x.jsonl")
    out = tmp_path / "est.jsonl"
    out.write_text("old\n")
    out.chmod(0o640)
    assert _run("--log", str(log), "--out", str(out), "--quiet") == 0
    rows = out.read_text().splitlines()
    assert rows
    assert all(json.loads(r)["t"] >= 0 for r in rows)
    assert out.stat().st_mode & 0o777 == 0o640  # the file's permissions are kept
    assert sorted(p.name for p in tmp_path.iterdir()) == ["est.jsonl", "x.jsonl"]


def test_safe_outputs_helpers(tmp_path: Path) -> None:
    a = tmp_path / "a"
    a.write_text("a")
    assert same_file(a, tmp_path / "." / "a")
    assert not same_file(a, tmp_path / "b")
    refuse_clobber({"--out": "-", "--trace": None}, {"--log": "-"})  # stdout, not given
    with safe_outputs({"--out": tmp_path / "new" / "b.jsonl.gz"}) as outs:
        temp = outs["--out"]
        assert temp is not None
        assert temp.endswith("-b.jsonl.gz")
        assert Path(temp).parent == tmp_path / "new"
        Path(temp).write_text("b")
    assert (tmp_path / "new" / "b.jsonl.gz").read_text() == "b"
    assert not Path(temp).exists()
    with pytest.raises(InputError, match=r":0:0: \(file\): is a directory, not a file$"):
        safe_outputs({"--out": tmp_path / "new"})


# ----------------------------------------------------------------- 2. bounded YAML


def _bomb(levels: int = 7) -> str:
    lines = ["name: bomb", "a0: &a0 [x, x, x, x, x, x, x, x, x]"]
    lines += [f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 9) + "]" for i in range(1, levels + 1)]
    return "\n".join([*lines, "segments: []", "rules: []"]) + "\n"


def test_alias_bombs_are_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rules = tmp_path / "rules.yaml"
    rules.write_text(_bomb().replace("segments: []\n", ""))
    assert main(["check", str(rules)]) == 2
    assert capsys.readouterr().out.splitlines() == [
        f"{rules}:3:10: a1[0]: YAML aliases ('*name') are not supported"]
    mp = tmp_path / "map.yaml"
    mp.write_text(_bomb().replace("rules: []\n", ""))
    assert main(["run", "--map", str(mp), "--log", str(_log(tmp_path / "x.jsonl")),
                 "--out", str(tmp_path / "e.jsonl")]) == 2
    assert capsys.readouterr().err.splitlines() == [
        f"{mp}:3:10: a1[0]: YAML aliases ('*name') are not supported"]
    with pytest.raises(InputError, match="aliases"):  # an alias to itself
        load_yaml_text("a: &a [*a]\n", "self.yaml")


def test_size_node_and_depth_limits(tmp_path: Path) -> None:
    big = tmp_path / "big.yaml"
    with open(big, "wb") as f:  # a sparse file of 100 MB: only 1 MiB + 1 byte is read
        f.truncate(100 * 1024 * 1024)
    with pytest.raises(InputError) as exc:
        load_yaml(big)
    assert str(exc.value) == (f"{big}:1:1: (file): the file is 104.9 MB, more than the 1.0 MB "
                              "limit of a YAML input file")
    many = "rules:\n" + "".join(f"  - {i}\n" for i in range(20_005))
    with pytest.raises(InputError) as exc:
        load_yaml_text(many, "many.yaml")
    assert str(exc.value) == ("many.yaml:19999:5: (document): more than 20000 YAML nodes (the "
                              "limit of an input file)")
    load_yaml_text(many, "many.yaml", limits=MAP_LIMITS)  # a map may hold far more
    deep = "a: " + "[" * 40 + "]" * 40 + "\n"
    with pytest.raises(InputError, match=r"^deep\.yaml:1:\d+: a(\[0\])+: nested more than 32 "):
        load_yaml_text(deep, "deep.yaml")
    load_yaml_text(deep, "deep.yaml", limits=YamlLimits(max_depth=64))


def test_a_map_of_20000_segments_loads(tmp_path: Path) -> None:
    mp = tmp_path / "big-map.yaml"
    segs = "".join(f"  - {{id: s{i}, kind: wall, start: [{i * 0.01:.2f}, 0.0], "
                   f"end: [{i * 0.01:.2f}, 1.0]}}\n" for i in range(20_000))
    mp.write_text("name: big\nsegments:\n" + segs)
    assert len(load_map(mp).segments) == 20_000


def test_a_20000_rule_file_is_refused_at_once(tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    rules = tmp_path / "many.yaml"
    rules.write_text("name: many\nrules:\n" + "".join(
        f"  - {{name: r{i}, when: nearest_robot_m < 0.5, then: {{ignore: [compass]}}}}\n"
        for i in range(20_000)))
    assert main(["check", str(rules)]) == 2
    (line,) = capsys.readouterr().out.splitlines()
    assert line.startswith(f"{rules}:1:1: (file): the file is 1.5 MB, more than the 1.0 MB")


# ----------------------------------------------------------------- 4. honest exit codes


def test_a_log_without_cycles_fails(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "est.jsonl"
    empty = tmp_path / "empty.jsonl"
    empty.write_text("")
    assert _run("--log", str(empty), "--out", str(out)) == 1
    assert capsys.readouterr().err.splitlines() == [
        f"fusion run: error: {empty} is empty: no valid cycle, nothing written"]
    junk = tmp_path / "junk.jsonl"
    junk.write_bytes(bytes(range(256)) * 80)  # 20 kB of bytes that are no JSON
    assert _run("--log", str(junk), "--out", str(out), "--quiet") == 1
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1
    assert err[0].startswith(f"fusion run: error: {junk}: every line is bad (")
    no_odometry = tmp_path / "truth.jsonl"
    no_odometry.write_text('{"t": 0.0, "type": "compass", "heading": 0.1}\n')
    assert _run("--log", str(no_odometry), "--out", str(out)) == 1
    assert "no valid odometry record (1 valid records" in capsys.readouterr().err
    assert not out.exists()


def test_a_truncated_gz_warns_with_the_offset_or_fails_strict(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    plain = _log(tmp_path / "x.jsonl", 600).read_bytes()
    log = tmp_path / "cut.jsonl.gz"
    data = gzip.compress(plain)
    log.write_bytes(data[: len(data) // 3])
    out = tmp_path / "est.jsonl"
    assert _run("--log", str(log), "--out", str(out), "--quiet") == 0
    err = capsys.readouterr().err.splitlines()
    assert err[0].startswith(f"warning: {log}: the compressed file is truncated after byte ")
    assert err[1].startswith("fusion run: policy odometry: ")
    assert _run("--log", str(log), "--out", str(out)) == 0
    assert "the log ends after byte" in capsys.readouterr().err
    out.unlink()
    assert _run("--log", str(log), "--out", str(out), "--strict") == 1
    assert "(file): the compressed file is truncated" in capsys.readouterr().err
    assert not out.exists()


def test_compare_without_ground_truth(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    lines = [x for x in _log(tmp_path / "x.jsonl").read_text().splitlines()
             if "ground_truth" not in x]
    log = tmp_path / "no-truth.jsonl"
    log.write_text("\n".join(lines) + "\n")
    args = ["compare", "--logs", str(log), "--policy", "odometry", "--map", MAP,
            "--out", str(tmp_path / "report"), "--no-plots", "--no-progress"]
    assert main(args) == 2
    assert capsys.readouterr().err.splitlines() == [
        f"fusion compare: error: {log} has no ground_truth records: the error metrics need "
        "them (--without-truth computes only cycles, jumps and speed)"]
    assert main([*args, "--without-truth"]) == 0


# ----------------------------------------------------------------- 5. command-line manners


class _ClosedPipe(io.TextIOBase):
    def write(self, s: str) -> int:
        raise BrokenPipeError(32, "Broken pipe")

    def flush(self) -> None:
        raise BrokenPipeError(32, "Broken pipe")


def test_a_closed_stdout_keeps_the_status(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("segments: [1]\n")
    monkeypatch.setattr(sys, "stdout", _ClosedPipe())
    assert main(["check", bad.as_posix()]) == 2
    assert main(["check", MAP]) == 0
    assert capsys.readouterr().err == ""


def test_check_piped_into_head_is_quiet(tmp_path: Path) -> None:
    files = [MAP] * 3000  # 3000 "ok" lines: more than a pipe's buffer
    proc = subprocess.Popen([sys.executable, "-c", "from fusion.cli import main; "
                             "import sys; sys.exit(main())", "check", *files],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert proc.stdout is not None
    assert proc.stderr is not None
    assert proc.stdout.readline().endswith(b": ok\n")
    proc.stdout.close()  # as `head -1` does
    err = proc.stderr.read()
    assert proc.wait(timeout=300) == 0
    assert err == b""


def test_trace_to_a_bad_path_is_one_line(tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    log = _log(tmp_path / "x.jsonl")
    assert _run("--log", str(log), "--out", str(tmp_path / "e.jsonl"),
                "--trace", "/proc/nope/t.jsonl") == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert line.startswith("/proc/nope/t.jsonl:0:0: (file): cannot write: ")


def test_a_negative_first_value_in_a_comma_list(tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    obs = _log(tmp_path / "obs.jsonl", 4)
    code = main(["locate", "--map", MAP, "--observations", str(obs), "--guess", "-1.2,3,0.5"])
    assert code in (0, 3)
    assert "expected one argument" not in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:  # argparse's own exit, with its one-line error
        main(["locate", "--map", MAP, "--observations", str(obs), "--guess", "-1.2,x,0"])
    assert exc.value.code == 2
    assert "expected X,Y,THETA" in capsys.readouterr().err


def test_check_rules_against_a_robot(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    robot = tmp_path / "robot.yaml"
    robot.write_text((ROBOTS / "laser-office.yaml").read_text()
                     .replace("  hough:\n    kind: hough", "  laser:\n    kind: hough"))
    rules = tmp_path / "rules.yaml"
    rules.write_text("name: laser-rules\nrules:\n  - name: few-lines\n"
                     "    when: laser.inliers < 10\n    then: {ignore: [laser]}\n")
    assert main(["check", str(rules)]) == 2  # the default robot has no 'laser'
    assert "laser" in capsys.readouterr().out
    assert main(["check", "--robot", str(robot), str(rules)]) == 0
    assert main(["check", str(rules), str(robot)]) == 0  # the robot file among the files
    assert capsys.readouterr().out.splitlines()[-2:] == [f"{rules}: ok", f"{robot}: ok"]


def test_check_knows_scenarios_and_cameras(tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    scenario = SCENARIOS / "robocup-nominal.yaml"
    camera = CONFIGS / "cameras" / "default.yaml"
    assert main(["check", str(scenario), str(camera)]) == 0
    capsys.readouterr()
    bad = tmp_path / "camera.yaml"
    bad.write_text(camera.read_text().replace("focal_length_mm: 3.6", "focal_length_mm: -1"))
    assert main(["check", str(bad)]) == 2
    (line,) = capsys.readouterr().out.splitlines()
    assert line == f"{bad}:8:1: focal_length_mm: Input should be greater than 0"


def test_odometry_going_back_in_time_is_skipped(tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    log = tmp_path / "back.jsonl"
    log.write_text("".join(json.dumps({"t": t, "type": "odometry", "pose": [t, 0.0, 0.0]}) + "\n"
                           for t in (0.0, 0.1, -5.0, 0.2)))
    out = tmp_path / "est.jsonl"
    assert _run("--log", str(log), "--out", str(out)) == 0
    assert [json.loads(r)["t"] for r in out.read_text().splitlines()] == [0.0, 0.1, 0.2]
    err = capsys.readouterr().err.splitlines()
    assert err[0] == (f"warning: {log}:3: odometry.t: -5.0 is earlier than the previous "
                      "odometry record's 0.1 (the clock does not go back)")
    assert "3 cycles, 1 skipped lines" in err[1]
    assert _run("--log", str(log), "--out", str(out), "--strict") == 1
    assert capsys.readouterr().err.splitlines() == [
        f"{log}:3:0: odometry.t: -5.0 is earlier than the previous odometry record's 0.1 "
        "(the clock does not go back)"]
