"""Compile sympy expressions into a tape: the register program the Rust engine evaluates.

* :func:`compile_tape` — any list of expressions → a :class:`Tape`;
* :func:`compile_closed_loop` — the paper's two-loop structure (plant f, g, h and the nominal
  α_o, β_o, z of eq. 21) → one :class:`ClosedLoopTape` in the layout the engine's closed loop reads.

The compiler runs :func:`sympy.cse` over all expressions together, walks the reduced
expressions once (identical subtrees are emitted once), lowers each node to one or a few tape
instructions, and then allocates registers by liveness so that the register file stays small
(it is replicated over the engine's lanes). The engine validates every program again on load.

Supported: ``+ − × ÷``, integer and real powers (``sqrt`` included), ``exp``, ``log``, ``sin``,
``cos``, ``tan``, ``tanh``, ``Abs``, and numeric constants (integers, rationals, floats, π, e).
Anything else raises :class:`~robustiol.errors.UnsupportedExpression` naming the function.

Example
-------
>>> import sympy as sp
>>> from robustiol import compile_tape
>>> x, k = sp.symbols("x k")
>>> tape = compile_tape([k * sp.exp(-x), x**2], [x, k], output_names=["a", "b"])
>>> tape.evaluate([[0.0, 2.0]]).tolist()
[[2.0, 0.0]]
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from typing import Any, Iterable, Mapping, Sequence

import numpy as np
import sympy as sp

from . import _core, checks
from .errors import InvalidInput, UnsupportedExpression

__all__ = ["Tape", "compile_tape", "ClosedLoopTape", "compile_closed_loop", "PLANT_SUFFIX", "HAT_SUFFIX"]

_MAGIC = b"RBTP"
_HEADER = struct.Struct("<4sHHIIIII")
_INSTR = struct.Struct("<B3xIII")
_OP = dict(_core.OPCODES)

_UNARY = {
    sp.exp: "exp",
    sp.log: "log",
    sp.sin: "sin",
    sp.cos: "cos",
    sp.tan: "tan",
    sp.tanh: "tanh",
    sp.Abs: "abs",
}


@dataclass(frozen=True)
class Tape:
    """A compiled program: plain data that pickles and round-trips byte for byte.

    Attributes
    ----------
    code : bytes
        The program in the engine's byte format (validated by the engine on load).
    slots : tuple of str
        Names of the input slots, in order.
    outputs : tuple of str
        Names of the outputs, in order.
    """

    code: bytes
    slots: tuple[str, ...] = field(default=())
    outputs: tuple[str, ...] = field(default=())
    #: The engine's program, parsed and validated once (rebuilt from ``code`` after unpickling).
    _program: "_core.Program | None" = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not isinstance(self.code, bytes):
            raise InvalidInput(f"Tape.code must be bytes, got {type(self.code).__name__}")
        prog = _core.Program(self.code)  # raises InvalidProgram
        object.__setattr__(self, "_program", prog)
        if self.slots and len(self.slots) != prog.n_slots:
            raise InvalidInput(f"{len(self.slots)} slot names for a program with {prog.n_slots} slots")
        if self.outputs and len(self.outputs) != prog.n_outputs:
            raise InvalidInput(
                f"{len(self.outputs)} output names for a program with {prog.n_outputs} outputs"
            )

    @classmethod
    def from_bytes(
        cls, code: bytes, slots: Sequence[str] = (), outputs: Sequence[str] = ()
    ) -> "Tape":
        """Loads (and validates) a tape from its byte encoding."""
        return cls(bytes(code), tuple(slots), tuple(outputs))

    def to_bytes(self) -> bytes:
        """The byte encoding; ``Tape.from_bytes(t.to_bytes()).to_bytes() == t.to_bytes()``."""
        return self.code

    @property
    def program(self) -> _core.Program:
        """The engine's validated program object (parsed once, when the tape was made)."""
        prog = self._program
        if prog is None:  # pragma: no cover - __post_init__ and __setstate__ set it
            prog = _core.Program(self.code)
            object.__setattr__(self, "_program", prog)
        return prog

    def __getstate__(self) -> dict[str, Any]:
        return {"code": self.code, "slots": self.slots, "outputs": self.outputs}

    def __setstate__(self, state: dict[str, Any]) -> None:
        for key, value in state.items():
            object.__setattr__(self, key, value)
        object.__setattr__(self, "_program", _core.Program(self.code))

    @property
    def n_slots(self) -> int:
        """Number of input slots."""
        return _HEADER.unpack_from(self.code)[3]

    @property
    def n_outputs(self) -> int:
        """Number of outputs."""
        return _HEADER.unpack_from(self.code)[7]

    @property
    def n_instructions(self) -> int:
        """Number of instructions."""
        return _HEADER.unpack_from(self.code)[6]

    @property
    def n_registers(self) -> int:
        """Number of registers (each holds one value per engine lane)."""
        return _HEADER.unpack_from(self.code)[4]

    def evaluate(self, inputs: "np.typing.ArrayLike") -> np.ndarray:
        """Evaluates the program in the engine.

        Parameters
        ----------
        inputs : (N, n_slots) or (n_slots,) array_like
            Input slot values, one row per point.

        Returns
        -------
        (N, n_outputs) or (n_outputs,) ndarray
        """
        x = np.asarray(inputs, dtype=np.float64)
        single = x.ndim == 1
        x2 = np.ascontiguousarray(x.reshape(1, -1) if single else x)
        out = self.program.evaluate(x2)
        return out[0] if single else out

    def jacobian(self, inputs: "np.typing.ArrayLike", wrt: Sequence[int | str | sp.Symbol]) -> tuple[np.ndarray, np.ndarray]:
        """Values and first derivatives by forward-mode automatic differentiation in the engine.

        The values are bitwise :meth:`evaluate`'s; the derivatives apply the chain rule to the
        same operations (no symbolic work, no finite-difference error).

        Parameters
        ----------
        inputs : (N, n_slots) or (n_slots,) array_like
            Input slot values, one row per point.
        wrt : sequence of k slot indices, slot names or Symbols
            The inputs to differentiate with respect to (distinct).

        Returns
        -------
        values : (N, n_outputs) or (n_outputs,) ndarray
        jacobian : (N, n_outputs, k) or (n_outputs, k) ndarray
            ``jacobian[p, i, j]`` = ∂ output_i / ∂ input ``wrt[j]`` at row p.
        """
        index = {s: i for i, s in enumerate(self.slots)}
        cols = []
        for w in wrt:
            if isinstance(w, (sp.Symbol, str)):
                name = w.name if isinstance(w, sp.Symbol) else w
                if name not in index:
                    raise InvalidInput(f"wrt: {name} is not an input of this tape; its inputs are {list(self.slots)}")
                cols.append(index[name])
            else:
                cols.append(checks.integer(w, "wrt entry", minimum=0, maximum=self.n_slots - 1))
        x = np.asarray(inputs, dtype=np.float64)
        single = x.ndim == 1
        x2 = np.ascontiguousarray(x.reshape(1, -1) if single else x)
        vals, jac = self.program.jacobian(x2, cols)
        return (vals[0], jac[0]) if single else (vals, jac)

    def instructions(self) -> list[tuple[str, int, int, int]]:
        """The decoded instructions ``(op, dst, a, b)``, for reading and debugging."""
        _, _, _, _, _, n_consts, n_instrs, _ = _HEADER.unpack_from(self.code)
        names = {v: k for k, v in _OP.items()}
        base = _HEADER.size + 8 * n_consts
        return [
            (names[op], dst, a, b)
            for op, dst, a, b in (
                _INSTR.unpack_from(self.code, base + _INSTR.size * i) for i in range(n_instrs)
            )
        ]

    def constant_values(self) -> list[float]:
        """The program's constant pool (what ``const`` instructions read by index)."""
        n_consts = _HEADER.unpack_from(self.code)[5]
        return list(struct.unpack_from(f"<{n_consts}d", self.code, _HEADER.size))

    def output_registers(self) -> list[int]:
        """The register each output is read from, in output order."""
        _, _, _, _, _, n_consts, n_instrs, n_outputs = _HEADER.unpack_from(self.code)
        base = _HEADER.size + 8 * n_consts + _INSTR.size * n_instrs
        return list(struct.unpack_from(f"<{n_outputs}I", self.code, base))

    def __repr__(self) -> str:
        return (
            f"Tape(slots={len(self.slots) or self.n_slots}, outputs={self.n_outputs}, "
            f"instructions={self.n_instructions}, registers={self.n_registers})"
        )


