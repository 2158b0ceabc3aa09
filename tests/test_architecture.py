"""The house rules: stages import only earlier stages, no module takes another's private names.

* The import-linter contract of ``pyproject.toml`` holds for the package source, and it breaks
  when a circle is added (an early stage importing a later one, at module level or in a
  function).
* No module imports a private name (``_x``) of another module, and the only name any module
  takes from the package root is the compiled engine ``_core`` (anything else would be a hidden
  circle through ``__init__``).
* The module map of ``docs/architecture.md`` ("How it is built") names every module of the
  package and of the two Rust crates once, and only modules that exist.
"""

from __future__ import annotations

import ast
import os
import re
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


#: The page that holds the module map ("How it is built"), moved there from the README.
ARCHITECTURE = ROOT / "docs" / "architecture.md"


def _module_map() -> str:
    """The module map: the fenced block under "## The module map" of docs/architecture.md."""
    text = ARCHITECTURE.read_text(encoding="utf-8")
    section = text.split("\n## The module map\n", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"^```[^\n]*\n(.*?)^```", section, flags=re.M | re.S)
    assert len(blocks) == 1, f"docs/architecture.md's module map should be one code block, found {len(blocks)}"
    return blocks[0]


def _entries(block: str, folder: str, suffix: str) -> list[str]:
    """The file names listed under ``folder`` (its indented lines, up to the next top-level entry)."""
    assert block.count(f"\n{folder}") + block.startswith(folder) == 1, f"{folder} should head one entry of the map"
    lines = block.split(folder, 1)[1].splitlines()[1:]
    listed = []
    for line in lines:
        if line and not line.startswith(" "):
            break  # the next top-level entry (docs/, tests/, …)
        listed += [w for w in line.replace(",", " ").split() if w.endswith(suffix)]
    return listed


def _once(listed: list[str], actual: set[str], where: str) -> None:
    twice = sorted({m for m in listed if listed.count(m) > 1})
    assert not twice, f"docs/architecture.md lists {twice} more than once under {where}"
    assert set(listed) == actual, (f"docs/architecture.md lists {sorted(set(listed) - actual)} under {where} that do not "
                                   f"exist; misses {sorted(actual - set(listed))}")


def test_the_module_map_lists_every_module():
    """The module map names each module of the package once, and only modules that exist."""
    listed = _entries(_module_map(), "python/robustiol/", ".py")
    examples = {p.name for p in (PACKAGE / "examples").glob("*.py")} - {"__init__.py"}
    _once(listed, {p.name for p in PACKAGE.glob("*.py")} | examples, "python/robustiol/")


def test_the_module_map_lists_every_rust_module():
    block = _module_map()
    for crate in ("rust/core/src/", "rust/py/src/"):
        _once(_entries(block, crate, ".rs"), {p.name for p in (ROOT / crate).glob("*.rs")}, crate)


def test_the_module_map_check_finds_a_missing_or_doubled_module():
    # The checks above read the map as written: a module left out, or named twice, fails.
    block = "python/robustiol/\n  model.py   Model\n  iolin.py, model.py   twice\ndocs/\n"
    listed = _entries(block, "python/robustiol/", ".py")
    assert listed == ["model.py", "iolin.py", "model.py"]
    with pytest.raises(AssertionError, match="more than once"):
        _once(listed, {"model.py", "iolin.py"}, "python/robustiol/")
    with pytest.raises(AssertionError, match="misses"):
        _once(["model.py"], {"model.py", "iolin.py"}, "python/robustiol/")
