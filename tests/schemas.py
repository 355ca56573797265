"""The rule schema of the built-in localizers (their backends' declared figures), for the
tests that load rule files without a robot."""

from __future__ import annotations

from fusion.policies import standard_schema

STANDARD = standard_schema()
