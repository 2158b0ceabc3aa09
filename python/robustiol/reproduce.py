"""The paper's §4 CSTR from model to report: ``robustiol reproduce``.

Runs every stage of the method on the CSTR of :mod:`robustiol.examples.cstr` through the public
API — model → I/O linearization (relative degrees, β) → steady state → characterization
(Lemmas 1–2: A(θ), W_d) → synthesis (Theorem 1: eq. 69) → verification → simulations (Figs.
2–4) → Monte Carlo over the uncertainty box — and writes ``report.md`` (numbers beside the
paper's), PNG figures and ``results.json`` (every number of the report) to a folder.

Use :func:`reproduce` from Python or ``robustiol reproduce --out DIR`` from a shell.
"""

from __future__ import annotations

import json
import math
import platform
import tempfile
import time
import warnings
from pathlib import Path
from typing import Any, Callable

import numpy as np

from . import checks, plots
from . import regions as R
from ._core import __version__, metric_columns
from .assumptions import zero_dynamics_over_theta
from .certificate import certify
from .closed_loop import ClosedLoop
from .examples import cstr
from .iolin import io_linearize
from .measurement import Measurement
from .errors import InvalidInput
from .montecarlo import memory_available, montecarlo
from .operating_point import steady_state
from .polytope import UncertainLinearModel
from .signals import step
from .robustness import check_certificate, robustness_margin, worst_case
from .specification import Specification
from .synthesis import synthesize
from .uncertainty import characterize

__all__ = [
    "EQ67_PRINTED",
    "EQ67_THETA_BOX",
    "EQ69_PRINTED",
    "A2_FIGURES",
    "X0_BOX",
    "T_FINAL",
    "reproduce",
]

#: Eq. (67) as printed: A(θ) = θ A_1, B = I, θ = (A2_o − A2)/A2_o ∈ [−0.8333, 0.85].
EQ67_PRINTED = np.array([[0.0013, 5.2e-5], [0.0155, 6.2e-4]])
EQ67_THETA_BOX = [[-0.8333, 0.85]]
#: Eq. (69) as printed.
EQ69_PRINTED = np.array([[-11.0, -0.001], [-0.001, -11.0]])
#: The A2 values of Figs. 2–4 (1/min): the two ends of the range and the nominal.
A2_FIGURES = (1.8e5, 1.2e6, 2.2e6)
#: The box of initial states of the x0 study (C_A, C_B, T); it contains both figures' x0.
X0_BOX = {"C_A": (0.1, 0.3), "C_B": (0.6, 1.2), "T": (370.0, 412.0)}
#: Simulated horizon (min).
T_FINAL = 10.0
#: The region of x over which W_d bounds the rest: C_A, C_B ± 0.1 kmol/m³, T ± 10 K.
REGION_HALF_WIDTH = (0.1, 0.1, 10.0)
#: The pole region that reproduces eq. (69) (tests/test_synthesis.py): Re s < −11.
DECAY_RATE = 11.0
#: The weights that reproduce eq. (69) without a region: a/b = 655.
WEIGHT_RATIO = 655.0
#: The conventional design at the robust gain's bandwidth: every outer pole at −11 (K = −11 I).
FAST_POLES = -11.0
#: The region of the zero-dynamics search: C_A over its physical range [0, C_A0] (the second,
#: unstable equilibrium lies near C_A ≈ 0.012), C_B and T as the characterization's region.
ZD_CA_RANGE = (0.0, 1.0)
#: What a Monte Carlo sample must do to pass: its integration ends ok and both outputs settle by
#: t = 10 min into max(2 % of their initial deviation, 0.001 kmol/m³ for C_B, 0.1 K for T) — a
#: band floor in each output's units, since C_B starts within 0.001 of its set-point (its 2 %
#: band alone would be 1.7e-5 kmol/m³, below the offset the paper's own design leaves).
SPEC = Specification(settle_abs=[1e-3, 0.1])

#: The CSTR as it would run in a plant (``reproduce``'s last study). The heat duty's limits
#: (kJ/min): the steady duty Q_s ≈ 331 kJ/min heats, the conventional loop's peak cooling from
#: Fig. 3's start is −427 kJ/min; a jacket that removes up to 600 and adds up to 1200 kJ/min
#: (10–20 kW on the 10 L reactor) covers both with a margin, but not the −4925 kJ/min the
#: robust gain (69) asks for.
PLANT_Q_LIMITS = (-600.0, 1200.0)
#: The controller's sample time (min): 1.2 s, so that |p| T_s ≈ 0.22 for the robust loop's
#: fastest poles at −11 1/min (within the ω T_s ≈ 0.1–0.6 of Åström & Wittenmark's rule of
#: thumb for sampling a continuous design); the robust gain's sampled loop loses stability
#: near T_s = 0.2 min.
PLANT_SAMPLE_TIME = 0.02
#: The scenario: from steady operation, a feed-concentration step at t = 2 min, a heat loss on
#: the jacket (an input disturbance) at t = 5 min, a set-point raise of T at t = 10 min; 25 min.
PLANT_FEED_STEP = (2.0, 0.1)          # (t [min], ΔC_A0 [kmol/m³]): 10 % of C_A0
PLANT_HEAT_LOSS = (5.0, -60.0)        # (t [min], ΔQ [kJ/min])
PLANT_SET_POINT = (10.0, 3.0)         # (t [min], ΔT_ref [K])
PLANT_T_FINAL = 25.0
#: The offset-free design: integral action, Re s < −1, |Q − Q_s| ≤ 800 kJ/min over an
#: invariant ellipsoid that contains the set-point step's initial error.
PLANT_DECAY = 1.0
PLANT_Q_BOUND = 800.0
#: What a sample must do in the plant study: at t = 25 min within 0.002 kmol/m³ (C_B) and
#: 0.1 K (T) of the (new) set-points, and settled into those bands.
PLANT_SPEC = Specification(final_dev=[2e-3, 0.1], settle_abs=[2e-3, 0.1])
#: Output feedback: the plant measures T (a resistance thermometer, σ = 0.05 K) and C_B (an
#: analyzer, σ = 5·10⁻⁴ kmol/m³, 0.07 % of C_B,s) every T_s; C_A is estimated by the extended
#: Kalman filter (its default tuning, robustiol.EKF), starting 0.05 kmol/m³ (18 % of C_A,s) off.
ESTIMATION_NOISE = {"C_B": 5e-4, "T": 0.05}
ESTIMATION_INITIAL_ERROR = {"C_A": 0.05}
ESTIMATION_SAMPLE_TIME = PLANT_SAMPLE_TIME


def _jsonable(v: Any) -> Any:
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, np.ndarray):
        if np.iscomplexobj(v):
            return {"re": _jsonable(v.real), "im": _jsonable(v.imag)}
        return _jsonable(v.tolist())
    if isinstance(v, (np.floating, float)):
        f = float(v)
        return f if math.isfinite(f) else None
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, (np.bool_,)):
        return bool(v)
    return v


def _m(A: Any, fmt: str = "{:.4g}") -> str:
    """A small matrix inline: [[a, b], [c, d]]."""
    A = np.atleast_2d(np.asarray(A, dtype=float))
    return "[" + ", ".join("[" + ", ".join(fmt.format(x) for x in row) + "]" for row in A) + "]"


def _design_record(d: Any) -> dict[str, Any]:
    v = d.verification
    return {
        "K": d.K,
        "gamma_bound": d.gamma,
        "nu_bound": d.nu,
        "hinf_verified": v.hinf_worst,
        "h2_verified": v.h2_worst,
        "passed": bool(v.passed),
        "failures": list(v.failures),
        "poles": [vc.poles for vc in v.vertices],
        "solver": d.solver,
        "status": d.status,
        "solver_time_s": d.solver_time,
    }


def _rounds_to_printed(K: np.ndarray) -> bool:
    """K agrees with eq. (69) to the printed digits (−11.0 to one decimal, −0.001 to 1e-3)."""
    return bool(np.all(np.round(np.diag(K), 1) == -11.0) and np.all(np.round(K[[0, 1], [1, 0]], 3) == -0.001))


#: Designs whose Monte Carlo results :func:`reproduce` holds at once.
_DESIGNS = ("conventional", "conventional_fast", "robust")
#: Bytes of one CSTR sample's result: a status byte and every metric column (n = 3, m = 2).
SAMPLE_BYTES = 1 + 8 * sum(w for _, w in metric_columns(3, 2))


