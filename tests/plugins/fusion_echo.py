"""A third-party localizer plugin for the registry tests (installed into a temporary dist).

``EchoBackend`` is a well-formed backend: it reports the prior back as a full pose.
``BrokenBackend`` is not: its ``Config`` is not a ``LocalizerConfig``. Both are registered
by ``tests/robot/test_registry.py`` through a ``fusion_echo-0.1.dist-info/entry_points.txt`` in
a temporary directory put on ``sys.path``.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import ClassVar

from pydantic import BaseModel, Field

from fusion.types import FieldMap, Report, ReportStatus
from localizers.base import Localizer, LocalizerConfig, LocalizerInput


class EchoConfig(LocalizerConfig):
    """How much to trust the echoed prior (a variance scale)."""

    scale: float = Field(default=1.0, gt=0.0)


class EchoLocalizer:
    """Reports the prior as a pose, its covariance scaled by ``config.scale``."""

    def __init__(self, name: str, config: EchoConfig) -> None:
        self.name = name
        self.config = config

    def reset(self) -> None:
        """Stateless."""

    def update(self, inp: LocalizerInput) -> Report:
        """Echo the prior (field frame)."""
        return Report(self.name, inp.cycle.t, ReportStatus.POSE, pose=inp.prior.pose,
                      cov=inp.prior.cov * self.config.scale, quality={"echoed": True})


class EchoBackend:
    kind: ClassVar[str] = "echo"
    Config: ClassVar[type[LocalizerConfig]] = EchoConfig
    QUALITY: ClassVar[Mapping[str, type]] = {"echoed": bool}

    @classmethod
    def create(cls, name: str, config: LocalizerConfig, field_map: FieldMap) -> Localizer:
        assert isinstance(config, EchoConfig)
        return EchoLocalizer(name, config)


class NotAConfig(BaseModel):
    pass


class BrokenBackend:
    kind: ClassVar[str] = "broken"
    Config: ClassVar[type[BaseModel]] = NotAConfig

    @classmethod
    def create(cls, name: str, config: LocalizerConfig, field_map: FieldMap) -> Localizer:
        raise RuntimeError("the registry must reject this backend before create()")