class _Emitter:
    """Lowers sympy expressions to virtual-register SSA instructions."""

    def __init__(self, slots: Sequence[sp.Symbol]):
        self.slot_index = {s: i for i, s in enumerate(slots)}
        self.instrs: list[tuple[str, int, int]] = []  # (op, a, b); dst = position
        self.consts: list[float] = []
        self.const_index: dict[bytes, int] = {}
        self.const_reg: dict[bytes, int] = {}
        self.memo: dict[sp.Basic, int] = {}
        self.names: dict[sp.Symbol, int] = {}  # cse replacement symbols
        self.need_memo: dict[sp.Basic, int] = {}

    def _push(self, op: str, a: int = 0, b: int = 0) -> int:
        self.instrs.append((op, a, b))
        return len(self.instrs) - 1

    def const(self, value: float) -> int:
        if not np.isfinite(value):
            raise UnsupportedExpression(f"non-finite constant {value} in expression")
        key = struct.pack("<d", value)
        if key not in self.const_index:
            self.const_index[key] = len(self.consts)
            self.consts.append(float(value))
        reg = self.const_reg.get(key)
        if reg is None:
            reg = self._push("const", self.const_index[key])
            self.const_reg[key] = reg
        return reg

    def emit(self, e: sp.Basic) -> int:
        reg = self.memo.get(e)
        if reg is None:
            reg = self._lower(e)
            self.memo[e] = reg
        return reg

    def _ordered_product(self, nodes: list[sp.Basic]) -> list[int]:
        """Emits factors in order of decreasing need, multiplying as it goes; returns [] or
        [register of the product]."""
        if not nodes:
            return []
        nodes = sorted(nodes, key=lambda n: -self.need(n))
        acc = self.emit(nodes[0])
        for n in nodes[1:]:
            acc = self._push("mul", acc, self.emit(n))
        return [acc]

    def need(self, e: sp.Basic) -> int:
        """Registers needed to evaluate ``e`` with its operands in the best order (the
        Sethi–Ullman/Ershov number); values already in registers need none."""
        if e in self.memo or e in self.names:
            return 0
        got = self.need_memo.get(e)
        if got is None:
            kids = sorted((self.need(a) for a in e.args), reverse=True) if e.args else []
            got = max([1] + [k + i for i, k in enumerate(kids)])
            self.need_memo[e] = got
        return got

    def _lower(self, e: sp.Basic) -> int:
        if isinstance(e, sp.Symbol):
            if e in self.names:
                return self.names[e]
            if e in self.slot_index:
                return self._push("load", self.slot_index[e])
            raise InvalidInput(f"symbol {e} is not an input slot")
        if e.is_Number or isinstance(e, sp.NumberSymbol):
            if not e.is_real:
                raise UnsupportedExpression(f"non-real constant {e}")
            return self.const(float(e))
        if isinstance(e, sp.Add):
            # Terms in order of decreasing register need, each folded into the partial sum as
            # soon as it is computed (Sethi–Ullman): at most one pending value per level.
            terms: list[tuple[bool, sp.Basic]] = []
            for term in e.args:
                coeff, rest = term.as_coeff_Mul()
                if coeff.is_Number and coeff < 0:
                    terms.append((True, -coeff * rest))
                else:
                    terms.append((False, term))
            terms.sort(key=lambda it: -self.need(it[1]))
            # `negated`: acc holds minus the partial sum (when the first term is subtracted).
            negated, acc = terms[0][0], self.emit(terms[0][1])
            for is_neg, node in terms[1:]:
                r = self.emit(node)
                if negated and not is_neg:  # −acc + r
                    acc, negated = self._push("sub", r, acc), False
                elif negated:  # −acc − r = −(acc + r)
                    acc = self._push("add", acc, r)
                else:
                    acc = self._push("sub" if is_neg else "add", acc, r)
            return self._push("neg", acc) if negated else acc
        if isinstance(e, sp.Mul):
            coeff, rest = e.as_coeff_Mul()
            negate = False
            if coeff.is_Number and coeff < 0:
                negate = True
                e = -coeff * rest
            num_nodes: list[sp.Basic] = []
            den_nodes: list[sp.Basic] = []
            for f in sp.Mul.make_args(e):
                base, expo = f.as_base_exp()
                if expo.is_Number and expo < 0 and not (base.is_Number and expo.is_Integer):
                    den_nodes.append(sp.Pow(base, -expo))
                else:
                    num_nodes.append(f)
            num = self._ordered_product(num_nodes)
            den = self._ordered_product(den_nodes)
            if num and den:
                out = self._push("div", num[0], den[0])
            elif den:
                out = self._push("div", self.const(1.0), den[0])
            else:
                out = num[0]
            return self._push("neg", out) if negate else out
        if isinstance(e, sp.Pow):
            base, expo = e.args
            if expo.is_Integer:
                n = int(expo)
                if not -(2**31) <= n < 2**31:
                    raise UnsupportedExpression(f"integer exponent {n} out of range in {e}")
                return self._push("powi", self.emit(base), n & 0xFFFFFFFF)
            if expo == sp.Rational(1, 2):
                return self._push("sqrt", self.emit(base))
            if expo == sp.Rational(-1, 2):
                return self._push("div", self.const(1.0), self._push("sqrt", self.emit(base)))
            if base == sp.E:
                return self._push("exp", self.emit(expo))
            if self.need(expo) > self.need(base):
                rb = self.emit(expo)
                return self._push("pow", self.emit(base), rb)
            ra = self.emit(base)
            return self._push("pow", ra, self.emit(expo))
        for func, op in _UNARY.items():
            if isinstance(e, func):
                if len(e.args) != 1:
                    raise UnsupportedExpression(f"{func.__name__} with {len(e.args)} arguments in {e}")
                return self._push(op, self.emit(e.args[0]))
        name = type(e).__name__ if not isinstance(e, sp.Function) else e.func.__name__
        raise UnsupportedExpression(
            f"unsupported function or object {name!r} in expression {e}; the tape supports "
            "+, -, *, /, powers, sqrt, exp, log, sin, cos, tan, tanh, Abs and numeric constants"
        )


