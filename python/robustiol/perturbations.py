"""Lemma 1 (paper §3, eqs. 9–22): the perturbations a nominal inner loop leaves in the true plant.

The nominal inner loop u = β_o(x)⁻¹(−α_o(x) + v) (eq. 21), built on θ_o, does not cancel the
true plant's nonlinearities. Writing f = f_o + δf, g = g_o + δg (eqs. 9–10), the normal-form
coordinates z = T(x) of the *nominal* model obey, exactly,

    ż = F z + B_o v + Δ(x, θ) + Γ(x, θ) v,                                   (eq. 22)
    Δ = L_δf T − L_δg T β_o⁻¹ α_o,     Γ = L_δg T β_o⁻¹,

whose rows are, on the chains, Δ_i^(j) = L_δf L_{f_o}^{i−1} h_j (eqs. 16, 24) and, on the last
row of each chain, Δ_B^(j) = Δ_{r_j}^(j) − Δ_β^(j) α_o with Δ_β = L_δg L_{f_o}^{r−1} h β_o⁻¹
(eqs. 18, 22, 25 — eq. 25 prints "+Δ_β α_o"; the derivation, and eq. 22, give the minus).
:func:`perturbations` returns these as sympy expressions (:class:`Perturbations`); Lemma 2
(:mod:`robustiol.uncertainty`) splits them into a polytope and a bounded rest.
"""

from __future__ import annotations

import sympy as sp

from ._symbolic import lie_derivative, tidy_matrix
from .iolin import IOLinearization

__all__ = ["Perturbations", "perturbations"]


