"""Every DVC stage lists the code it runs: each `mlnav`/`pipelines` module its command imports,
directly or through other modules, lies under one of the stage's deps. A module left out
would let an edit to it pass unseen, and `dvc repro` would keep stale outputs."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("mlnav", "pipelines")


def _module_file(name: str, root: Path = ROOT, packages=PACKAGES) -> Path | None:
    """The file of a dotted module of this repository (None for a third-party one)."""
    if name.split(".")[0] not in packages:
        return None
    base = root.joinpath(*name.split("."))
    for path in (base.with_suffix(".py"), base / "__init__.py"):
        if path.is_file():
            return path
    return None


def _imports(path: Path, root: Path = ROOT) -> set[str]:
    """Dotted names of every module ``path`` imports, at any depth of its code (a lazy import
    inside a function counts), with ``from X import y`` also giving ``X.y`` (a submodule)."""
    package = ".".join(path.relative_to(root).with_suffix("").parts)
    if path.name == "__init__.py":
        package = package.rsplit(".", 1)[0] + "._"  # a package's own level-1 import is itself
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                parent = package.rsplit(".", node.level)[0]
                base = f"{parent}.{node.module}" if node.module else parent
            else:
                base = node.module or ""
            names.add(base)
            names.update(f"{base}.{a.name}" for a in node.names)
    return names


def _closure(module: str, root: Path = ROOT, packages=PACKAGES) -> set[Path]:
    """Files of the repository's modules that running ``python -m module`` imports."""
    todo, seen = [module], set()
    while todo:
        path = _module_file(todo.pop(), root, packages)
        if path is None or path in seen:
            continue
        seen.add(path)
        todo.extend(_imports(path, root))
        # Importing a.b.c runs a/__init__.py and a/b/__init__.py first: every package above
        # the file (a package's own __init__.py is the file itself).
        rel = path.relative_to(root).with_suffix("").parts
        if path.name == "__init__.py":
            rel = rel[:-1]
        for i in range(1, len(rel)):
            todo.append(".".join(rel[:i]))
    return seen


def _stages() -> list[tuple[str, dict]]:
    stages = yaml.safe_load((ROOT / "dvc.yaml").read_text())["stages"]
    return [(name, stage.get("do", stage)) for name, stage in stages.items()]


@pytest.mark.parametrize("name,stage", _stages(), ids=[n for n, _ in _stages()])
def test_each_stage_lists_every_module_its_command_imports(name, stage):
    deps = [str(d) for d in stage["deps"]]
    modules = re.findall(r"python -m ([\w.]+)", stage["cmd"])
    assert modules, f"stage {name}: no `python -m` command"
    missing = set()
    for module in modules:
        for path in _closure(module):
            rel = path.relative_to(ROOT).as_posix()
            # A package's __init__ that only documents it changes no output.
            if path.name == "__init__.py" and not _has_code(path):
                continue
            if not any(rel == d or rel.startswith(d.rstrip("/") + "/") for d in deps):
                missing.add(rel)
    assert not missing, f"stage {name}: add to its deps in dvc.yaml: {sorted(missing)}"


def _has_code(path: Path) -> bool:
    """Whether a package's ``__init__`` holds more than its docstring and version string."""

    def inert(n: ast.stmt) -> bool:
        if isinstance(n, ast.Expr) and isinstance(n.value, ast.Constant):
            return True
        return isinstance(n, ast.Assign) and [getattr(t, "id", "") for t in n.targets] == [
            "__version__"
        ]

    return not all(inert(n) for n in ast.parse(path.read_text()).body)


def test_the_import_walk_sees_lazy_relative_and_package_imports(tmp_path):
    def write(rel: str, text: str = "") -> None:
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text(text)

    write("pkg/__init__.py", "from . import core\n")
    write("pkg/core.py", "X = 1\n")
    write("pkg/sub/__init__.py", "")
    write("pkg/sub/lazy.py", "def f():\n    from ..other import g\n    return g\n")
    write("pkg/other.py", "import pkg.deep.leaf\n")
    write("pkg/deep/__init__.py", "Y = 2\n")
    write("pkg/deep/leaf.py", "")
    write("pkg/unused.py", "")
    write("app.py", "from pkg.sub import lazy\n")
    files = {p.relative_to(tmp_path).as_posix() for p in _closure("app", tmp_path, ("app", "pkg"))}
    assert files == {
        "app.py",
        "pkg/__init__.py",  # the package above pkg.sub, and its relative import of core
        "pkg/core.py",
        "pkg/sub/__init__.py",
        "pkg/sub/lazy.py",  # `from pkg.sub import lazy`: a submodule
        "pkg/other.py",  # a lazy, relative (level 2) import inside a function
        "pkg/deep/__init__.py",  # `import pkg.deep.leaf` runs the package first
        "pkg/deep/leaf.py",
    }


def test_the_walk_reaches_the_code_behind_the_stages():
    # The train stage's script reaches the Lightning module through a lazy import; export's
    # terrain import runs mlnav/terrain/__init__.py, which imports every terrain module.
    train = {p.relative_to(ROOT).as_posix() for p in _closure("pipelines.train")}
    assert {"mlnav/models/train.py", "mlnav/heuristic_contract.py"} <= train
    export = {p.relative_to(ROOT).as_posix() for p in _closure("pipelines.export")}
    assert {"mlnav/terrain/__init__.py", "mlnav/terrain/synthetic.py"} <= export


@pytest.mark.parametrize("name,stage", _stages(), ids=[n for n, _ in _stages()])
def test_no_dep_lies_inside_another_of_its_stage(name, stage):
    deps = [str(d).rstrip("/") for d in stage["deps"]]
    assert len(set(deps)) == len(deps), f"stage {name}: a dep is listed twice"
    nested = [(a, b) for a in deps for b in deps if a != b and a.startswith(b + "/")]
    assert not nested, f"stage {name}: drop the deps that a folder dep holds: {nested}"