def _allocate(instrs: list[tuple[str, int, int]], outputs: list[int]) -> tuple[list[tuple[str, int, int, int]], list[int], int]:
    """Linear-scan register allocation over SSA values: reuse a register once its value is dead."""
    reads = {"add", "sub", "mul", "div", "pow"}
    unary = {"neg", "sqrt", "exp", "log", "sin", "cos", "tan", "tanh", "abs", "powi"}
    last_use = list(range(len(instrs)))
    for i, (op, a, b) in enumerate(instrs):
        if op in reads:
            last_use[a] = i
            last_use[b] = i
        elif op in unary:
            last_use[a] = i
    n = len(instrs)
    for o in outputs:
        last_use[o] = n  # outputs stay live to the end
    phys = [0] * n
    free: list[int] = []
    n_regs = 0
    dying_at: dict[int, list[int]] = {}
    for v, lu in enumerate(last_use):
        dying_at.setdefault(lu, []).append(v)
    out: list[tuple[str, int, int, int]] = []
    for i, (op, a, b) in enumerate(instrs):
        pa = phys[a] if op in reads or op in unary else a
        pb = phys[b] if op in reads else b
        # Operands whose last use is this instruction free their registers for its result.
        for v in dying_at.get(i, []):
            if v != i:
                free.append(phys[v])
        if free:
            free.sort(reverse=True)
            reg = free.pop()
        else:
            reg = n_regs
            n_regs += 1
        phys[i] = reg
        if last_use[i] == i:  # value never used: its register is free again at once
            free.append(reg)
        out.append((op, reg, pa, pb))
    return out, [phys[o] for o in outputs], n_regs


