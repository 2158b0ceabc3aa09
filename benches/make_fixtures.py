"""Writes the CSTR closed loop as compiled by robustiol to rust/core/benches/data/.

The Rust benchmarks (``cargo bench``) and tests read these files, so they measure exactly
the program the Python compiler produces. ``tests/test_fixtures.py`` fails when the committed
files drift from the compiler's output; rerun this script then::

    python benches/make_fixtures.py
"""

from __future__ import annotations

import json
from pathlib import Path

from robustiol.examples import cstr

OUT = Path(__file__).resolve().parent.parent / "rust" / "core" / "benches" / "data"


def fixture() -> tuple[bytes, dict]:
    compiled = cstr.compile_cstr()
    ss = cstr.steady_state()
    meta = {
        "description": "Paper's CSTR (eqs. 62-68) closed loop with the robust gain (69); see robustiol.examples.cstr",
        "n": compiled.n,
        "m": compiled.m,
        "p": compiled.p,
        "r": compiled.r,
        "slots": list(compiled.tape.slots),
        "outputs": list(compiled.tape.outputs),
        "constants": list(compiled.constant_values),
        "constant_names": list(compiled.constants),
        "K": cstr.K_ROBUST.tolist(),
        "z_ref": ss.y.tolist(),
        "y_ref": ss.y.tolist(),
        "u_ref": ss.u.tolist(),
        "x0": cstr.X0_FIG3.tolist(),
        "a2_range": list(cstr.A2_RANGE),
        "a2_nominal": cstr.A2_NOMINAL,
        "t_final": 10.0,
        "rtol": 1e-6,
        "atol": 1e-9,
    }
    return compiled.tape.to_bytes(), meta


def main() -> None:
    code, meta = fixture()
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "cstr.tape").write_bytes(code)
    (OUT / "cstr.json").write_text(json.dumps(meta, indent=2) + "\n")
    print(f"wrote {OUT / 'cstr.tape'} ({len(code)} bytes) and cstr.json")


if __name__ == "__main__":
    main()
