"""Peer comparison: the CSTR benchmark case through robustiol's public API, SciPy and numba.

The case (``docs/benchmarks.md``): the paper's CSTR with inner loop + gain (69), A2 uniform
over [1.8e5, 2.2e6], x0 = (0.15, 0.7, 390), t in [0, 10] min, Dormand–Prince 5(4) at rtol 1e-6,
atol 1e-9, ISE carried as an extra state. Every implementation integrates the same samples
and the script checks that they agree — the ISE of every sample within one tolerance unit
(atol + rtol·|ISE|) of robustiol's, else it stops with an error — before it prints µs per
trajectory and the ratios::

    python benches/compare.py [--samples 20000] [--scipy-samples 200] [--threads 1]

numba is optional (``pip install '.[bench]'``); without it that row is skipped.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.integrate import solve_ivp

from robustiol.examples import cstr

C = cstr.TABLE_1
SS = cstr.steady_state()
K = cstr.K_ROBUST
T_FINAL = 10.0
RTOL, ATOL = 1e-6, 1e-9


def rhs_numpy(t: float, s: np.ndarray, a2: float) -> np.ndarray:
    """The closed loop with ISE, written directly (paper eqs. 21, 62, 69)."""
    CA, CB, T = s[0], s[1], s[2]
    R, rcp = C["R"], C["rho"] * C["Cp"]
    k1 = C["A1"] * np.exp(-C["E1"] / (R * T))
    e2 = np.exp(-C["E2"] / (R * T))
    k3 = C["A3"] * np.exp(-C["E3"] / (R * T))
    hs = C["heat_sign"]

    def f(a: float) -> np.ndarray:
        k2 = a * e2
        return np.array([
            -k1 * CA - k3 * CA**2,
            k1 * CA - k2 * CB,
            hs * (C["dH1"] * k1 * CA + C["dH2"] * k2 * CB + C["dH3"] * k3 * CA**2) / rcp,
        ])

    f_nom, f_true = f(cstr.A2_NOMINAL), f(a2)
    g = np.array([[C["CA0"] - CA, 0.0], [-CB, 0.0], [(C["T0"] - T) / rcp, 1.0 / (C["V"] * rcp)]])
    y = np.array([CB, T])
    v = K @ (y - SS.y)
    u = np.linalg.solve(g[1:], v - f_nom[1:])
    e = y - SS.y
    return np.concatenate([f_true + g @ u, e * e])


def run_scipy(a2: np.ndarray) -> tuple[np.ndarray, float]:
    ise = np.empty((a2.size, 2))
    t0 = time.perf_counter()
    for i, a in enumerate(a2):
        sol = solve_ivp(rhs_numpy, (0.0, T_FINAL), np.r_[cstr.X0_FIG3, 0.0, 0.0], args=(a,), method="RK45", rtol=RTOL, atol=ATOL)
        ise[i] = sol.y[3:, -1]
    return ise, time.perf_counter() - t0


def numba_sweep():  # type: ignore[no-untyped-def]
    """A numba-compiled Dormand–Prince loop with the RHS coded by hand (the numba row of docs/benchmarks.md)."""
    import numba

    consts = np.array([C[k] for k in ("A1", "E1", "A3", "E3", "E2", "R", "rho", "Cp", "V", "T0", "CA0", "dH1", "dH2", "dH3", "heat_sign")])
    kk = K.copy()
    yref = SS.y.copy()
    x0 = cstr.X0_FIG3.copy()
    a2n = cstr.A2_NOMINAL

    @numba.njit(cache=False, fastmath=False)
    def rhs(y, p, out):  # type: ignore[no-untyped-def]
        a2 = p[0]
        A1, E1, A3, E3, E2, R, rho, Cp, V, T0, CA0, dH1, dH2, dH3, hs = consts
        CA, CB, T = y[0], y[1], y[2]
        rcp = rho * Cp
        k1 = A1 * np.exp(-E1 / (R * T))
        e2 = np.exp(-E2 / (R * T))
        k3 = A3 * np.exp(-E3 / (R * T))
        k2n, k2 = a2n * e2, a2 * e2
        fn2 = k1 * CA - k2n * CB
        fn3 = hs * (dH1 * k1 * CA + dH2 * k2n * CB + dH3 * k3 * CA * CA) / rcp
        e1, e2_ = CB - yref[0], T - yref[1]
        v1 = kk[0, 0] * e1 + kk[0, 1] * e2_
        v2 = kk[1, 0] * e1 + kk[1, 1] * e2_
        b11, b12, b21, b22 = -CB, 0.0, (T0 - T) / rcp, 1.0 / (V * rcp)
        r1, r2 = v1 - fn2, v2 - fn3
        det = b11 * b22 - b12 * b21
        u1 = (r1 * b22 - b12 * r2) / det
        u2 = (b11 * r2 - b21 * r1) / det
        out[0] = -k1 * CA - k3 * CA * CA + (CA0 - CA) * u1
        out[1] = k1 * CA - k2 * CB - CB * u1
        out[2] = hs * (dH1 * k1 * CA + dH2 * k2 * CB + dH3 * k3 * CA * CA) / rcp + (T0 - T) / rcp * u1 + u2 / (V * rcp)
        out[3] = e1 * e1
        out[4] = e2_ * e2_

    return numba_dopri(rhs, x0, 2, T_FINAL)


def numba_dopri(rhs, x0: np.ndarray, n_quad: int, t_final: float):  # type: ignore[no-untyped-def]
    """``solve(params) -> (quadratures (n, n_quad), nfev (n,))``: Dormand–Prince 5(4) at RTOL/ATOL
    with Hairer's starting step and the engine's step control, compiled by numba around
    ``rhs(y, p, out)`` (an ``@njit`` function of the state with its ``n_quad`` quadratures
    appended and one sample's parameters ``p``), from ``x0`` over [0, ``t_final``]."""
    import numba

    from robustiol import _core

    tab = _core.tableau("dopri5")
    A = np.zeros((7, 7))
    for i, row in enumerate(tab["a"]):
        A[i, : len(row)] = row
    B = np.array(tab["b"] + [0.0])
    E = np.array(tab["e"])
    nx = len(x0)
    T_FINAL = t_final

    @numba.njit(cache=False)
    def solve(params):  # type: ignore[no-untyped-def]
        n = params.shape[0]
        res = np.empty((n, n_quad))
        nf = np.empty(n)
        dim = nx + n_quad
        Kst = np.empty((7, dim))
        y = np.empty(dim)
        yn = np.empty(dim)
        ys = np.empty(dim)
        f1 = np.empty(dim)
        for s in range(n):
            p = params[s]
            y[:nx] = x0
            y[nx:] = 0.0
            t = 0.0
            rhs(y, p, Kst[0])
            nfev = 1
            # Hairer's starting step.
            d0 = 0.0
            d1 = 0.0
            for i in range(dim):
                sc = ATOL + abs(y[i]) * RTOL
                d0 += (y[i] / sc) ** 2
                d1 += (Kst[0, i] / sc) ** 2
            d0, d1 = np.sqrt(d0 / dim), np.sqrt(d1 / dim)
            h0 = 1e-6 if (d0 < 1e-5 or d1 < 1e-5) else 0.01 * d0 / d1
            for i in range(dim):
                ys[i] = y[i] + h0 * Kst[0, i]
            rhs(ys, p, f1)
            nfev += 1
            d2 = 0.0
            for i in range(dim):
                sc = ATOL + abs(y[i]) * RTOL
                d2 += ((f1[i] - Kst[0, i]) / sc) ** 2
            d2 = np.sqrt(d2 / dim) / h0
            if d1 <= 1e-15 and d2 <= 1e-15:
                h1 = max(1e-6, h0 * 1e-3)
            else:
                h1 = (0.01 / max(d1, d2)) ** 0.2
            h = min(100 * h0, h1)
            rejected_last = False
            while t < T_FINAL:
                last = False
                if h >= T_FINAL - t:
                    h = T_FINAL - t
                    last = True
                for st in range(1, 7):
                    for i in range(dim):
                        acc = 0.0
                        for j in range(st):
                            acc += A[st, j] * Kst[j, i]
                        ys[i] = y[i] + h * acc
                    if st < 6:
                        rhs(ys, p, Kst[st])
                for i in range(dim):
                    acc = 0.0
                    for j in range(6):
                        acc += B[j] * Kst[j, i]
                    yn[i] = y[i] + h * acc
                rhs(yn, p, Kst[6])
                nfev += 6
                err = 0.0
                for i in range(dim):
                    e = 0.0
                    for j in range(7):
                        e += E[j] * Kst[j, i]
                    sc = ATOL + RTOL * max(abs(y[i]), abs(yn[i]))
                    err += (h * e / sc) ** 2
                err = np.sqrt(err / dim)
                if err < 1.0:
                    fac = 10.0 if err == 0.0 else min(10.0, 0.9 * err**-0.2)
                    if rejected_last:
                        fac = min(1.0, fac)
                    t = T_FINAL if last else t + h
                    y[:] = yn
                    Kst[0] = Kst[6]
                    h *= fac
                    rejected_last = False
                else:
                    h *= max(0.2, 0.9 * err**-0.2)
                    rejected_last = True
            res[s] = y[nx:]
            nf[s] = nfev
        return res, nf

    return solve


def _agree(name: str, err: float) -> None:
    """The same method at the same tolerances: the ISEs must agree to one tolerance unit (they
    differ by ~1e-7 units in practice: the same steps, rounding apart)."""
    if not err <= 1.0:
        raise SystemExit(f"robustiol and {name} disagree: ISE differs by {err:.3g} tolerance units (> 1)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--samples", type=int, default=20_000)
    ap.add_argument("--scipy-samples", type=int, default=200)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    a2 = rng.uniform(*cstr.A2_RANGE, size=args.samples)

    sim = cstr.simulator(cstr.K_ROBUST, quadratures=["ise"])
    sim.sweep(a2[:64].reshape(-1, 1), cstr.X0_FIG3, T_FINAL, threads=args.threads)  # warm up
    t0 = time.perf_counter()
    res = sim.sweep(a2.reshape(-1, 1), cstr.X0_FIG3, T_FINAL, threads=args.threads)
    t_engine = time.perf_counter() - t0
    assert (res.status == 0).all(), res.status_counts()
    us_engine = 1e6 * t_engine / args.samples
    rows = [("robustiol (public API, sweep)", us_engine, res.metrics["nfev"].mean())]

    ns = min(args.scipy_samples, args.samples)
    ise_sp, t_sp = run_scipy(a2[:ns])
    err = np.max(np.abs(ise_sp - res.metrics["ise"][:ns]) / (ATOL + RTOL * np.abs(ise_sp)))
    rows.append(("SciPy solve_ivp RK45, per trajectory", 1e6 * t_sp / ns, float("nan")))
    print(f"ISE: robustiol vs SciPy, max difference {err:.2g} tolerance units over {ns} samples")
    _agree("SciPy", err)

    try:
        solve = numba_sweep()
    except ImportError:
        print("numba not installed: skipping its row (pip install '.[bench]')")
    else:
        solve(a2[:8].reshape(-1, 1))  # compile
        t0 = time.perf_counter()
        ise_nb, nf_nb = solve(a2.reshape(-1, 1))
        t_nb = time.perf_counter() - t0
        err = np.max(np.abs(ise_nb - res.metrics["ise"]) / (ATOL + RTOL * np.abs(ise_nb)))
        print(f"ISE: robustiol vs numba, max difference {err:.2g} tolerance units over {args.samples} samples")
        _agree("numba", err)
        rows.append(("numba @njit Dormand-Prince loop", 1e6 * t_nb / args.samples, nf_nb.mean()))

    print(f"\nCSTR benchmark case, {args.samples} samples, threads={args.threads}")
    print(f"{'implementation':40s} {'µs/trajectory':>14s} {'vs robustiol':>13s} {'RHS evals':>10s}")
    for name, us, nf in rows:
        print(f"{name:40s} {us:14.2f} {us / us_engine:12.2f}x {nf:10.1f}")


if __name__ == "__main__":
    main()
