//! Butcher tableaus as data (SciPy's `_ivp/rk.py` layout).
//!
//! A method with `S` stages has `c`, `a` (row `i` holds the `i` coefficients of stage `i`), `b`
//! (length `S`), an error estimator `e` of length `S + 1` (empty for fixed-step methods) and a
//! dense-output matrix `p` of `S + 1` rows. Row `S` of `e` and `p` weighs `k_S = f(t + h, y_new)`,
//! which every step evaluates: it is the next step's first stage (c₀ = 0), and for a
//! first-same-as-last pair like Dormand–Prince it is also a stage of the error estimate. The
//! continuous extension is `y(t + θh) = y + h Σ_j k_j Σ_q p[j][q] θ^(q+1)`.
//!
//! The integrator takes any number of stages. Adding a method means adding a table (and
//! listing it in [`ALL`]); `tests/integrators.rs` checks the invariants of every table (its
//! shapes, Σb = 1, row sums of `a` equal `c`, Σe = 0, the interpolant ends at `b`) and its
//! order conditions (trees up to order 5, Hairer, Nørsett & Wanner I, §II.2) for b, for
//! b̂ = b + e and for the continuous extension.
//!
//! | name | method | order (error estimate) | dense output |
//! | --- | --- | --- | --- |
//! | `dopri5` | Dormand–Prince 5(4), FSAL | 5 (4) | order 4 (Shampine) |
//! | `rk4` | classic Runge–Kutta, fixed step | 4 | cubic Hermite |
//! | `bs32` | Bogacki–Shampine 3(2), FSAL | 3 (2) | cubic Hermite |
//! | `tsit5` | Tsitouras 5(4), FSAL | 5 (4) | order 4 (Tsitouras) |

/// An explicit Runge–Kutta method.
#[derive(Debug, Clone, Copy)]
pub struct Tableau {
    /// Short name used by the Python API.
    pub name: &'static str,
    /// Where the coefficients come from.
    pub reference: &'static str,
    pub c: &'static [f64],
    pub a: &'static [&'static [f64]],
    pub b: &'static [f64],
    /// The error estimator b̂ − b over the `S + 1` evaluations (SciPy's `E`; only its norm is
    /// used, so the sign is a convention); empty for a fixed-step method.
    pub e: &'static [f64],
    /// Dense output, `S + 1` rows of coefficients of θ, θ², θ³, θ⁴.
    pub p: &'static [[f64; 4]],
    /// Order of the propagated solution.
    pub order: u32,
    /// Order of the embedded error estimate (step-size exponent −1/(error_order + 1)).
    pub error_order: u32,
}

impl Tableau {
    /// Number of stages S.
    pub fn stages(&self) -> usize {
        self.c.len()
    }
    /// Whether the method has an error estimator (and so adapts its step).
    pub fn adaptive(&self) -> bool {
        !self.e.is_empty()
    }
    /// Checks the shapes the integrator relies on: S ≥ 1 stages, c₀ = 0 (k₀ is f(t, y)), row
    /// `i` of `a` with `i` entries, `b` with S, `e` with 0 or S + 1 (and then an error order
    /// ≥ 1), `p` with S + 1 rows, every coefficient finite. Says what is wrong.
    pub fn check(&self) -> Result<(), String> {
        let s = self.stages();
        if s == 0 {
            return Err("no stages".into());
        }
        if self.c[0] != 0.0 {
            return Err(format!("c[0] must be 0 (the first stage is f(t, y)), got {}", self.c[0]));
        }
        if self.a.len() != s {
            return Err(format!("a has {} rows, expected S = {s}", self.a.len()));
        }
        if let Some(i) = (0..s).find(|&i| self.a[i].len() != i) {
            return Err(format!("row {i} of a has {} entries, expected {i}", self.a[i].len()));
        }
        if self.b.len() != s {
            return Err(format!("b has {} entries, expected S = {s}", self.b.len()));
        }
        if !self.e.is_empty() && self.e.len() != s + 1 {
            return Err(format!("e has {} entries, expected 0 or S + 1 = {}", self.e.len(), s + 1));
        }
        if self.adaptive() && self.error_order == 0 {
            return Err("an adaptive method needs error_order >= 1".into());
        }
        if self.p.len() != s + 1 {
            return Err(format!("p has {} rows, expected S + 1 = {}", self.p.len(), s + 1));
        }
        let all = self.c.iter().chain(self.a.iter().flat_map(|r| r.iter())).chain(self.b).chain(self.e);
        if !all.chain(self.p.iter().flatten()).all(|v| v.is_finite()) {
            return Err("a coefficient is not finite".into());
        }
        Ok(())
    }