class Perturbations:
    """The perturbations a nominal inner loop leaves behind (Lemma 1, eqs. 9–22).

    Every attribute is a sympy Matrix in the states, the physical uncertain parameters and
    the model's constants (symbolic, as in the model). Build with :func:`perturbations`.

    Attributes
    ----------
    delta_f : (n, 1) Matrix
        δf = f(x, θ) − f_o(x) (eq. 9).
    delta_g : (n, m) Matrix
        δg = g(x, θ) − g_o(x) (eq. 10).
    Delta : (r, 1) Matrix
        L_δf z_k for every normal-form coordinate z_k = L_{f_o}^{i−1} h_j: the Δ_i^(j) of
        eqs. 16–17, stacked like ``lin.z_flat``.
    Delta_alpha : (r − m, 1) Matrix
        The chain rows of ``Delta`` (i < r_j), eq. 24.
    Delta_r : (m, 1) Matrix
        The last rows Δ_{r_j}^(j) (eq. 17).
    Delta_beta1 : (m, m) Matrix
        L_δg L_{f_o}^{r_j−1} h_j (eq. 18).
    Delta_beta : (m, m) Matrix
        Δ_β = Δ_β1 β_o⁻¹ (eq. 22), the perturbation on the inputs v.
    Delta_B : (m, 1) Matrix
        Δ_{r_j}^(j) − Δ_β^(j) α_o (eqs. 22, 25; the printed eq. 25 has "+", the derivation "−").
    chain_input : (r − m, m) Matrix
        L_δg L_{f_o}^{i−1} h_j on the chain rows; zero when the relative degrees hold for
        every θ (Assumption 3, which Lemma 1 uses). When it is not, it is carried into Γ.
    drift : (r, 1) Matrix
        Δ(x, θ) = L_δf T − L_δg T β_o⁻¹ α_o: everything the loop leaves in ż besides F z + B_o v
        + Γ v (eq. 22 / 49).
    input : (r, m) Matrix
        Γ(x, θ) = L_δg T β_o⁻¹: the rows of Δ_β on the last row of each chain.
    Delta_eta : (n − r, 1) Matrix
        L_δf φ (eq. 14) for the complementary coordinates η = φ(x).
    Delta_eta_tilde : (n − r, m) Matrix
        L_δg φ (eq. 15).
    zero_dynamics : (n − r, 1) Matrix
        The perturbed zero dynamics: η̇ = L_f φ + L_g φ u* of the *true* plant under the
        nominal loop u* = β_o⁻¹(−α_o) that holds z (eq. 12 with v = 0), in x and θ.
    parameters : tuple of Symbol
        The uncertain parameters the expressions contain.
    """

    def __init__(self, lin: IOLinearization):
        M = lin.model
        self.lin = lin
        states = list(M.states)
        n, m, r = M.n, M.m, lin.r
        self.parameters = tuple(M.parameters)
        f, g = sp.Matrix(M.f), sp.Matrix(M.g)
        fo, go = sp.Matrix(M.f_nominal), sp.Matrix(M.g_nominal)
        self.delta_f = tidy_matrix(f - fo)
        self.delta_g = tidy_matrix(g - go)
        dF, dG = sp.Matrix(self.delta_f), sp.Matrix(self.delta_g)
        T = list(lin.z_flat)
        Delta = [lie_derivative(t, dF, states) for t in T]
        LdgT = sp.Matrix(r, m, lambda k, j: lie_derivative(T[k], dG[:, j], states))
        self.Delta = tidy_matrix(sp.Matrix(Delta))
        last: list[int] = []
        chain: list[int] = []
        k = 0
        for ri in lin.relative_degrees:
            chain.extend(range(k, k + ri - 1))
            last.append(k + ri - 1)
            k += ri
        self._last, self._chain = tuple(last), tuple(chain)
        self.Delta_alpha = sp.ImmutableMatrix([self.Delta[i] for i in chain]) if chain else sp.ImmutableMatrix(sp.zeros(0, 1))
        self.Delta_r = sp.ImmutableMatrix([self.Delta[i] for i in last])
        self.Delta_beta1 = tidy_matrix(LdgT[last, :])
        self.chain_input = tidy_matrix(LdgT[chain, :]) if chain else sp.ImmutableMatrix(sp.zeros(0, m))
        # Γ = L_δg T β_o⁻¹ (skipped when δg does not reach z: the common case).
        if all(e == 0 for e in LdgT):
            Gamma = sp.zeros(r, m)
        else:
            B = sp.Matrix(lin.beta)
            if m <= 3:
                Gamma = LdgT * B.adjugate(method="berkowitz") / B.det(method="berkowitz")
            else:
                Gamma = (B.T.LUsolve(LdgT.T)).T
        self.input = tidy_matrix(Gamma)
        alpha = sp.Matrix(lin.alpha)
        drift = sp.Matrix(Delta) - sp.Matrix(Gamma) * alpha
        self.drift = tidy_matrix(drift)
        self.Delta_beta = sp.ImmutableMatrix(self.input[last, :])
        self.Delta_B = sp.ImmutableMatrix([self.drift[i] for i in last])
        eta = list(lin.eta)
        if eta:
            self.Delta_eta = tidy_matrix(sp.Matrix([lie_derivative(e, dF, states) for e in eta]))
            self.Delta_eta_tilde = tidy_matrix(
                sp.Matrix(len(eta), m, lambda i, j: lie_derivative(eta[i], dG[:, j], states))
            )
            ustar = lin.solve_beta(-alpha)
            field_true = f + g * ustar
            self.zero_dynamics = sp.ImmutableMatrix([lie_derivative(e, field_true, states) for e in eta])
        else:
            self.Delta_eta = sp.ImmutableMatrix(sp.zeros(0, 1))
            self.Delta_eta_tilde = sp.ImmutableMatrix(sp.zeros(0, m))
            self.zero_dynamics = sp.ImmutableMatrix(sp.zeros(0, 1))
        self.n, self.m, self.r = n, m, r

    def equations(self) -> str:
        """The transformed z-subsystem under the nominal loop, eq. (22), one line per row."""
        lines = []
        z = list(self.lin.z_flat)
        k = 0
        for j, ri in enumerate(self.lin.relative_degrees):
            for i in range(ri):
                lhs = f"d/dt[{z[k]}]"
                if i < ri - 1:
                    rhs = f"{z[k + 1]} + ({self.drift[k]})"
                else:
                    inp = " + ".join(
                        f"({self.input[k, l]})*v{l + 1}" for l in range(self.m) if self.input[k, l] != 0
                    )
                    rhs = f"v{j + 1} + ({self.drift[k]})" + (f" + {inp}" if inp else "")
                lines.append(f"{lhs} = {rhs}")
                k += 1
        return "\n".join(lines)

    def __repr__(self) -> str:
        name = f" of {self.lin.model.name!r}" if self.lin.model.name else ""
        nz = sum(1 for e in self.drift if e != 0)
        ni = sum(1 for e in self.input if e != 0)
        return (
            f"Perturbations{name}(parameters={[s.name for s in self.parameters]}, r={self.r}, "
            f"nonzero drift rows={nz}, nonzero input entries={ni})"
        )


def perturbations(lin: IOLinearization) -> Perturbations:
    """Lemma 1: the perturbations Δ of eqs. 12–22 that the nominal inner loop of ``lin``
    leaves in the true plant, as sympy expressions (see :class:`Perturbations`)."""
    return Perturbations(lin)
