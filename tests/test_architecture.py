"""The layering rules that import-linter alone does not check."""

from __future__ import annotations

import ast
import importlib
import io
import textwrap
import tokenize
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


def test_no_test_folder_shadows_a_package() -> None:
    """tests/ is on sys.path (its conftest.py): a folder there named like a package would
    be imported in its place (a namespace package found before the editable install)."""
    clash = [p.name for p in (ROOT / "tests").iterdir() if p.is_dir() and p.name in PACKAGES]
    assert clash == [], f"rename these test folders: {clash}"


def test_init_files_only_reexport() -> None:
    """The top-level packages' ``__init__.py`` stay empty; a subpackage's may hold a
    docstring, ``__all__`` and imports from its own modules (its public names), nothing
    else: importing a package never runs code of its own."""
    for package in PACKAGES:
        top = ROOT / package / "__init__.py"
        assert top.read_text().strip() == "", f"{top} must stay empty"
        for init in (ROOT / package).rglob("*/__init__.py"):
            sub = ".".join(init.parent.relative_to(ROOT).parts)
            for node in ast.parse(init.read_text()).body:
                if isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant):
                    continue  # the docstring
                if isinstance(node, ast.ImportFrom) and node.module is not None and (
                        node.module == "__future__" or node.module.startswith(sub + ".")):
                    continue
                if isinstance(node, ast.Assign) and [getattr(t, "id", None)
                                                     for t in node.targets] == ["__all__"]:
                    continue
                raise AssertionError(f"{init}:{node.lineno}: only a docstring, __all__ and "
                                     f"imports from {sub}.* belong in a package's __init__")


def top_level_imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    found: set[str] = set()
    for node in tree.body:  # module level only: lazy imports inside functions are allowed
        if isinstance(node, ast.Import):
            found.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module.split(".")[0])
    return found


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
            if path.parent == ROOT / "fusion" / "vision":
                continue
            if "cv2" in all_imports(path):
                offenders.append(str(path.relative_to(ROOT)))
    assert offenders == []


def test_localizers_and_rules_import_only_the_bottom_layer() -> None:
    bottom = {"fusion.types", "fusion.geometry", "fusion.mat3", "fusion.errors", "fusion.yamlio",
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


def test_package_names_are_their_modules_names() -> None:
    """Each name a subpackage's ``__init__`` exports is a submodule's public name, the
    same object (a facade, never a definition of its own)."""
    for package in PACKAGES:
        for init in (ROOT / package).rglob("*/__init__.py"):
            name = ".".join(init.parent.relative_to(ROOT).parts)
            pkg = importlib.import_module(name)
            subs = [importlib.import_module(f"{name}.{p.stem}")
                    for p in sorted(init.parent.glob("*.py")) if p.stem != "__init__"]
            for public in getattr(pkg, "__all__", ()):
                owners = [m for m in subs if public in getattr(m, "__all__", ())]
                assert owners, f"{name}.{public} is no submodule's public name"
                assert getattr(pkg, public) is getattr(owners[0], public), f"{name}.{public}"


MAX_CODE_LINES = 800
"""Issue 20: no module of the packages over this many code lines."""

MAX_PARAMETERS = 10
"""Issue 20: no function over this many parameters (``self`` and ``cls`` not counted)."""


def code_lines(source: str) -> int:
    """The lines of ``source`` that hold code: not blank, not only a comment, not part of
    a docstring (a string standing alone as a statement)."""
    tree = ast.parse(source)
    prose: set[int] = set()
    for node in ast.walk(tree):
        if (isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant)
                and isinstance(node.value.value, str) and node.end_lineno is not None):
            prose.update(range(node.lineno, node.end_lineno + 1))
    skip = {tokenize.COMMENT, tokenize.NL, tokenize.NEWLINE, tokenize.INDENT,
            tokenize.DEDENT, tokenize.ENDMARKER}
    lines: set[int] = set()
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type not in skip:
            lines.update(n for n in range(tok.start[0], tok.end[0] + 1) if n not in prose)
    return len(lines)


def parameter_counts(source: str) -> list[tuple[int, str, int]]:
    """``(line, name, parameters)`` of every function in ``source``, a method's ``self``
    or ``cls`` not counted, ``*args`` and ``**kwargs`` one each."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            a = node.args
            names = [p.arg for p in (*a.posonlyargs, *a.args, *a.kwonlyargs)]
            n = len(names) + (a.vararg is not None) + (a.kwarg is not None)
            if names and names[0] in ("self", "cls"):
                n -= 1
            found.append((node.lineno, node.name, n))
    return sorted(found)


def test_code_lines_count_code_only() -> None:
    source = "\n".join([
        '"""A module docstring,',
        'on two lines."""',
        "",
        "# a comment",
        "X = (1,",
        "     2)  # a trailing comment",
        "",
        "",
        "def f() -> str:",
        '    """A docstring."""',
        '    return """a string',
        'that is a value"""',
    ])
    # X's two lines, the def, the return's two (a string that is a value is code)
    assert code_lines(source) == 5


def test_parameter_counts_leave_out_self() -> None:
    source = textwrap.dedent('''
        class A:
            def m(self, a, b=1, *args, c, **kw): ...
        def f(x, /, y): ...
    ''')
    assert parameter_counts(source) == [(3, "m", 5), (4, "f", 2)]


def test_no_module_over_the_code_line_limit() -> None:
    over = []
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            n = code_lines(path.read_text())
            if n > MAX_CODE_LINES:
                over.append(f"{path.relative_to(ROOT)}: {n} code lines")
    assert over == [], f"split these modules (at most {MAX_CODE_LINES} code lines): {over}"


def test_no_signature_over_the_parameter_limit() -> None:
    over = []
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            for line, name, n in parameter_counts(path.read_text()):
                if n > MAX_PARAMETERS:
                    over.append(f"{path.relative_to(ROOT)}:{line} {name}: {n} parameters")
    assert over == [], (f"pass a config object or a parameter dataclass (at most "
                        f"{MAX_PARAMETERS} parameters): {over}")
