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
import time
import warnings
from pathlib import Path
from typing import Any, Callable

import numpy as np

from . import plots
from . import regions as R
from ._core import __version__
from .closed_loop import ClosedLoop
from .examples import cstr
from .iolin import io_linearize
from .montecarlo import montecarlo
from .operating_point import steady_state
from .polytope import UncertainLinearModel
from .robustness import robustness_margin, worst_case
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
#: What a Monte Carlo sample must do to pass: its integration ends ok and both outputs settle by
#: t = 10 min into max(2 % of their initial deviation, 0.001 kmol/m³ for C_B, 0.1 K for T) — a
#: band floor in each output's units, since C_B starts within 0.001 of its set-point (its 2 %
#: band alone would be 1.7e-5 kmol/m³, below the offset the paper's own design leaves).
SPEC = Specification(settle_abs=[1e-3, 0.1])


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
    if samples < 1:
        raise ValueError("samples must be at least 1")
    say = log or (lambda s: None)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    wall0 = time.perf_counter()
    timings: dict[str, float] = {}
    stages = 10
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
        "W_d_argmax": [{k: v for k, v in a.items()} for a in plant.W_d_argmax],
        "region": plant.region,
        "rest_constant_per_theta": rest0,
    }
    done("characterize", f"A_1 derived {_m(A1)} vs printed {_m(EQ67_PRINTED)} "
         f"(row 2 × {ratio[1, 0]:.2f}), W_d = diag({plant.W_d_bound[0]:.4g}, {plant.W_d_bound[1]:.4g})")

    # ---------------------------------------------------------------- 4. synthesize (Theorem 1)
    printed = UncertainLinearModel.from_affine(np.zeros((2, 2)), [EQ67_PRINTED], np.eye(2), theta_box=EQ67_THETA_BOX)
    d_region = synthesize(printed, objective="mixed", a=1.0, b=1.0, region=R.HalfPlane(DECAY_RATE))
    d_weights = synthesize(printed, objective="mixed", a=WEIGHT_RATIO, b=1.0)
    d_unit = synthesize(printed, objective="mixed", a=1.0, b=1.0)
    d_derived = synthesize(plant, objective="mixed", a=1.0, b=1.0, region=R.HalfPlane(DECAY_RATE))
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
                    "passed": bool(v.passed), "max_pole_real": max(float(np.max(vc.poles.real)) for vc in v.vertices)}
    R_["verification"] = ver
    vr = ver["eq67_printed_region"]
    done("verification", f"γ {vr['gamma_bound']:.4g} ≥ ‖·‖∞ {vr['hinf_verified']:.4g}, ν {vr['nu_bound']:.4g} ≥ ‖·‖₂ "
         f"{vr['h2_verified']:.4g}, poles Re ≤ {vr['max_pole_real']:.4g}: {'passed' if vr['passed'] else 'FAILED'}")

    # ---------------------------------------------------------------- 6. simulations (Figs. 2–4)
    robust = ClosedLoop(lin, op, cstr.K_ROBUST)
    designs = {
        "conventional": robust.with_gain(cstr.K_CONVENTIONAL),
        "robust": robust,
        "derived": robust.with_gain(d_derived.K),
    }
    gains = {"conventional": cstr.K_CONVENTIONAL, "robust": cstr.K_ROBUST, "derived": d_derived.K}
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

    # ---------------------------------------------------------------- 7. Monte Carlo
    mc: dict[str, Any] = {}
    studies: dict[str, Any] = {}
    n_x0 = max(samples // 4, 1)
    for name in ("conventional", "robust"):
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

    # ---------------------------------------------------------------- 9. figures
    figs: list[str] = []
    if figures:
        figs = _figures(out, op, trajs, studies, t)
    R_["figures"] = figs
    done("figures", f"{len(figs)} PNG files" if figures else "skipped")

    # ---------------------------------------------------------------- 10. report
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


def _figures(out: Path, op: Any, trajs: dict, studies: dict, t: np.ndarray) -> list[str]:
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

    fig, axes = plt.subplots(2, 2, figsize=(10.0, 7.2), sharex=True, sharey=True)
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
    w(f"| W_d, weights, pole region | not printed | W_d = diag({ch['W_d_bound'][0]:.3g}, {ch['W_d_bound'][1]:.3g}); "
      f"eq. (69) reproduced with a = b = 1, W_d = I, Re s < −{DECAY_RATE:g} (or a/b = {WEIGHT_RATIO:g}) |")
    w(f"| eq. (69) K | [[−11.0, −0.001], [−0.001, −11.0]] | {_m(reg['K'], '{:.4g}')} |")
    w(f"| Fig. 2 (conventional, 85 % perturbation) | \"loss of performance\" | stable; T offset {c85['final_offset'][1]:+.3g} K, "
      f"ISE(T) {c85['ise'][1]:.3g} |")
    w(f"| Figs. 3–4 (robust, three A2, two x0) | set-points held | largest T offset {r_max:.3g} K (from the rest's constant term) |")
    w(f"| whole box ({mc['robust']['samples']} samples) | — | fraction passing {mc['conventional']['fraction_passed']:.4f} "
      f"(conventional), {mc['robust']['fraction_passed']:.4f} (robust) |\n")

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
      f"W_d = diag({ch['W_d_bound'][0]:.4g}, {ch['W_d_bound'][1]:.4g}). The rest has a constant term "
      f"θ·({ch['rest_constant_per_theta'][0]:.4g}, {ch['rest_constant_per_theta'][1]:.4g}) at z = 0 "
      "(Δ at the set-point is θ k₂(T_S) C_BS ≠ 0), so a pure state feedback leaves a small offset under mismatch.\n")

    w("## Eq. (69): the robust gain\n")
    w("| design | settings | K | γ bound | ‖T_zw‖∞ verified | ν bound | ‖T_zw‖₂ verified | printed digits |\n|---|---|---|---|---|---|---|---|")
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

    w("## Monte Carlo over the uncertainty box\n")
    c, r = mc["conventional"], mc["robust"]
    w(f"A2 from a scrambled Sobol sequence over [1.8e5, 2.2e6], x0 of Fig. 3, {c['samples']} samples per design "
      "(the same samples for both); worst case by differential evolution (plus the box corners); robustness margin "
      "= the largest scaling s of the A2 box about the nominal with every sample passing (bisection, s ≤ 4). "
      "These are estimates from simulation at the samples drawn.\n")
    w("A sample **passes** when it meets this specification: " + "; ".join(SPEC.describe()) + ". "
      "Its *status* only says how its integration ended (ok: it reached t = 10 min with finite states).\n")
    w("| | conventional | robust (69) |\n|---|---|---|")
    w(f"| fraction passing the specification | {c['fraction_passed']:.4f} | {r['fraction_passed']:.4f} |")
    w(f"| fraction whose integration ended ok | {c['fraction_ok']:.4f} | {r['fraction_ok']:.4f} |")
    for i, qv in enumerate(c["quantiles"]):
        w(f"| ISE(T) q{qv:g} [K² min] | {c['ise_T_quantiles'][i]:.4g} | {r['ise_T_quantiles'][i]:.4g} |")
    for i, qv in enumerate(c["quantiles"]):
        if qv in (0.5, 1.0):
            w(f"| ISE(C_B) q{qv:g} | {c['ise_C_B_quantiles'][i]:.3g} | {r['ise_C_B_quantiles'][i]:.3g} |")
    w(f"| max \\|T offset\\| at 10 min [K] | {c['final_offset_T_max']:.3g} | {r['final_offset_T_max']:.3g} |")
    w(f"| worst case over A2: A2, ISE(T) | {c['worst_case']['A2'][0]:.4g}, {c['worst_case']['ise']:.4g} | "
      f"{r['worst_case']['A2'][0]:.4g}, {r['worst_case']['ise']:.4g} |")
    w(f"| worst case over A2 × x0 box: ISE | {c['worst_case_x0']['ise']:.4g} at x0 = {_m(c['worst_case_x0']['x0'], '{:.3g}')} | "
      f"{r['worst_case_x0']['ise']:.4g} at x0 = {_m(r['worst_case_x0']['x0'], '{:.3g}')} |")
    sf = lambda m: f"{m['s']:.3g}" + (" (all pass up to s_max)" if m["s_fail"] is None else f", fails at {m['s_fail']:.3g}")  # noqa: E731
    w(f"| robustness margin s | {sf(c['robustness_margin'])} | {sf(r['robustness_margin'])} |")
    w(f"| x0 study ({c['x0_study']['samples']} samples, A2 × x0 box): fraction passing | {c['x0_study']['fraction_passed']:.4f} | "
      f"{r['x0_study']['fraction_passed']:.4f} |")
    w(f"| max \\|Q\\| [kJ/min] (effort) | {c['max_abs_u_max'][1]:.4g} | {r['max_abs_u_max'][1]:.4g} |")
    w(f"| Monte Carlo wall time per trajectory, all threads [µs] | {c['us_per_trajectory']:.1f} | {r['us_per_trajectory']:.1f} |")
    w("")
    s_phys = R_["settings"]["A2_nominal"] / (R_["settings"]["A2_nominal"] - R_["settings"]["A2_range"][0])
    w(f"Both designs keep every sampled trajectory ok over the whole box, and the margin search finds no failure "
      f"(a scaling s > {s_phys:.3g} already includes non-physical A2 < 0): the uncertainty in A2 does not threaten "
      f"stability. The robust gain buys speed (ISE of T {c['ise_T_quantiles'][2] / r['ise_T_quantiles'][2]:.1f} times "
      f"smaller at the median) and a {c['final_offset_T_max'] / r['final_offset_T_max']:.1f} times smaller mismatch "
      f"offset, at the price of a larger control effort (|Q| peaks at {r['max_abs_u_max'][1]:.3g} instead of "
      f"{c['max_abs_u_max'][1]:.3g} kJ/min; no input limits are imposed, as in the paper).\n")
    if R_["figures"]:
        w("## Figures\n")
        for f in R_["figures"]:
            w(f"![{f}]({f})")
        w("")
    return "\n".join(L)