def compile_tape(
    exprs: Iterable[sp.Expr | float],
    slots: Sequence[sp.Symbol],
    *,
    output_names: Sequence[str] | None = None,
    cse: bool = True,
) -> Tape:
    """Compiles expressions in the symbols ``slots`` into a :class:`Tape`.

    Parameters
    ----------
    exprs : iterable of sympy expressions (or numbers)
        The outputs, in order.
    slots : sequence of sympy.Symbol
        The program's inputs, in order: every free symbol of ``exprs`` must be one of them.
    output_names : sequence of str, optional
        Names of the outputs (default ``out0, out1, …``).
    cse : bool
        Run :func:`sympy.cse` first (default). Identical subtrees are shared either way.

    Returns
    -------
    Tape

    Raises
    ------
    InvalidInput
        A free symbol is not a slot, slots repeat, or names do not match the outputs.
    UnsupportedExpression
        An expression uses a function the tape cannot encode.
    """
    slots = list(slots)
    if not all(isinstance(s, sp.Symbol) for s in slots):
        raise InvalidInput("slots must be sympy Symbols")
    if len(set(slots)) != len(slots):
        raise InvalidInput(f"slots repeat: {slots}")
    exprs_l = [sp.sympify(e) for e in exprs]
    unknown = set().union(*(e.free_symbols for e in exprs_l)) - set(slots) if exprs_l else set()
    if unknown:
        names = ", ".join(sorted(str(s) for s in unknown))
        raise InvalidInput(f"expressions use symbols that are not input slots: {names}")
    if output_names is None:
        output_names = [f"out{i}" for i in range(len(exprs_l))]
    if len(output_names) != len(exprs_l):
        raise InvalidInput(f"{len(output_names)} output names for {len(exprs_l)} expressions")
    if cse and exprs_l:
        taken = {s.name for s in slots}
        symbols = (sp.Symbol(f"_cse{i}") for i in range(10**9) if f"_cse{i}" not in taken)
        replacements, reduced = sp.cse(exprs_l, symbols=symbols, order="none")
    else:
        replacements, reduced = [], exprs_l
    em = _Emitter(slots)
    for sym, sub in replacements:
        em.names[sym] = em.emit(sub)
    out_regs = [em.emit(e) for e in reduced]
    instrs, outputs, n_regs = _allocate(em.instrs, out_regs)
    code = bytearray(
        _HEADER.pack(_MAGIC, _core.TAPE_VERSION, 0, len(slots), n_regs, len(em.consts), len(instrs), len(outputs))
    )
    for c in em.consts:
        code += struct.pack("<d", c)
    for op, dst, a, b in instrs:
        code += _INSTR.pack(_OP[op], dst, a, b)
    for o in outputs:
        code += struct.pack("<I", o)
    return Tape(bytes(code), tuple(s.name for s in slots), tuple(output_names))


