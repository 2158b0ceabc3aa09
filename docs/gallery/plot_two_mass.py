"""
Two coupled masses with uncertain actuator gains
================================================

A second worked example, not the paper's: two carts on a line, each held by a spring (the
first one stiffening, a Duffing term) and a damper, coupled by a spring, each pushed by its
own actuator whose gain is uncertain, with a little cross-talk of actuator 1 onto cart 2:

.. math::

    \\ddot x_1 &= -k_1 x_1 - k_3 x_1^3 - c_1 \\dot x_1 + k_c (x_2 - x_1) + b_1 u_1, \\\\
    \\ddot x_2 &= -k_2 x_2 - c_2 \\dot x_2 - k_c (x_2 - x_1) + \\varepsilon b_1 u_1 + b_2 u_2,

with b₁ ∈ [0.7, 1.3], b₂ ∈ [0.8, 1.2] (nominal 1). Both outputs x₁, x₂ have relative degree 2
(Σr = n: no zero dynamics), and the uncertainty is in the input matrix, so the characteristic
matrix β depends on θ and Lemma 2's B(θ) = B_o + Γ(θ) is not the identity — the case the
paper's CSTR (Δ_β = 0) does not exercise. The model is written in sympy in
:func:`robustiol.examples.two_mass.model`; :func:`robustiol.examples.two_mass.run` runs the
same pipeline as this page.
"""

# %%
# The model, its operating point and its I/O linearization
# --------------------------------------------------------
import matplotlib.pyplot as plt
import numpy as np

from robustiol import ClosedLoop, characterize, compare, regions, synthesize
from robustiol.examples import two_mass

M = two_mass.model()
x1, v1, x2, v2 = M.states
op = M.steady_state(outputs={x1: two_mass.SET_POINT[0], x2: two_mass.SET_POINT[1]})
lin = M.io_linearize(op)
print("relative degrees:", lin.relative_degrees, " z =", [str(e) for e in lin.z_flat])
print("x_s =", np.round(op.x, 4), " u_s =", np.round(op.u, 4))

# %%
# Lemmas 1–2: B(θ) is not the identity
# ------------------------------------
# B(θ) = β(x_s, θ) β_o(x_s)⁻¹ on the velocity rows: four vertices, the corners of the box of
# (b₁, b₂). The bound W_d of the higher-order rest over the region × Θ is certified (interval
# branch and bound, the default ``bound="certified"``); it sits on the velocity rows, where the
# Duffing term and the cross-talk act.
region = {"x1": (op.x[0] - 0.3, op.x[0] + 0.3), "v1": (-0.5, 0.5),
          "x2": (op.x[2] - 0.3, op.x[2] + 0.3), "v2": (-0.5, 0.5)}
plant = characterize(lin, op, region=region)
for k, (A, B) in enumerate(plant.vertices):
    print(f"vertex {k}: B rows of the velocities =", np.round(B[[1, 3]], 3).tolist())
print(f"W_d = diag{tuple(np.round(np.diag(plant.W_d), 5).tolist())} ({plant.bound})")

# %%
# Synthesis with a composite pole region
# --------------------------------------
# Mixed H2/H∞ at the four vertices, the poles in the intersection of Re s < −1, a damping
# ratio ≥ 0.7 and the disk of radius 6 about −4 (eq. 46): the region's blocks stack.
design = synthesize(plant, objective="mixed",
                    region=regions.HalfPlane(1.0) & regions.ConicSector.from_damping_ratio(0.7) & regions.Disk(-4.0, 6.0))
print("K =", np.round(design.K, 3))
print(f"γ ≤ {design.gamma:.4g}, ν ≤ {design.nu:.4g} (certified), verification passed: {design.verification.passed}")
poles = np.concatenate([v.poles for v in design.verification.vertices])
fig, ax = plt.subplots(figsize=(5, 4), layout="constrained")
ax.plot(poles.real, poles.imag, "x")
ax.axvline(-1.0, color="0.6", ls="--")
ax.add_patch(plt.Circle((-4.0, 0.0), 6.0, fill=False, color="0.6", ls="--"))
ax.set(xlabel="Re s", ylabel="Im s", title="closed-loop poles at the four vertices", aspect="equal")

# %%
# The robust loop against the conventional one at the box's corners
# -----------------------------------------------------------------
# The conventional loop places every chain's poles at −1.5 on the nominal linearization; at
# the corners the actuator gains are off by up to 30 %.
robust = ClosedLoop(lin, op, design.K)
conventional = ClosedLoop.conventional(lin, op, -1.5, compiled=robust.compiled)
t = np.linspace(0.0, 15.0, 301)
fig, axes = plt.subplots(1, 2, figsize=(9, 3.5), sharey=True, layout="constrained")
for ax, (name, loop) in zip(axes, (("conventional", conventional), ("robust", robust))):
    for theta in ({"b1": 1.0, "b2": 1.0}, {"b1": 0.7, "b2": 0.8}, {"b1": 1.3, "b2": 1.2}):
        tr = loop.simulate(two_mass.X0, t, theta=theta)
        ax.plot(tr.t, tr.y[:, 0], label=f"x₁, b = ({theta['b1']}, {theta['b2']})")
        ax.plot(tr.t, tr.y[:, 1], ls="--", color=ax.lines[-1].get_color())
    ax.set(title=name, xlabel="t (s)")
axes[0].set_ylabel("x₁ (solid), x₂ (dashed) in m")
axes[0].legend(fontsize="small")

# %%
# Offset-free: the same LMIs with integral action
# -----------------------------------------------
# With B(θ) ≠ B_o a proportional outer gain leaves an offset wherever the actuator gains are
# off (a few centimetres at the corners above). ``integral=True`` augments the polytope with
# ξ̇ = y − y_s and designs v = K_z z̄ + K_i ξ with the same region at every augmented vertex.
offset_free = synthesize(plant, objective="mixed", integral=True,
                         region=regions.HalfPlane(1.0) & regions.ConicSector.from_damping_ratio(0.7) & regions.Disk(-4.0, 6.0))
print("K_i =", np.round(offset_free.K_i, 3), " verification passed:", offset_free.verification.passed)
integral = ClosedLoop(lin, op, offset_free)
tr = integral.simulate(two_mass.X0, t, theta={"b1": 0.7, "b2": 0.8})
print("offset-free at b = (0.7, 0.8): y(15) − y_s =", np.round(tr.y[-1] - op.y, 6))

# %%
# Monte Carlo over the box
# ------------------------
# 4096 Sobol samples of (b₁, b₂), the same for the three designs, judged by the default
# specification: the integration ends ok and every output has settled by t = 15 s into its
# band, 2 % of its initial deviation (1 cm for x₁, 4 mm for x₂). The proportional designs end
# ok on every sample but leave offsets beyond that band over most of the box; the offset-free
# one settles. All of these are estimates.
cmp = compare({"conventional": conventional, "robust": robust, "robust, offset-free": integral}, 4096,
              theta="sobol", x0=two_mass.X0, t_final=15.0, seed=0, progress=False)
for name, res in cmp.results.items():
    ise = res.metrics["ise"].sum(axis=1)
    print(f"{name}: {res.fraction_ok():.2%} ended ok, {res.fraction_passed():.2%} pass; "
          f"failures per criterion {res.verdict().counts()}; total ISE median {np.median(ise):.4g}, max {ise.max():.4g}")
cmp.plot("ise", log=True)
plt.show()
