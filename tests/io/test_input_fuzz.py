"""Randomly damaged copies of a real log through ``fusion run``, in-process.

The log is the first 150 lines of the shipped simulated RoboCup log
(tests/golden/nominal.jsonl.gz: range points, compass, landmarks, context, ground truth).
Each copy is damaged a few times over (a line truncated, a record's type swapped, a number
replaced by NaN, 1e999 or null, binary junk, a line duplicated, deleted or moved) and
replayed. Whatever the damage: no traceback and no internal error (``fusion: error:``
with an exception's name), exit 0 or 1, and at most one estimate, finite, per valid
odometry record.
"""

from __future__ import annotations

import gzip
import json
import math
import random
import re
from pathlib import Path

import pytest
from paths import F2000_MAP, GOLDEN, RULES

from fusion.cli import main

MAP = str(F2000_MAP)
LOG = GOLDEN / "nominal.jsonl.gz"
ROBOCUP_RULES = str(RULES / "robocup.yaml")
COPIES = 150
TYPES = ("odometry", "range_points", "compass", "landmarks", "context", "ground_truth",
         "initial_pose", "sonar")
_NUMBER = re.compile(rb"-?\d+\.\d+(?:e[-+]?\d+)?")


def _base() -> list[bytes]:
    with gzip.open(LOG, "rb") as f:
        return [f.readline() for _ in range(150)]


def _damage(lines: list[bytes], rng: random.Random) -> list[bytes]:
    out = list(lines)
    for _ in range(rng.randint(1, 6)):
        i = rng.randrange(len(out))
        op = rng.randrange(8)
        line = out[i]
        if op == 0:  # truncated
            out[i] = line[: rng.randrange(max(1, len(line)))] + b"\n"
        elif op == 1:  # type swapped
            out[i] = re.sub(rb'"type": ?"[a-z_]+"',
                            b'"type":"' + rng.choice(TYPES).encode() + b'"', line, count=1)
        elif op == 2:  # a number replaced by NaN, 1e999, null, a huge or a negative time
            nums = list(_NUMBER.finditer(line))
            if nums:
                m = rng.choice(nums)
                new = rng.choice([b"NaN", b"1e999", b"null", b"-Infinity", b"1e308", b"-5.0",
                                  b'"x"', b"[]"])
                out[i] = line[: m.start()] + new + line[m.end():]
        elif op == 3:  # binary junk
            out.insert(i, bytes(rng.randrange(256) for _ in range(rng.randrange(1, 80))) + b"\n")
        elif op == 4:  # duplicated
            out.insert(i, line)
        elif op == 5 and len(out) > 1:  # deleted
            del out[i]
        elif op == 6:  # moved elsewhere (out of time order)
            del out[i]
            out.insert(rng.randrange(len(out) + 1), line)
        else:  # newline lost: two records on one line
            out[i] = line.rstrip(b"\n")
    return out


def _valid_odometry(lines: list[bytes]) -> int:
    """An upper bound on the cycles: lines that parse as an odometry record with a pose."""
    n = 0
    for raw in lines:
        try:
            d = json.loads(raw)
        except (ValueError, UnicodeDecodeError):
            continue
        if isinstance(d, dict) and d.get("type") == "odometry" and "pose" in d:
            n += 1
    return n


def test_damaged_logs_never_crash(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    base = _base()
    rng = random.Random(18)
    out = tmp_path / "est.jsonl"
    codes = {0: 0, 1: 0}
    for k in range(COPIES):
        lines = _damage(base, rng)
        log = tmp_path / "log.jsonl"
        log.write_bytes(b"".join(lines))
        out.unlink(missing_ok=True)
        code = main(["run", "--map", MAP, "--log", str(log), "--out", str(out), "--quiet",
                     "--policy", "hough" if k % 3 == 0 else ROBOCUP_RULES])
        err = capsys.readouterr().err
        assert code in (0, 1), (k, err)
        assert "Traceback" not in err, (k, err)
        assert not re.search(r"fusion: error: [A-Za-z]+(Error|Exception)", err), (k, err)
        codes[code] += 1
        if code == 1:
            assert not out.exists()  # a failure writes nothing
            continue
        rows = [json.loads(x) for x in out.read_text().splitlines()]
        assert 0 < len(rows) <= _valid_odometry(lines), k
        for r in rows:
            assert all(math.isfinite(v) for v in [r["t"], *r["pose"]])
            assert all(math.isfinite(v) for row in r["cov"] for v in row)
        ts = [r["t"] for r in rows]
        assert ts == sorted(ts), k  # never back in time
    assert codes[0] > COPIES // 2  # most copies still hold cycles
