"""
The paper's CSTR, from model to Monte Carlo evidence
====================================================

The example of Kolavennu, Palanki & Cockburn (2001), §4: a continuous stirred-tank reactor
A → B → C (van de Vusse kinetics without the side reaction) whose outputs are the
concentration of B and the temperature, manipulated by the dilution rate F/V and the heat
duty Q, with the pre-exponential factor A2 of the second reaction uncertain over
[1.8·10⁵, 2.2·10⁶] 1/min (eqs. 60–63, Table 1).

The same stages as ``python -m robustiol reproduce``, with fewer samples: the I/O
linearization, Lemmas 1–2, the robust gain of eq. (69) by synthesis, Figs. 2–4, a certificate
for the nonlinear loop, and a Monte Carlo study over the box.
"""

# %%
# The model and its I/O linearization
# -----------------------------------
# Relative degrees (1, 1), the characteristic matrix β (eq. 3) and α (eq. 8); the operating
# point from the set-point T = 378.73 K at F/V = 0.1 1/min (eq. 67 fixes T_S); one zero
# dynamics eigenvalue, stable (eq. 6).
import numpy as np
import matplotlib.pyplot as plt

from robustiol import (ClosedLoop, Specification, certify, characterize, check_certificate, compare, plots, regions,
                       synthesize)
from robustiol.examples import cstr

M = cstr.model()
C_A, C_B, T = M.states
op = M.steady_state(outputs={T: 378.73}, inputs={"F_V": 0.1})
lin = M.io_linearize(op)
print("relative degrees:", lin.relative_degrees)
print("x_s =", np.round(op.x, 4), " u_s =", np.round(op.u, 3))
print(lin.is_minimum_phase(op))

# %%
# What the uncertainty leaves behind (Lemmas 1–2)
# -----------------------------------------------
# The nominal inner loop u = β_o(x)⁻¹(v − α_o(x)) (eq. 21) leaves, in the true plant, the
# polytopic linear model ż = A(θ) z + B(θ) v + W_d d̃ with A(θ) = θ A_1, B = I (eq. 67) and
# the rest bounded by W_d over a region around x_s — a certified bound (interval branch and
# bound), not a sampled one.
x = op.x
plant = characterize(lin, op, region={"C_A": (x[0] - 0.1, x[0] + 0.1), "C_B": (x[1] - 0.1, x[1] + 0.1),
                                      "T": (x[2] - 10, x[2] + 10)})
print(plant.summary())

# %%
# The robust gain by synthesis (Theorem 1)
# ----------------------------------------
# Mixed H2/H∞ with a = b = 1, the closed-loop poles left of −11 (eq. 46) and the paper's H2
# channel on v: the result is eq. (69), K ≈ −11 I. γ and ν are certified by the returned
# (X, K) at both vertices; the verification recomputes the true norms and poles.
design = synthesize(plant, a=1.0, b=1.0, region=regions.HalfPlane(11.0), input_weights="outer")
print("K =", np.round(design.K, 3))
print(f"γ ≤ {design.gamma:.4g}, ν ≤ {design.nu:.4g}, verification passed: {design.verification.passed}")

# %%
# Figs. 2–4: the conventional and the robust loop under mismatch
# --------------------------------------------------------------
# The conventional design places the outer poles at −1.5 (eq. 68); the robust one is eq. (69).
# Under a mismatched A2 the conventional loop is slow to reject the perturbation, the robust
# one holds T within a few thousandths of a kelvin of the set-point.
robust = ClosedLoop(lin, op, design.K)
conventional = robust.with_gain(-1.5 * np.eye(2))
t = np.linspace(0.0, 10.0, 201)
fig, axes = plt.subplots(2, 2, figsize=(9, 6), sharex=True, layout="constrained")
for A2 in (1.8e5, 1.2e6, 2.2e6):
    for col, (name, loop) in enumerate((("conventional (68)", conventional), ("robust (69)", robust))):
        tr = loop.simulate(cstr.X0_FIG3, t, theta={"A2": A2})
        axes[0, col].plot(tr.t, tr.y[:, 0], label=f"A2 = {A2:.3g}")
        axes[1, col].plot(tr.t, tr.y[:, 1])
        axes[0, col].set_title(name)
        print(f"{name:18s} A2 = {A2:8.3g}: {tr.status}, T(10) − T_s = {tr.y[-1, 1] - op.y[1]:+.2e} K")
axes[0, 0].set_ylabel("C_B (mol/L)")
axes[1, 0].set_ylabel("T (K)")
for ax in axes[1]:
    ax.set_xlabel("t (min)")
axes[0, 0].legend()

# %%
# A certificate for the nonlinear loop
# ------------------------------------
# What the design guarantees for the nonlinear loop: decay at every vertex, the rest bounded
# over the W_d box, and the region's faces give an ultimate bound in an invariant ellipsoid
# (certified). Its check by simulation from the covered initial set is an estimate.
cert = certify(design)
print(cert.claim)
print("checked by simulation (estimate):", check_certificate(cert, robust, 1024, t_final=10.0).passed)

# %%
# Monte Carlo evidence over the box
# ---------------------------------
# 20,000 Sobol samples of A2, the same for both designs, from Fig. 3's start. A sample's
# status says how its integration ended; whether it *passed* is judged by a specification:
# here ``robustiol reproduce``'s — both outputs settled by t = 10 min into max(2 % of their
# initial deviation, 0.001 kmol/m³ for C_B, 0.1 K for T). C_B starts within 0.001 of its
# set-point, so its 2 % band alone would be smaller than the offset the paper's own design
# leaves under mismatch. Every number of a study is an estimate.
spec = Specification(settle_abs=[1e-3, 0.1])
cmp = compare({"conventional (68)": conventional, "robust (69)": robust}, 20_000, theta="sobol",
              x0=cstr.X0_FIG3, t_final=10.0, seed=0, spec=spec, progress=False)
for name, res in cmp.results.items():
    print(f"{name}: {res.fraction_passed():.2%} pass, statuses {res.status_counts()}, "
          f"failures per criterion {res.verdict().counts()}")
table = cmp.table()
print(table.filter(regex=r"^(ise\[1\]|final_dev\[1\]|settling_time\[1\]) q(0\.5|1)$").T)

# %%
# The ISE over the box (the temperature's dominates), the two designs' ISE distributions, and
# the robust loop's envelope over 200 samples spread evenly over A2: the C_B offset that A2's
# mismatch leaves, and T held at its set-point.
study = cmp.results["robust (69)"]
fig = plots.robustness_map(study, "ise")
fig.suptitle("robust (69): ISE over the box")
cmp.plot("ise", log=True)
# (Every 100th sample *by A2*: a stride through the Sobol sequence itself, such as samples 0, 100,
# 200, …, would cover only a quarter of the box — its indices share their two lowest bits.)
spread = study.trajectories(np.argsort(study.theta[:, 0])[::100], t)
plots.envelope(spread, reference=op.y, names=["C_B (kmol/m³)", "T (K)"])
plt.show()
