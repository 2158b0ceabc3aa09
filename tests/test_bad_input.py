"""Bad input at every public entry point: the exception type, and a message that names the
argument (one validation policy, :mod:`robustiol.checks`).

Each case is ``(id, call, exception type, words)``: ``call(ctx)`` must raise that type, and its
message must contain every one of ``words`` (the argument's name, and where it matters what to
pass). The table covers Model, io_linearize, steady_state, characterize, synthesize, regions,
ClosedLoop, Simulator.simulate and sweep, montecarlo, compare, worst_case, robustness_margin,
results I/O, the tape loader and the CLI.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
import sympy as sp

import robustiol as R
from robustiol import _core, regions
from robustiol.errors import CheckpointBusy, InvalidInput, InvalidModel, InvalidProgram
from robustiol.examples import cstr

import mc_models

x_, u_, p_ = sp.symbols("x u p")


@pytest.fixture(scope="module")
def ctx(cstr_setup):
    s = cstr_setup
    plant = R.characterize(s.lin, s.op, region=s.region, bound="sampled", samples=256)
    sim = mc_models.simulator(2.0)
    return SimpleNamespace(
        M=s.M, op=s.op, lin=s.lin, region=s.region, plant=plant, sim=sim,
        cl=R.ClosedLoop(s.lin, s.op, -1.5), box={"theta": (0.0, 1.0)}, A2=s.M.theta.symbols[0],
    )


def mc(c, **kw):
    args = dict(box=c.box, x0=[1.0], t_final=1.0, seed=0)
    args.update(kw)
    return R.montecarlo(c.sim, kw.pop("n", 16) if "n" not in args else args.pop("n"), **args)


def _bad_parquet(tmp):
    p = tmp / "bad.parquet"
    p.write_bytes(b"PAR1 this is not parquet")
    return R.MonteCarloResult.from_parquet(p)


def _foreign_parquet(tmp):
    import pyarrow as pa
    import pyarrow.parquet as pq

    p = tmp / "foreign.parquet"
    pq.write_table(pa.table({"a": [1.0, 2.0]}), p)
    return R.MonteCarloResult.from_parquet(p)


def _damaged_manifest(tmp):
    d = tmp / "ck"
    d.mkdir()
    (d / "manifest.json").write_text('{"settings": {"n_samples": 10, ')
    return R.MonteCarloResult.from_parquet(d)


def _busy(c, tmp):
    from robustiol.store import DirectoryLock

    d = tmp / "busy"
    d.mkdir()
    with DirectoryLock(str(d)):
        R.montecarlo(c.sim, 8, box=c.box, x0=[1.0], t_final=1.0, checkpoint=d)


def _cli(*argv):
    from robustiol.cli import main

    main(list(argv))


CASES = [
    # --- Model -----------------------------------------------------------------------------
    ("model: states not symbols", lambda c: R.Model(["x"], [u_], [x_], [x_], [[1]]), InvalidModel, ["states"]),
    ("model: non-square", lambda c: R.Model([x_], [u_], [x_, x_], [x_], [[1]]), InvalidModel, ["outputs", "inputs"]),
    ("model: f wrong length", lambda c: R.Model([x_], [u_], [x_], [x_, x_], [[1]]), InvalidModel, ["f"]),
    ("model: g wrong shape", lambda c: R.Model([x_], [u_], [x_], [x_], [[1, 2]]), InvalidModel, ["g"]),
    ("model: unknown symbol", lambda c: R.Model([x_], [u_], [x_], [p_ * x_], [[1]]), InvalidModel, ["p"]),
    # --- io_linearize / steady_state ---------------------------------------------------------
    ("io_linearize: points=0", lambda c: c.M.io_linearize(c.op, points=0), InvalidInput, ["points"]),
    ("io_linearize: seed=-1", lambda c: c.M.io_linearize(c.op, seed=-1), InvalidInput, ["seed"]),
    ("io_linearize: op not an operating point", lambda c: c.M.io_linearize("op"), InvalidInput, ["op"]),
    ("steady_state: tol=-1", lambda c: c.M.steady_state(outputs={"T": 378.0}, inputs={"F_V": 0.1}, tol=-1), InvalidInput, ["tol", "> 0"]),
    ("steady_state: tries=2.5", lambda c: c.M.steady_state(outputs={"T": 378.0}, inputs={"F_V": 0.1}, tries=2.5), InvalidInput, ["tries", "integer"]),
    ("steady_state: seed=-3", lambda c: c.M.steady_state(outputs={"T": 378.0}, inputs={"F_V": 0.1}, seed=-3), InvalidInput, ["seed"]),
    ("steady_state: unknown output", lambda c: c.M.steady_state(outputs={"Q": 1.0}, inputs={"F_V": 0.1}), InvalidInput, ["Q"]),
    ("steady_state: too few specs", lambda c: c.M.steady_state(outputs={"T": 378.0}), InvalidInput, ["set-points", "input values", "missing"]),
    ("steady_state: guess length", lambda c: c.M.steady_state(outputs={"T": 378.0}, inputs={"F_V": 0.1}, guess=[1.0, 2.0]), InvalidInput, ["guess"]),
    # --- characterize ------------------------------------------------------------------------
    ("characterize: region missing", lambda c: R.characterize(c.lin, c.op, region=None), InvalidInput, ["region"]),
    ("characterize: region without x_s", lambda c: R.characterize(c.lin, c.op, region={"C_A": (0, 0.1), "C_B": (0, 0.1), "T": (0, 1)}), InvalidInput, ["region"]),
    ("characterize: unknown method", lambda c: R.characterize(c.lin, c.op, region=c.region, method="magic"), InvalidInput, ["method"]),
    ("characterize: unknown bound", lambda c: R.characterize(c.lin, c.op, region=c.region, bound="guess"), InvalidInput, ["bound"]),
    ("characterize: parametrization", lambda c: R.characterize(c.lin, c.op, region=c.region, parametrization="log"), InvalidInput, ["parametrization"]),
    ("characterize: samples=0", lambda c: R.characterize(c.lin, c.op, region=c.region, bound="sampled", samples=0), InvalidInput, ["samples"]),
    ("characterize: W_d_margin<0", lambda c: R.characterize(c.lin, c.op, region=c.region, W_d_margin=-1.0), InvalidInput, ["W_d_margin"]),
    # --- synthesize --------------------------------------------------------------------------
    ("synthesize: plant", lambda c: R.synthesize("plant"), InvalidInput, ["plant"]),
    ("synthesize: objective", lambda c: R.synthesize(c.plant, objective="fast"), InvalidInput, ["objective"]),
    ("synthesize: a<0", lambda c: R.synthesize(c.plant, a=-1.0), InvalidInput, ["a must be", "≥ 0"]),
    ("synthesize: a=nan", lambda c: R.synthesize(c.plant, a=float("nan")), InvalidInput, ["a must be", "finite"]),
    ("synthesize: a a string", lambda c: R.synthesize(c.plant, a="1"), InvalidInput, ["a must be", "real number"]),
    ("synthesize: a and b zero", lambda c: R.synthesize(c.plant, a=0, b=0), InvalidInput, ["a > 0 or b > 0"]),
    ("synthesize: hinf_cap=0", lambda c: R.synthesize(c.plant, hinf_cap=0.0), InvalidInput, ["hinf_cap"]),
    ("synthesize: margin=-1", lambda c: R.synthesize(c.plant, margin=-1e-3), InvalidInput, ["margin"]),
    ("synthesize: region", lambda c: R.synthesize(c.plant, region="left"), InvalidInput, ["region"]),
    ("synthesize: solver", lambda c: R.synthesize(c.plant, solver="NOPE"), InvalidInput, ["solver"]),
    # --- regions -----------------------------------------------------------------------------
    ("regions: HalfPlane nan", lambda c: regions.HalfPlane(float("nan")), InvalidInput, ["alpha"]),
    ("regions: Disk radius<0", lambda c: regions.Disk(-1.0, -2.0), InvalidInput, ["radius"]),
    ("regions: ConicSector angle", lambda c: regions.ConicSector(3.0), InvalidInput, ["half_angle"]),
    ("regions: VerticalStrip low>high", lambda c: regions.VerticalStrip(-1.0, -2.0), InvalidInput, ["low", "high"]),
    ("regions: HorizontalStrip", lambda c: regions.HorizontalStrip(-1.0), InvalidInput, ["omega"]),
    ("regions: Intersection of junk", lambda c: regions.Intersection([1, 2]), InvalidInput, ["Region"]),
    # --- ClosedLoop ----------------------------------------------------------------------------
    ("ClosedLoop: K shape", lambda c: R.ClosedLoop(c.lin, c.op, np.ones((3, 3))), InvalidInput, ["K", "(2, 2)"]),
    ("ClosedLoop: K nan", lambda c: R.ClosedLoop(c.lin, c.op, np.full((2, 2), np.nan)), InvalidInput, ["K", "non-finite"]),
    ("ClosedLoop: K bool", lambda c: R.ClosedLoop(c.lin, c.op, True), InvalidInput, ["K"]),
    ("ClosedLoop: K complex", lambda c: R.ClosedLoop(c.lin, c.op, np.complex128(-1 + 1j)), InvalidInput, ["K"]),
    ("ClosedLoop: integral shape", lambda c: R.ClosedLoop(c.lin, c.op, -1.5, integral=np.ones(3)), InvalidInput, ["Ki"]),
    # --- Simulator.simulate ------------------------------------------------------------------------
    ("simulate: x0 scalar", lambda c: c.cl.simulate(5.0, [0.0, 1.0]), InvalidInput, ["x0", "(3,)"]),
    ("simulate: x0 wrong length", lambda c: c.cl.simulate([1.0, 2.0], [0.0, 1.0]), InvalidInput, ["x0", "(3,)"]),
    ("simulate: x0 nan", lambda c: c.cl.simulate([np.nan, 0.7, 390.0], [0.0, 1.0]), InvalidInput, ["x0", "non-finite"]),
    ("simulate: t 2-d", lambda c: c.cl.simulate(cstr.X0_FIG3, [[0.0, 1.0]]), InvalidInput, ["t", "1-d"]),
    ("simulate: t unsorted", lambda c: c.cl.simulate(cstr.X0_FIG3, [1.0, 0.5]), InvalidInput, ["t must be sorted"]),
    ("simulate: t empty", lambda c: c.cl.simulate(cstr.X0_FIG3, []), InvalidInput, ["t must hold"]),
    ("simulate: t negative", lambda c: c.cl.simulate(cstr.X0_FIG3, [-1.0, 1.0]), InvalidInput, ["t must start"]),
    ("simulate: θ outside box", lambda c: c.cl.simulate(cstr.X0_FIG3, [0.0, 1.0], theta={"A2": 5e6}), InvalidInput, ["theta", "outside", "allow_outside_box"]),
    ("simulate: θ unknown name", lambda c: c.cl.simulate(cstr.X0_FIG3, [0.0, 1.0], theta={"A3": 1e6}), InvalidInput, ["A3"]),
    ("simulate: max_steps float", lambda c: c.cl.simulate(cstr.X0_FIG3, [0.0, 1.0], max_steps=2.7), InvalidInput, ["max_steps", "integer"]),
    ("simulate: max_steps=-1", lambda c: c.cl.simulate(cstr.X0_FIG3, [0.0, 1.0], max_steps=-1), InvalidInput, ["max_steps", "positive integer"]),
    ("simulate: dt with dopri5", lambda c: c.cl.simulate(cstr.X0_FIG3, [0.0, 1.0], dt=0.1), InvalidInput, ["dt", "adaptive", "rk4"]),
    ("simulate: rk4 without dt", lambda c: c.cl.simulate(cstr.X0_FIG3, [0.0, 1.0], method="rk4"), InvalidInput, ["dt"]),
    ("simulate: unknown method", lambda c: c.cl.simulate(cstr.X0_FIG3, [0.0, 1.0], method="euler"), InvalidInput, ["method", "dopri5"]),
    ("simulate: rtol<0", lambda c: c.cl.simulate(cstr.X0_FIG3, [0.0, 1.0], rtol=-1e-6), InvalidInput, ["rtol", "> 0"]),
    ("simulate: atol 2-d", lambda c: c.cl.simulate(cstr.X0_FIG3, [0.0, 1.0], atol=np.ones((2, 2))), InvalidInput, ["atol"]),
    ("simulate: first_step=0", lambda c: c.cl.simulate(cstr.X0_FIG3, [0.0, 1.0], first_step=0.0), InvalidInput, ["first_step"]),
    ("simulate: solver junk", lambda c: c.cl.simulate(cstr.X0_FIG3, [0.0, 1.0], solver="fast"), InvalidInput, ["solver"]),
    ("simulate: allow_outside_box=1", lambda c: c.cl.simulate(cstr.X0_FIG3, [0.0, 1.0], allow_outside_box=1), InvalidInput, ["allow_outside_box"]),
    # --- Simulator.sweep ---------------------------------------------------------------------------
    ("sweep: threads=True", lambda c: c.sim.sweep([[0.5]], [1.0], 1.0, threads=True), InvalidInput, ["threads"]),
    ("sweep: threads=0", lambda c: c.sim.sweep([[0.5]], [1.0], 1.0, threads=0), InvalidInput, ["threads"]),
    ("sweep: threads=10**6", lambda c: c.sim.sweep([[0.5]], [1.0], 1.0, threads=10**6), InvalidInput, ["threads", "per core"]),
    ("sweep: threads=2.0", lambda c: c.sim.sweep([[0.5]], [1.0], 1.0, threads=2.0), InvalidInput, ["threads"]),
    ("sweep: t_final=0", lambda c: c.sim.sweep([[0.5]], [1.0], 0.0), InvalidInput, ["t_final", "> 0"]),
    ("sweep: t_final string", lambda c: c.sim.sweep([[0.5]], [1.0], "1"), InvalidInput, ["t_final"]),
    ("sweep: theta shape", lambda c: c.sim.sweep(np.ones((4, 2)), [1.0], 1.0), InvalidInput, ["theta", "(N, 1)"]),
    ("sweep: theta nan", lambda c: c.sim.sweep([[np.nan]], [1.0], 1.0), InvalidInput, ["theta", "non-finite"]),
    ("sweep: x0 shape", lambda c: c.sim.sweep([[0.5], [0.6]], np.ones((3, 1)), 1.0), InvalidInput, ["x0"]),
    ("sweep: x0 strings", lambda c: c.sim.sweep([[0.5]], ["a"], 1.0), InvalidInput, ["x0"]),
    ("sweep: progress not callable", lambda c: c.sim.sweep([[0.5]], [1.0], 1.0, progress=3), InvalidInput, ["progress"]),
    ("sweep: θ outside the box", lambda c: c.cl.sweep({"A2": [1e9]}, cstr.X0_FIG3, 1.0), InvalidInput, ["outside", "allow_outside_box"]),
    # --- montecarlo --------------------------------------------------------------------------------
    ("montecarlo: n=0", lambda c: mc(c, n=0), InvalidInput, ["n must be"]),
    ("montecarlo: n=2.5", lambda c: mc(c, n=2.5), InvalidInput, ["n must be"]),
    ("montecarlo: sampler", lambda c: mc(c, theta="halton"), InvalidInput, ["sampler", "halton"]),
    ("montecarlo: box missing θ", lambda c: mc(c, box={"other": (0, 1)}), InvalidInput, ["box", "theta"]),
    ("montecarlo: box low>high", lambda c: mc(c, box={"theta": (1.0, 0.0)}), InvalidInput, ["box", "low > high"]),
    ("montecarlo: x0 missing", lambda c: mc(c, x0=None), InvalidInput, ["x0 is required"]),
    ("montecarlo: x0 and x0_box", lambda c: mc(c, x0_box={"x": (0, 1)}), InvalidInput, ["x0", "x0_box"]),
    ("montecarlo: x0 shape", lambda c: mc(c, x0=[1.0, 2.0]), InvalidInput, ["x0 must have shape"]),
    ("montecarlo: t_final<0", lambda c: mc(c, t_final=-1.0), InvalidInput, ["t_final"]),
    ("montecarlo: seed=-1", lambda c: mc(c, seed=-1), InvalidInput, ["seed"]),
    ("montecarlo: seed float", lambda c: mc(c, seed=1.5), InvalidInput, ["seed"]),
    ("montecarlo: threads=10**6", lambda c: mc(c, threads=10**6), InvalidInput, ["threads"]),
    ("montecarlo: unknown metric", lambda c: mc(c, metrics=["speed"]), InvalidInput, ["metrics", "speed"]),
    ("montecarlo: metric twice", lambda c: mc(c, metrics=["ise", "ise"]), InvalidInput, ["metrics", "twice"]),
    ("montecarlo: shard_size=0", lambda c: mc(c, shard_size=0), InvalidInput, ["shard_size"]),
    ("montecarlo: θ array outside box", lambda c: mc(c, theta=np.array([[2.0]]), n=None), InvalidInput, ["outside"]),
    ("montecarlo: spec junk", lambda c: mc(c, spec="settled"), InvalidInput, ["spec"]),
    ("montecarlo: scale without box", lambda c: R.montecarlo(c.sim, 4, x0=[1.0], t_final=1.0, scale=2.0), InvalidInput, ["box"]),
    ("montecarlo: checkpoint a file", lambda c: mc(c, checkpoint=__file__), InvalidInput, ["checkpoint", "not a directory"]),
    ("montecarlo: checkpoint busy", lambda c: _busy(c, c.tmp), CheckpointBusy, ["in use by process", "another checkpoint"]),
    ("montecarlo: max_steps=2.7", lambda c: mc(c, max_steps=2.7), InvalidInput, ["max_steps"]),
    ("montecarlo: sim not a simulator", lambda c: R.montecarlo("sim", 4, box=c.box, x0=[1.0], t_final=1.0), InvalidInput, ["sim must be"]),
    # --- compare -----------------------------------------------------------------------------------
    ("compare: empty", lambda c: R.compare({}, 4, box=c.box, x0=[1.0], t_final=1.0), InvalidInput, ["designs"]),
    ("compare: int name", lambda c: R.compare({1: c.sim}, 4, box=c.box, x0=[1.0], t_final=1.0), InvalidInput, ["designs", "str"]),
    ("compare: path traversal", lambda c: R.compare({"../x": c.sim}, 4, box=c.box, x0=[1.0], t_final=1.0), InvalidInput, ["'../x'", "directory name"]),
    ("compare: names equal up to case", lambda c: R.compare({"Robust": c.sim, "robust": c.sim}, 4, box=c.box, x0=[1.0], t_final=1.0), InvalidInput, ["'Robust'", "'robust'"]),
    ("compare: hidden name", lambda c: R.compare({".hidden": c.sim}, 4, box=c.box, x0=[1.0], t_final=1.0), InvalidInput, ["'.hidden'"]),
    # --- worst_case / robustness_margin -------------------------------------------------------------
    ("worst_case: bad x0", lambda c: R.worst_case(c.sim, box=c.box, x0=[1.0, 2.0], t_final=1.0), InvalidInput, ["x0"]),
    ("worst_case: unknown metric", lambda c: R.worst_case(c.sim, "speed", box=c.box, x0=[1.0], t_final=1.0), InvalidInput, ["metric", "speed"]),
    ("worst_case: t_final<0", lambda c: R.worst_case(c.sim, box=c.box, x0=[1.0], t_final=-1.0), InvalidInput, ["t_final"]),
    ("worst_case: failures", lambda c: R.worst_case(c.sim, box=c.box, x0=[1.0], t_final=1.0, failures="best"), InvalidInput, ["failures"]),
    ("worst_case: popsize=0", lambda c: R.worst_case(c.sim, box=c.box, x0=[1.0], t_final=1.0, popsize=0), InvalidInput, ["popsize"]),
    ("worst_case: threads", lambda c: R.worst_case(c.sim, box=c.box, x0=[1.0], t_final=1.0, threads=-2), InvalidInput, ["threads"]),
    ("worst_case: rtol", lambda c: R.worst_case(c.sim, box=c.box, x0=[1.0], t_final=1.0, rtol=0.0), InvalidInput, ["rtol"]),
    ("robustness_margin: s_max", lambda c: R.robustness_margin(c.sim, c.box, nominal=[0.5], x0=[1.0], t_final=1.0, s_max=-1.0), InvalidInput, ["s_max"]),
    ("robustness_margin: n=0", lambda c: R.robustness_margin(c.sim, c.box, nominal=[0.5], x0=[1.0], t_final=1.0, n=0), InvalidInput, ["n"]),
    ("robustness_margin: tol", lambda c: R.robustness_margin(c.sim, c.box, nominal=[0.5], x0=[1.0], t_final=1.0, tol=0.0), InvalidInput, ["tol"]),
    # --- results I/O -----------------------------------------------------------------------------------
    ("from_parquet: missing", lambda c: R.MonteCarloResult.from_parquet(c.tmp / "nope.parquet"), InvalidInput, ["does not exist"]),
    ("from_parquet: not parquet", lambda c: _bad_parquet(c.tmp), InvalidInput, ["bad.parquet", "not a readable Parquet"]),
    ("from_parquet: foreign parquet", lambda c: _foreign_parquet(c.tmp), InvalidInput, ["foreign.parquet", "not written by robustiol"]),
    ("from_parquet: damaged manifest", lambda c: _damaged_manifest(c.tmp), InvalidInput, ["manifest.json", "damaged", "Delete the directory"]),
    ("from_parquet: not a checkpoint", lambda c: R.MonteCarloResult.from_parquet(c.tmp), InvalidInput, ["not a robustiol checkpoint"]),
    # --- the tape loader ----------------------------------------------------------------------------------
    ("tape: garbage", lambda c: _core.Program(b"nope"), InvalidProgram, ["header"]),
    ("tape: bad magic", lambda c: _core.Program(b"XXXX" + bytes(60)), InvalidProgram, ["magic"]),
    ("tape: not bytes", lambda c: _core.Program(12), TypeError, ["bytes"]),
    # --- the CLI (argparse exits with status 2 and a usage line) ------------------------------------------
    ("cli: --seed -1", lambda c: _cli("reproduce", "--seed", "-1"), SystemExit, []),
    ("cli: --samples 2.5", lambda c: _cli("reproduce", "--samples", "2.5"), SystemExit, []),
    ("cli: --samples 0", lambda c: _cli("demo", "--samples", "0"), SystemExit, []),
    ("cli: --samples 10**12", lambda c: _cli("reproduce", "--samples", str(10**12)), SystemExit, []),
    ("cli: --threads 10**6", lambda c: _cli("reproduce", "--threads", str(10**6)), SystemExit, []),
    ("cli: --out a file", lambda c: _cli("reproduce", "--out", __file__), SystemExit, []),
    ("cli: unknown command", lambda c: _cli("fly"), SystemExit, []),
]

CLI_WORDS = {
    "cli: --seed -1": ["--seed", "at least 0"],
    "cli: --samples 2.5": ["--samples", "integer"],
    "cli: --samples 0": ["--samples", "at least 1"],
    "cli: --samples 10**12": ["--samples", "GiB"],
    "cli: --threads 10**6": ["--threads", "per core"],
    "cli: --out a file": ["--out", "not a directory"],
    "cli: unknown command": ["invalid choice"],
}


def test_the_table_is_large_enough_and_its_ids_unique():
    ids = [c[0] for c in CASES]
    assert len(ids) == len(set(ids))
    assert len(CASES) >= 80


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_bad_input_is_refused_with_a_message_naming_the_argument(case, ctx, tmp_path, capsys):
    name, call, exc_type, words = case
    ctx.tmp = tmp_path
    with pytest.raises(exc_type) as info:
        call(ctx)
    if exc_type is SystemExit:
        assert info.value.code == 2
        err = capsys.readouterr().err
        assert err.startswith("usage: robustiol"), err
        msg = err
        words = CLI_WORDS[name]
    else:
        msg = str(info.value)
    for w in words:
        assert w in msg, f"{name}: {w!r} not in {msg!r}"


def test_numpy_scalars_are_numbers_everywhere(ctx):
    """np.float32 / np.int64 are accepted wherever Python numbers are (same results)."""
    d1 = R.synthesize(ctx.plant, a=1.0, b=1.0, region=regions.HalfPlane(1.0))
    d2 = R.synthesize(ctx.plant, a=np.float32(1), b=np.int64(1), region=regions.HalfPlane(np.float64(1.0)))
    np.testing.assert_array_equal(d1.K, d2.K)
    a = R.montecarlo(ctx.sim, np.int64(8), box=ctx.box, x0=[1.0], t_final=np.float32(1.0), seed=np.uint8(3), threads=np.int32(1))
    b = R.montecarlo(ctx.sim, 8, box=ctx.box, x0=[1.0], t_final=1.0, seed=3, threads=1)
    assert a.identical(b)


def test_a_0d_gain_is_the_same_design_as_the_float(ctx):
    """K = np.array(-1.5), np.float64(-1.5) and -1.5 all mean 'every chain's poles at −1.5'."""
    for K in (np.array(-1.5), np.float64(-1.5), np.float32(-1.5), -1.5):
        np.testing.assert_array_equal(R.ClosedLoop(ctx.lin, ctx.op, K).K, ctx.cl.K)


