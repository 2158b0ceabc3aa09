"""The controller as dependency-free C99 source, from the tape the engine runs.

:func:`export_c` writes ``<name>.h`` and ``<name>.c`` for a closed loop's controller — the
nominal inner loop u = β_o(x)⁻¹(v − α_o(x)) of eq. (21) with the outer gain
v = K (z(x) − z_ref) + K_i ξ and the input limits where the loop has them — so that a
designed controller can run on a real one. The C code is generated from the same compiled tape
(:class:`robustiol.compile.ClosedLoopTape`) the engine evaluates: only the instructions the
controller's outputs α_o, β_o and z need (a backward liveness pass), in the tape's order, with
the run-time constants and θ_o baked in as literals written exactly (``%.17g``), ``powi`` as
the engine's binary powering (the same multiplications), the other elementary functions from
``<math.h>``, and the m×m solve by Gaussian elimination with partial pivoting.

What is exported, and what is not:

* Full-state feedback only (a loop on an estimator's x̂ is refused: export the filter
  separately).
* Integral action: ``xi`` is the controller's state ξ (m), which the caller integrates with
  the rate ``<name>_xi_rate`` returns, ξ̇ = y − y_ref + K_aw (u − û) (û the input before the
  limits; the back-calculation term only where the loop has an anti-windup gain K_aw):
  continuously, or, for the loop's digital integrator (``discrete_integral=True``),
  ξ_(k+1) = ξ_k + T_s·rate at each sampling instant.
* Sampled-data loops and delays are properties of the simulation, not of the control law: the
  function is the law at one instant. A reference signal's feedforward (the engine adds the
  r-th derivative of y_ref(t) to v) is not part of the export: pass z_ref(t) = (y_ref, ẏ_ref, …)
  and add it yourself.
* A θ that α_o, β_o or z read (the tape keeps the nominal values as constants, so the loops
  robustiol builds read none) is taken at the loop's θ_o.
"""

from __future__ import annotations

import re
import struct
from pathlib import Path
from typing import Any

import numpy as np

from .closed_loop import ClosedLoop
from .engine import Simulator
from .errors import InvalidInput

__all__ = ["export_c"]

_C_UNARY = {"neg": "-({a})", "sqrt": "sqrt({a})", "exp": "exp({a})", "log": "log({a})", "sin": "sin({a})",
            "cos": "cos({a})", "tan": "tan({a})", "tanh": "tanh({a})", "abs": "fabs({a})"}
_C_BINARY = {"add": "{a} + {b}", "sub": "{a} - {b}", "mul": "{a} * {b}", "div": "{a} / {b}", "pow": "pow({a}, {b})"}


def _lit(v: float) -> str:
    """A C double literal that reads back as exactly ``v``."""
    v = float(v)
    if v != v or v in (float("inf"), float("-inf")):
        raise InvalidInput(f"cannot export the non-finite constant {v}")
    s = repr(v)
    return s if ("e" in s or "." in s) else s + ".0"


def _array(values: Any) -> str:
    return "{" + ", ".join(_lit(v) for v in np.ravel(values)) + "}"


