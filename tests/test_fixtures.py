"""The committed benchmark fixtures are what the compiler produces now."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT / "rust" / "core" / "benches" / "data"
HINT = "the committed fixture is stale: rerun `python benches/make_fixtures.py` and commit rust/core/benches/data/"


def _make_fixtures():
    spec = importlib.util.spec_from_file_location("make_fixtures", ROOT / "benches" / "make_fixtures.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_fixture_files_are_current():
    module = _make_fixtures()
    assert module.OUT == DATA
    code, meta = module.fixture()
    assert (DATA / "cstr.tape").read_bytes() == code, HINT
    assert json.loads((DATA / "cstr.json").read_text()) == meta, HINT
    # Byte-identical to what main() writes, too (formatting included).
    assert (DATA / "cstr.json").read_text() == json.dumps(meta, indent=2) + "\n", HINT


def test_fixture_is_a_valid_program():
    from robustiol import Tape, _core

    code = (DATA / "cstr.tape").read_bytes()
    meta = json.loads((DATA / "cstr.json").read_text())
    tape = Tape.from_bytes(code, meta["slots"], meta["outputs"])
    assert tape.n_slots == meta["n"] + meta["p"] + len(meta["constants"])
    assert tape.n_outputs == len(meta["outputs"])
    assert _core.Program(code).to_bytes() == code