# --- the closed loop of the paper (eqs. 21, 35) -------------------------------------------------


def _as_matrix(obj: Any, rows: int, cols: int, name: str) -> sp.Matrix:
    M = sp.Matrix(obj)
    if M.shape == (rows * cols, 1) and cols > 1:
        M = M.reshape(rows, cols)
    if M.shape != (rows, cols):
        raise InvalidInput(f"{name} must be {rows}×{cols}, got {M.shape[0]}×{M.shape[1]}")
    return M


#: Suffix of a constant's plant-side copy (:func:`compile_closed_loop`'s ``plant_copies``).
PLANT_SUFFIX = "__plant"


@dataclass(frozen=True)
class ClosedLoopTape:
    """The closed loop compiled for the engine (plain data; pickles).

    Attributes
    ----------
    tape : Tape
        Inputs ``x`` (n), ``θ`` (p), constants (n_const); outputs ``f`` (n), ``g`` (n×m
        row-major), ``h`` (m), ``α_o`` (m), ``β_o`` (m×m row-major), ``z`` (r). With
        sensors (output feedback) the inputs end with ``x̂`` (n), α_o, β_o and z are taken at
        x̂, and the outputs go on with the estimator's: ``c(x)`` (q), ``f_o(x̂)`` (n),
        ``g_o(x̂)`` (n×m), ``∂f_o/∂x`` (n×n), ``∂g_o/∂x`` (n×m×n, entry ((i·m + j)·n + k) =
        ∂g_o[i,j]/∂x_k).
    n, m, p, r : int
        States, inputs (= outputs), uncertain parameters, normal-form coordinates.
    states, parameters, constants : tuple of str
        Slot names.
    constant_values : tuple of float
        Default values of the constants (overridable per :class:`Simulator`).
    sensor_tape : Tape or None
        With sensors: inputs ``x`` (n) and the constants; outputs ``c(x)`` (q), then
        ``H = ∂c/∂x`` (q×n row-major) — what the filter's measurement update evaluates — and,
        for a high-gain observer, z(x) (n).
    q : int
        Number of sensors (0 for full-state feedback).
    observer : str
        "" (full state), "ekf" or "high_gain". For "high_gain" the estimate slots hold ẑ
        (``z<k>__hat``), α_o, β_o, z are taken at x̂ = T⁻¹(ẑ), and the estimator's outputs are
        ``c(x)`` (q) then ``x̂`` (n).
    """

    tape: Tape
    n: int
    m: int
    p: int
    r: int
    states: tuple[str, ...]
    parameters: tuple[str, ...]
    constants: tuple[str, ...]
    constant_values: tuple[float, ...] = field(default=())
    sensor_tape: Tape | None = None
    q: int = 0
    observer: str = ""