    /// The dense-output weights of the `S + 1` evaluations at fraction `theta` of a step.
    pub fn dense_weights(&self, theta: f64, out: &mut [f64]) {
        let th = [theta, theta * theta, theta * theta * theta, theta * theta * theta * theta];
        for (w, row) in out.iter_mut().zip(self.p) {
            *w = row[0] * th[0] + row[1] * th[1] + row[2] * th[2] + row[3] * th[3];
        }
    }
}

/// Dormand & Prince (1980), "A family of embedded Runge–Kutta formulae", J. Comput. Appl. Math.
/// 6(1):19–26, the 5(4) pair of Table 2; continuous extension of Dormand & Prince (1986) /
/// Shampine (1986) as in Hairer, Nørsett & Wanner, *Solving ODEs I*, §II.6 (dopri5 `contd5`).
pub const DOPRI5: Tableau = Tableau {
    name: "dopri5",
    reference: "Dormand & Prince (1980) J. Comput. Appl. Math. 6:19-26; dense output: Hairer, Norsett & Wanner I, II.6",
    c: &[0.0, 1.0 / 5.0, 3.0 / 10.0, 4.0 / 5.0, 8.0 / 9.0, 1.0],
    a: &[
        &[],
        &[1.0 / 5.0],
        &[3.0 / 40.0, 9.0 / 40.0],
        &[44.0 / 45.0, -56.0 / 15.0, 32.0 / 9.0],
        &[19372.0 / 6561.0, -25360.0 / 2187.0, 64448.0 / 6561.0, -212.0 / 729.0],
        &[9017.0 / 3168.0, -355.0 / 33.0, 46732.0 / 5247.0, 49.0 / 176.0, -5103.0 / 18656.0],
    ],
    b: &[35.0 / 384.0, 0.0, 500.0 / 1113.0, 125.0 / 192.0, -2187.0 / 6784.0, 11.0 / 84.0],
    e: &[
        -71.0 / 57600.0,
        0.0,
        71.0 / 16695.0,
        -71.0 / 1920.0,
        17253.0 / 339200.0,
        -22.0 / 525.0,
        1.0 / 40.0,
    ],
    p: &[
        [1.0, -8048581381.0 / 2820520608.0, 8663915743.0 / 2820520608.0, -12715105075.0 / 11282082432.0],
        [0.0, 0.0, 0.0, 0.0],
        [0.0, 131558114200.0 / 32700410799.0, -68118460800.0 / 10900136933.0, 87487479700.0 / 32700410799.0],
        [0.0, -1754552775.0 / 470086768.0, 14199869525.0 / 1410260304.0, -10690763975.0 / 1880347072.0],
        [0.0, 127303824393.0 / 49829197408.0, -318862633887.0 / 49829197408.0, 701980252875.0 / 199316789632.0],
        [0.0, -282668133.0 / 205662961.0, 2019193451.0 / 616988883.0, -1453857185.0 / 822651844.0],
        [0.0, 40617522.0 / 29380423.0, -110615467.0 / 29380423.0, 69997945.0 / 29380423.0],
    ],
    order: 5,
    error_order: 4,
};

/// The classic fourth-order method of Kutta (1901), fixed step. Its dense output is the cubic
/// Hermite interpolant through (y, f(y)) and (y_new, f(y_new)), written in the same `p` form:
/// row j = b_j (3θ² − 2θ³) + [j = 0](θ − 2θ² + θ³), row S = θ³ − θ².
pub const RK4: Tableau = Tableau {
    name: "rk4",
    reference: "Kutta (1901) Z. Math. Phys. 46:435-453; Hairer, Norsett & Wanner I, Table II.1.2",
    c: &[0.0, 0.5, 0.5, 1.0],
    a: &[&[], &[0.5], &[0.0, 0.5], &[0.0, 0.0, 1.0]],
    b: &[1.0 / 6.0, 1.0 / 3.0, 1.0 / 3.0, 1.0 / 6.0],
    e: &[],
    p: &[
        [1.0, -1.5, 2.0 / 3.0, 0.0],
        [0.0, 1.0, -2.0 / 3.0, 0.0],
        [0.0, 1.0, -2.0 / 3.0, 0.0],
        [0.0, 0.5, -1.0 / 3.0, 0.0],
        [0.0, -1.0, 1.0, 0.0],
    ],
    order: 4,
    error_order: 0,
};

