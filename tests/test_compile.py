"""robustiol.compile_tape: sympy expressions → tape, cross-checked against sympy.lambdify.

The reference is ``sympy.lambdify(..., "numpy")`` at seeded random points. Slots live in
ranges chosen so that no expression below suffers catastrophic cancellation (x ∈ [1, 2],
y ∈ [3, 5], z ∈ [−0.5, −0.1]): then the engine and numpy, which may order or round a few
operations differently (x·(1/3) vs x/3, its own exp/log within 2 ulp of libm), agree to a few
ulp, far inside the 1e-13 relative tolerance.
"""

from __future__ import annotations

import pickle
import struct

import numpy as np
import pytest
import sympy as sp

import robustiol
from robustiol import Tape, _core, compile_tape
from robustiol.errors import InvalidInput, InvalidProgram, UnsupportedExpression

x, y, z = SLOTS = sp.symbols("x y z")
RTOL = 1e-13
HEADER = struct.Struct("<4sHHIIIII")


def _points(n: int = 257, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.column_stack(
        [rng.uniform(1.0, 2.0, n), rng.uniform(3.0, 5.0, n), rng.uniform(-0.5, -0.1, n)]
    )


def _reference(exprs, pts: np.ndarray) -> np.ndarray:
    fn = sp.lambdify(SLOTS, list(exprs), "numpy")
    cols = fn(*pts.T)
    return np.column_stack([np.broadcast_to(np.asarray(c, dtype=float), pts.shape[:1]) for c in cols])


def _check(exprs, *, cse: bool = True, pts: np.ndarray | None = None) -> Tape:
    pts = _points() if pts is None else pts
    tape = compile_tape(exprs, SLOTS, cse=cse)
    got = tape.evaluate(pts)
    want = _reference(exprs, pts)
    assert got.shape == want.shape == (pts.shape[0], len(exprs))
    np.testing.assert_allclose(got, want, rtol=RTOL, atol=0)
    return tape


CASES = {
    "add": [x + y + z, x + y, z + x + 2 * y],
    "sub": [y - x, x - y - z, 2 * y - 3 * x + z],
    "neg": [-x, -(x * y), -x - y, -(y * sp.exp(z))],
    "mul": [x * y * z, 3 * x * y, sp.Rational(2, 7) * x * z, 0.1 * y],
    "div": [x / y, (x + y) / (y - x), x / (y * z), 1 / x, 3 / (x * y)],
    "powi_pos": [x**2, x**3, z**5, y**12, x**40, (x + y) ** 3],
    "powi_neg": [x**-1, x**-3, z**-4, y**-7, (x * y) ** -2, x * y**-2],
    "powi_zero": [sp.Pow(x, 0, evaluate=False), sp.Pow(z, 0, evaluate=False) + x],
    "rational_pow": [
        x ** sp.Rational(1, 3),
        y ** sp.Rational(3, 2),
        x ** sp.Rational(-2, 3),
        y ** sp.Rational(5, 4) * x,
    ],
    "real_pow": [x**2.5, x**-0.75, y**x, 2**x, x ** (y / 4), sp.pi**z],
    "sqrt": [sp.sqrt(x), sp.sqrt(x * y + 1), 1 / sp.sqrt(y), x / sp.sqrt(y), y ** sp.Rational(-1, 2)],
    "exp": [sp.exp(x), sp.exp(-y), sp.exp(z * y), x * sp.exp(-2 / y), sp.E**x, sp.exp(x) * sp.exp(y)],
    "log": [sp.log(x), sp.log(x * y), sp.log(1 + x**2), sp.log(y, 2), sp.log(-z)],
    "trig": [sp.sin(x * y), sp.cos(z), sp.sin(x) * sp.cos(y), sp.tan(z), sp.tan(x / 3), sp.cos(x) ** 2],
    "tanh": [sp.tanh(x - y), sp.tanh(z), sp.tanh(x) * y],
    "abs": [sp.Abs(z), sp.Abs(x - y), sp.Abs(z) * x, sp.Abs(sp.sin(y))],
    "constants": [
        sp.Integer(7) + 0 * x,
        x + sp.Rational(1, 3),
        sp.Float(0.1) * x,
        sp.pi * x + sp.E,
        sp.GoldenRatio * y,
        sp.Float("1e-300") * x,
    ],
    "arrhenius": [
        2e6 * sp.exp(-5e4 / (8.314 * (300 + 50 * x))) * y - 1.2e6 * sp.exp(-6.5e4 / (8.314 * (300 + 50 * x))) * x,
        (sp.exp(-1 / x) * y**2 + sp.sqrt(y)) / (1 + sp.tanh(x)),
    ],
}


@pytest.mark.parametrize("cse", [True, False])
@pytest.mark.parametrize("name", sorted(CASES))
def test_matches_lambdify(name, cse):
    _check(CASES[name], cse=cse)


def test_all_cases_in_one_tape():
    # One program with every output: shared registers across unrelated expressions.
    exprs = [e for name in sorted(CASES) for e in CASES[name]]
    _check(exprs)


@pytest.mark.parametrize("name", sorted(CASES))
def test_jacobian_is_sympys_derivative(name):
    """Forward-mode AD on the tape (every opcode, through the cases above) against sympy's
    symbolic derivatives evaluated by lambdify; the values are bitwise evaluate's."""
    exprs = CASES[name]
    pts = _points(33)
    tape = compile_tape(exprs, SLOTS)
    vals, jac = tape.jacobian(pts, [x, "y", 2])
    assert vals.shape == (33, len(exprs)) and jac.shape == (33, len(exprs), 3)
    assert np.array_equal(vals, tape.evaluate(pts))
    real = sp.symbols("x y z", real=True)  # so that d|x|/dx is sign(x)
    for k in range(3):
        ds = [sp.diff(e.subs(dict(zip(SLOTS, real))), real[k]).subs(dict(zip(real, SLOTS))) for e in exprs]
        want = _reference(ds, pts)
        np.testing.assert_allclose(jac[:, :, k], want, rtol=1e-12, atol=1e-13 * max(1.0, float(np.max(np.abs(want)))))
    # A subset of slots, in another order, and one point.
    v1, j1 = tape.jacobian(pts[0], [2, 0])
    np.testing.assert_array_equal(j1, jac[0][:, [2, 0]])
    np.testing.assert_array_equal(v1, vals[0])


def test_jacobian_rejects_bad_slots():
    tape = compile_tape([x * y], SLOTS)
    with pytest.raises(InvalidInput, match="wrt entry must be ≤ 2"):
        tape.jacobian(_points(2), [3])
    with pytest.raises(InvalidInput, match="w is not an input"):
        tape.jacobian(_points(2), [sp.Symbol("w")])
    with pytest.raises(InvalidInput, match="twice"):
        tape.jacobian(_points(2), [0, 0])
    with pytest.raises(InvalidInput, match=r"shape \(N, 3\)"):
        tape.jacobian(np.zeros((2, 2)), [0])
    vals, jac = tape.jacobian(_points(2), [])
    assert jac.shape == (2, 1, 0)


def test_zero_power_is_one_even_at_zero():
    tape = compile_tape([sp.Pow(x, 0, evaluate=False)], [x], cse=False)
    assert [op for op, *_ in tape.instructions()].count("powi") == 1
    np.testing.assert_array_equal(tape.evaluate([[0.0], [-3.0], [2.5]]), [[1.0], [1.0], [1.0]])


def test_integer_powers_of_negative_bases_and_exact_values():
    # Integer powers by repeated multiplication are exact for small integers.
    tape = compile_tape([x**3, x**-2, x**4], [x])
    np.testing.assert_array_equal(tape.evaluate([[-2.0], [3.0]]), [[-8.0, 0.25, 16.0], [27.0, 1.0 / 9.0, 81.0]])


def test_integer_exponent_out_of_range():
    with pytest.raises(UnsupportedExpression, match="exponent"):
        compile_tape([x ** (2**40)], [x])


def test_shared_subexpressions_are_emitted_once():
    e = sp.exp(x * y)
    exprs = [e + sp.sin(e), (1 + e) ** 2, e * z, e]
    for cse in (True, False):
        tape = _check(exprs, cse=cse)
        ops = [op for op, *_ in tape.instructions()]
        assert ops.count("exp") == 1, ops
        assert ops.count("sin") == 1, ops


def test_outputs_bare_slots_and_constants():
    exprs = [x, sp.Integer(3), sp.pi, y, 2.5, sp.Rational(-1, 8)]
    tape = compile_tape(exprs, SLOTS)
    pts = _points(19)
    got = tape.evaluate(pts)
    np.testing.assert_array_equal(got[:, 0], pts[:, 0])
    np.testing.assert_array_equal(got[:, 3], pts[:, 1])
    np.testing.assert_array_equal(got[:, [1, 2, 4, 5]], np.broadcast_to([3.0, np.pi, 2.5, -0.125], (19, 4)))


def test_duplicated_outputs():
    exprs = [x * y, x * y, x, x, sp.exp(z), sp.exp(z)]
    tape = _check(exprs)
    got = tape.evaluate(_points(9))
    np.testing.assert_array_equal(got[:, 0], got[:, 1])
    np.testing.assert_array_equal(got[:, 2], got[:, 3])
    np.testing.assert_array_equal(got[:, 4], got[:, 5])


def test_evaluate_single_point_and_names():
    tape = compile_tape([y * sp.exp(-x), x**2], [x, y], output_names=["a", "b"])
    assert tape.slots == ("x", "y") and tape.outputs == ("a", "b")
    assert tape.n_slots == 2 and tape.n_outputs == 2
    np.testing.assert_array_equal(tape.evaluate([0.0, 2.0]), [2.0, 0.0])
    np.testing.assert_array_equal(tape.evaluate([[0.0, 2.0]]), [[2.0, 0.0]])


UNSUPPORTED = [
    (sp.Piecewise((x, x > 0), (0, True)), "Piecewise"),
    (sp.Max(x, y), "Max"),
    (sp.Min(x, y) + 1, "Min"),
    (sp.asin(x), "asin"),
    (x + sp.asin(y), "asin"),
    (sp.sign(x), "sign"),
    (sp.Function("f")(x), "'f'"),
    (sp.exp(sp.Function("gfun")(x, y)), "gfun"),
    (sp.atan2(x, y), "atan2"),
    (sp.floor(x), "floor"),
    (sp.I * x, "ImaginaryUnit"),
    (sp.zoo, "zoo"),
    (sp.oo, "oo"),
    (x - sp.oo, "oo"),
    (sp.nan, "nan"),
]


@pytest.mark.parametrize("expr,name", UNSUPPORTED, ids=[n for _, n in UNSUPPORTED])
def test_unsupported_functions_are_named(expr, name):
    with pytest.raises(UnsupportedExpression) as info:
        compile_tape([x, expr], [x, y])
    assert name in str(info.value)


def test_free_symbol_not_a_slot():
    w = sp.Symbol("w_extra")
    with pytest.raises(InvalidInput) as info:
        compile_tape([x + w * y], [x, y])
    assert info.type is InvalidInput
    assert "w_extra" in str(info.value)


def test_slot_and_name_validation():
    with pytest.raises(InvalidInput, match="repeat"):
        compile_tape([x], [x, x])
    with pytest.raises(InvalidInput, match="output names"):
        compile_tape([x, y], [x, y], output_names=["only_one"])


# --- plain data --------------------------------------------------------------------------


def _sample_tape() -> Tape:
    return compile_tape(CASES["arrhenius"] + CASES["trig"], SLOTS, output_names=[f"o{i}" for i in range(8)])


def test_tape_pickles_and_round_trips():
    t = _sample_tape()
    t2 = pickle.loads(pickle.dumps(t))
    assert t2 == t
    assert t2.slots == t.slots and t2.outputs == t.outputs
    assert Tape.from_bytes(t.to_bytes()).to_bytes() == t.to_bytes()
    assert Tape.from_bytes(t.to_bytes(), t.slots, t.outputs) == t
    pts = _points(17)
    np.testing.assert_array_equal(t2.evaluate(pts), t.evaluate(pts))


def test_program_round_trip_and_pickle():
    code = _sample_tape().to_bytes()
    prog = _core.Program(code)
    assert prog.to_bytes() == code
    prog2 = pickle.loads(pickle.dumps(prog))
    assert isinstance(prog2, _core.Program)
    assert prog2.to_bytes() == code
    n_slots, n_regs, n_consts, n_instrs, n_outputs = HEADER.unpack_from(code)[3:]
    assert (prog.n_slots, prog.n_regs, prog.n_consts, prog.n_instrs, prog.n_outputs) == (
        n_slots,
        n_regs,
        n_consts,
        n_instrs,
        n_outputs,
    )
    pts = _points(11)
    np.testing.assert_array_equal(prog2.evaluate(pts), prog.evaluate(pts))


def test_byte_layout_matches_the_documented_format():
    tape = compile_tape([y * sp.exp(-x), x**-2], [x, y])
    magic, version, reserved, n_slots, n_regs, n_consts, n_instrs, n_outputs = HEADER.unpack_from(tape.code)
    assert (magic, version, reserved, n_slots, n_outputs) == (b"RBTP", _core.TAPE_VERSION, 0, 2, 2)
    assert len(tape.code) == HEADER.size + 8 * n_consts + 16 * n_instrs + 4 * n_outputs
    ops = dict(_core.OPCODES)
    decoded = tape.instructions()
    assert len(decoded) == n_instrs
    for op, dst, a, b in decoded:
        assert op in ops and dst < n_regs


# --- register allocation ------------------------------------------------------------------


_READS = {"add": 2, "sub": 2, "mul": 2, "div": 2, "pow": 2, "const": 0, "load": 0}


def _max_live(tape: Tape) -> int:
    """The fewest registers any allocation of this instruction order can use.

    Rebuilds SSA values from the decoded program (a read refers to the latest write of its
    register) and counts, at each instruction, the values written so far that are still read
    later (outputs stay live to the end) plus the one it writes.
    """
    instrs = tape.instructions()
    n = len(instrs)
    n_out = tape.n_outputs
    outputs = struct.unpack_from(f"<{n_out}I", tape.code, len(tape.code) - 4 * n_out)
    current: dict[int, int] = {}
    last: list[int] = []
    for i, (op, dst, a, b) in enumerate(instrs):
        for reg in (a, b)[: _READS.get(op, 1)]:
            last[current[reg]] = i
        current[dst] = len(last)
        last.append(i)
    for reg in outputs:
        last[current[reg]] = n
    return max(sum(1 for v in range(i + 1) if last[v] > i or v == i) for i in range(n))


def _chain(depth: int, scaled: bool) -> sp.Expr:
    acc = x
    for k in range(1, depth + 1):
        acc = sp.sin(acc) * y + (k * z if scaled else z)
    return acc


def _contractive_points() -> np.ndarray:
    """Points with |y| < 1, where acc ← y·sin(acc) + c contracts: a 1-ulp difference between
    the engine's sin and numpy's (libm's) stays an ulp-sized difference over 60 levels instead
    of growing like |y|⁶⁰ (with the default y ∈ [3, 5] the iteration is chaotic)."""
    pts = _points()
    pts[:, 1] = pts[:, 1] / 6.0
    return pts


def test_long_chain_uses_three_registers():
    # acc ← y·sin(acc) + z: only acc, y and z are ever live, whatever the depth.
    tape = _check([_chain(60, scaled=False)], pts=_contractive_points())
    assert tape.n_instructions > 180
    assert tape.n_registers == 3, tape


def test_long_chain_register_allocation_is_optimal():
    # acc ← y·sin(acc) + k·z: sympy orders k·z first, so one such value per level is pending
    # while the deeper operand is emitted; linear scan then needs exactly that many registers.
    tape = _check([_chain(60, scaled=True)], pts=_contractive_points())
    assert tape.n_registers == _max_live(tape)
    assert tape.n_registers < tape.n_instructions, tape


def test_register_allocation_is_optimal_for_every_case():
    for name in sorted(CASES):
        for cse in (True, False):
            tape = compile_tape(CASES[name], SLOTS, cse=cse)
            assert tape.n_registers == _max_live(tape), name


def test_big_model_allocates_far_fewer_registers_than_instructions():
    from robustiol.examples import cstr

    tape = cstr.compile_cstr().tape
    assert tape.n_registers == _max_live(tape)
    assert tape.n_registers < tape.n_instructions / 2, tape


def test_cstr_tape_matches_independent_model():
    """The compiled CSTR closed loop evaluates f, g, h, α_o, β_o, z of eq. (62) exactly."""
    import cstr_reference as ref
    from robustiol.examples import cstr

    compiled = cstr.compile_cstr()
    rng = np.random.default_rng(3)
    n = 64
    X = np.column_stack([rng.uniform(0.05, 1.0, n), rng.uniform(0.05, 1.5, n), rng.uniform(300.0, 450.0, n)])
    A2 = rng.uniform(*cstr.A2_RANGE, n)
    consts = np.broadcast_to(np.asarray(compiled.constant_values), (n, len(compiled.constants)))
    out = compiled.tape.evaluate(np.column_stack([X, A2, consts]))
    f = ref.f(X.T, A2).T
    g = ref.g(X.T).transpose(2, 0, 1).reshape(n, 6)
    fo = ref.f(X.T, ref.A2_NOMINAL).T
    want = np.column_stack([f, g, X[:, 1:], fo[:, 1:], g[:, 2:], X[:, 1:]])
    assert list(compiled.constants) == list(ref.PARAMS) + ["A2_nominal"]
    assert list(compiled.constant_values) == list(ref.PARAMS.values()) + [ref.A2_NOMINAL]
    scale = np.abs(want) + 1e-300
    # f[2] and α_o[1] are sums of three heat terms of mixed sign; compare them on the scale of
    # their largest term.
    k1, k2, k3 = ref.rates(X[:, 2], A2)
    heat = np.abs(np.column_stack([4.5e5 * k1 * X[:, 0], 5e5 * k2 * X[:, 1], 6e5 * k3 * X[:, 0] ** 2])).max(axis=1) / 4200
    scale[:, 2] = np.maximum(scale[:, 2], heat)
    k1o, k2o, k3o = ref.rates(X[:, 2], ref.A2_NOMINAL)
    heat_o = np.abs(np.column_stack([4.5e5 * k1o * X[:, 0], 5e5 * k2o * X[:, 1], 6e5 * k3o * X[:, 0] ** 2])).max(axis=1) / 4200
    scale[:, 12] = np.maximum(scale[:, 12], heat_o)
    # f[1] = k1 C_A − k2 C_B can cancel too.
    scale[:, 1] = np.maximum(scale[:, 1], np.maximum(k1 * X[:, 0], k2 * X[:, 1]))
    scale[:, 11] = np.maximum(scale[:, 11], np.maximum(k1o * X[:, 0], k2o * X[:, 1]))
    err = np.abs(out - want) / scale
    assert err.max() < 1e-13, err.max(axis=0)


# --- invalid bytes ------------------------------------------------------------------------


def _valid_code() -> bytes:
    return compile_tape([x * sp.exp(-y) + z**3, sp.sqrt(x) / y, x**-2, sp.sin(z) * 2.5], SLOTS).to_bytes()


def _load_or_invalid(code: bytes) -> bool:
    """True if `code` loads (then it must round-trip and evaluate); InvalidProgram otherwise."""
    try:
        prog = _core.Program(code)
    except InvalidProgram:
        return False
    assert prog.to_bytes() == code
    out = prog.evaluate(np.full((3, prog.n_slots), 0.75))
    assert out.shape == (3, prog.n_outputs)
    return True


def test_invalid_program_is_value_error():
    assert issubclass(InvalidProgram, ValueError)
    assert issubclass(InvalidProgram, robustiol.errors.RobustiolError)


def test_truncated_tapes_are_rejected():
    code = _valid_code()
    for n in range(len(code)):
        with pytest.raises(InvalidProgram):
            _core.Program(code[:n])
    with pytest.raises(InvalidProgram):
        _core.Program(code + b"\x00")


def test_bad_magic_version_reserved():
    code = bytearray(_valid_code())
    bad = bytearray(code)
    bad[0:4] = b"RBTX"
    with pytest.raises(InvalidProgram, match="magic"):
        _core.Program(bytes(bad))
    for version in (0, _core.TAPE_VERSION + 1, 0xFFFF):
        bad = bytearray(code)
        bad[4:6] = struct.pack("<H", version)
        with pytest.raises(InvalidProgram, match="version"):
            _core.Program(bytes(bad))
    bad = bytearray(code)
    bad[6:8] = struct.pack("<H", 1)
    with pytest.raises(InvalidProgram):
        _core.Program(bytes(bad))


def test_tape_class_validates_too():
    with pytest.raises(InvalidProgram):
        Tape(b"RBTP")
    with pytest.raises(InvalidProgram):
        Tape.from_bytes(b"\x00" * 64)
    with pytest.raises(InvalidInput, match="slot names"):
        Tape.from_bytes(_valid_code(), slots=["a", "b"])
    with pytest.raises(InvalidInput, match="output names"):
        Tape.from_bytes(_valid_code(), outputs=["a"])
    with pytest.raises(InvalidInput, match="bytes"):
        Tape(bytearray(_valid_code()))  # type: ignore[arg-type]


def test_random_garbage_is_rejected():
    rng = np.random.default_rng(12345)
    for _ in range(3000):
        n = int(rng.integers(0, 300))
        code = rng.integers(0, 256, n, dtype=np.uint8).tobytes()
        # Random bytes essentially never start with the magic number; all must be rejected.
        assert not _load_or_invalid(code)


def test_random_bodies_behind_a_valid_header():
    """Headers that pass the length check, with random constants, instructions and outputs."""
    rng = np.random.default_rng(777)
    loaded = 0
    for _ in range(3000):
        n_slots = int(rng.integers(0, 4))
        n_regs = int(rng.integers(0, 6))
        n_consts = int(rng.integers(0, 3))
        n_instrs = int(rng.integers(0, 6))
        n_outputs = int(rng.integers(0, 4))
        head = HEADER.pack(b"RBTP", _core.TAPE_VERSION, 0, n_slots, n_regs, n_consts, n_instrs, n_outputs)
        consts = rng.normal(size=n_consts).tobytes()
        instrs = b"".join(
            struct.pack(
                "<B3xIII",
                int(rng.integers(0, 20)),
                int(rng.integers(0, 6)),
                int(rng.integers(0, 4)),
                int(rng.integers(0, 3)),
            )
            for _ in range(n_instrs)
        )
        outs = rng.integers(0, 6, n_outputs).astype("<u4").tobytes()
        loaded += _load_or_invalid(head + consts + instrs + outs)
    # Some random programs are valid: the check above ran on them too.
    assert 0 < loaded < 3000


def test_single_byte_mutations_never_crash():
    code = _valid_code()
    rng = np.random.default_rng(99)
    loaded = 0
    for pos in range(len(code)):
        for value in {code[pos] ^ 0x01, code[pos] ^ 0x80, 0x00, 0xFF, int(rng.integers(0, 256))} - {code[pos]}:
            bad = bytearray(code)
            bad[pos] = value
            loaded += _load_or_invalid(bytes(bad))
    # Mutated constants stay valid programs; mutated magic/indices must not.
    assert loaded > 0