def test_theta_keys_as_symbols_or_names(ctx):
    """A parameter may be named by its Symbol or its name, in simulate, sweep and montecarlo."""
    t = [0.0, 1.0]
    a = ctx.cl.simulate(cstr.X0_FIG3, t, theta={ctx.A2: 1e6})
    b = ctx.cl.simulate(cstr.X0_FIG3, t, theta={"A2": 1e6})
    np.testing.assert_array_equal(a.x, b.x)
    vals = np.linspace(2e5, 2e6, 5)
    s1 = ctx.cl.sweep({ctx.A2: vals}, cstr.X0_FIG3, 1.0)
    s2 = ctx.cl.sweep({"A2": vals}, cstr.X0_FIG3, 1.0)
    np.testing.assert_array_equal(s1.metrics["ise"], s2.metrics["ise"])
    m1 = R.montecarlo(ctx.cl, theta={ctx.A2: vals}, x0=cstr.X0_FIG3, t_final=1.0)
    m2 = R.montecarlo(ctx.cl, theta={"A2": vals}, x0=cstr.X0_FIG3, t_final=1.0)
    assert m1.identical(m2)


def test_theta_outside_the_box_runs_when_asked(ctx):
    tr = ctx.cl.simulate(cstr.X0_FIG3, [0.0, 1.0], theta={"A2": 3e6}, allow_outside_box=True)
    assert tr.status in R.STATUS_NAMES
    res = ctx.cl.sweep({"A2": [3e6]}, cstr.X0_FIG3, 1.0, allow_outside_box=True)
    assert res.n == 1
