"""The localizer registry: built-in kinds, entry-point plugins, and their checks."""

from __future__ import annotations

import pickle
import shutil
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pytest
from paths import PLUGINS

from fusion.types import Cycle, Estimate, FieldMap, OdometryRecord, Pose, ReportStatus
from localizers import registry
from localizers.base import LocalizerConfig, LocalizerInput, backend_entry
from localizers.compass import CompassBackend, CompassConfig
from localizers.landmarks import LandmarksBackend
from localizers.odometry import OdometryBackend
from localizers.registry import (
    RegistryError,
    UnknownKindError,
    available_kinds,
    check_backend,
    get_backend,
    quality_figures,
)

PLUGIN = PLUGINS / "fusion_echo.py"
BUILTIN_KINDS = "compass, hough, landmarks, odometry"


def test_builtin_kinds_are_listed() -> None:
    assert set(available_kinds()) >= {"odometry", "compass", "landmarks", "hough"}


@pytest.mark.parametrize(
    ("kind", "cls"),
    [("odometry", OdometryBackend), ("compass", CompassBackend), ("landmarks", LandmarksBackend)],
)
def test_builtin_backends_load_and_declare_quality(kind: str, cls: type) -> None:
    assert get_backend(kind) is cls
    q = quality_figures(kind)
    assert q is not None
    assert all(t in (bool, int, float, str) for t in q.values())


@pytest.mark.parametrize(("kind", "config_name"), [
    ("odometry", "OdometryConfig"), ("compass", "CompassConfig"),
    ("landmarks", "LandmarksConfig")])
def test_a_backend_given_another_kinds_config_says_which(kind: str, config_name: str) -> None:
    other = registry.get_backend("compass" if kind != "compass" else "odometry").Config()
    with pytest.raises(TypeError, match=rf"^{kind} needs a {config_name}, got "
                       rf"{type(other).__name__}$"):
        registry.get_backend(kind).create(kind, other, FieldMap("empty", ()))


@pytest.mark.parametrize("kind", sorted(registry.BUILTIN))
def test_a_builtin_entry_is_named_where_the_registry_finds_it(kind: str) -> None:
    """An entry built by backend_entry is the class its ``module:Class`` names, and
    travels to a worker process (pickle, by that name) as itself."""
    backend = get_backend(kind)
    assert registry.BUILTIN[kind].endswith(f":{backend.__name__}")
    assert pickle.loads(pickle.dumps(backend)) is backend
    loc = backend.create("mine", backend.Config(), FieldMap("empty", ()))
    assert loc.name == "mine"
    assert type(loc).__module__ == backend.__module__


def test_an_entry_checks_its_config_before_it_builds() -> None:
    built: list[tuple[str, LocalizerConfig]] = []

    def build(name: str, config: CompassConfig, field_map: FieldMap) -> Any:
        built.append((name, config))
        return object()

    entry = backend_entry("probe", CompassConfig, {"n": int}, build, "A test entry.")
    assert (entry.kind, entry.Config, entry.QUALITY, entry.__doc__) == (
        "probe", CompassConfig, {"n": int}, "A test entry.")
    check_backend(entry, "probe", "test")
    with pytest.raises(TypeError, match=r"^probe needs a CompassConfig, got OdometryConfig$"):
        entry.create("p", OdometryBackend.Config(), FieldMap("empty", ()))
    assert built == []
    cfg = CompassConfig()
    entry.create("p", cfg, FieldMap("empty", ()))
    assert built == [("p", cfg)]


def test_quality_names() -> None:
    assert quality_figures("compass") == {
        "disturbed": bool, "reason": str, "disagreement_deg": float,
        "turn_mismatch_deg": float, "field_strength": float, "count": int,
        "offset_deg": float, "offset_sigma_deg": float, "sigma_deg": float,
    }
    assert {"dist_since_fix_m", "time_since_fix_s", "jump", "speed_mps"} <= set(
        quality_figures("odometry") or {})
    assert {"count", "used", "gdop", "residual", "ambiguous"} <= set(
        quality_figures("landmarks") or {})


def test_unknown_kind_suggests() -> None:
    with pytest.raises(UnknownKindError) as err:
        get_backend("compas")
    assert str(err.value) == (
        f"unknown localizer kind 'compas' (did you mean 'compass'?); known kinds: {BUILTIN_KINDS}"
    )
    assert err.value.suggestion == "compass"


def test_unknown_kind_without_suggestion() -> None:
    with pytest.raises(UnknownKindError, match=r"^unknown localizer kind 'zzz'; known kinds: "):
        get_backend("zzz")


def test_missing_module_fails_only_when_requested(monkeypatch: pytest.MonkeyPatch) -> None:
    table = dict(registry.BUILTIN, ghost="localizers.ghost_module:GhostBackend")
    monkeypatch.setattr(registry, "BUILTIN", table)
    assert "ghost" in available_kinds()
    assert get_backend("compass") is CompassBackend  # the others still load
    with pytest.raises(RegistryError) as err:
        get_backend("ghost")
    assert str(err.value) == (
        "localizer kind 'ghost' (localizers.ghost_module:GhostBackend) cannot be loaded:"
        " ModuleNotFoundError: No module named 'localizers.ghost_module'"
    )


