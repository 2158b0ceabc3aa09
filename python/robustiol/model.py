"""The uncertain input-affine model of the paper's eq. (1): ẋ = f(x, θ) + g(x, θ) u, y = h(x).

A :class:`Model` is plain data — sympy expressions, symbols and numbers — validated once, at
construction, with :class:`~robustiol.errors.InvalidModel` messages that say what is wrong and
where. The uncertain parameters θ live in a box Θ given by one :class:`Uncertain` per
parameter (nominal value θ_o and bounds); constants are fixed numbers that stay symbolic in the
expressions (so they reach the engine as run-time values and can be changed without
recompiling).

Example
-------
>>> import sympy as sp
>>> from robustiol import Model, Uncertain
>>> x1, x2, u, b = sp.symbols("x1 x2 u b")
>>> pendulum = Model([x1, x2], [u], [x1], f=[x2, -sp.sin(x1) - b * x2], g=[0, 1],
...                  parameters={b: Uncertain(0.5, 0.1, 1.0)})
>>> pendulum.f_nominal.T
Matrix([[x2, -0.5*x2 - sin(x1)]])
"""

from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

import sympy as sp

from .errors import InvalidModel
from .parameters import ParameterSpace, Uncertain, finite_float

__all__ = ["Uncertain", "Model"]

_NONFINITE = (sp.oo, -sp.oo, sp.zoo, sp.nan)


def _symbol_list(obj: Any, what: str) -> tuple[sp.Symbol, ...]:
    if isinstance(obj, (sp.Basic, str)) or not hasattr(obj, "__iter__"):
        raise InvalidModel(f"{what} must be a sequence of sympy Symbols, got {obj!r}")
    out = tuple(obj)
    if not out:
        raise InvalidModel(f"{what} must not be empty")
    for s in out:
        if not isinstance(s, sp.Symbol):
            raise InvalidModel(f"{what} must be sympy Symbols; {s!r} is a {type(s).__name__}")
    dup = sorted({s.name for s in out if out.count(s) > 1})
    if dup:
        raise InvalidModel(f"{what} repeat {dup}")
    return out


def _expr(e: Any, what: str) -> sp.Expr:
    try:
        x = sp.sympify(e)
    except (sp.SympifyError, TypeError) as exc:
        raise InvalidModel(f"{what} is not a sympy expression: {exc}") from None
    if not isinstance(x, sp.Expr):
        raise InvalidModel(f"{what} must be a scalar expression, got {type(x).__name__}")
    if x.has(*_NONFINITE):
        raise InvalidModel(f"{what} = {x} contains a non-finite number")
    for num in x.atoms(sp.Float):
        if not math.isfinite(float(num)):
            raise InvalidModel(f"{what} = {x} contains a non-finite number")
    return x


