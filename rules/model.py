"""The rule file's structure, as pydantic models (validated through :mod:`fusion.yamlio`).

These models check the shape of a rule file (keys, types, ranges); the loader
(:mod:`rules.loader`) then checks its meaning (names, expression types, localizers,
duplicates, reachability). See docs/rules.md for the format with examples.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

__all__ = [
    "ContextModel",
    "DefaultsModel",
    "DisplacedModel",
    "GateModel",
    "HoldModel",
    "MergeModel",
    "RuleFileModel",
    "RuleModel",
    "ThenModel",
]

Method = Literal["replace", "inverse_covariance", "blend", "ekf"]
Strategy = Literal["passive", "active", "hold"]
NonNegative = Annotated[float, Field(ge=0)]
RULE_NAME = r"^[A-Za-z0-9][A-Za-z0-9_.-]*$"


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, strict=True,
                              frozen=True)


class MergeModel(_Model):
    """How to merge one localizer's result (or every localizer's, under ``default``).

    ``pose`` sets x, y and theta at once; ``x``/``y``/``theta`` override it. ``factor`` is
    the blend factor; it is required when a component here is ``blend``.
    """

    pose: Method | None = None
    x: Method | None = None
    y: Method | None = None
    theta: Method | None = None
    factor: Annotated[float, Field(gt=0, le=1)] | None = None

    @model_validator(mode="after")
    def _check(self) -> MergeModel:
        methods = (self.pose, self.x, self.y, self.theta)
        if all(m is None for m in methods) and self.factor is None:
            raise ValueError("set at least one of pose, x, y, theta, factor")
        if "blend" in methods and self.factor is None:
            raise ValueError("'blend' needs a factor in (0, 1]")
        return self

    def components(self) -> dict[str, Method]:
        """The methods set here, per component (``pose`` expanded)."""
        out: dict[str, Method] = {}
        if self.pose is not None:
            out = {"x": self.pose, "y": self.pose, "theta": self.pose}
        for c in ("x", "y", "theta"):
            m = getattr(self, c)
            if m is not None:
                out[c] = m
        return out


class GateModel(_Model):
    """The gate of one localizer (or of every localizer, under ``default``).

    ``max_correction_m`` / ``max_correction_deg``: a number, or a number expression
    evaluated each cycle. ``min_quality``: a condition, or ``{name: minimum}`` thresholds
    (all must hold). ``confirmations``: consecutive cycles needed before a large jump is
    applied (0 = never applied).
    """

    max_correction_m: NonNegative | str | None = None
    max_correction_deg: NonNegative | str | None = None
    min_quality: str | dict[str, float] | None = None
    confirmations: Annotated[int, Field(ge=0, le=1000)] | None = None

    @field_validator("max_correction_m", "max_correction_deg", mode="before")
    @classmethod
    def _limit(cls, v: object) -> object:
        if v is None or isinstance(v, str):
            return v
        if isinstance(v, int | float) and not isinstance(v, bool):
            if v < 0:
                raise ValueError("must be >= 0")
            return float(v)
        raise ValueError("must be a number or a number expression (a string)")

    @field_validator("min_quality", mode="before")
    @classmethod
    def _quality(cls, v: object) -> object:
        if v is None or isinstance(v, str | dict):
            return v
        raise ValueError("must be a condition (a string) or {name: minimum} thresholds")

    @model_validator(mode="after")
    def _check(self) -> GateModel:
        if all(getattr(self, k) is None for k in type(self).model_fields):
            raise ValueError("set at least one of max_correction_m, max_correction_deg, "
                             "min_quality, confirmations")
        return self


class DisplacedModel(_Model):
    """How far the robot may have been moved without odometry seeing it, when the rule puts
    the engine in active: one standard deviation of position (metres) and heading
    (degrees) around the estimate, the prior of its hypotheses."""

    sigma_m: Annotated[float, Field(gt=0, le=100)]
    sigma_deg: Annotated[float, Field(gt=0, le=180)]


class ThenModel(_Model):
    """A rule's consequent."""

    strategy: Strategy | None = None
    use: list[str] = Field(default_factory=list)
    ignore: list[str] = Field(default_factory=list)
    merge: dict[str, MergeModel] = Field(default_factory=dict)
    gates: dict[str, GateModel] = Field(default_factory=dict)
    displaced: DisplacedModel | None = None
    stop: bool = False

    @model_validator(mode="after")
    def _check(self) -> ThenModel:
        if self.displaced is not None and self.strategy != "active":
            raise ValueError("'displaced' needs strategy: active in the same rule")
        return self


class RuleModel(_Model):
    """One rule: ``when`` the condition holds, ``then`` the consequent applies."""

    name: Annotated[str, Field(pattern=RULE_NAME, max_length=80)]
    description: str = ""
    when: str
    then: ThenModel

    @field_validator("when", mode="before")
    @classmethod
    def _when(cls, v: object) -> object:
        if isinstance(v, bool):
            return "true" if v else "false"
        if not isinstance(v, str):
            raise ValueError("must be a condition: an expression string, or true/false")
        return v


class ContextModel(_Model):
    """A context value declared by the rule file."""

    type: Literal["bool", "int", "float", "str"]
    default: bool | int | float | str | None = None
    description: str = ""

    @model_validator(mode="after")
    def _check(self) -> ContextModel:
        d = self.default
        if d is None:
            return self
        ok = {"bool": isinstance(d, bool),
              "int": isinstance(d, int) and not isinstance(d, bool),
              "float": isinstance(d, int | float) and not isinstance(d, bool),
              "str": isinstance(d, str)}[self.type]
        if not ok:
            raise ValueError(f"default {d!r} is not a {self.type}")
        return self


class DefaultsModel(_Model):
    """What holds when no rule says otherwise."""

    strategy: Strategy = "passive"
    use: list[str] | Literal["all"] = "all"
    ignore: list[str] = Field(default_factory=list)
    merge: dict[str, MergeModel] = Field(default_factory=dict)
    gates: dict[str, GateModel] = Field(default_factory=dict)


class HoldModel(_Model):
    """How the correction held back while a rule holds is applied when the hold ends.

    ``release: blend`` applies it at a bounded rate, ``rate_mps`` metres per second of
    position and ``rate_dps`` degrees per second of heading; ``release: jump`` applies it
    at once (no rate then)."""

    release: Literal["blend", "jump"] = "blend"
    rate_mps: Annotated[float, Field(gt=0, le=10)] = 0.5
    rate_dps: Annotated[float, Field(gt=0, le=360)] = 10.0

    @model_validator(mode="after")
    def _check(self) -> HoldModel:
        rates = {"rate_mps", "rate_dps"} & self.model_fields_set
        if self.release == "jump" and rates:
            raise ValueError(f"{', '.join(sorted(rates))}: a rate is for release: blend "
                             "(release: jump applies the held-back correction at once)")
        return self


class RuleFileModel(_Model):
    """A whole rule file."""

    name: str
    description: str = ""
    defaults: DefaultsModel = Field(default_factory=DefaultsModel)
    hold: HoldModel = Field(default_factory=HoldModel)
    context: dict[str, ContextModel] = Field(default_factory=dict)
    rules: list[RuleModel]