def test_missing_attribute(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(registry, "BUILTIN", {"ghost": "localizers.compass:NoSuchBackend"})
    with pytest.raises(RegistryError, match=(
        r"^localizer kind 'ghost' \(localizers.compass:NoSuchBackend\) cannot be loaded:"
        r" AttributeError: .*NoSuchBackend")):
        get_backend("ghost")


class _Good:
    kind: ClassVar[str] = "good"
    Config: ClassVar[type[LocalizerConfig]] = CompassConfig

    @classmethod
    def create(cls, name: str, config: LocalizerConfig, field_map: FieldMap) -> Any:
        return None


def _variant(**attrs: Any) -> type:
    return type("Variant", (_Good,), attrs)


@pytest.mark.parametrize(
    ("obj", "message"),
    [
        (42, "is not a class but int"),
        (_variant(kind=None), "the backend has no 'kind' string attribute"),
        (_variant(kind="other"), "the backend declares kind 'other'"),
        (_variant(Config=dict),
         "'Config' must be a subclass of localizers.base.LocalizerConfig"),
        (_variant(create=None), "the backend has no callable 'create'"),
        (_variant(QUALITY=["x"]), "'QUALITY' must map figure names to types"),
        (_variant(QUALITY={"x": list}),
         "QUALITY['x'] must be one of bool, int, float, str, got <class 'list'>"),
    ],
)
def test_check_backend_messages(obj: Any, message: str) -> None:
    with pytest.raises(RegistryError) as err:
        check_backend(obj, "good", "here:Good")
    assert str(err.value) == f"localizer kind 'good' (here:Good): {message}"


def test_check_backend_accepts_good() -> None:
    assert check_backend(_Good, "good", "here:Good") is _Good
    quality: Mapping[str, type] = {"a": float, "b": bool}
    assert check_backend(_variant(QUALITY=quality), "good", "x") is not None


# --------------------------------------------------------------------------- entry points


@pytest.fixture
def plugin_dist(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A real distribution 'fusion-echo' with three entry points, on sys.path."""
    pkg = tmp_path / "fusion_echo"
    pkg.mkdir()
    shutil.copy(PLUGIN, pkg / "__init__.py")
    info = tmp_path / "fusion_echo-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: fusion-echo\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(
        "[fusion.localizers]\n"
        "echo = fusion_echo:EchoBackend\n"
        "broken = fusion_echo:BrokenBackend\n"
        "absent = fusion_echo_absent:Backend\n"
        "compass = fusion_echo:EchoBackend\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    for mod in ("fusion_echo", "fusion_echo_absent"):
        monkeypatch.delitem(sys.modules, mod, raising=False)
    return tmp_path


def test_entry_point_plugin_is_found_and_works(plugin_dist: Path) -> None:
    kinds = available_kinds()
    assert {"echo", "broken", "absent"} <= set(kinds)
    backend = get_backend("echo")
    assert backend.kind == "echo"
    assert quality_figures("echo") == {"echoed": bool}
    config = backend.Config.model_validate({"scale": 2.0})
    loc = backend.create("mirror", config, FieldMap("empty", ()))
    odo = OdometryRecord(1.0, Pose(0.0, 0.0, 0.0))
    prior = Estimate(1.0, Pose(1.0, 2.0, 0.5), np.eye(3) * 0.1)
    report = loc.update(LocalizerInput(Cycle(1.0, odo), prior, "track", lambda t: np.zeros(3)))
    assert report.status is ReportStatus.POSE
    assert report.pose == prior.pose
    assert report.cov is not None
    assert report.cov[0, 0] == pytest.approx(0.2)


def test_entry_point_cannot_take_a_builtin_name(plugin_dist: Path) -> None:
    assert get_backend("compass") is CompassBackend


def test_broken_plugin_is_rejected_with_its_origin(plugin_dist: Path) -> None:
    with pytest.raises(RegistryError) as err:
        get_backend("broken")
    assert str(err.value) == (
        "localizer kind 'broken' (entry point 'fusion_echo:BrokenBackend' of distribution"
        " 'fusion-echo'): 'Config' must be a subclass of localizers.base.LocalizerConfig"
    )


def test_plugin_whose_module_is_missing(plugin_dist: Path) -> None:
    with pytest.raises(RegistryError) as err:
        get_backend("absent")
    assert str(err.value) == (
        "localizer kind 'absent' (entry point 'fusion_echo_absent:Backend' of distribution"
        " 'fusion-echo') cannot be loaded: ModuleNotFoundError: No module named"
        " 'fusion_echo_absent'"
    )


def test_suggestion_includes_plugins(plugin_dist: Path) -> None:
    with pytest.raises(UnknownKindError) as err:
        get_backend("ecko")
    assert err.value.suggestion == "echo"