def export_c(loop: ClosedLoop | Simulator, directory: Any, name: str = "controller") -> tuple[Path, Path]:
    """Writes the controller of ``loop`` as C99 source: ``<directory>/<name>.h`` and ``.c``.

    The generated function (``n``, ``m``, ``r`` as in the loop: states, inputs, normal-form
    coordinates)::

        int <name>(const double x[n], const double z_ref[r], const double xi[m], double u[m]);

    computes u = clip(β_o(x)⁻¹(K (z(x) − z_ref) + K_i ξ − α_o(x)), u_min, u_max) in the units of
    the model (x and u as the model's states and inputs; z_ref in the normal-form coordinates
    z = (y_1, ẏ_1, …) of eq. (4), the loop's own z_ref available as ``<NAME>_Z_REF``; ``xi`` may
    be NULL without integral action). It returns 0, or 1 when β_o(x) is singular (u is then
    left unchanged). The header also defines ``<NAME>_N``, ``_M``, ``_R`` and, with integral
    action, ``<NAME>_Y_REF`` (the loop's y_ref) and the integrator's rate at the same instant::

        int <name>_xi_rate(const double x[n], const double z_ref[r], const double xi[m],
                           const double y_ref[m], double xi_dot[m]);

    ξ̇ = h(x) − y_ref + K_aw (u − û), with u and û = β_o(x)⁻¹(v − α_o(x)) the input after and
    before the limits (the engine's back-calculation; K_aw = 0 where the loop has none). The
    caller integrates ξ with it: continuously, or for a digital integrator (the loop's
    ``discrete_integral=True``) ξ_(k+1) = ξ_k + T_s·ξ̇ at each sampling instant.

    Parameters
    ----------
    loop : ClosedLoop or Simulator
        A full-state-feedback loop (not on an estimator's x̂).
    directory : path-like
        Created if missing; the two files are written there (replacing earlier ones).
    name : str
        A C identifier: the function's name and the files' stem.

    Returns
    -------
    (header path, source path)

    Raises
    ------
    InvalidInput
        Not a loop, a name that is not a C identifier, or a loop on an estimator.
    """
    sim = loop.simulator if isinstance(loop, ClosedLoop) else loop
    if not isinstance(sim, Simulator):
        raise InvalidInput(f"export_c takes a ClosedLoop or a Simulator, got {type(loop).__name__}")
    if not (isinstance(name, str) and re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", name)):
        raise InvalidInput(f"name must be a C identifier, got {name!r}")
    c = sim.compiled
    if c.observer or c.q:
        raise InvalidInput("export_c exports full-state feedback; this loop runs on an estimator's x̂")
    n, m, r, p = c.n, c.m, c.r, c.p
    tape = c.tape
    n_regs, consts, instrs, outputs = tape.n_registers, tape.constant_values(), tape.instructions(), tape.output_registers()
    Ki = None if sim.Ki is None else np.asarray(sim.Ki, dtype=float).reshape(m, m)
    K_aw = None if sim.K_aw is None else np.asarray(sim.K_aw, dtype=float).reshape(m, m)
    # Outputs: f (n), g (n m), h (m), α_o (m), β_o (m m), z (r).
    base = n + n * m + m
    want = outputs[base: base + m + m * m + r]
    h_regs = outputs[base - m: base] if Ki is not None else []  # y = h(x), for ξ's rate
    # Backward liveness from the controller's outputs.
    live = set(want) | set(h_regs)
    keep = [False] * len(instrs)
    for i in range(len(instrs) - 1, -1, -1):
        op, dst, a, b = instrs[i]
        if dst not in live:
            continue
        keep[i] = True
        live.discard(dst)
        if op in _C_BINARY:
            live.update((a, b))
        elif op in _C_UNARY or op == "powi":
            live.add(a)
    slot_value: dict[int, str] = {}
    for i, (op, dst, a, b) in enumerate(instrs):
        if keep[i] and op == "load":
            if a < n:
                slot_value[a] = f"x[{a}]"
            elif a < n + p:
                slot_value[a] = _lit(sim.theta_nominal[a - n])
            else:
                slot_value[a] = _lit(sim.constants[a - n - p])
    body = []
    for i, (op, dst, a, b) in enumerate(instrs):
        if not keep[i]:
            continue
        if op == "const":
            e = _lit(consts[a])
        elif op == "load":
            e = slot_value[a]
        elif op == "powi":
            e = f"robustiol_powi(t[{a}], {struct.unpack('<i', struct.pack('<I', b))[0]})"
        elif op in _C_UNARY:
            e = _C_UNARY[op].format(a=f"t[{a}]")
        else:
            e = _C_BINARY[op].format(a=f"t[{a}]", b=f"t[{b}]")
        body.append(f"    t[{dst}] = {e};")
    alpha, beta, z = want[:m], want[m: m + m * m], want[m + m * m:]
    K = np.asarray(sim.K, dtype=float).reshape(m, r)
    lim = sim._limits
    u_min = lim.get("u_min")
    u_max = lim.get("u_max")
    N = name.upper()
    integral = Ki is not None
    hdr = [
        f"/* {name}.h: the controller of a robustiol closed loop (generated; do not edit).",
        " *",
        " * u = clip(beta_o(x)^-1 (K (z(x) - z_ref) + K_i xi - alpha_o(x)), u_min, u_max),",
        " * the nominal inner loop of Kolavennu, Palanki & Cockburn (2001), eq. (21), and the",
        " * outer state feedback. Units: those of the model (x: its states "
        + ", ".join(c.states) + "; u: its inputs, in their order).",
        " * z = (y_1, dy_1/dt, ...) are the normal-form coordinates of eq. (4).",
        " * Returns 0, or 1 if beta_o(x) is singular (u unchanged). xi may be NULL without",
        " * integral action. */",
        f"#ifndef {N}_H",
        f"#define {N}_H",
        f"#define {N}_N {n}",
        f"#define {N}_M {m}",
        f"#define {N}_R {r}",
        f"#define {N}_INTEGRAL {int(integral)}",
        f"#define {N}_ANTI_WINDUP {int(K_aw is not None)}",
        f"/* The loop's z_ref (its operating point), {r} values. */",
        f"extern const double {N}_Z_REF[{r}];",
    ]
    if integral:
        hdr.append(f"extern const double {N}_Y_REF[{m}];")
    hdr.append(f"int {name}(const double x[{n}], const double z_ref[{r}], const double xi[{m}], double u[{m}]);")
    if integral:
        hdr += [
            "/* The integrators' rate at the same instant: xi_dot = h(x) - y_ref + K_aw (u - u_hat),",
            " * u_hat the input before the limits (" + ("the back-calculation of the loop's anti-windup"
                                                     if K_aw is not None else "no anti-windup gain: K_aw = 0") + ").",
            " * Integrate xi with it continuously, or for a digital integrator",
            " * xi[k+1] = xi[k] + T_s * xi_dot at each sampling instant. Returns as the controller. */",
            f"int {name}_xi_rate(const double x[{n}], const double z_ref[{r}], const double xi[{m}], "
            f"const double y_ref[{m}], double xi_dot[{m}]);",
        ]
    hdr += [f"#endif /* {N}_H */", ""]
    src = [
        f"/* {name}.c: generated by robustiol.export_c from the closed loop's tape; C99, libm only. */",
        "#include <math.h>",
        "#include <stddef.h>",
        f'#include "{name}.h"',
        "",
        f"const double {N}_Z_REF[{r}] = {_array(sim.z_ref)};",
    ]
    if integral:
        src.append(f"const double {N}_Y_REF[{m}] = {_array(sim.y_ref)};")
    src.append(f"static const double K[{m}][{r}] = {{" + ", ".join(_array(row) for row in K) + "};")
    if integral:
        src.append(f"static const double KI[{m}][{m}] = {{" + ", ".join(_array(row) for row in Ki) + "};")
    if K_aw is not None:
        src.append(f"static const double KAW[{m}][{m}] = {{" + ", ".join(_array(row) for row in K_aw) + "};")
    src += [
        "",
        "/* x^n by binary powering: the engine's multiplications, in its order. */",
        "static double robustiol_powi(double x, int n)",
        "{",
        "    unsigned e = n < 0 ? 0u - (unsigned)n : (unsigned)n;",
        "    double base = x, acc = 1.0;",
        "    while (e > 0) {",
        "        if (e & 1u) acc *= base;",
        "        e >>= 1;",
        "        if (e > 0) base *= base;",
        "    }",
        "    return n < 0 ? 1.0 / acc : acc;",
        "}",
        "",
        "/* The control law at x: u_hat before the limits, u after them, and y = h(x). */",
        f"static int law(const double x[{n}], const double z_ref[{r}], const double xi[{m}], double u_hat[{m}], "
        f"double u[{m}], double y[{m}])",
        "{",
        f"    double t[{max(n_regs, 1)}];",
        f"    double a[{m}][{m + 1}];",
        "    int i, j, k;",
        "    (void)xi;",
        *body,
    ]
    if integral:
        src += [f"    y[{i}] = t[{h_regs[i]}];" for i in range(m)]
    else:
        src.append("    (void)y;")
    src.append(f"    /* A = beta_o(x) | rhs = v - alpha_o(x), v = K (z - z_ref){' + K_i xi' if integral else ''}. */")
    for i in range(m):
        for j in range(m):
            src.append(f"    a[{i}][{j}] = t[{beta[i * m + j]}];")
        terms = " + ".join(f"K[{i}][{q}] * (t[{z[q]}] - z_ref[{q}])" for q in range(r))
        if integral:
            terms += " + (xi != NULL ? " + " + ".join(f"KI[{i}][{q}] * xi[{q}]" for q in range(m)) + " : 0.0)"
        src.append(f"    a[{i}][{m}] = ({terms}) - t[{alpha[i]}];")
    src += [
        "    /* Gaussian elimination with partial pivoting. */",
        f"    for (k = 0; k < {m}; ++k) {{",
        "        int piv = k;",
        f"        for (i = k + 1; i < {m}; ++i)",
        "            if (fabs(a[i][k]) > fabs(a[piv][k])) piv = i;",
        "        if (!(fabs(a[piv][k]) > 0.0)) return 1;",
        "        if (piv != k)",
        f"            for (j = 0; j <= {m}; ++j) {{ double s = a[k][j]; a[k][j] = a[piv][j]; a[piv][j] = s; }}",
        f"        for (i = k + 1; i < {m}; ++i) {{",
        "            double f = a[i][k] / a[k][k];",
        f"            for (j = k; j <= {m}; ++j) a[i][j] -= f * a[k][j];",
        "        }",
        "    }",
        f"    for (i = {m - 1}; i >= 0; --i) {{",
        f"        double s = a[i][{m}];",
        f"        for (j = i + 1; j < {m}; ++j) s -= a[i][j] * a[j][{m}];",
        f"        a[i][{m}] = s / a[i][i];",
        "    }",
    ]
    for i in range(m):
        e = f"u_hat[{i}]"
        if u_min is not None and np.isfinite(u_min[i]):
            e = f"fmax({e}, {_lit(u_min[i])})"
        if u_max is not None and np.isfinite(u_max[i]):
            e = f"fmin({e}, {_lit(u_max[i])})"
        src += [f"    u_hat[{i}] = a[{i}][{m}];", f"    u[{i}] = {e};"]
    src += [
        "    return 0;",
        "}",
        "",
        f"int {name}(const double x[{n}], const double z_ref[{r}], const double xi[{m}], double u[{m}])",
        "{",
        f"    double u_hat[{m}], y[{m}];",
        "    return law(x, z_ref, xi, u_hat, u, y);  /* u is written only after a successful solve */",
        "}",
    ]
    if integral:
        src += [
            "",
            f"int {name}_xi_rate(const double x[{n}], const double z_ref[{r}], const double xi[{m}], "
            f"const double y_ref[{m}], double xi_dot[{m}])",
            "{",
            f"    double u_hat[{m}], u[{m}], y[{m}];",
            "    int i;",
            "    if (law(x, z_ref, xi, u_hat, u, y) != 0) return 1;",
            f"    for (i = 0; i < {m}; ++i) {{",
            "        double rate = y[i] - y_ref[i];",
        ]
        if K_aw is not None:  # the engine's order: the error, then each input's cut in turn
            src += [f"        rate += KAW[i][{q}] * (u[{q}] - u_hat[{q}]);" for q in range(m)]
        src += ["        xi_dot[i] = rate;", "    }", "    return 0;", "}"]
    src.append("")
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    h_path, c_path = out / f"{name}.h", out / f"{name}.c"
    h_path.write_text("\n".join(hdr), encoding="utf-8")
    c_path.write_text("\n".join(src), encoding="utf-8")
    return h_path, c_path