class Model:
    """An uncertain input-affine nonlinear model, eq. (1) of the paper.

    Parameters
    ----------
    states : sequence of n Symbols
        x.
    inputs : sequence of m Symbols
        u (they must not appear in f, g or the outputs: the model is input-affine).
    outputs : sequence of m expressions
        y = h(x), in states and constants only. The method needs a square system: as many
        outputs as inputs.
    f : n expressions
        Drift f(x, θ).
    g : (n, m) expressions
        Input matrix g(x, θ) (a sequence of n rows, a sympy Matrix, or, for m = 1, a
        sequence of n expressions).
    parameters : mapping Symbol → Uncertain
        The uncertain parameters θ and the box Θ (may be empty).
    constants : mapping Symbol → float, optional
        Fixed numbers; they stay symbolic in the expressions.
    name : str, optional

    Attributes
    ----------
    n, m, p : int
        Numbers of states, inputs (= outputs) and uncertain parameters.
    f, g, h : sympy Matrix
        (n, 1), (n, m), (m, 1).
    theta_nominal : dict Symbol → float
        θ_o.
    theta : ParameterSpace
        The parameters' names, symbols, θ_o and box Θ: how every later stage reads θ.
    """

    def __init__(
        self,
        states: Sequence[sp.Symbol],
        inputs: Sequence[sp.Symbol],
        outputs: Sequence[Any],
        f: Any,
        g: Any,
        parameters: Mapping[sp.Symbol, Uncertain] | None = None,
        constants: Mapping[sp.Symbol, float] | None = None,
        name: str | None = None,
    ):
        self.name = None if name is None else str(name)
        self.states = _symbol_list(states, "states")
        self.inputs = _symbol_list(inputs, "inputs")
        n, m = len(self.states), len(self.inputs)
        if isinstance(outputs, (sp.Basic, str)) or not hasattr(outputs, "__iter__"):
            outputs = [outputs]
        outs = [_expr(e, f"outputs[{i}]") for i, e in enumerate(list(outputs))]
        if len(outs) != m:
            raise InvalidModel(
                f"the model has {len(outs)} outputs and {m} inputs; the method (I/O linearization with "
                f"a square characteristic matrix, paper eq. 3) needs a square system: as many "
                f"outputs as inputs"
            )
        parameters = dict(parameters or {})
        constants = dict(constants or {})
        self.parameters: dict[sp.Symbol, Uncertain] = {}
        for s, u in parameters.items():
            if not isinstance(s, sp.Symbol):
                raise InvalidModel(f"parameters: keys must be sympy Symbols, got {s!r}")
            if isinstance(u, (tuple, list)) and len(u) == 3:
                u = Uncertain(*u)
            if not isinstance(u, Uncertain):
                raise InvalidModel(f"parameters: {s} must map to Uncertain(nominal, low, high), got {u!r}")
            self.parameters[s] = u
        self.constants: dict[sp.Symbol, float] = {}
        for s, v in constants.items():
            if not isinstance(s, sp.Symbol):
                raise InvalidModel(f"constants: keys must be sympy Symbols, got {s!r}")
            self.constants[s] = finite_float(v, f"constant {s}")
        groups = {
            "states": set(self.states),
            "inputs": set(self.inputs),
            "parameters": set(self.parameters),
            "constants": set(self.constants),
        }
        names = list(groups)
        for i, a in enumerate(names):
            for b in names[i + 1 :]:
                both = groups[a] & groups[b]
                if both:
                    raise InvalidModel(f"{sorted(map(str, both))} appear both in {a} and in {b}")

        # f: n expressions
        if isinstance(f, sp.MatrixBase):
            f_list = list(f)
            if 1 not in f.shape:
                raise InvalidModel(f"f must be a column of n = {n} expressions, got a {f.shape[0]}×{f.shape[1]} matrix")
        elif isinstance(f, (sp.Basic, str)) or not hasattr(f, "__iter__"):
            f_list = [f]
        else:
            f_list = list(f)
        if len(f_list) != n:
            raise InvalidModel(f"f has {len(f_list)} entries; it needs one per state (n = {n})")
        self.f = sp.ImmutableMatrix([_expr(e, f"f[{i}]") for i, e in enumerate(f_list)])
        # g: n×m
        if isinstance(g, sp.MatrixBase):
            G = sp.Matrix(g)
            if m == 1 and G.shape == (1, n):
                G = G.T
        else:
            rows = [g] if isinstance(g, (sp.Basic, str)) or not hasattr(g, "__iter__") else list(g)
            if m == 1 and all(isinstance(r, (sp.Basic, int, float, str)) for r in rows):
                rows = [[r] for r in rows]
            lens = {len(r) if hasattr(r, "__len__") and not isinstance(r, (sp.Basic, str)) else -1 for r in rows}
            if -1 in lens or len(lens) > 1:
                raise InvalidModel(f"g must be an n×m = {n}×{m} array of expressions (a sequence of {n} rows of {m})")
            G = sp.Matrix(rows) if rows else sp.zeros(0, m)
        if G.shape != (n, m):
            raise InvalidModel(f"g must be n×m = {n}×{m} (states × inputs), got {G.shape[0]}×{G.shape[1]}")
        self.g = sp.ImmutableMatrix(n, m, [_expr(G[i, j], f"g[{i},{j}]") for i in range(n) for j in range(m)])
        self.h = sp.ImmutableMatrix(outs)

        allowed = groups["states"] | groups["parameters"] | groups["constants"]
        for label, M in (("f", self.f), ("g", self.g)):
            for idx, e in enumerate(M):
                where = f"{label}[{idx}]" if label == "f" else f"g[{idx // m},{idx % m}]"
                syms = e.free_symbols
                if syms & groups["inputs"]:
                    raise InvalidModel(
                        f"{where} contains the input(s) {sorted(map(str, syms & groups['inputs']))}: the model "
                        f"must be input-affine, ẋ = f(x, θ) + g(x, θ) u, with u outside f and g"
                    )
                bad = syms - allowed
                if bad:
                    raise InvalidModel(
                        f"{where} contains {sorted(map(str, bad))}, which is none of the states, "
                        f"parameters or constants"
                    )
        for i, e in enumerate(self.h):
            syms = e.free_symbols
            if syms & groups["inputs"]:
                raise InvalidModel(f"outputs[{i}] contains the input(s) {sorted(map(str, syms & groups['inputs']))}: y = h(x)")
            if syms & groups["parameters"]:
                raise InvalidModel(
                    f"outputs[{i}] depends on the uncertain parameter(s) {sorted(map(str, syms & groups['parameters']))}; "
                    f"the outputs are measured, y = h(x)"
                )
            bad = syms - groups["states"] - groups["constants"]
            if bad:
                raise InvalidModel(f"outputs[{i}] contains {sorted(map(str, bad))}, which is none of the states or constants")
        self.n, self.m, self.p = n, m, len(self.parameters)
        self.theta = ParameterSpace.from_uncertain(self.parameters)

    # --- plain data ---------------------------------------------------------------------

    def __getstate__(self) -> dict[str, Any]:
        return {k: v for k, v in self.__dict__.items() if not k.startswith("_cache")}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Model):
            return NotImplemented
        return self.__getstate__() == other.__getstate__()

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        params = ", ".join(f"{s}: {u!r}" for s, u in self.parameters.items())
        consts = f"{len(self.constants)} constants" if len(self.constants) > 6 else (
            "{" + ", ".join(f"{s}: {v:g}" for s, v in self.constants.items()) + "}"
        )
        head = f"Model({self.name!r}, " if self.name else "Model("
        return (
            f"{head}states={list(self.states)}, inputs={list(self.inputs)}, outputs={list(self.h)}, "
            f"parameters={{{params}}}, constants={consts})"
        )

    # --- nominal model ------------------------------------------------------------------

    @property
    def theta_nominal(self) -> dict[sp.Symbol, float]:
        """θ_o: each uncertain parameter's nominal value."""
        return {s: u.nominal for s, u in self.parameters.items()}

    def parameter(self, key: Any) -> sp.Symbol:
        """The parameter Symbol for ``key`` (a Symbol or its name)."""
        return self.theta.symbol(key)

    @property
    def f_nominal(self) -> sp.ImmutableMatrix:
        """f(x, θ_o): the drift with each uncertain parameter at its nominal value."""
        if "_cache_f_nominal" not in self.__dict__:
            self._cache_f_nominal = self.f.subs(self.theta.subs()) if self.parameters else self.f
        return self._cache_f_nominal

    @property
    def g_nominal(self) -> sp.ImmutableMatrix:
        """g(x, θ_o): the input matrix with each uncertain parameter at its nominal value."""
        if "_cache_g_nominal" not in self.__dict__:
            self._cache_g_nominal = self.g.subs(self.theta.subs()) if self.parameters else self.g
        return self._cache_g_nominal

    def f_at(self, theta: Mapping[Any, float] | None = None) -> sp.ImmutableMatrix:
        """f(x, θ) with the given parameter values (others nominal)."""
        return self.f.subs(self.theta.subs(theta)) if self.parameters else self.f

    def g_at(self, theta: Mapping[Any, float] | None = None) -> sp.ImmutableMatrix:
        """g(x, θ) with the given parameter values (others nominal)."""
        return self.g.subs(self.theta.subs(theta)) if self.parameters else self.g