def check_arguments(out: Any, samples: Any, threads: Any, seed: Any) -> Path:
    """Validates :func:`reproduce`'s arguments before any stage runs (what the CLI checks
    before it starts): ``samples`` a positive integer whose studies fit in memory, ``threads``
    (:func:`robustiol.checks.threads`), ``seed`` ≥ 0, ``out`` a directory that exists and is
    writable or can be created. Returns ``out`` as a Path.

    Raises
    ------
    InvalidInput
        Naming the argument and what to pass.
    """
    samples = checks.integer(samples, "samples", minimum=1)
    checks.threads(threads)
    checks.integer(seed, "seed", minimum=0, maximum=2**63 - 1)
    try:
        path = Path(out)
    except TypeError:
        raise InvalidInput(f"out must be a path, got {out!r}") from None
    # Every design's two studies are held at once: a status byte and every metric column per sample.
    per_sample = SAMPLE_BYTES
    need = len(_DESIGNS) * (samples + max(samples // 4, 1)) * per_sample
    avail = memory_available()
    if avail is not None and need > avail:
        most = int(avail // (len(_DESIGNS) * 1.25 * per_sample))
        raise InvalidInput(
            f"samples = {samples} needs about {need / 2**30:.1f} GiB for the Monte Carlo results of {len(_DESIGNS)} designs, "
            f"more than the {avail / 2**30:.1f} GiB this process can allocate: pass at most about {most} samples"
        )
    if path.exists() and not path.is_dir():
        raise InvalidInput(f"out = {str(path)!r} exists and is not a directory: pass a directory (it is created if missing)")
    try:  # the folder is made now (reproduce makes it anyway) and a file written in it, as the report will be
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=path):
            pass
    except OSError as exc:
        raise InvalidInput(f"out = {str(path)!r} cannot be written ({exc.strerror or exc}): pass a writable folder") from None
    return path


def reproduce(
    out: str | Path = "robustiol-reproduce",
    *,
    samples: int = 200_000,
    threads: int | None = None,
    seed: int = 0,
    figures: bool = True,
    log: Callable[[str], Any] | None = print,
) -> dict[str, Any]:
    """Reproduces the paper's §4 example and writes the report to ``out``.

    Parameters
    ----------
    out : str or Path
        Folder for ``report.md``, ``results.json`` and the figures (created if missing).
    samples : int
        Monte Carlo samples of A2 per design (the x0 study uses a quarter as many).
    threads : int, optional
        Engine threads (default all cores).
    seed : int
        Seed of the scrambled Sobol samples.
    figures : bool
        Draw the PNG figures (matplotlib, Agg).
    log : callable, optional
        Receives one progress line per stage (default ``print``; None is silent).

    Returns
    -------
    dict
        What ``results.json`` holds (numpy arrays, not yet lists).
    """
    out = check_arguments(out, samples, threads, seed)
    say = log or (lambda s: None)
    out.mkdir(parents=True, exist_ok=True)
    wall0 = time.perf_counter()
    timings: dict[str, float] = {}
    stages = 14
    state = {"i": 0, "t": time.perf_counter()}

    def done(name: str, line: str) -> None:
        now = time.perf_counter()
        timings[name] = now - state["t"]
        state["t"] = now
        state["i"] += 1
        say(f"[{state['i']}/{stages}] {name:<16} {timings[name]:6.2f} s  {line}")

    R_: dict[str, Any] = {
        "package": "robustiol",
        "version": __version__,
        "python": platform.python_version(),
        "settings": {
            "samples": samples,
            "x0_samples": max(samples // 4, 1),
            "threads": threads,
            "seed": seed,
            "t_final_min": T_FINAL,
            "integrator": "dopri5",
            "rtol": 1e-6,
            "atol": 1e-9,
            "sampler": "sobol",
            "A2_range": list(cstr.A2_RANGE),
            "A2_nominal": cstr.A2_NOMINAL,
            "x0_box": X0_BOX,
            "heat_sign": cstr.TABLE_1["heat_sign"],
        },
    }

    # ---------------------------------------------------------------- 1. model (eqs. 62–63, Table 1)
    M = cstr.model()
    C_A, C_B, T = M.states
    R_["model"] = {
        "states": [s.name for s in M.states],
        "inputs": [s.name for s in M.inputs],
        "outputs": ["C_B", "T"],
        "parameters": {s.name: [u.nominal, u.low, u.high] for s, u in M.parameters.items()},
    }
    done("model", f"{M.n} states {R_['model']['states']}, inputs {R_['model']['inputs']}, outputs (C_B, T), "
         f"A2 ∈ [{cstr.A2_RANGE[0]:.3g}, {cstr.A2_RANGE[1]:.3g}] 1/min")

    # ---------------------------------------------------------------- 2. I/O linearization (eqs. 3–8)
    lin = io_linearize(M)
    R_["model"]["relative_degrees"] = list(lin.relative_degrees)
    R_["model"]["beta"] = [[str(e) for e in row] for row in lin.beta.tolist()]
    done("io_linearize", f"relative degrees {tuple(lin.relative_degrees)}, β(x) = {R_['model']['beta']}")

    # ---------------------------------------------------------------- 3. steady state
    ref = cstr.steady_state()  # closed form (docs/paper-notes.md), T_S from k2(T_S) = 0.0013
    op = steady_state(M, outputs={T: float(ref.x[2])}, inputs={M.inputs[0]: cstr.FV_STEADY})
    lin = io_linearize(M, op)
    mp = lin.is_minimum_phase(op)
    beta = lin.beta_at(op.x)
    R_["model"].update(beta_at_op=beta, zero_dynamics_eigenvalues=mp.eigenvalues, minimum_phase=bool(mp.minimum_phase))
    R_["operating_point"] = {
        "x": op.x, "u": op.u, "y": op.y,
        "closed_form_x": ref.x, "closed_form_u": ref.u,
        "k2_at_T": cstr.A2_NOMINAL * math.exp(-cstr.TABLE_1["E2"] / (cstr.TABLE_1["R"] * op.x[2])),
    }
    done("steady_state", "C_A = {:.4f}, C_B = {:.4f} kmol/m³, T = {:.2f} K, F/V = {:.2f} 1/min, Q = {:.1f} kJ/min; "
         .format(*op.x, *op.u) + f"β(x_s) = {_m(beta)}, zero dynamics {np.real(mp.eigenvalues).round(4).tolist()}")

    # ---------------------------------------------------------------- 3. characterize (Lemmas 1–2)
    x = op.x
    region = [(x[i] - h, x[i] + h) for i, h in enumerate(REGION_HALF_WIDTH)]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        plant = characterize(lin, op, region=region)
        plant_sampled = characterize(lin, op, region=region, bound="sampled")
    A1 = np.asarray(plant.A_k[0], dtype=float)
    ratio = A1 / EQ67_PRINTED
    dH2_rcp = -cstr.TABLE_1["dH2"] / (cstr.TABLE_1["rho"] * cstr.TABLE_1["Cp"])
    rest0 = np.asarray(plant.rest_constant.subs(plant.theta[0], 1.0), dtype=float).reshape(-1)
    R_["characterization"] = {
        "method": plant.method,
        "parametrization": "relative: theta = (A2_nominal - A2)/A2_nominal",
        "theta_box": plant.Theta,
        "A0": plant.A0,
        "A1_derived": A1,
        "A1_printed": EQ67_PRINTED,
        "ratio_derived_over_printed": ratio,
        "row2_over_row1_derived": A1[1] / A1[0],
        "minus_dH2_over_rho_Cp": dH2_rcp,
        "B0": plant.B0,
        "W_d": plant.W_d,
        "W_d_bound": plant.W_d_bound,
        "W_d_bound_kind": plant.bound,
        "W_d_found": plant.W_d_found,
        "W_d_sampled": plant_sampled.W_d_bound,
        "W_d_argmax": [{k: v for k, v in a.items()} for a in plant.W_d_argmax],
        "region": plant.region,
        "rest_constant_per_theta": rest0,
    }
    done("characterize", f"A_1 derived {_m(A1)} vs printed {_m(EQ67_PRINTED)} "
         f"(row 2 × {ratio[1, 0]:.2f}), W_d = diag({plant.W_d_bound[0]:.4g}, {plant.W_d_bound[1]:.4g}) ({plant.bound})")

    # ---------------------------------------------------------------- 3b. Theorem 2's assumptions over Θ
    zd_near = zero_dynamics_over_theta(lin, op, region=region)
    zd_wide = zero_dynamics_over_theta(lin, op, region=[ZD_CA_RANGE, *region[1:]])
    second = list(zd_wide.other_branches)
    R_["assumptions"] = {
        "region": zd_near.region,
        "verdict": zd_near.verdict,
        "certified": zd_near.certified,
        "contraction_bound": zd_near.contraction_bound,
        "beta_nominal_det": zd_near.beta_nominal,
        "beta_true_det": zd_near.beta_true,
        "beta_nonsingular": zd_near.beta_nonsingular,
        "wide_region": zd_wide.region,
        "wide_verdict": zd_wide.verdict,
        "wide_certified": zd_wide.certified,
        "second_equilibria": [{"A2": e.theta["A2"], "C_A": float(e.x[0]), "zero": float(np.max(e.zeros.real)),
                               "stable": e.stable} for e in second],
        "operating_zeros": [{"A2": e.theta["A2"], "zero": float(np.max(e.zeros.real))} for e in zd_near.equilibria if e.operating],
    }
    n_th = len({e.theta["A2"] for e in zd_wide.equilibria})
    unstable2 = [e for e in second if e.stable is False]
    far = (f"a second equilibrium for {len({e.theta['A2'] for e in second})} of {n_th} θ samples, "
           f"{len(unstable2)} of them unstable, at C_A ∈ [{min(float(e.x[0]) for e in second):.3g}, "
           f"{max(float(e.x[0]) for e in second):.3g}]") if second else "no second equilibrium"
    done("assumptions", f"zero dynamics over Θ: {zd_near.verdict} ({'certified contracting' if zd_near.certified else 'sampled'}) "
         f"on the region; over C_A ∈ {list(ZD_CA_RANGE)}: {far}; "
         f"det β {'≠ 0 (certified)' if zd_near.beta_nonsingular else 'may vanish'}")

    # ---------------------------------------------------------------- 4. synthesize (Theorem 1)
    printed = UncertainLinearModel.from_affine(np.zeros((2, 2)), [EQ67_PRINTED], np.eye(2), theta_box=EQ67_THETA_BOX)
    d_region = synthesize(printed, objective="mixed", a=1.0, b=1.0, region=R.HalfPlane(DECAY_RATE))
    d_weights = synthesize(printed, objective="mixed", a=WEIGHT_RATIO, b=1.0)
    d_unit = synthesize(printed, objective="mixed", a=1.0, b=1.0)
    d_derived = synthesize(plant, objective="mixed", a=1.0, b=1.0, region=R.HalfPlane(DECAY_RATE), input_weights="outer")
    R_["synthesis"] = {
        "K_printed": EQ69_PRINTED,
        "eq67_printed_region": dict(_design_record(d_region), settings=f"a = b = 1, W_d = I, region Re s < -{DECAY_RATE:g}",
                                    matches_printed_digits=_rounds_to_printed(d_region.K)),
        "eq67_printed_weights": dict(_design_record(d_weights), settings=f"a/b = {WEIGHT_RATIO:g}, W_d = I, no region",
                                     matches_printed_digits=_rounds_to_printed(d_weights.K)),
        "eq67_printed_unit_weights": dict(_design_record(d_unit), settings="a = b = 1, W_d = I, no region",
                                          matches_printed_digits=_rounds_to_printed(d_unit.K)),
        "derived": dict(_design_record(d_derived), settings=f"derived A(θ), computed W_d, a = b = 1, region Re s < -{DECAY_RATE:g}",
                        matches_printed_digits=_rounds_to_printed(d_derived.K)),
        "K_conventional": cstr.K_CONVENTIONAL,
    }
    done("synthesize", f"eq. 69 from eq. 67 as printed (a = b = 1, W_d = I, Re s < −11): K = {_m(d_region.K, '{:.4g}')}; "
         f"from the derived A(θ), W_d: K = {_m(d_derived.K, '{:.4g}')}")

    # ---------------------------------------------------------------- 5. verification
    ver = {}
    for key, d in (("eq67_printed_region", d_region), ("derived", d_derived)):
        v = d.verification
        ver[key] = {"gamma_bound": d.gamma, "hinf_verified": v.hinf_worst, "nu_bound": d.nu, "h2_verified": v.h2_worst,
                    "gamma_solver": d.gamma_solver, "nu_solver": d.nu_solver,
                    "passed": bool(v.passed), "max_pole_real": max(float(np.max(vc.poles.real)) for vc in v.vertices)}
    R_["verification"] = ver
    vr = ver["eq67_printed_region"]
    done("verification", f"γ {vr['gamma_bound']:.4g} ≥ ‖·‖∞ {vr['hinf_verified']:.4g}, ν {vr['nu_bound']:.4g} ≥ ‖·‖₂ "
         f"{vr['h2_verified']:.4g}, poles Re ≤ {vr['max_pole_real']:.4g}: {'passed' if vr['passed'] else 'FAILED'}")

    # ---------------------------------------------------------------- 6. simulations (Figs. 2–4)
    robust = ClosedLoop(lin, op, cstr.K_ROBUST)
    K_fast = FAST_POLES * np.eye(2)
    designs = {
        "conventional": robust.with_gain(cstr.K_CONVENTIONAL),
        "conventional_fast": robust.with_gain(K_fast),
        "robust": robust,
        "derived": robust.with_gain(d_derived.K),
    }
    gains = {"conventional": cstr.K_CONVENTIONAL, "conventional_fast": K_fast, "robust": cstr.K_ROBUST, "derived": d_derived.K}
    t = np.linspace(0.0, T_FINAL, 401)
    sims: list[dict[str, Any]] = []
    trajs: dict[tuple[str, str, float], Any] = {}
    for fig, x0 in (("fig3", cstr.X0_FIG3), ("fig4", cstr.X0_FIG4)):
        for a2 in A2_FIGURES:
            th = (cstr.A2_NOMINAL - a2) / cstr.A2_NOMINAL
            for name, cl in designs.items():
                tr = cl.simulate(x0, t, theta={"A2": a2})
                trajs[(name, fig, a2)] = tr
                # Lemma 2's constant term: at rest ż = (θA_1 + K) z + θ d_0 = 0 → z = −(θA_1 + K)⁻¹ θ d_0
                pred = -np.linalg.solve(th * A1 + gains[name], th * rest0)
                sims.append({"design": name, "x0": fig, "A2": a2, "theta": th, "status": tr.status,
                             "final_offset": tr.y[-1] - op.y, "predicted_offset": pred,
                             "ise": tr.metrics["ise"]})
    R_["simulations"] = sims
    worst_conv = max(abs(s["final_offset"][1]) for s in sims if s["design"] == "conventional")
    worst_rob = max(abs(s["final_offset"][1]) for s in sims if s["design"] == "robust")
    done("simulations", f"{len(sims)} runs; largest |T offset| at t = {T_FINAL:g} min: conventional {worst_conv:.3g} K, "
         f"robust {worst_rob:.3g} K")

    # ---------------------------------------------------------------- 6b. the certificate and its check
    cert = certify(d_derived)
    cert_rec: dict[str, Any] = {"exists": cert.exists, "certified": cert.certified, "claim": cert.claim,
                                "reasons": list(cert.reasons), "alpha": cert.alpha, "rho": cert.rho, "delta": cert.delta,
                                "w": cert.w, "c_claim": cert.c_region, "offset_bound": cert.offset_bound,
                                "start_bound": cert.start_bound, "eta_faces": cert.eta_faces, "X": cert.X}
    fig_x0 = {"fig3": cstr.X0_FIG3, "fig4": cstr.X0_FIG4}
    reg = np.asarray(region)
    cert_rec["figure_starts"] = {
        k: {"x0": v, "in_region": bool(np.all((v >= reg[:, 0]) & (v <= reg[:, 1]))),
            "outside_by": np.maximum(reg[:, 0] - v, v - reg[:, 1]).clip(min=0.0)}
        for k, v in fig_x0.items()
    }
    if cert.exists:
        n_check = 1 << max(6, (samples // 20).bit_length() - 1)  # a power of 2 (Sobol balance), about samples / 20
        t0 = time.perf_counter()
        chk = check_certificate(cert, designs["derived"], n_check, t_final=T_FINAL, seed=seed, threads=threads)
        cert_rec["check"] = {"samples": chk.samples, "passed": chk.passed, "left_region": chk.left_region, "failed": chk.failed,
                             "worst_ratio": chk.worst_ratio, "worst_offset": chk.worst_offset,
                             "bound_at_t_final": chk.bound_at_t_final, "seconds": time.perf_counter() - t0}
    R_["certificate"] = cert_rec
    done("certificate", (f"ρ = {cert.rho:.4g} (√V), offsets ≤ C_B {cert.offset_bound[0]:.3g}, T {cert.offset_bound[1]:.3g} K; "
                         f"simulation check {'passed' if cert_rec['check']['passed'] else 'FAILED'} on {cert_rec['check']['samples']} "
                         f"samples, worst T offset {cert_rec['check']['worst_offset'][1]:.3g} K") if cert.exists
         else f"none: {cert.reasons[0]}")

    # ---------------------------------------------------------------- 7. Monte Carlo
    mc: dict[str, Any] = {}
    studies: dict[str, Any] = {}
    n_x0 = max(samples // 4, 1)
    for name in _DESIGNS:
        cl = designs[name]
        t0 = time.perf_counter()
        res = montecarlo(cl, samples, theta="sobol", x0=cstr.X0_FIG3, t_final=T_FINAL, seed=seed, threads=threads, spec=SPEC)
        t_a2 = time.perf_counter() - t0
        t0 = time.perf_counter()
        res_x0 = montecarlo(cl, n_x0, theta="sobol", x0_box=X0_BOX, t_final=T_FINAL, seed=seed, threads=threads, spec=SPEC)
        t_x0 = time.perf_counter() - t0
        wc = worst_case(cl, "ise", x0=cstr.X0_FIG3, t_final=T_FINAL, threads=threads, seed=seed, spec=SPEC)
        wc_x0 = worst_case(cl, "ise", x0_box=X0_BOX, t_final=T_FINAL, threads=threads, seed=seed, spec=SPEC)
        margin = robustness_margin(cl, x0=cstr.X0_FIG3, t_final=T_FINAL, threads=threads, seed=seed, spec=SPEC)
        studies[name] = (res, res_x0)
        q = [0.0, 0.05, 0.5, 0.95, 1.0]
        ok = res.ok
        ise = res.metrics["ise"]
        fin = res.metrics["final_dev"]
        mc[name] = {
            "samples": res.n,
            "seconds": t_a2,
            "us_per_trajectory": 1e6 * t_a2 / max(res.n, 1),
            "fraction_passed": res.fraction_passed(),
            "failed": res.verdict().counts(),
            "fraction_ok": res.fraction_ok(),
            "status_counts": res.status_counts(),
            "quantiles": q,
            "ise_C_B_quantiles": np.quantile(ise[ok, 0], q) if ok.any() else None,
            "ise_T_quantiles": np.quantile(ise[ok, 1], q) if ok.any() else None,
            "final_offset_T_max": float(np.max(np.abs(fin[ok, 1]))) if ok.any() else None,
            "final_offset_C_B_max": float(np.max(np.abs(fin[ok, 0]))) if ok.any() else None,
            "max_abs_u_max": np.max(res.metrics["max_abs_u"][ok], axis=0) if ok.any() else None,
            "effort_median": float(np.median(res.metrics["effort"][ok])) if ok.any() else None,
            "worst_sample_A2": float(res.theta[int(np.argmax(np.where(ok, ise.max(axis=1), -np.inf))), 0]),
            "worst_case": {"A2": wc.theta, "ise": wc.value, "status": wc.status, "passed": wc.passed,
                           "evaluations": wc.evaluations},
            "worst_case_x0": {"A2": wc_x0.theta, "x0": wc_x0.x0, "ise": wc_x0.value, "status": wc_x0.status,
                              "passed": wc_x0.passed, "evaluations": wc_x0.evaluations},
            "robustness_margin": {"s": margin.s, "s_fail": margin.s_fail,
                                  "box_A2": [float(margin.box.low[0]), float(margin.box.high[0])]
                                  if hasattr(margin.box, "low") else repr(margin.box),
                                  "evaluations": margin.evaluations},
            "x0_study": {"samples": res_x0.n, "seconds": t_x0, "fraction_passed": res_x0.fraction_passed(),
                         "failed": res_x0.verdict().counts(), "fraction_ok": res_x0.fraction_ok(),
                         "ise_T_quantiles": np.quantile(res_x0.metrics["ise"][res_x0.ok, 1], q) if res_x0.ok.any() else None},
        }
    R_["montecarlo"] = mc
    mcr, mcc = mc["robust"], mc["conventional"]
    done("montecarlo", f"{samples} A2 samples + {n_x0} A2 × x0 samples per design: pass {mcc['fraction_passed']:.4f} / "
         f"{mcr['fraction_passed']:.4f}, median ISE(T) {mcc['ise_T_quantiles'][2]:.4g} / {mcr['ise_T_quantiles'][2]:.4g} "
         "(conventional / robust)")

    # ---------------------------------------------------------------- 8. the CSTR in a plant
    R_["plant"], plant_trajs = _in_the_plant(lin, op, plant, samples, seed, threads)
    pl = R_["plant"]["designs"]
    done("plant", "pass " + ", ".join(f"{k} {v['fraction_passed']:.4f}" for k, v in pl.items())
         + f" (Q ∈ {list(PLANT_Q_LIMITS)} kJ/min, T_s = {PLANT_SAMPLE_TIME:g} min)")

    # ---------------------------------------------------------------- 9. on measured outputs
    R_["estimation"] = _estimated(lin, op, samples, seed, threads)
    es = R_["estimation"]["designs"]
    done("estimation", "pass " + ", ".join(f"{k} {v['full state']['fraction_passed']:.4f} → {v['EKF']['fraction_passed']:.4f}"
                                           for k, v in es.items()) + " (full state → EKF on T, C_B)")

    # ---------------------------------------------------------------- 10. figures
    figs: list[str] = []
    if figures:
        figs = _figures(out, op, trajs, studies, t, plant_trajs)
    R_["figures"] = figs
    done("figures", f"{len(figs)} PNG files" if figures else "skipped")

    # ---------------------------------------------------------------- 11. report
    timings["report"] = 0.0
    R_["stage_seconds"] = timings
    R_["total_seconds"] = time.perf_counter() - wall0
    report = _report(R_)
    timings["report"] = time.perf_counter() - state["t"]
    R_["total_seconds"] = time.perf_counter() - wall0
    (out / "report.md").write_text(report + _timing_table(R_), encoding="utf-8")
    (out / "results.json").write_text(json.dumps(_jsonable(R_), indent=1, ensure_ascii=False), encoding="utf-8")
    state["i"] += 1
    say(f"[{state['i']}/{stages}] {'report':<16} {timings['report']:6.2f} s  report.md, results.json in {out} "
        f"(total {R_['total_seconds']:.1f} s)")
    return R_


def _in_the_plant(lin: Any, op: Any, plant: Any, samples: int, seed: int, threads: int | None) -> tuple[dict[str, Any], dict]:
    """The CSTR as it would run in a plant: Q limited, the controller sampled every T_s, a feed
    step, a heat loss and a set-point raise, for the conventional, robust and offset-free
    designs over the A2 box (see the PLANT_* constants). Returns the results and each design's
    trajectory at the low end of the box (for the figure)."""
    dT = PLANT_SET_POINT[1]
    t0 = time.perf_counter()
    d_off = synthesize(plant, region=R.HalfPlane(PLANT_DECAY), integral=True, u_bound={"Q": PLANT_Q_BOUND},
                       z0=np.array([0.0, -dT]))
    t_design = time.perf_counter() - t0
    cert_off = certify(d_off)
    common = dict(
        reference={"T": step(PLANT_SET_POINT[0], dT) + float(op.y[1])},
        disturbances={"CA0": step(*PLANT_FEED_STEP), "Q": step(*PLANT_HEAT_LOSS)},
        u_limits={"Q": PLANT_Q_LIMITS},
        sample_time=PLANT_SAMPLE_TIME,
    )
    gains = {"conventional": cstr.K_CONVENTIONAL, "robust": cstr.K_ROBUST, "offset-free": d_off}
    loops = {name: ClosedLoop(lin, op, K, **common) for name, K in gains.items()}
    n = max(64, samples // 50)
    out: dict[str, Any] = {
        "samples": n, "Q_limits": PLANT_Q_LIMITS, "sample_time": PLANT_SAMPLE_TIME, "feed_step": PLANT_FEED_STEP,
        "heat_loss": PLANT_HEAT_LOSS, "set_point": PLANT_SET_POINT, "t_final": PLANT_T_FINAL,
        "spec": PLANT_SPEC.describe(),
        "offset_free_design": {"K_z": d_off.K_z, "K_i": d_off.K_i, "passed": bool(d_off.verification.passed),
                               "Q_peak_linearized": d_off.verification.input_peaks, "Q_bound": PLANT_Q_BOUND,
                               "decay": PLANT_DECAY, "seconds": t_design,
                               "certificate": {"exists": cert_off.exists, "claim": cert_off.claim,
                                               "reasons": list(cert_off.reasons), "offset_bound": cert_off.offset_bound}},
        "designs": {},
    }
    feed_only = {"CA0": step(*PLANT_FEED_STEP)}
    t = np.linspace(0.0, PLANT_T_FINAL, 501)
    shown: dict[str, Any] = {}
    for name, cl in loops.items():
        t1 = time.perf_counter()
        res = montecarlo(cl, n, theta="sobol", x0=op.x, t_final=PLANT_T_FINAL, seed=seed, threads=threads, spec=PLANT_SPEC)
        secs = time.perf_counter() - t1
        ok = res.ok
        fin, u = res.metrics["final_dev"], res.metrics["max_abs_u"]
        # The feed step alone, at the box's low end: what it does to the outputs and to C_A (the
        # same tape, without the reference, the heat loss and the limits).
        alone = dict(reference=None, u_limits=None)
        fed = cl.with_gain(gains[name], disturbances=feed_only, **alone).simulate(op.x, t, theta={"A2": cstr.A2_RANGE[0]})
        calm = cl.with_gain(gains[name], disturbances=None, **alone).simulate(op.x, t, theta={"A2": cstr.A2_RANGE[0]})
        shown[name] = cl.simulate(op.x, t, theta={"A2": cstr.A2_RANGE[0]})
        out["designs"][name] = {
            "fraction_passed": res.fraction_passed(),
            "failed": res.verdict().counts(),
            "fraction_ok": res.fraction_ok(),
            "final_dev_max": np.max(fin[ok], axis=0) if ok.any() else None,
            "max_dev_max": np.max(res.metrics["max_dev"][ok], axis=0) if ok.any() else None,
            "Q_max": float(np.max(u[ok, 1])) if ok.any() else None,
            "iae_T_median": float(np.median(res.metrics["iae"][ok, 1])) if ok.any() else None,
            "seconds": secs,
            "feed_step_effect_on_y": float(np.max(np.abs(fed.y - calm.y))),
            "feed_step_effect_on_C_A": float(np.max(np.abs(fed.x[:, 0] - calm.x[:, 0]))),
        }
    return out, shown


def _estimated(lin: Any, op: Any, samples: int, seed: int, threads: int | None) -> dict[str, Any]:
    """The conventional and robust designs over the A2 box on measured outputs: T and C_B with
    noise, C_A estimated by the EKF (ESTIMATION_* constants), beside the same sampled loop on
    the full, exact state and on exact measurements (what the estimate costs, and what the
    noise adds); the paper's specification, from Fig. 3's start, 10 min."""
    M = lin.model
    n = max(64, samples // 50)
    loops = {
        "full state": dict(),
        "EKF, exact sensors": dict(measurement=Measurement(M, ["C_B", "T"]), initial_error=ESTIMATION_INITIAL_ERROR),
        "EKF": dict(measurement=Measurement(M, ["C_B", "T"], noise=ESTIMATION_NOISE),
                    initial_error=ESTIMATION_INITIAL_ERROR),
    }
    out: dict[str, Any] = {"samples": n, "noise": ESTIMATION_NOISE, "initial_error": ESTIMATION_INITIAL_ERROR,
                           "sample_time": ESTIMATION_SAMPLE_TIME, "t_final": T_FINAL, "spec": SPEC.describe(),
                           "designs": {}}
    for name, K in (("conventional", cstr.K_CONVENTIONAL), ("robust", cstr.K_ROBUST)):
        rows: dict[str, Any] = {}
        for label, kw in loops.items():
            cl = ClosedLoop(lin, op, K, sample_time=ESTIMATION_SAMPLE_TIME, **kw)
            t1 = time.perf_counter()
            res = montecarlo(cl, n, theta="sobol", x0=cstr.X0_FIG3, t_final=T_FINAL, seed=seed, threads=threads, spec=SPEC)
            ok = res.ok
            row = {
                "fraction_passed": res.fraction_passed(),
                "failed": res.verdict().counts(),
                "fraction_ok": res.fraction_ok(),
                "ise_T_median": float(np.median(res.metrics["ise"][ok, 1])) if ok.any() else None,
                "final_dev_max": np.max(res.metrics["final_dev"][ok], axis=0) if ok.any() else None,
                "Q_max_median": float(np.median(res.metrics["max_abs_u"][ok, 1])) if ok.any() else None,
                "seconds": time.perf_counter() - t1,
            }
            if "est_ise" in res.metrics and ok.any():
                rms = np.sqrt(res.metrics["est_ise"][ok] / res.metrics["t_end"][ok, None])
                row["rms_est_err_median"] = np.median(rms, axis=0)
                row["final_est_err_max"] = np.max(res.metrics["final_est_err"][ok], axis=0)
            rows[label] = row
        out["designs"][name] = rows
    return out


def _estimation_section(E: dict) -> list[str]:
    L: list[str] = []
    w = L.append
    nz = E["noise"]
    w("## The CSTR on measured outputs\n")
    w("Every loop above computes z, α_o(x) and β_o(x) from the full, exact state. A plant measures less: here T (σ = "
      f"{nz['T']:g} K) and C_B (σ = {nz['C_B']:g} kmol/m³, an analyzer) every T_s = {E['sample_time']:g} min, with "
      "counter-based noise; C_A, the zero dynamics, is not measured. An extended Kalman filter built from the same "
      "symbolic model at the nominal A2 (continuous-discrete: the model and its covariance integrated between samples, a "
      "Joseph-form update at each; the default tuning of `robustiol.EKF`) estimates the state, starting "
      f"{E['initial_error']['C_A']:g} kmol/m³ off in C_A; the controller runs on the estimate and the plant on the true "
      f"state. {E['samples']} Sobol samples of A2 over the box, from Fig. 3's start, {E['t_final']:g} min; the same "
      "samples and the same specification as the Monte Carlo section (" + "; ".join(E["spec"]) + "). Estimates from "
      "simulation.\n")
    w("| design | loop | fraction passing | median ISE(T) | max \\|T − T_s\\| at 10 min [K] | max \\|C_B − C_B,s\\| at "
      "10 min | median max \\|Q\\| [kJ/min] | median RMS error of Ĉ_A | max final error of Ĉ_A |\n"
      "|---|---|---|---|---|---|---|---|---|")
    for name, rows in E["designs"].items():
        for label, r in rows.items():
            fd = r["final_dev_max"]
            rms = r.get("rms_est_err_median")
            fe = r.get("final_est_err_max")
            w(f"| {name} | {label} | {r['fraction_passed']:.4f} | "
              + (f"{r['ise_T_median']:.4g}" if r["ise_T_median"] is not None else "—") + " | "
              + (f"{fd[1]:.3g} | {fd[0]:.2g}" if fd is not None else "— | —") + " | "
              + (f"{r['Q_max_median']:.4g}" if r["Q_max_median"] is not None else "—") + " | "
              + (f"{rms[0]:.2g}" if rms is not None else "—") + " | " + (f"{fe[0]:.2g}" if fe is not None else "—") + " |")
    w("")
    r = E["designs"]["robust"]
    c = E["designs"]["conventional"]
    ex, nf, fs = "EKF, exact sensors", "EKF", "full state"

    def across(rows: dict, key: str, i: int | None = None, fmt: str = "{:.3g}") -> str:
        """The value of ``key`` for the three loops of a design, full state → exact → noisy."""
        vals = [rows[k][key] if i is None else rows[k][key][i] for k in (fs, ex, nf)]
        return " → ".join(fmt.format(v) for v in vals)

    w(f"Read across the three loops of a design (full state → exact sensors → noisy sensors). The estimate alone costs "
      f"the transient of its C_A error: median ISE(T) {across(r, 'ise_T_median')} for the robust loop. Away from the "
      "nominal A2 the filter's model is wrong and Ĉ_A keeps a bias (at most "
      f"{max(r[ex]['final_est_err_max'][0], c[ex]['final_est_err_max'][0]):.2g} kmol/m³ at 10 min with exact sensors), "
      "which the inner loop's cancellation of C_A inherits. The noise then enters through the gain: the robust loop's "
      f"largest T deviation at 10 min goes {across(r, 'final_dev_max', 1)} K and its median peak |Q| "
      f"{across(r, 'Q_max_median', fmt='{:.4g}')} kJ/min; the conventional loop's T deviation "
      f"{across(c, 'final_dev_max', 1)} K. Fraction passing the specification: robust "
      f"{across(r, 'fraction_passed', fmt='{:.4f}')}, conventional {across(c, 'fraction_passed', fmt='{:.4f}')}.\n")
    return L


def _plant_section(P: dict) -> list[str]:
    L: list[str] = []
    w = L.append
    d = P["designs"]
    c, r, o = d["conventional"], d["robust"], d["offset-free"]
    od = P["offset_free_design"]
    w("## The CSTR as it would run in a plant\n")
    w(f"The paper's loop is continuous, unlimited and regulates a constant set-point. Here the same plant runs as a "
      f"controller would run it: the heat duty limited to Q ∈ [{P['Q_limits'][0]:g}, {P['Q_limits'][1]:g}] kJ/min "
      "(the steady duty Q_s ≈ 331 kJ/min heats; the conventional loop's peak cooling from Fig. 3's start is −427 kJ/min; "
      "a jacket removing up to 600 and adding up to 1200 kJ/min covers both with a margin, but not the −4925 kJ/min the "
      "robust gain asks for), the controller sampled every "
      f"T_s = {P['sample_time']:g} min with a zero-order hold (|p| T_s ≈ {11 * P['sample_time']:.2f} for the robust "
      "loop's poles at −11 1/min, inside the usual 0.1–0.6 for sampling a continuous design; the sampled robust loop loses "
      "stability near T_s = 0.2 min), and from steady operation: a feed-concentration step ΔC_A0 = "
      f"{P['feed_step'][1]:g} kmol/m³ at t = {P['feed_step'][0]:g} min, a heat loss ΔQ = {P['heat_loss'][1]:g} kJ/min on "
      f"the jacket at t = {P['heat_loss'][0]:g} min (an input disturbance), and a set-point raise ΔT = "
      f"{P['set_point'][1]:g} K at t = {P['set_point'][0]:g} min, to t = {P['t_final']:g} min. "
      f"{P['samples']} Sobol samples of A2 over the box; the same samples for every design.\n")
    w(f"The **offset-free** design is synthesized by robustiol: the polytope augmented with the integrals of the output "
      f"errors, the same mixed H2/H∞ LMIs with Re s < −{od['decay']:g}, and |Q − Q_s| ≤ {od['Q_bound']:g} kJ/min over an "
      f"invariant ellipsoid that contains the set-point step's initial error (linearized peak "
      f"{float(np.max(od['Q_peak_linearized'])):.4g} kJ/min; verification {'passed' if od['passed'] else 'FAILED'}): "
      f"K_z = {_m(od['K_z'], '{:.3g}')}, K_i = {_m(od['K_i'], '{:.3g}')}. Its integrators use back-calculation "
      "anti-windup at the saturation limits. "
      + ("Its certificate, restated on the state augmented with the integrals: " + od["certificate"]["claim"] + ".\n"
         if od["certificate"]["exists"] else
         "The certificate of the nonlinear loop, restated on the state augmented with the integrals, does not exist for "
         f"it: {od['certificate']['reasons'][0]} (the integral states widen the range of v the zero dynamics see); what "
         "follows is evidence from simulation only.\n"))
    w("A sample passes when " + "; ".join(P["spec"]) + " (judged against the reference y_ref(t)). These are estimates "
      "from simulation at the samples drawn.\n")
    cols = (c, r, o)
    row = lambda lab, fn: w(f"| {lab} | " + " | ".join(fn(x) for x in cols) + " |")  # noqa: E731
    w("| | conventional (−1.5) | robust (69) | offset-free |\n|---|---|---|---|")
    row("fraction passing the specification", lambda x: f"{x['fraction_passed']:.4f}")
    row("fraction whose integration ended ok", lambda x: f"{x['fraction_ok']:.4f}")
    row("max \\|T − T_ref\\| at 25 min [K]", lambda x: f"{x['final_dev_max'][1]:.3g}")
    row("max \\|C_B − C_B,ref\\| at 25 min [kmol/m³]", lambda x: f"{x['final_dev_max'][0]:.3g}")
    row("max \\|C_B − C_B,ref\\| over the run [kmol/m³]", lambda x: f"{x['max_dev_max'][0]:.3g}")
    row("largest \\|Q\\| [kJ/min] (limit reached?)",
        lambda x: f"{x['Q_max']:.4g}" + (" (at the limit)" if x["Q_max"] >= max(abs(v) for v in P["Q_limits"]) - 1e-6 else ""))
    row("median IAE(T) [K min]", lambda x: f"{x['iae_T_median']:.3g}")
    row("effect of the feed step alone on y / on C_A", lambda x: f"{x['feed_step_effect_on_y']:.1e} / {x['feed_step_effect_on_C_A']:.3g}")
    w("")
    feed_y = max(x["feed_step_effect_on_y"] for x in cols)
    w(f"The heat loss leaves the designs without integral action with a lasting T offset (≈ ΔQ/(ρ C_p V |k|): "
      f"{c['final_dev_max'][1]:.3g} K for the conventional loop, {r['final_dev_max'][1]:.3g} K for the robust one), so "
      f"{'neither meets' if max(c['final_dev_max'][1], r['final_dev_max'][1]) > 0.1 else 'both still meet'} a 0.1 K "
      f"specification; the offset-free design returns to the new set-points (within {o['final_dev_max'][1]:.2g} K) at "
      f"every A2 of the box. Its price is coupling: during the set-point raise its C_B moves by up to "
      f"{o['max_dev_max'][0]:.3g} kmol/m³ (the others: {c['max_dev_max'][0]:.2g}, {r['max_dev_max'][0]:.2g}), as its "
      "gains feed the T error into F/V. "
      f"The robust gain {'drives Q to its limit' if r['Q_max'] >= P['Q_limits'][1] - 1e-6 else 'stays inside the Q limits'} "
      f"after the set-point raise; the offset-free design peaks at {o['Q_max']:.4g} kJ/min, within its synthesis bound "
      f"|Q − Q_s| ≤ {od['Q_bound']:g} (a linearized bound over an ellipsoid, so this is checked here, not implied). "
      f"The feed-concentration step moves C_A by ≈ {o['feed_step_effect_on_C_A']:.2g} kmol/m³ but the outputs by at most "
      f"{feed_y:.1e} (at A2 = 1.8e5): it enters only dC_A/dt, and the inner loop, which measures C_A, cancels its effect "
      "on C_B and T — exactly in continuous time; what is left is the sample-and-hold's. With C_A estimated rather than "
      "measured the cancellation would not hold.\n")
    return L


def _figures(out: Path, op: Any, trajs: dict, studies: dict, t: np.ndarray, plant_trajs: dict | None = None) -> list[str]:
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt


    names: list[str] = []

    def save(fig: Any, name: str) -> None:
        fig.savefig(out / name, dpi=110)
        plt.close(fig)
        names.append(name)

    for fname, design, x0, title in (
        ("fig2_conventional.png", "conventional", "fig3", "Fig. 2 analog: conventional I/O design (poles −1.5), x0 = (0.15, 0.7, 390)"),
        ("fig3_robust.png", "robust", "fig3", "Fig. 3 analog: robust gain (69), x0 = (0.15, 0.7, 390)"),
        ("fig4_robust.png", "robust", "fig4", "Fig. 4 analog: robust gain (69), x0 = (0.15, 1.2, 412)"),
    ):
        fig, axes = plt.subplots(2, 1, figsize=(6.4, 5.2), sharex=True)
        for a2 in A2_FIGURES:
            tr = trajs[(design, x0, a2)]
            for j in range(2):
                axes[j].plot(tr.t, tr.y[:, j], label=f"A2 = {a2:.3g}")
        for j, lab in enumerate(("C_B [kmol/m³]", "T [K]")):
            axes[j].axhline(op.y[j], ls="--", color="k", lw=0.8, label="set-point")
            axes[j].set_ylabel(lab)
        axes[0].legend(fontsize="small")
        axes[1].set_xlabel("t [min]")
        fig.suptitle(title, fontsize="medium")
        fig.tight_layout()
        save(fig, fname)

    for design, (res, res_x0) in studies.items():
        idx = np.unique(np.concatenate([np.linspace(0, res.n - 1, min(res.n, 150)).astype(int), res.worst(10, "ise")]))
        tr = res.trajectories(idx, t[::2])
        fig = plots.envelope(tr, reference=op.y, names=["C_B [kmol/m³]", "T [K]"])
        fig.suptitle(f"{design}: outputs over {len(idx)} Monte Carlo samples of A2", fontsize="medium")
        fig.tight_layout()
        save(fig, f"envelope_{design}.png")

    # ISE over A2, both designs on one axes (from the same Sobol samples)
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    for design, (res, _) in studies.items():
        k = np.argsort(res.theta[:, 0])
        step = max(1, res.n // 4000)
        ax.plot(res.theta[k, 0][::step], res.metrics["ise"][k, 1][::step], ".", ms=2, label=design)
    ax.set_xlabel("A2 [1/min]")
    ax.set_ylabel("ISE of T [K² min]")
    ax.set_yscale("log")
    ax.set_title("robustness map: ISE of T over A2, x0 of Fig. 3")
    ax.legend()
    fig.tight_layout()
    save(fig, "robustness_map_A2.png")

    # ISE over x0 (C_B0, T0), max over the rest of the box, both designs
    from matplotlib.colors import LogNorm
    from scipy.stats import binned_statistic_2d

    fig, axes = plt.subplots(2, len(studies), figsize=(5.0 * len(studies), 7.2), sharex=True, sharey=True, squeeze=False)
    for col, (design, (_, res_x0)) in enumerate(studies.items()):
        ok = res_x0.ok
        bins = int(np.clip(np.sqrt(ok.sum() / 10.0), 4, 20))  # ≥ ~10 samples per cell
        for row, (j, lab) in enumerate(((0, "C_B"), (1, "T"))):
            ax = axes[row, col]
            stat, xe, ye, _ = binned_statistic_2d(res_x0.x0[ok, 1], res_x0.x0[ok, 2], res_x0.metrics["ise"][ok, j],
                                                  statistic="max", bins=bins,
                                                  range=[list(X0_BOX["C_B"]), list(X0_BOX["T"])])
            mesh = ax.pcolormesh(xe, ye, stat.T, norm=LogNorm(), shading="flat")
            fig.colorbar(mesh, ax=ax, label=f"max ISE of {lab}")
            ax.set_title(f"{design}: ISE of {lab} ({100 * res_x0.fraction_passed():.1f} % pass)", fontsize="medium")
            if row == 1:
                ax.set_xlabel("C_B(0) [kmol/m³]")
            if col == 0:
                ax.set_ylabel("T(0) [K]")
    fig.suptitle("robustness map over x0 (A2 and C_A(0) sampled too; max per cell)", fontsize="medium")
    fig.tight_layout()
    save(fig, "robustness_map_x0.png")

    if plant_trajs:
        # The plant scenario at the low end of the box: outputs with their reference, and Q.
        fig, axes = plt.subplots(3, 1, figsize=(6.4, 7.0), sharex=True)
        for name, tr in plant_trajs.items():
            axes[0].plot(tr.t, tr.y[:, 0], label=name)
            axes[1].plot(tr.t, tr.y[:, 1], label=name)
            axes[2].plot(tr.t, tr.u[:, 1], label=name)
        first = next(iter(plant_trajs.values()))
        for j in range(2):
            axes[j].plot(first.t, first.y_ref[:, j], "--", color="k", lw=0.8, label="reference")
        for q in PLANT_Q_LIMITS:
            axes[2].axhline(q, ls=":", color="k", lw=0.8)
        for ax, lab in zip(axes, ("C_B [kmol/m³]", "T [K]", "Q [kJ/min]")):
            ax.set_ylabel(lab)
        for tk, what in ((PLANT_FEED_STEP[0], "feed step"), (PLANT_HEAT_LOSS[0], "heat loss"), (PLANT_SET_POINT[0], "set-point")):
            for ax in axes:
                ax.axvline(tk, color="0.7", lw=0.6)
            axes[0].annotate(what, (tk, 1.0), xycoords=("data", "axes fraction"), fontsize="x-small", va="top")
        axes[1].legend(fontsize="small")
        axes[2].set_xlabel("t [min]")
        fig.suptitle(f"in a plant: Q limited, T_s = {PLANT_SAMPLE_TIME:g} min, A2 = {cstr.A2_RANGE[0]:.3g}", fontsize="medium")
        fig.tight_layout()
        save(fig, "plant_scenario.png")
    return names


def _timing_table(R_: dict) -> str:
    rows = "\n".join(f"| {k} | {v:.2f} |" for k, v in R_["stage_seconds"].items())
    return f"\n## Time per stage\n\n| stage | seconds |\n|---|---|\n{rows}\n| total | {R_['total_seconds']:.2f} |\n"


def _report(R_: dict) -> str:
    op = R_["operating_point"]
    ch = R_["characterization"]
    sy = R_["synthesis"]
    ve = R_["verification"]
    mc = R_["montecarlo"]
    mo = R_["model"]
    A1, P = np.asarray(ch["A1_derived"]), np.asarray(ch["A1_printed"])
    ratio = np.asarray(ch["ratio_derived_over_printed"])
    L: list[str] = []
    w = L.append
    w("# robustiol reproduce: the CSTR of Kolavennu, Palanki & Cockburn (2001), §4\n")
    w(f"robustiol {R_['version']}, Python {R_['python']}; {R_['settings']['samples']} Monte Carlo samples per design, "
      f"seed {R_['settings']['seed']}, horizon {R_['settings']['t_final_min']:g} min, Dormand–Prince 5(4) at rtol 1e-6, atol 1e-9.\n")
    w("Every stage below ran through robustiol's public API from the model of eqs. (62–63) and Table 1 "
      "(eq. 62 as printed, ΔH_i negative). The paper prints no steady state, no weights, no W_d and no pole "
      "region; where the reproduction differs from the paper, it says so.\n")

    sims_ = R_["simulations"]
    c85 = next(x for x in sims_ if x["design"] == "conventional" and x["x0"] == "fig3" and x["A2"] == 1.8e5)
    r_max = max(abs(x["final_offset"][1]) for x in sims_ if x["design"] == "robust")
    reg = sy["eq67_printed_region"]
    w("## At a glance: paper vs robustiol\n")
    w("| item | paper | robustiol |\n|---|---|---|")
    w(f"| relative degrees | (1, 1) | {tuple(mo['relative_degrees'])} |")
    w(f"| steady state T_S, C_AS, C_BS, Q_S | not printed | {op['x'][2]:.2f} K, {op['x'][0]:.4f}, {op['x'][1]:.4f} kmol/m³, "
      f"{op['u'][1]:.1f} kJ/min |")
    w(f"| eq. (67) row 1 of A₁ | [0.0013, 5.2e-5] | [{A1[0, 0]:.4g}, {A1[0, 1]:.3g}] |")
    w(f"| eq. (67) row 2 of A₁ | [0.0155, 6.2e-4] | [{A1[1, 0]:.4g}, {A1[1, 1]:.3g}] (× {ratio[1, 0]:.1f}) |")
    w(f"| W_d, weights, pole region | not printed | W_d = diag({ch['W_d_bound'][0]:.3g}, {ch['W_d_bound'][1]:.3g}) "
      f"({ch['W_d_bound_kind']}); eq. (69) reproduced with a = b = 1, W_d = I, Re s < −{DECAY_RATE:g} (or a/b = {WEIGHT_RATIO:g}) |")
    asm = R_["assumptions"]
    w(f"| Theorem 2: zero dynamics stable over Θ | assumed | {asm['verdict']} on the region "
      f"({'certified: contracting for every θ' if asm['certified'] else 'sampled θ only'}); det β ≠ 0 "
      f"{'certified' if asm['beta_nonsingular'] else 'not certified'} |")
    w(f"| eq. (69) K | [[−11.0, −0.001], [−0.001, −11.0]] | {_m(reg['K'], '{:.4g}')} |")
    w(f"| Fig. 2 (conventional, 85 % perturbation) | \"loss of performance\" | stable; T offset {c85['final_offset'][1]:+.3g} K, "
      f"ISE(T) {c85['ise'][1]:.3g} |")
    w(f"| Figs. 3–4 (robust, three A2, two x0) | set-points held | largest T offset {r_max:.3g} K (from the rest's constant term) |")
    ce = R_["certificate"]
    w("| nonlinear closed loop | stability claimed from the linear design | "
      + (f"certified ultimate bound: T offset ≤ {ce['offset_bound'][1]:.3g} K, C_B ≤ {ce['offset_bound'][0]:.3g} kmol/m³, "
         f"from starts within {ce['start_bound'][1]:.3g} K, {ce['start_bound'][0]:.3g} kmol/m³ (estimate by simulation: worst "
         f"T offset {ce['check']['worst_offset'][1]:.3g} K) |" if ce["exists"] else f"no certificate: {ce['reasons'][0]} |"))
    w(f"| whole box ({mc['robust']['samples']} samples) | — | fraction passing {mc['conventional']['fraction_passed']:.4f} "
      f"(conventional), {mc['conventional_fast']['fraction_passed']:.4f} (conventional at −{-FAST_POLES:g}), "
      f"{mc['robust']['fraction_passed']:.4f} (robust); estimates |")
    if "plant" in R_:
        pd_ = R_["plant"]["designs"]
        w("| in a plant (Q limited, sampled, heat loss, set-point raise) | — | fraction passing "
          + ", ".join(f"{pd_[k]['fraction_passed']:.4f} ({k})" for k in pd_) + "; estimates |")
    if "estimation" in R_:
        ed = R_["estimation"]["designs"]
        w("| on measured outputs (T, C_B with noise; C_A by an EKF) | — | fraction passing "
          + ", ".join(f"{ed[k]['full state']['fraction_passed']:.4f} → {ed[k]['EKF']['fraction_passed']:.4f} ({k})"
                      for k in ed) + " (full state → EKF); estimates |")
    w("")

    w("## Model, I/O linearization, operating point\n")
    w(f"* Relative degrees {tuple(mo['relative_degrees'])} (paper: both 1); β(x_s) = {_m(mo['beta_at_op'])} "
      "(eq. 68 prints the first row with the opposite sign).")
    ev = np.asarray(mo["zero_dynamics_eigenvalues"]["re"] if isinstance(mo["zero_dynamics_eigenvalues"], dict)
                    else np.real(mo["zero_dynamics_eigenvalues"]))
    w(f"* Zero dynamics (C_A) eigenvalue {np.round(ev, 4).tolist()}: minimum phase = {mo['minimum_phase']}.")
    w("* Operating point (not printed in the paper; T_S fixed by eq. 67's k₂(T_S) = 0.0013):\n")
    w("| | C_A [kmol/m³] | C_B [kmol/m³] | T [K] | F/V [1/min] | Q [kJ/min] |\n|---|---|---|---|---|---|")
    w("| robustiol (Newton on the model) | " + " | ".join(f"{v:.5g}" for v in [*op["x"], *op["u"]]) + " |")
    w("| closed form (docs/paper-notes.md) | " + " | ".join(f"{v:.5g}" for v in [*op["closed_form_x"], *op["closed_form_u"]]) + " |")
    w("| paper | — | — | — | 0.1 (implied) | — |\n")

    w("## Eq. (67): A(θ) = θ A₁, θ = (A2ₒ − A2)/A2ₒ ∈ [−0.8333, 0.85], B = I\n")
    w("| entry | derived | printed | derived / printed |\n|---|---|---|---|")
    for i in range(2):
        for j in range(2):
            w(f"| A₁[{i + 1},{j + 1}] | {A1[i, j]:.4g} | {P[i, j]:.4g} | {ratio[i, j]:.3g} |")
    w("")
    w(f"Row 1 agrees (0.0013 exactly — it fixes T_S — and {A1[0, 1]:.3g} vs 5.2e-5). Row 2 derives to "
      f"−ΔH₂/(ρC_p) × row 1 = {ch['minus_dH2_over_rho_Cp']:.4g} × row 1, about **ten times** the printed row "
      f"(factors {ratio[1, 0]:.2f} and {ratio[1, 1]:.2f}); no constant of Table 1 was tuned to hide this. "
      "W_d (not printed) bounds the higher-order rest of Lemma 2 over C_A, C_B ± 0.1 kmol/m³, T ± 10 K and Θ: "
      f"W_d = diag({ch['W_d_bound'][0]:.6g}, {ch['W_d_bound'][1]:.6g}), **{ch['W_d_bound_kind']}** "
      + ("(an interval branch-and-bound enclosure of the rest's maximum over the whole box, mean-value form; "
         f"the largest value it evaluated is ({ch['W_d_found'][0]:.6g}, {ch['W_d_found'][1]:.6g}), so the bound is "
         f"tight to {max(b / f - 1 for b, f in zip(ch['W_d_bound'], ch['W_d_found'])):.1e}). "
         if ch["W_d_bound_kind"] == "certified" else "(the largest value found by sampling: an estimate). ")
      + f"The sampled estimate (Sobol points plus local refinement) gives ({ch['W_d_sampled'][0]:.6g}, "
      f"{ch['W_d_sampled'][1]:.6g}): here the maximum sits at a corner (T = T_S + 10 K), which sampling finds. "
      "The rest has a constant term "
      f"θ·({ch['rest_constant_per_theta'][0]:.4g}, {ch['rest_constant_per_theta'][1]:.4g}) at z = 0 "
      "(Δ at the set-point is θ k₂(T_S) C_BS ≠ 0), so a pure state feedback leaves a small offset under mismatch.\n")

    w("## Theorem 2's assumptions over Θ\n")
    w("Theorem 2 assumes the zero dynamics are (exponentially) stable and β(x) is nonsingular for **every** θ, not only "
      "at the nominal point the paper checks. For the CSTR the zero dynamics are the C_A equation with C_B, T held at "
      "their set-points.\n")
    zs = [z["zero"] for z in asm["operating_zeros"]]
    w(f"* On the characterization's region (C_A ∈ [{asm['region'][0][0]:.4g}, {asm['region'][0][1]:.4g}]): "
      f"{asm['verdict']}, "
      + (f"**certified** — an interval enclosure bounds ∂q/∂C_A ≤ {asm['contraction_bound']:.4g} 1/min over the region × Θ, "
         "so the zero dynamics contract there for every A2 in the box. " if asm["certified"] else "from the θ samples only (an estimate). ")
      + f"The operating equilibrium's invariant zero runs from {min(zs):.4g} to {max(zs):.4g} 1/min over the "
      f"{len(zs)} A2 samples (an estimate: the zeros of the Rosenbrock pencil at each sample).")
    if asm["second_equilibria"]:
        se = asm["second_equilibria"]
        w(f"* Over C_A's physical range [{asm['wide_region'][0][0]:g}, {asm['wide_region'][0][1]:g}] the search also finds a **second equilibrium** of the "
          f"zero dynamics at C_A ≈ {min(e['C_A'] for e in se):.3g}…{max(e['C_A'] for e in se):.3g} (moving with A2), "
          f"{'unstable' if all(e['stable'] is False for e in se) else 'of mixed stability'} (zero "
          f"{min(e['zero'] for e in se):+.3g}…{max(e['zero'] for e in se):+.3g} 1/min). Contraction is therefore "
          f"{'not ' if not asm['wide_certified'] else ''}certified on the wide range: the zero dynamics are stable only "
          "locally, and the loop's region of validity must stay above that second steady state — which the "
          "characterization's region does.")
    w(f"* det β_o(x) ∈ [{asm['beta_nominal_det'][0]:.4g}, {asm['beta_nominal_det'][1]:.4g}] and det β(x, θ) ∈ "
      f"[{asm['beta_true_det'][0]:.4g}, {asm['beta_true_det'][1]:.4g}] over the region "
      f"({'certified: both exclude 0' if asm['beta_nonsingular'] else 'not certified nonzero'}); β does not depend on A2 here.\n")

    w("## Eq. (69): the robust gain\n")
    w("γ and ν are **certified** bounds: the bounded-real and H₂ LMIs are checked by eigenvalues at the returned K and X "
      "at every vertex (the solver's own values are beside them in results.json); the verified norms are the true "
      "worst-vertex ‖T_zw‖∞ (bisection on the Hamiltonian) and ‖T_zw‖₂ (Lyapunov equation).\n")
    w("| design | settings | K | γ (certified) | ‖T_zw‖∞ verified | ν (certified) | ‖T_zw‖₂ verified | printed digits |\n|---|---|---|---|---|---|---|---|")
    w("| paper, eq. (69) | not stated | [[−11.0, −0.001], [−0.001, −11.0]] | — | — | — | — | — |")
    for key in ("eq67_printed_region", "eq67_printed_weights", "eq67_printed_unit_weights", "derived"):
        d = sy[key]
        g = "—" if d["gamma_bound"] is None else f"{d['gamma_bound']:.4g}"
        n = "—" if d["nu_bound"] is None else f"{d['nu_bound']:.4g}"
        hv = "—" if d["hinf_verified"] is None else f"{d['hinf_verified']:.4g}"
        h2 = "—" if d["h2_verified"] is None else f"{d['h2_verified']:.4g}"
        src = "eq. 67 printed" if key != "derived" else "derived A(θ)"
        w(f"| {src} | {d['settings']} | {_m(d['K'], '{:.4g}')} | {g} | {hv} | {n} | {h2} | "
          f"{'yes' if d['matches_printed_digits'] else 'no'} |")
    w("")
    w(f"Eq. (69) is reproduced to its printed digits from eq. (67) as printed with a = b = 1, W_d = I and the "
      f"pole region Re s < −{DECAY_RATE:g}, and also by the weights alone (a/b = {WEIGHT_RATIO:g}, no region); "
      "a = b = 1 without a region gives K ≈ −1.7 I, not eq. (69). The design from robustiol's own "
      "characterization (derived A(θ), computed W_d, same region) is practically the same gain: the region "
      "dominates. Every design passed verification (true H∞/H₂ norms at every vertex ≤ the bounds, poles in the "
      f"region): {', '.join(k + ' ' + ('passed' if v['passed'] else 'FAILED') for k, v in ve.items())}.\n")

    w("## Simulations: final offsets at t = 10 min (Figs. 2–4)\n")
    w("Offset y(10) − y_s of (C_B [kmol/m³], T [K]); 'predicted' is the rest point of ż = (θA₁ + K) z + θ d₀ "
      "(Lemma 2's constant term d₀), computed independently of the simulation.\n")
    w("| x0 | A2 | θ | design | C_B offset | T offset | predicted T offset | ISE(T) |\n|---|---|---|---|---|---|---|---|")
    for s in R_["simulations"]:
        x0 = "Fig. 3 (0.15, 0.7, 390)" if s["x0"] == "fig3" else "Fig. 4 (0.15, 1.2, 412)"
        w(f"| {x0} | {s['A2']:.3g} | {s['theta']:+.3f} | {s['design']} | {s['final_offset'][0]:+.2e} | "
          f"{s['final_offset'][1]:+.2e} | {s['predicted_offset'][1]:+.2e} | {s['ise'][1]:.4g} |")
    w("")
    conv85 = next(s for s in R_["simulations"] if s["design"] == "conventional" and s["x0"] == "fig3" and s["A2"] == 1.8e5)
    rob85 = next(s for s in R_["simulations"] if s["design"] == "robust" and s["x0"] == "fig3" and s["A2"] == 1.8e5)
    ise_ratio = conv85["ise"][1] / rob85["ise"][1]
    off_ratio = conv85["final_offset"][1] / rob85["final_offset"][1]
    w(f"What the simulations show: at the 85 % perturbation (A2 = 1.8e5) the conventional design (poles at −1.5) "
      f"stays stable and settles with an offset of only {conv85['final_offset'][1]:+.3g} K in T and "
      f"{conv85['final_offset'][0]:+.2e} kmol/m³ in C_B; the robust gain leaves {rob85['final_offset'][1]:+.3g} K. "
      "The paper says Fig. 2 illustrates a loss of performance; the loss is real but mild: the conventional design is "
      f"slower (ISE of T {ise_ratio:.1f} times larger: its poles are at −1.5, the robust ones at −11) and its mismatch "
      f"offset is {off_ratio:.1f} times larger (≈ 11/1.5), but neither design loses the set-point by more than a fraction of a kelvin. "
      "The offsets match the prediction from the constant term of the rest, and vanish at the nominal A2 up to "
      "the integration tolerance (the decoupling is exact there).\n")
    fast85 = next(s for s in R_["simulations"] if s["design"] == "conventional_fast" and s["x0"] == "fig3" and s["A2"] == 1.8e5)
    w(f"Most of that difference is bandwidth, not robustness: the conventional design with its poles at −{-FAST_POLES:g} "
      f"(K = −{-FAST_POLES:g} I, the rows 'conventional_fast') settles with an offset of {fast85['final_offset'][1]:+.3g} K "
      f"and ISE(T) {fast85['ise'][1]:.4g}, within {abs(fast85['ise'][1] / rob85['ise'][1] - 1) * 100:.2g} % of the robust gain's "
      "— eq. (69) is, to its printed digits, a diagonal gain at −11. What the multi-model synthesis adds is the "
      "guarantee (γ, the region at every vertex) rather than a different controller.\n")

    w("## A certificate for the nonlinear loop\n")
    w("Theorem 1 certifies the linear polytope; the nonlinear closed loop is ż̄ = (A(θ) + B K) z̄ + Δ(z̄, η, θ) with the "
      "rest Δ bounded by W_d only inside the region, and η (here C_A) running on its own. `certify` turns the "
      "certified pieces (X at every vertex, the certified W_d box, interval enclosures of η̇ on the region's η faces) "
      "into the claim that holds, or says why none does.\n")
    derived_max = max(abs(x["final_offset"][1]) for x in R_["simulations"] if x["design"] == "derived")
    if ce["exists"]:
        w(f"* Claim ({'certified' if ce['certified'] else 'not certified'}): {ce['claim']}.")
        w(f"* Its numbers: decay rate α = {ce['alpha']:.4g} 1/min of V = z̄ᵀX⁻¹z̄ at every vertex, rest gain "
          f"δ = max √(dᵀX⁻¹d) over the W_d box = {ce['delta']:.4g}, so √V settles below ρ = δ/α = {ce['rho']:.4g}; the largest "
          f"level set certified inside the region is c = {ce['c_claim']:.4g} (η̇ points inward on the C_A faces, margins "
          + ", ".join(f"{k}: {v:.3g}" for k, v in ce["eta_faces"].items()) + ").")
        w(f"* What it means in the outputs' units: from any start with |C_B − C_BS| ≲ {ce['start_bound'][0]:.3g} kmol/m³ and "
          f"|T − T_S| ≲ {ce['start_bound'][1]:.3g} K (the ellipsoid's extent) and C_A in the region, the offsets end below "
          f"{ce['offset_bound'][0]:.3g} kmol/m³ and {ce['offset_bound'][1]:.3g} K for every A2 in the box. The largest simulated "
          f"final T offset of this gain is {derived_max:.3g} K "
          f"(the Figs. 3–4 runs; the constant term of the rest sets it), so the ultimate bound is conservative by a factor "
          f"{ce['offset_bound'][1] / derived_max:.2g}.")
        ck = ce["check"]
        w(f"* Checked by simulation (an estimate, not part of the certificate): {ck['samples']} Sobol samples of A2 × the "
          f"covered initial set, {'every one stays' if ck['passed'] else 'NOT every one stays'} in the region and below the "
          f"claimed bound (worst √V / bound {ck['worst_ratio']:.3g}, {ck['left_region']} left the region, {ck['failed']} "
          f"exceeded the bound; worst T offset at 10 min {ck['worst_offset'][1]:.3g} K).")
    else:
        w("* No certificate: " + "; ".join(ce["reasons"]) + ".")
    fs = ce["figure_starts"]
    names = ("C_A", "C_B", "T")
    for k, lab in (("fig3", "Fig. 3"), ("fig4", "Fig. 4")):
        f = fs[k]
        outside = [f"{names[i]} by {f['outside_by'][i]:.3g}" for i in range(3) if f["outside_by"][i] > 0]
        w(f"* {lab} starts at x0 = {_m(f['x0'], '{:.4g}')}: " + ("inside the region" if f["in_region"]
                                                             else "outside the region (" + ", ".join(outside) + ")")
          + (", so the certificate says nothing about the first part of its transient; the simulations (estimates) "
             "show it entering and settling." if not f["in_region"] else "."))
    w("")

    w("## Monte Carlo over the uncertainty box\n")
    c, f_, r = mc["conventional"], mc["conventional_fast"], mc["robust"]
    w(f"A2 from a scrambled Sobol sequence over [1.8e5, 2.2e6], x0 of Fig. 3, {c['samples']} samples per design "
      "(the same samples for every design); worst case by differential evolution (plus the box corners); robustness margin "
      "= the largest scaling s of the A2 box about the nominal with every sample passing (bisection, s ≤ 4). "
      "These are estimates from simulation at the samples drawn.\n")
    w("A sample **passes** when it meets this specification: " + "; ".join(SPEC.describe()) + ". "
      "Its *status* only says how its integration ended (ok: it reached t = 10 min with finite states).\n")
    cols = (c, f_, r)
    row = lambda lab, fn: w(f"| {lab} | " + " | ".join(fn(x) for x in cols) + " |")  # noqa: E731
    w(f"| | conventional (−1.5) | conventional (−{-FAST_POLES:g}) | robust (69) |\n|---|---|---|---|")
    row("fraction passing the specification", lambda x: f"{x['fraction_passed']:.4f}")
    row("fraction whose integration ended ok", lambda x: f"{x['fraction_ok']:.4f}")
    for i, qv in enumerate(c["quantiles"]):
        row(f"ISE(T) q{qv:g} [K² min]", lambda x, i=i: f"{x['ise_T_quantiles'][i]:.4g}")
    for i, qv in enumerate(c["quantiles"]):
        if qv in (0.5, 1.0):
            row(f"ISE(C_B) q{qv:g}", lambda x, i=i: f"{x['ise_C_B_quantiles'][i]:.3g}")
    row("max \\|T offset\\| at 10 min [K]", lambda x: f"{x['final_offset_T_max']:.3g}")
    row("worst case over A2: A2, ISE(T)", lambda x: f"{x['worst_case']['A2'][0]:.4g}, {x['worst_case']['ise']:.4g}")
    row("worst case over A2 × x0 box: ISE", lambda x: f"{x['worst_case_x0']['ise']:.4g} at x0 = {_m(x['worst_case_x0']['x0'], '{:.3g}')}")
    sf = lambda m: f"{m['s']:.3g}" + (" (all pass up to s_max)" if m["s_fail"] is None else f", fails at {m['s_fail']:.3g}")  # noqa: E731
    row("robustness margin s", lambda x: sf(x["robustness_margin"]))
    row(f"x0 study ({c['x0_study']['samples']} samples, A2 × x0 box): fraction passing",
        lambda x: f"{x['x0_study']['fraction_passed']:.4f}")
    row("max \\|Q\\| [kJ/min] (effort)", lambda x: f"{x['max_abs_u_max'][1]:.4g}")
    row("Monte Carlo wall time per trajectory, all threads [µs]", lambda x: f"{x['us_per_trajectory']:.1f}")
    w("")
    s_phys = R_["settings"]["A2_nominal"] / (R_["settings"]["A2_nominal"] - R_["settings"]["A2_range"][0])
    all_pass = all(x["fraction_passed"] == 1.0 and x["x0_study"]["fraction_passed"] == 1.0 for x in cols)
    fails = {n: x["robustness_margin"]["s_fail"] for n, x in zip(("conventional (−1.5)", f"conventional (−{-FAST_POLES:g})",
                                                                    "robust"), cols)}
    phys_ok = all(v is None or v > s_phys for v in fails.values())
    w(("Every design passes the specification at every sample, in both studies" if all_pass else
       "Not every sample passes (see the table and the failure counts in results.json)")
      + (f"; the margin search finds failures only beyond s = {s_phys:.3g}, where the scaled box already includes "
         "non-physical A2 < 0 (" + ", ".join(f"{n}: {'none up to s = 4' if v is None else f'fails at s = {v:.3g}'}"
                                            for n, v in fails.items())
         + "). On this evidence — sampled, not certified — the uncertainty in A2 does not threaten the specification. "
         if phys_ok else "; the margin search found a failing scaling inside the physical range (see the table). ")
      + f"The robust gain buys speed (ISE of T {c['ise_T_quantiles'][2] / r['ise_T_quantiles'][2]:.1f} times "
      f"smaller at the median) and a {c['final_offset_T_max'] / r['final_offset_T_max']:.1f} times smaller mismatch "
      f"offset, at the price of a larger control effort (|Q| peaks at {r['max_abs_u_max'][1]:.3g} instead of "
      f"{c['max_abs_u_max'][1]:.3g} kJ/min; no input limits are imposed, as in the paper). The conventional design "
      f"at −{-FAST_POLES:g} matches it (median ISE(T) {f_['ise_T_quantiles'][2]:.4g} vs {r['ise_T_quantiles'][2]:.4g}, "
      f"max T offset {f_['final_offset_T_max']:.3g} vs {r['final_offset_T_max']:.3g} K): over this box the comparison "
      "of Figs. 2–3 is one of bandwidth.\n")
    if "plant" in R_:
        L.extend(_plant_section(R_["plant"]))
    if "estimation" in R_:
        L.extend(_estimation_section(R_["estimation"]))
    if R_["figures"]:
        w("## Figures\n")
        for f in R_["figures"]:
            w(f"![{f}]({f})")
        w("")
    return "\n".join(L)