#: Suffix of the estimate's slot of each state (:func:`compile_closed_loop`'s ``sensors``).
HAT_SUFFIX = "__hat"


def compile_closed_loop(
    *,
    states: Sequence[sp.Symbol],
    parameters: Sequence[sp.Symbol],
    constants: Mapping[sp.Symbol, float],
    f: Any,
    g: Any,
    h: Any,
    alpha: Any,
    beta: Any,
    z: Any,
    plant_copies: Sequence[sp.Symbol] = (),
    sensors: Any = None,
    nominal_f: Any = None,
    nominal_g: Any = None,
    z_inverse: Any = None,
) -> ClosedLoopTape:
    """Compiles the two-loop structure of the paper (eqs. 21, 35) into one tape.

    Parameters
    ----------
    states : sequence of n Symbols
    parameters : sequence of p Symbols
        The uncertain parameters θ, supplied per sample at run time (physical values).
    constants : mapping Symbol → float
        Fixed numbers, supplied at run time (so they can be changed without recompiling).
    f : n expressions
        Drift f(x, θ).
    g : n×m expressions
        Input matrix g(x, θ).
    h : m expressions
        Outputs y = h(x).
    alpha : m expressions
        α_o(x) (eq. 8) at the nominal θ_o; only states and constants may appear.
    beta : m×m expressions
        β_o(x) (eq. 3) at the nominal θ_o.
    z : r expressions
        Normal-form coordinates h_i, L_f h_i, … (eq. 4), nominal.
    plant_copies : sequence of constant Symbols
        Constants the plant's f and g read from a slot of their own, ``<name>__plant``
        (appended to the constants, same value), so that a disturbance can move the plant's
        value (a feed concentration) while the controller keeps the nominal one.
    sensors : q expressions, optional
        Output feedback: the measured functions c(x) of the states and constants. The
        controller (α_o, β_o, z) then runs on an estimate x̂ (slots ``<state>__hat``), and the
        tape also gives what a continuous-discrete EKF needs (see :class:`ClosedLoopTape`),
        with the Jacobians differentiated symbolically here.
    nominal_f, nominal_g : n and n×m expressions
        With ``sensors``: the filter's model f_o(x), g_o(x) at the nominal θ_o (states and
        constants only).
    z_inverse : n expressions, optional
        With ``sensors``, instead of ``nominal_f``/``nominal_g``: a high-gain observer on the
        normal-form coordinates. x = T⁻¹(ẑ) in the Symbols ``z<k>__hat`` (k = 0 … n − 1).

    Returns
    -------
    ClosedLoopTape
    """
    states = list(states)
    parameters = list(parameters)
    n = len(states)
    if n == 0:
        raise InvalidInput("at least one state is needed")
    F = _as_matrix(f, n, 1, "f")
    H = sp.Matrix(h)
    m = H.shape[0]
    if H.shape[1] != 1 or m == 0:
        raise InvalidInput(f"h must be a column of m ≥ 1 expressions, got shape {H.shape}")
    G = _as_matrix(g, n, m, "g")
    A = _as_matrix(alpha, m, 1, "alpha")
    B = _as_matrix(beta, m, m, "beta")
    Z = sp.Matrix(z)
    if Z.shape[1] != 1 or Z.shape[0] == 0:
        raise InvalidInput(f"z must be a column of r ≥ 1 expressions, got shape {Z.shape}")
    r = Z.shape[0]
    const_syms = list(constants)
    copies = list(plant_copies)
    if set(copies) - set(const_syms):
        raise InvalidInput(f"plant_copies must be constants, got {sorted(map(str, set(copies) - set(const_syms)))}")
    if copies:
        sub = {c: sp.Symbol(c.name + PLANT_SUFFIX) for c in copies}
        F, G = F.xreplace(sub), G.xreplace(sub)
        constants = dict(constants)
        for c in copies:
            constants[sub[c]] = constants[c]
        const_syms = const_syms + [sub[c] for c in copies]
    theta_set = set(parameters)
    for name, M in (("alpha", A), ("beta", B), ("z", Z), ("h", H)):
        bad = M.free_symbols & theta_set
        if bad:
            raise InvalidInput(
                f"{name} must not depend on the uncertain parameters (the controller is built on "
                f"the nominal θ_o): found {sorted(map(str, bad))}"
            )
    hats: list[sp.Symbol] = []
    sensor_tape = None
    q = 0
    est_exprs: list[Any] = []
    est_names: list[str] = []
    observer = ""
    if sensors is not None:
        Cx = sp.Matrix(sensors)
        q = Cx.shape[0]
        if Cx.shape[1] != 1 or q == 0:
            raise InvalidInput(f"sensors must be a column of q ≥ 1 expressions, got shape {Cx.shape}")
        allowed = set(states) | set(constants)
        bad = Cx.free_symbols - allowed
        if bad:
            raise InvalidInput(f"sensors may use the states and constants only, found {sorted(map(str, bad))}")
        sensor_outputs = list(Cx) + list(Cx.jacobian(states))
        sensor_names = [f"c[{j}]" for j in range(q)] + [f"H[{j},{k}]" for j in range(q) for k in range(n)]
        if z_inverse is not None:
            observer = "high_gain"
            if r != n:
                raise InvalidInput(f"a high-gain observer needs Σr_i = n (no zero dynamics), got r = {r}, n = {n}")
            hats = [sp.Symbol(f"z{k}{HAT_SUFFIX}") for k in range(n)]
            Xi = _as_matrix(z_inverse, n, 1, "z_inverse")
            bad = Xi.free_symbols - set(hats) - set(constants)
            if bad:
                raise InvalidInput(f"z_inverse may use the z<k>__hat Symbols and constants only, found {sorted(map(str, bad))}")
            to_hat = dict(zip(states, list(Xi)))
            sensor_outputs += list(Z)
            sensor_names += [f"z[{k}]" for k in range(n)]
            A, B, Z = A.xreplace(to_hat), B.xreplace(to_hat), Z.xreplace(to_hat)
            est_exprs = list(Cx) + list(Xi)
            est_names = [f"c[{j}]" for j in range(q)] + [f"x_hat[{i}]" for i in range(n)]
        else:
            observer = "ekf"
            Fo = _as_matrix(nominal_f, n, 1, "nominal_f")
            Go = _as_matrix(nominal_g, n, m, "nominal_g")
            for name, M in (("nominal_f", Fo), ("nominal_g", Go)):
                bad = M.free_symbols - allowed
                if bad:
                    raise InvalidInput(f"{name} may use the states and constants only (the filter runs on the nominal "
                                       f"model), found {sorted(map(str, bad))}")
            hats = [sp.Symbol(s.name + HAT_SUFFIX) for s in states]
            to_hat = dict(zip(states, hats))
            A, B, Z = A.xreplace(to_hat), B.xreplace(to_hat), Z.xreplace(to_hat)
            Fh, Gh = Fo.xreplace(to_hat), Go.xreplace(to_hat)
            dF = Fh.jacobian(hats)
            dG = sp.Matrix([Gh[i, j] for i in range(n) for j in range(m)]).jacobian(hats)
            est_exprs = list(Cx) + list(Fh) + list(Gh) + list(dF) + list(dG)
            est_names = (
                [f"c[{j}]" for j in range(q)]
                + [f"f_o[{i}]" for i in range(n)]
                + [f"g_o[{i},{j}]" for i in range(n) for j in range(m)]
                + [f"df_o[{i},{k}]" for i in range(n) for k in range(n)]
                + [f"dg_o[{i},{j},{k}]" for i in range(n) for j in range(m) for k in range(n)]
            )
        sensor_tape = compile_tape(sensor_outputs, states + const_syms, output_names=sensor_names)
    exprs = list(F) + list(G) + list(H) + list(A) + list(B) + list(Z) + est_exprs
    names = (
        [f"f[{i}]" for i in range(n)]
        + [f"g[{i},{j}]" for i in range(n) for j in range(m)]
        + [f"h[{j}]" for j in range(m)]
        + [f"alpha[{j}]" for j in range(m)]
        + [f"beta[{i},{j}]" for i in range(m) for j in range(m)]
        + [f"z[{k}]" for k in range(r)]
        + est_names
    )
    tape = compile_tape(exprs, states + parameters + const_syms + hats, output_names=names)
    values = []
    for c in const_syms:
        v = float(constants[c])
        if not np.isfinite(v):
            raise InvalidInput(f"constant {c} = {v} is not finite")
        values.append(v)
    return ClosedLoopTape(
        tape=tape,
        n=n,
        m=m,
        p=len(parameters),
        r=r,
        states=tuple(s.name for s in states),
        parameters=tuple(s.name for s in parameters),
        constants=tuple(c.name for c in const_syms),
        constant_values=tuple(values),
        sensor_tape=sensor_tape,
        q=q,
        observer=observer,
    )
