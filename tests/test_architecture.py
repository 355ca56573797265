"""The layering rules that import-linter alone does not check."""

from __future__ import annotations

import ast
import tomllib
from pathlib import Path

from paths import ROOT

PACKAGES = ("fusion", "localizers", "rules")


def modules(package: str) -> list[str]:
    out = []
    for path in sorted((ROOT / package).rglob("*.py")):
        rel = path.relative_to(ROOT).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out.append(".".join(parts))
    return out


def layer_names() -> set[str]:
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())
    contracts = config["tool"]["importlinter"]["contracts"]
    layers = next(c for c in contracts if c["type"] == "layers")["layers"]
    names = set()
    for layer in layers:
        for part in layer.split("|"):
            names.add(part.strip().strip("()"))
    return names


def test_every_fusion_module_has_a_layer() -> None:
    named = layer_names()
    missing = []
    for mod in modules("fusion"):
        if mod == "fusion":
            continue
        # a module is covered when it or one of its parent packages is a layer
        parts = mod.split(".")
        if not any(".".join(parts[:i]) in named for i in range(2, len(parts) + 1)):
            missing.append(mod)
    assert missing == [], f"add these to the layers contract in pyproject.toml: {missing}"


def reexports_only(tree: ast.Module) -> bool:
    """Whether a module holds only a docstring, imports and ``__all__``: a package's
    public names, no code."""
    for i, node in enumerate(tree.body):
        if i == 0 and isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant):
            continue
        if isinstance(node, ast.Import | ast.ImportFrom):
            continue
        if isinstance(node, ast.Assign) and [ast.unparse(t) for t in node.targets] == ["__all__"]:
            continue
        return False
    return True


def test_init_files_are_empty_or_name_the_public_api() -> None:
    for package in PACKAGES:
        for init in (ROOT / package).rglob("__init__.py"):
            text = init.read_text()
            assert text.strip() == "" or reexports_only(ast.parse(text)), (
                f"{init} must stay empty or only import its package's public names"
            )


def all_imports(path: Path) -> set[str]:
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module.split(".")[0])
    return found


def test_cv2_only_in_vision_code() -> None:
    offenders = []
    for package in PACKAGES:
        for path in (ROOT / package).rglob("*.py"):
            name = path.name
            if package == "localizers" and name.startswith("vision"):
                continue
            if "cv2" in all_imports(path):
                offenders.append(str(path.relative_to(ROOT)))
    assert offenders == []


def test_localizers_and_rules_import_only_the_bottom_layer() -> None:
    bottom = {"fusion.types", "fusion.geometry", "fusion.errors", "fusion.yamlio",
              "fusion.maps", "fusion.logio"}
    offenders = []
    for package in ("localizers", "rules"):
        other = "rules" if package == "localizers" else "localizers"
        for path in (ROOT / package).rglob("*.py"):
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, ast.ImportFrom) and node.module:
                    mod = node.module
                    if (mod.startswith("fusion") and mod not in bottom) or mod.startswith(other):
                        offenders.append(f"{path.relative_to(ROOT)}: {mod}")
    assert offenders == []
