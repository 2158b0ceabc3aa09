"""The house rules: stages import only earlier stages, no module takes another's private names.

* The import-linter contract of ``pyproject.toml`` holds for the package source, and it breaks
  when a circle is added (an early stage importing a later one, at module level or in a
  function).
* No module imports a private name (``_x``) of another module, and the only name any module
  takes from the package root is the compiled engine ``_core`` (anything else would be a hidden
  circle through ``__init__``).
"""

from __future__ import annotations

import ast
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("importlinter")

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "python" / "robustiol"


def _lint(source_parent: Path) -> subprocess.CompletedProcess[str]:
    """lint-imports with the project's contract, over the package found in ``source_parent``."""
    env = dict(os.environ, PYTHONPATH=str(source_parent))
    code = "import sys; from importlinter.cli import lint_imports; sys.exit(lint_imports(config_filenames=(sys.argv[1],), no_cache=True))"
    return subprocess.run(
        [sys.executable, "-c", code, str(ROOT / "pyproject.toml")],
        cwd=source_parent, env=env, capture_output=True, text=True, timeout=300,
    )


def test_the_layers_contract_holds():
    proc = _lint(PACKAGE.parent)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "1 kept, 0 broken" in proc.stdout


@pytest.mark.parametrize(
    "module, line",
    [
        ("model.py", "from .montecarlo import montecarlo\n"),  # a later stage at module level
        ("iolin.py", "def _later():\n    from .uncertainty import characterize\n    return characterize\n"),  # lazily
        ("engine.py", "from .closed_loop import ClosedLoop\n"),  # the engine reaching up to its user
    ],
)
def test_the_contract_breaks_on_a_new_circle(tmp_path, module, line):
    copy = tmp_path / "robustiol"
    shutil.copytree(PACKAGE, copy, ignore=shutil.ignore_patterns("__pycache__", "*.so", "*.pyd"))
    with open(copy / module, "a") as f:
        f.write("\n" + line)
    proc = _lint(tmp_path)
    assert proc.returncode != 0, proc.stdout
    assert "BROKEN" in proc.stdout or "broken" in proc.stdout


def _modules() -> list[Path]:
    return sorted(p for p in PACKAGE.rglob("*.py") if "__pycache__" not in p.parts)


def _submodules(package_dir: Path) -> set[str]:
    return {p.stem for p in package_dir.glob("*.py")} | {p.name for p in package_dir.iterdir() if (p / "__init__.py").exists()}


def test_no_module_imports_private_names_or_the_package_root():
    problems = []
    for path in _modules():
        rel = path.relative_to(PACKAGE.parent)
        is_init = path.name == "__init__.py"
        here = path.parent
        tree = ast.parse(path.read_text(), filename=str(path))
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.level > 0:
                target = here
                for _ in range(node.level - 1):
                    target = target.parent
                if node.module:  # from .x import a, b
                    for alias in node.names:
                        if alias.name.startswith("_") and not alias.name.endswith("__"):
                            problems.append(f"{rel}:{node.lineno} imports the private name {alias.name} from .{node.module}")
                elif not is_init:  # from . import a: each must be a submodule (or the engine)
                    for alias in node.names:
                        if alias.name != "_core" and alias.name not in _submodules(target):
                            problems.append(f"{rel}:{node.lineno} takes {alias.name} from the package root")
            elif isinstance(node, (ast.Import, ast.ImportFrom)) and not is_init:
                names = [a.name for a in node.names] if isinstance(node, ast.Import) else [node.module or ""]
                for name in names:
                    if name == "robustiol" or (name.startswith("robustiol.") and name.split(".")[1].startswith("_") and name != "robustiol._core"):
                        problems.append(f"{rel}:{node.lineno} imports {name} absolutely")
    assert not problems, "\n".join(problems)


def test_the_readme_lists_every_module():
    """"How it is built" names each module of the package once, and only modules that exist."""
    text = (ROOT / "README.md").read_text()
    block = text.split("## How it is built", 1)[1].split("```")[3]  # the second code block
    lines = block.split("python/robustiol/", 1)[1].splitlines()[1:]
    package = []
    for line in lines:
        if line and not line.startswith(" "):
            break  # the next top-level entry (docs/, tests/, …)
        package.append(line)
    block = "\n".join(package)
    listed = {w for line in package for w in line.replace(",", " ").split() if w.endswith(".py")}
    examples = {p.name for p in (PACKAGE / "examples").glob("*.py")} - {"__init__.py"}
    actual = {p.name for p in PACKAGE.glob("*.py")} | examples
    assert listed == actual, f"README lists {sorted(listed - actual)} that do not exist; misses {sorted(actual - listed)}"


def test_the_readme_lists_every_rust_module():
    text = (ROOT / "README.md").read_text()
    block = text.split("## How it is built", 1)[1].split("```")[3]
    for crate in ("rust/core/src/", "rust/py/src/"):
        lines = block.split(crate, 1)[1].splitlines()[1:]
        listed = set()
        for line in lines:
            if line and not line.startswith(" "):
                break
            listed |= {w for w in line.split() if w.endswith(".rs")}
        actual = {p.name for p in (ROOT / crate).glob("*.rs")}
        assert listed == actual, f"{crate}: README lists {sorted(listed - actual)} that do not exist; misses {sorted(actual - listed)}"
