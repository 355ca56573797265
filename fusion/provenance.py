"""Where a result came from: the project's version and the sha256 of the files that made
it (map, log, rule file, robot configuration), and the seeds. Every report and summary of
the project records it, so a figure can be traced to the exact inputs that produced it.
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path

__all__ = ["FileHash", "Provenance", "file_sha256", "project_version", "provenance"]

_CHUNK = 1 << 20


def file_sha256(path: str | Path) -> str:
    """The file's sha256 (hex), read in chunks; ``"unreadable"`` when it cannot be read
    (provenance never stops a run that got this far)."""
    h = hashlib.sha256()
    try:
        with open(path, "rb") as f:
            while chunk := f.read(_CHUNK):
                h.update(chunk)
    except OSError:
        return "unreadable"
    return h.hexdigest()


def project_version() -> str:
    """The installed ``hough-fusion`` distribution's version (``unknown`` when the code
    runs from a tree that is not installed)."""
    try:
        return metadata.version("hough-fusion")
    except metadata.PackageNotFoundError:
        return "unknown"


@dataclass(frozen=True, slots=True)
class FileHash:
    """A file and its sha256."""

    path: str
    sha256: str


@dataclass(frozen=True, slots=True)
class Provenance:
    """The version, the files (by role: ``map``, ``log``, ``rules``, ``robot``) and the
    seeds of a result. ``policy`` is the ``--policy`` given (a built-in name has no rule
    file)."""

    version: str
    files: Mapping[str, FileHash] = field(default_factory=dict)
    policy: str | None = None
    seeds: Mapping[str, int] = field(default_factory=dict)

    def to_dict(self) -> dict[str, object]:
        """JSON-ready: ``{"version", "policy", "files": {role: {path, sha256}}, "seeds"}``."""
        return {"version": self.version, "policy": self.policy,
                "files": {k: {"path": v.path, "sha256": v.sha256}
                          for k, v in self.files.items()},
                "seeds": dict(self.seeds)}

    def as_strings(self) -> dict[str, str]:
        """Flat string pairs (MCAP metadata): ``version``, ``ROLE``, ``ROLE_sha256``,
        ``policy``, ``seed.NAME``."""
        out = {"version": self.version}
        if self.policy is not None:
            out["policy"] = self.policy
        for role, fh in self.files.items():
            out[role] = fh.path
            out[f"{role}_sha256"] = fh.sha256
        out.update({f"seed.{k}": str(v) for k, v in self.seeds.items()})
        return out

    def short(self) -> str:
        """One line for a summary: ``version 0.1.0, rules robocup.yaml sha256 1a2b3c4d5e6f,
        robot ...``; the rule and robot files (and seeds) only."""
        parts = [f"version {self.version}"]
        for role in ("rules", "robot"):
            fh = self.files.get(role)
            if fh is not None:
                parts.append(f"{role} {Path(fh.path).name} sha256 {fh.sha256[:12]}")
        parts.extend(f"seed {k} {v}" for k, v in self.seeds.items())
        return ", ".join(parts)


def provenance(*, map_path: str | Path | None = None, log: str | Path | None = None,
               rules: str | Path | None = None, robot: str | Path | None = None,
               scenario: str | Path | None = None, policy: str | None = None,
               seeds: Mapping[str, int] | None = None) -> Provenance:
    """The :class:`Provenance` of a result made from these files (None: not used; a
    ``log`` of ``-`` is standard input and has no hash)."""
    files: dict[str, FileHash] = {}
    for role, p in (("map", map_path), ("log", log), ("rules", rules), ("robot", robot),
                    ("scenario", scenario)):
        if p is not None and str(p) != "-":
            files[role] = FileHash(str(p), file_sha256(p))
    return Provenance(project_version(), files, policy, dict(seeds or {}))