/// Bogacki & Shampine (1989), "A 3(2) pair of Runge–Kutta formulas", Appl. Math. Lett.
/// 2(4):321–325: third-order b, second-order b̂ over the four evaluations (first same as
/// last: k₃ = f(t + h, y_new)), as SciPy's `RK23`. Dense output: the cubic Hermite interpolant
/// through (y, f(y)) and (y_new, f(y_new)), SciPy's `RK23.P` (row j = b_j (3θ² − 2θ³) +
/// [j = 0](θ − 2θ² + θ³), row S = θ³ − θ²).
pub const BS32: Tableau = Tableau {
    name: "bs32",
    reference: "Bogacki & Shampine (1989) Appl. Math. Lett. 2(4):321-325; dense output: cubic Hermite (SciPy RK23)",
    c: &[0.0, 1.0 / 2.0, 3.0 / 4.0],
    a: &[&[], &[1.0 / 2.0], &[0.0, 3.0 / 4.0]],
    b: &[2.0 / 9.0, 1.0 / 3.0, 4.0 / 9.0],
    // b̂ − b with b̂ = (7/24, 1/4, 1/3, 1/8).
    e: &[5.0 / 72.0, -1.0 / 12.0, -1.0 / 9.0, 1.0 / 8.0],
    p: &[
        [1.0, -4.0 / 3.0, 5.0 / 9.0, 0.0],
        [0.0, 1.0, -2.0 / 3.0, 0.0],
        [0.0, 4.0 / 3.0, -8.0 / 9.0, 0.0],
        [0.0, -1.0, 1.0, 0.0],
    ],
    order: 3,
    error_order: 2,
};

/// Tsitouras (2011), "Runge–Kutta pairs of order 5(4) satisfying only the first column
/// simplifying assumption", Comput. Math. Appl. 62(2):770–775: the pair of its Table 1, first
/// same as last (b is the seventh row of the paper's a, k₆ = f(t + h, y_new)). The paper gives
/// the coefficients as decimals; these are the nearest doubles. Dense output: the paper's
/// fourth-order continuous extension b_i(θ), expanded in powers of θ (its factored form, e.g.
/// b₇(θ) = 2.5 θ² (θ − 1)(θ − 0.6), multiplied out in 50-digit arithmetic and rounded).
///
/// `tests/integrators.rs` checks in double precision the 17 order conditions of order 5 for
/// b, the 8 of order 4 for b̂ = b + e (and that b̂ is not of order 5), and the continuous
/// conditions Σ b_i(θ) Φ_t = θ^ρ(t)/γ(t) of order 4. In 50-digit arithmetic the same
/// conditions hold to within 6e-16 (at 33 points θ for the interpolant), and each value is the
/// double nearest to the 80-digit value of OrdinaryDiffEq.jl's `Tsit5` table.
pub const TSIT5: Tableau = Tableau {
    name: "tsit5",
    reference: "Tsitouras (2011) Comput. Math. Appl. 62(2):770-775, Table 1; dense output: its 4th-order continuous extension",
    c: &[0.0, 0.161, 0.327, 0.9, 0.9800255409045097, 1.0],
    a: &[
        &[],
        &[0.161],
        &[-0.008480655492356989, 0.335480655492357],
        &[2.8971530571054935, -6.359448489975075, 4.3622954328695815],
        &[5.325864828439257, -11.748883564062828, 7.4955393428898365, -0.09249506636175525],
        &[5.86145544294642, -12.92096931784711, 8.159367898576159, -0.071584973281401, -0.028269050394068383],
    ],
    b: &[0.09646076681806523, 0.01, 0.4798896504144996, 1.379008574103742, -3.290069515436081, 2.324710524099774],
    // b̂ − b; the paper's b̂₇ = 1/66.
    e: &[
        -0.0017800110522257714,
        -0.0008164344596567469,
        0.007880878010261995,
        -0.1447110071732629,
        0.5823571654525552,
        -0.45808210592918697,
        1.0 / 66.0,
    ],
    p: &[
        [1.0, -2.763706197274826, 2.9132554618219126, -1.0530884977290216],
        [0.0, 0.13169999999999998, -0.2234, 0.1017],
        [0.0, 3.9302962368947516, -5.941033872131505, 2.490627285651253],
        [0.0, -12.411077166933676, 30.33818863028232, -16.548102889244902],
        [0.0, 37.50931341651104, -88.1789048947664, 47.37952196281928],
        [0.0, -27.896526289197286, 65.09189467479366, -34.87065786149661],
        [0.0, 1.5, -4.0, 2.5],
    ],
    order: 5,
    error_order: 4,
};

/// Every tableau the engine knows, by name.
pub const ALL: [&Tableau; 4] = [&DOPRI5, &RK4, &BS32, &TSIT5];

/// Looks a tableau up by its name.
pub fn by_name(name: &str) -> Option<&'static Tableau> {
    ALL.iter().copied().find(|t| t.name == name)
}
