"""The type stub of the compiled extension, and the documented public API."""

from __future__ import annotations

import inspect
import subprocess
import sys
import tomllib
from pathlib import Path

import robustiol
from robustiol import _core

ROOT = Path(__file__).resolve().parent.parent


def test_stub_matches_the_extension_module():
    proc = subprocess.run(
        [sys.executable, "-m", "mypy.stubtest", "robustiol._core"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "Success" in proc.stdout


def _documented(obj) -> bool:
    doc = obj.__doc__
    return isinstance(doc, str) and bool(doc.strip())


def test_public_names_exist_and_are_documented():
    assert len(set(robustiol.__all__)) == len(robustiol.__all__)
    for name in robustiol.__all__:
        assert hasattr(robustiol, name), name
        obj = getattr(robustiol, name)
        if inspect.ismodule(obj) or inspect.isclass(obj) or callable(obj):
            assert _documented(obj), f"robustiol.{name} has no docstring"
            if inspect.isclass(obj):
                # Not the signature dataclasses write when a class has no docstring.
                assert not obj.__doc__.startswith(f"{obj.__name__}("), name
    assert _documented(robustiol)
    namespace: dict = {}
    exec("from robustiol import *", namespace)
    assert set(robustiol.__all__) <= set(namespace)


def test_core_public_names_exist_and_are_documented():
    for name in _core.__all__:
        assert hasattr(_core, name), name
        obj = getattr(_core, name)
        if inspect.isclass(obj) or callable(obj):
            assert _documented(obj), f"robustiol._core.{name} has no docstring"


def test_version_and_status_names():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert robustiol.__version__ == _core.__version__ == project["version"]
    assert robustiol.STATUS_NAMES == tuple(_core.STATUS_NAMES)
    assert robustiol.STATUS_NAMES == ("ok", "diverged", "step_underflow", "step_limit", "singular_beta", "cancelled", "left_box")
