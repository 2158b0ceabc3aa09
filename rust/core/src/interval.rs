//! Rigorous interval evaluation of tape programs.
//!
//! An [`Interval`] `[lo, hi]` stands for a set of real numbers; an operation on intervals
//! returns an interval that contains every value the operation takes on its arguments
//! (an *enclosure*). [`Program::eval_interval`] evaluates a whole program this way, so its
//! outputs enclose the range of each output over a box of inputs. The enclosures contain
//! both the mathematically exact values of the tape (with its `f64` constants) and the values
//! the engine's own point evaluation ([`Program::eval_point`], [`Program::eval`]) computes,
//! which uses the polynomial `exp`/`ln` of [`crate::math`] and binary powering for `powi`
//! (property-tested in `tests/interval.rs`).
//!
//! # Rounding
//!
//! * `+ − × ÷ √` are correctly rounded in IEEE 754 (round to nearest: error ≤ ½ ulp). Each
//!   endpoint is computed in round-to-nearest and moved one representable number outward
//!   (`next_down` / `next_up`), which is a rigorous directed rounding. Round to nearest is
//!   monotone, so the engine's results also stay inside.
//! * `powi`: the engine's binary powering (`math::powi`) at the endpoints, which is monotone in
//!   |x| (a fixed sequence of correctly rounded products), widened by its rigorous error bound
//!   (relative (|n| − 1)·2⁻⁵³, see `tests/math.rs`): relative |n|·2⁻⁵² plus 128·2⁻¹⁰⁷⁴ for
//!   gradual underflow. Negative exponents take the outward-rounded reciprocal.
//! * `exp ln sin cos tan tanh pow` come from std's libm at the endpoints (critical points
//!   handled separately). **Assumption**: libm's results are within 1 ulp of the exact value
//!   (2 ulp for `tanh`; glibc documents ≤ 1–2 ulp for these on x86-64), and the engine's
//!   `math::exp`/`math::ln` within 2 ulp of libm (tested on 10⁶ points in `tests/math.rs`;
//!   at the endpoints both are computed and the farther one is taken), its `math::sin`/
//!   `math::cos` (what the tape evaluates) within 1 ulp of libm (same tests: an interior value
//!   is then within 1 + 1 + 1 ulp of the endpoint's libm value), its `math::tan` and
//!   `math::pow` within 2 ulp of libm (1 + 2 + 1). A value at an interior point can therefore
//!   be up to 4 ulp beyond the endpoint's libm value, so every endpoint value v is widened by
//!   [`ELEM_REL`]·|v| + [`ELEM_ABS`] (4¼ ulp relative to the bottom of v's binade, plus 8
//!   subnormal units for underflow). `math::tanh` is within 2 ulp of libm, whose own `tanh`
//!   may be 2 ulp off (2 + 2 + 2): its endpoints are widened by [`TANH_REL`] (6¼ ulp) instead.
//!   All are then clipped to the
//!   function's mathematical range (`exp ≥ 0`, `|sin|, |cos|, |tanh| ≤ 1`, `√ ≥ 0`, even powers
//!   and `pow(x > 0, y)` ≥ 0).
//! * `sin`, `cos`, `tan`: the multiples kπ/2 inside the interval are located with the
//!   rigorous enclosure `[next_down(π/2), next_up(π/2)]` of π/2 and outward-rounded division,
//!   so an extremum (or a pole of `tan`) that might lie inside is counted as inside. Beyond
//!   |x|/(π/2) ≥ 2⁵² a non-degenerate interval gets `[−1, 1]` (or, for `tan`, is undefined).
//!
//! # Undefined values
//!
//! Division by an interval containing 0, `√` of an interval reaching below 0, `ln` of one
//! reaching 0 or below, `pow(x, y)` unless x > 0 (or x ≥ 0 with y > 0), a negative integer
//! power of an interval containing 0, `tan` over a possible pole, and any NaN make the result
//! *possibly undefined*: the operation returns `None`, the register becomes [`Interval::ENTIRE`]
//! and is flagged, and everything computed from it is flagged too. The flags of the outputs
//! tell "unbounded because possibly undefined" from an honest (if infinite) bound: an
//! unflagged output is a real enclosure even when an endpoint is infinite (overflow).
//!
//! Endpoints may be infinite (`[1e308, ∞]` after an overflow), but an interval always holds
//! real numbers: `lo ≤ hi`, neither is NaN, `lo < +∞` and `hi > −∞`.

use crate::error::{Error, Result};
use crate::math;
use crate::tape::{Arity, Instr, Op, Program};

/// Relative widening of an elementary function's endpoint values (4¼ · 2⁻⁵², see the module
/// documentation).
pub const ELEM_REL: f64 = 4.25 * f64::EPSILON;
/// Relative widening of `tanh`'s endpoint values (6¼ · 2⁻⁵², see the module documentation).
pub const TANH_REL: f64 = 6.25 * f64::EPSILON;
/// Absolute widening of an elementary function's endpoint values: 8 · 2⁻¹⁰⁷⁴ (underflow).
pub const ELEM_ABS: f64 = 8.0 * TINY;
/// The smallest positive subnormal, 2⁻¹⁰⁷⁴.
const TINY: f64 = f64::from_bits(1);
/// 2⁵²: beyond this |x|/(π/2), the position of x in its period is not resolved.
const TWO_52: f64 = 4_503_599_627_370_496.0;

/// A closed interval `[lo, hi]` of real numbers (see the module documentation for the
/// invariants). The fields are public; [`Interval::checked`] validates a pair.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Interval {
    pub lo: f64,
    pub hi: f64,
}

impl Interval {
    /// `[−∞, +∞]`: every real number.
    pub const ENTIRE: Interval = Interval {
        lo: f64::NEG_INFINITY,
        hi: f64::INFINITY,
    };

    /// `[lo, hi]`, unchecked: the caller guarantees the invariants.
    #[inline]
    pub const fn new(lo: f64, hi: f64) -> Interval {
        Interval { lo, hi }
    }

    /// The degenerate interval `[x, x]` (x finite).
    #[inline]
    pub const fn point(x: f64) -> Interval {
        Interval { lo: x, hi: x }
    }

    /// `[lo, hi]` if it is a valid interval: no NaN, `lo ≤ hi`, `lo < +∞`, `hi > −∞`.
    pub fn checked(lo: f64, hi: f64) -> Result<Interval> {
        if lo.is_nan() || hi.is_nan() {
            return Err(Error::input(format!("interval [{lo}, {hi}] has a NaN endpoint")));
        }
        if lo > hi {
            return Err(Error::input(format!("interval [{lo}, {hi}] has lo > hi")));
        }
        if lo == f64::INFINITY || hi == f64::NEG_INFINITY {
            return Err(Error::input(format!(
                "interval [{lo}, {hi}] holds no real number (an endpoint is infinite on the wrong side)"
            )));
        }
        Ok(Interval { lo, hi })
    }

    /// Whether `x` lies in the interval (never for NaN).
    #[inline]
    pub fn contains(&self, x: f64) -> bool {
        self.lo <= x && x <= self.hi
    }

    /// Whether every point of `other` lies in `self`.
    #[inline]
    pub fn encloses(&self, other: &Interval) -> bool {
        self.lo <= other.lo && other.hi <= self.hi
    }

    /// Whether this is `[−∞, +∞]`.
    #[inline]
    pub fn is_entire(&self) -> bool {
        self.lo == f64::NEG_INFINITY && self.hi == f64::INFINITY
    }

    /// `hi − lo`, rounded up.
    #[inline]
    pub fn width(&self) -> f64 {
        if self.lo == self.hi {
            0.0
        } else {
            (self.hi - self.lo).next_up()
        }
    }

    /// A point of the interval near its middle (finite when both endpoints are).
    #[inline]
    pub fn mid(&self) -> f64 {
        if self.lo == self.hi {
            return self.lo;
        }
        let m = 0.5 * self.lo + 0.5 * self.hi;
        m.clamp(self.lo, self.hi)
    }

    /// max |x| over the interval.
    #[inline]
    pub fn mag(&self) -> f64 {
        self.lo.abs().max(self.hi.abs())
    }

    /// min |x| over the interval.
    #[inline]
    pub fn mig(&self) -> f64 {
        if self.lo <= 0.0 && 0.0 <= self.hi {
            0.0
        } else {
            self.lo.abs().min(self.hi.abs())
        }
    }

    /// The intersection, or `None` when it is empty.
    #[inline]
    pub fn intersect(&self, other: &Interval) -> Option<Interval> {
        let lo = self.lo.max(other.lo);
        let hi = self.hi.min(other.hi);
        (lo <= hi).then_some(Interval { lo, hi })
    }

    /// The smallest interval containing both.
    #[inline]
    pub fn hull(&self, other: &Interval) -> Interval {
        Interval {
            lo: self.lo.min(other.lo),
            hi: self.hi.max(other.hi),
        }
    }

    /// Quotient; `None` when `b` contains 0.
    pub fn checked_div(self, b: Interval) -> Option<Interval> {
        div(self, b)
    }
    /// `None` when the interval reaches below 0.
    pub fn sqrt(self) -> Option<Interval> {
        sqrt(self)
    }
    pub fn exp(self) -> Interval {
        exp(self)
    }
    /// `None` unless the interval is > 0.
    pub fn ln(self) -> Option<Interval> {
        ln(self)
    }
    pub fn sin(self) -> Interval {
        sin(self)
    }
    pub fn cos(self) -> Interval {
        cos(self)
    }
    /// `None` when a pole may lie inside.
    pub fn tan(self) -> Option<Interval> {
        tan(self)
    }
    pub fn tanh(self) -> Interval {
        tanh(self)
    }
    pub fn abs(self) -> Interval {
        abs(self)
    }
    /// x^n for an integer n (`None` for n < 0 over an interval containing 0).
    pub fn powi(self, n: i32) -> Option<Interval> {
        powi(self, n)
    }
    /// x^y = exp(y ln x) (`None` unless x > 0, or x ≥ 0 with y > 0).
    pub fn pow(self, y: Interval) -> Option<Interval> {
        pow(self, y)
    }
}

impl std::ops::Add for Interval {
    type Output = Interval;
    fn add(self, b: Interval) -> Interval {
        add(self, b)
    }
}

impl std::ops::Sub for Interval {
    type Output = Interval;
    fn sub(self, b: Interval) -> Interval {
        sub(self, b)
    }
}

impl std::ops::Mul for Interval {
    type Output = Interval;
    fn mul(self, b: Interval) -> Interval {
        mul(self, b)
    }
}

impl std::ops::Neg for Interval {
    type Output = Interval;
    fn neg(self) -> Interval {
        neg(self)
    }
}

// ---------------------------------------------------------------------------------------------
// Directed rounding

/// Round-to-nearest result moved one number down: a lower bound of the exact value.
#[inline(always)]
fn dn(x: f64) -> f64 {
    x.next_down()
}

/// Round-to-nearest result moved one number up: an upper bound of the exact value.
#[inline(always)]
fn up(x: f64) -> f64 {
    x.next_up()
}

/// `v − (ELEM_REL·|v| + ELEM_ABS)` rounded down; +∞ (an overflow) counts as `f64::MAX`.
#[inline(always)]
fn elem_dn(v: f64) -> f64 {
    widen_dn(v, ELEM_REL, ELEM_ABS)
}

/// `v + (ELEM_REL·|v| + ELEM_ABS)` rounded up; −∞ counts as `−f64::MAX`.
#[inline(always)]
fn elem_up(v: f64) -> f64 {
    widen_up(v, ELEM_REL, ELEM_ABS)
}

#[inline(always)]
fn widen_dn(v: f64, rel: f64, abs: f64) -> f64 {
    let v = if v == f64::INFINITY { f64::MAX } else { v };
    let w = ((v.abs() * rel).next_up() + abs).next_up();
    (v - w).next_down()
}

#[inline(always)]
fn widen_up(v: f64, rel: f64, abs: f64) -> f64 {
    let v = if v == f64::NEG_INFINITY { -f64::MAX } else { v };
    let w = ((v.abs() * rel).next_up() + abs).next_up();
    (v + w).next_up()
}

/// An interval from bounds that are valid except that an overflowing lower bound may read
/// +∞ (or an upper one −∞): those are brought back to the largest finite number, which is
/// still a bound of the (finite) exact values.
#[inline(always)]
fn fix(lo: f64, hi: f64) -> Interval {
    let lo = if lo == f64::INFINITY { f64::MAX } else { lo };
    let hi = if hi == f64::NEG_INFINITY { -f64::MAX } else { hi };
    debug_assert!(lo <= hi, "[{lo}, {hi}]");
    // Defensive: never hand out a reversed interval (only possible if an assumption on libm
    // failed); the hull is the conservative answer.
    Interval {
        lo: lo.min(hi),
        hi: hi.max(lo),
    }
}

/// Like [`fix`] but `None` for a NaN endpoint.
#[inline(always)]
fn fix_nan(lo: f64, hi: f64) -> Option<Interval> {
    if lo.is_nan() || hi.is_nan() {
        None
    } else {
        Some(fix(lo, hi))
    }
}

// ---------------------------------------------------------------------------------------------
// Arithmetic

/// Sum.
#[inline]
pub fn add(a: Interval, b: Interval) -> Interval {
    fix(dn(a.lo + b.lo), up(a.hi + b.hi))
}

/// Difference.
#[inline]
pub fn sub(a: Interval, b: Interval) -> Interval {
    fix(dn(a.lo - b.hi), up(a.hi - b.lo))
}

/// Negation, exact.
#[inline]
pub fn neg(a: Interval) -> Interval {
    Interval { lo: -a.hi, hi: -a.lo }
}

/// Lower bound of a·b with 0·(±∞) = 0 (an endpoint ±∞ stands for unbounded reals, and 0
/// times any real is 0).
#[inline(always)]
fn mul_dn(a: f64, b: f64) -> f64 {
    if a == 0.0 || b == 0.0 {
        0.0
    } else {
        dn(a * b)
    }
}

#[inline(always)]
fn mul_up(a: f64, b: f64) -> f64 {
    if a == 0.0 || b == 0.0 {
        0.0
    } else {
        up(a * b)
    }
}

/// Product: the extremes of a·b over the box lie at its corners; by the signs of the
/// factors, which corners (one product per bound, except when both straddle 0).
#[inline]
pub fn mul(a: Interval, b: Interval) -> Interval {
    let (lo, hi) = if a.lo >= 0.0 {
        if b.lo >= 0.0 {
            (mul_dn(a.lo, b.lo), mul_up(a.hi, b.hi))
        } else if b.hi <= 0.0 {
            (mul_dn(a.hi, b.lo), mul_up(a.lo, b.hi))
        } else {
            (mul_dn(a.hi, b.lo), mul_up(a.hi, b.hi))
        }
    } else if a.hi <= 0.0 {
        if b.lo >= 0.0 {
            (mul_dn(a.lo, b.hi), mul_up(a.hi, b.lo))
        } else if b.hi <= 0.0 {
            (mul_dn(a.hi, b.hi), mul_up(a.lo, b.lo))
        } else {
            (mul_dn(a.lo, b.hi), mul_up(a.lo, b.lo))
        }
    } else if b.lo >= 0.0 {
        (mul_dn(a.lo, b.hi), mul_up(a.hi, b.hi))
    } else if b.hi <= 0.0 {
        (mul_dn(a.hi, b.lo), mul_up(a.lo, b.lo))
    } else {
        (
            mul_dn(a.lo, b.hi).min(mul_dn(a.hi, b.lo)),
            mul_up(a.lo, b.lo).max(mul_up(a.hi, b.hi)),
        )
    };
    fix(lo, hi)
}

/// The four-corner product, for testing [`mul`]'s sign cases against.
#[doc(hidden)]
pub fn mul_corners(a: Interval, b: Interval) -> Interval {
    let lo = mul_dn(a.lo, b.lo)
        .min(mul_dn(a.lo, b.hi))
        .min(mul_dn(a.hi, b.lo))
        .min(mul_dn(a.hi, b.hi));
    let hi = mul_up(a.lo, b.lo)
        .max(mul_up(a.lo, b.hi))
        .max(mul_up(a.hi, b.lo))
        .max(mul_up(a.hi, b.hi));
    fix(lo, hi)
}

/// 1/b for b not containing 0.
fn recip(b: Interval) -> Option<Interval> {
    if b.lo <= 0.0 && 0.0 <= b.hi {
        return None;
    }
    let (lo, hi) = (dn(1.0 / b.hi), up(1.0 / b.lo));
    // 1/b has b's sign; keep the bound that rounding pushed across 0 on the right side.
    let (lo, hi) = if b.lo > 0.0 {
        (lo.max(0.0), hi)
    } else {
        (lo, hi.min(0.0))
    };
    fix_nan(lo, hi)
}

/// Quotient; `None` when the divisor contains 0. The extremes lie at the corners; 0/y is
/// exact and needs no widening.
pub fn div(a: Interval, b: Interval) -> Option<Interval> {
    if b.lo <= 0.0 && 0.0 <= b.hi {
        return None;
    }
    let corners = [(a.lo, b.lo), (a.lo, b.hi), (a.hi, b.lo), (a.hi, b.hi)];
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for (x, y) in corners {
        if x == 0.0 {
            lo = lo.min(0.0);
            hi = hi.max(0.0);
            continue;
        }
        let q = x / y;
        if q.is_nan() {
            // ∞/∞ at a corner: through the reciprocal (where 0·∞ = 0).
            return recip(b).map(|r| mul(a, r));
        }
        lo = lo.min(dn(q));
        hi = hi.max(up(q));
    }
    Some(fix(lo, hi))
}

/// √x; `None` when x reaches below 0.
pub fn sqrt(x: Interval) -> Option<Interval> {
    if x.lo < 0.0 {
        return None;
    }
    fix_nan(dn(x.lo.sqrt()).max(0.0), up(x.hi.sqrt()))
}

/// |x|, exact.
#[inline]
pub fn abs(x: Interval) -> Interval {
    if x.lo >= 0.0 {
        x
    } else if x.hi <= 0.0 {
        neg(x)
    } else {
        Interval {
            lo: 0.0,
            hi: (-x.lo).max(x.hi),
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Elementary functions

/// e^x: monotone; libm and the engine's polynomial at each endpoint, the farther one widened.
pub fn exp(x: Interval) -> Interval {
    let lo = x.lo.exp().min(math::exp(x.lo));
    let hi = x.hi.exp().max(math::exp(x.hi));
    fix(elem_dn(lo).max(0.0), elem_up(hi))
}

/// ln x; `None` unless x > 0.
pub fn ln(x: Interval) -> Option<Interval> {
    if x.lo <= 0.0 {
        return None;
    }
    let lo = x.lo.ln().min(math::ln(x.lo));
    let hi = x.hi.ln().max(math::ln(x.hi));
    fix_nan(elem_dn(lo), elem_up(hi))
}

/// tanh x: monotone, within [−1, 1]; libm and the engine's at each endpoint, the farther one
/// widened by [`TANH_REL`].
pub fn tanh(x: Interval) -> Interval {
    let lo = x.lo.tanh().min(math::tanh(x.lo));
    let hi = x.hi.tanh().max(math::tanh(x.hi));
    fix(widen_dn(lo, TANH_REL, ELEM_ABS).max(-1.0), widen_up(hi, TANH_REL, ELEM_ABS).min(1.0))
}

/// The integers k with kπ/2 possibly in `x` (x finite, not degenerate), as a range of f64
/// integers, or `None` when they cannot be resolved (|x| ≥ 2⁵²·π/2) or are 4 or more (a whole
/// period, every kind of critical point).
fn half_pi_multiples(x: Interval) -> Option<(f64, f64)> {
    const PIO2: Interval = Interval {
        lo: 1.570_796_326_794_896_4, // next_down(FRAC_PI_2) — checked in the tests
        hi: 1.570_796_326_794_896_8, // next_up(FRAC_PI_2)
    };
    let t = div(x, PIO2)?;
    if !(t.lo.abs() < TWO_52 && t.hi.abs() < TWO_52) {
        return None;
    }
    let (k0, k1) = (t.lo.ceil(), t.hi.floor());
    if k1 - k0 >= 3.0 {
        return None;
    }
    Some((k0, k1))
}

/// Whether some k in [k0, k1] has k ≡ r (mod 4).
fn has_residue(k0: f64, k1: f64, r: f64) -> bool {
    let mut k = k0;
    while k <= k1 {
        if k.rem_euclid(4.0) == r {
            return true;
        }
        k += 1.0;
    }
    false
}

/// sin or cos (`shift` = 0 for sin, 1 for cos: cos x = sin(x + π/2), so its extrema sit at
/// the multiples kπ/2 with k ≡ 1 − shift (max) and 3 − shift (min) mod 4).
fn sincos(x: Interval, f: fn(f64) -> f64, shift: f64) -> Interval {
    const FULL: Interval = Interval { lo: -1.0, hi: 1.0 };
    let bounded = |lo: f64, hi: f64| fix(elem_dn(lo).max(-1.0), elem_up(hi).min(1.0));
    if x.lo == x.hi {
        let v = f(x.lo);
        return bounded(v, v);
    }
    // (hi − lo is never NaN: lo < +∞ and hi > −∞.)
    if x.hi - x.lo > 8.0 {
        return FULL;
    }
    let Some((k0, k1)) = half_pi_multiples(x) else {
        return FULL;
    };
    let (a, b) = (f(x.lo), f(x.hi));
    let mut out = bounded(a.min(b), a.max(b));
    if has_residue(k0, k1, (1.0 - shift).rem_euclid(4.0)) {
        out.hi = 1.0;
    }
    if has_residue(k0, k1, (3.0 - shift).rem_euclid(4.0)) {
        out.lo = -1.0;
    }
    out
}

/// sin x, with the extrema at π/2 + 2kπ (1) and −π/2 + 2kπ (−1) that may lie inside.
pub fn sin(x: Interval) -> Interval {
    sincos(x, f64::sin, 0.0)
}

/// cos x, with the extrema at 2kπ (1) and π + 2kπ (−1) that may lie inside.
pub fn cos(x: Interval) -> Interval {
    sincos(x, f64::cos, 1.0)
}

/// tan x: increasing between its poles π/2 + kπ; `None` when a pole may lie inside.
pub fn tan(x: Interval) -> Option<Interval> {
    if x.lo == x.hi {
        let v = x.lo.tan();
        return fix_nan(elem_dn(v), elem_up(v));
    }
    if x.hi - x.lo >= 3.0 {
        return None;
    }
    let (k0, k1) = half_pi_multiples(x)?;
    if has_residue(k0, k1, 1.0) || has_residue(k0, k1, 3.0) {
        return None;
    }
    fix_nan(elem_dn(x.lo.tan()), elem_up(x.hi.tan()))
}

/// x^n (n ≥ 1) by the engine's binary powering. For n = 2³¹ (the |n| of `i32::MIN`) that is
/// the square of x^(2³⁰), exactly as `math::powi` forms it before taking the reciprocal.
#[inline]
fn engine_powu(x: f64, n: u32) -> f64 {
    match i32::try_from(n) {
        Ok(n) => math::powi(x, n),
        Err(_) => {
            let v = math::powi(x, 1 << 30);
            v * v
        }
    }
}

/// Bounds of |x|^n (n ≥ 1) computed as the engine does, widened by binary powering's error.
#[inline]
fn pow_abs_dn(x: f64, n: u32) -> f64 {
    let (rel, abs) = powi_slack(n);
    widen_dn(engine_powu(x.abs(), n), rel, abs).max(0.0)
}

#[inline]
fn pow_abs_up(x: f64, n: u32) -> f64 {
    let (rel, abs) = powi_slack(n);
    widen_up(engine_powu(x.abs(), n), rel, abs)
}

/// Relative and absolute widening of binary powering to the n-th power: its rounding error
/// is below (n − 1)·2⁻⁵³ relative (plus one subnormal unit per product in gradual underflow,
/// at most 62 products).
#[inline]
fn powi_slack(n: u32) -> (f64, f64) {
    (n as f64 * f64::EPSILON, 128.0 * TINY)
}

/// x^n for n ≥ 0 (as an unsigned exponent so that |i32::MIN| fits).
fn powu(x: Interval, n: u32) -> Interval {
    if n == 0 {
        return Interval::point(1.0);
    }
    if n % 2 == 1 {
        // Odd: increasing, sign of x (binary powering is odd-symmetric exactly).
        let lo = if x.lo >= 0.0 {
            pow_abs_dn(x.lo, n)
        } else {
            -pow_abs_up(x.lo, n)
        };
        let hi = if x.hi >= 0.0 {
            pow_abs_up(x.hi, n)
        } else {
            -pow_abs_dn(x.hi, n)
        };
        return fix(lo, hi);
    }
    if x.lo >= 0.0 {
        fix(pow_abs_dn(x.lo, n), pow_abs_up(x.hi, n))
    } else if x.hi <= 0.0 {
        fix(pow_abs_dn(x.hi, n), pow_abs_up(x.lo, n))
    } else {
        fix(0.0, pow_abs_up((-x.lo).max(x.hi), n))
    }
}

/// x^n for an integer n: by the parity of n, negative n as the reciprocal of x^|n| (`None`
/// when x contains 0). A reciprocal of a power that underflowed to 0 is unbounded above, not
/// undefined (x itself is away from 0).
pub fn powi(x: Interval, n: i32) -> Option<Interval> {
    if n >= 0 {
        return Some(powu(x, n as u32));
    }
    if x.lo <= 0.0 && 0.0 <= x.hi {
        return None;
    }
    // |x|^|n| > 0, then its reciprocal, then the sign (binary powering and the reciprocal are
    // odd-symmetric exactly, so the engine's values follow the same path).
    let q = powu(abs(x), n.unsigned_abs());
    let lo = if q.hi == f64::INFINITY {
        0.0
    } else {
        dn(1.0 / q.hi).max(0.0)
    };
    let hi = if q.lo <= 0.0 { f64::INFINITY } else { up(1.0 / q.lo) };
    let r = fix(lo, hi);
    Some(if x.hi < 0.0 && n % 2 != 0 { neg(r) } else { r })
}

/// x^y = exp(y ln x) for x > 0 (or x ≥ 0 and y > 0, where 0^y = 0): monotone in each
/// argument, so its extremes over the box lie at the four corners, taken from libm's `pow`
/// (the engine's own) and widened. `None` outside that domain.
pub fn pow(x: Interval, y: Interval) -> Option<Interval> {
    if !(x.lo > 0.0 || (x.lo == 0.0 && y.lo > 0.0)) {
        return None;
    }
    let c = [x.lo.powf(y.lo), x.lo.powf(y.hi), x.hi.powf(y.lo), x.hi.powf(y.hi)];
    if c.iter().any(|v| v.is_nan()) {
        return None;
    }
    let lo = c[0].min(c[1]).min(c[2]).min(c[3]);
    let hi = c[0].max(c[1]).max(c[2]).max(c[3]);
    Some(fix(elem_dn(lo).max(0.0), elem_up(hi)))
}

/// One tape operation on intervals (`imm`: the exponent of `PowI`); `None` when the result is
/// possibly undefined. `Const` and `Load` are not arithmetic and give `None`.
#[inline]
pub fn apply(op: Op, a: Interval, b: Interval, imm: u32) -> Option<Interval> {
    match op {
        Op::Add => Some(add(a, b)),
        Op::Sub => Some(sub(a, b)),
        Op::Mul => Some(mul(a, b)),
        Op::Div => div(a, b),
        Op::Neg => Some(neg(a)),
        Op::PowI => powi(a, imm as i32),
        Op::Pow => pow(a, b),
        Op::Sqrt => sqrt(a),
        Op::Exp => Some(exp(a)),
        Op::Log => ln(a),
        Op::Sin => Some(sin(a)),
        Op::Cos => Some(cos(a)),
        Op::Tan => tan(a),
        Op::Tanh => Some(tanh(a)),
        Op::Abs => Some(abs(a)),
        Op::Const | Op::Load => None,
    }
}

// ---------------------------------------------------------------------------------------------
// Programs

/// An interval evaluator of one program, reusable across evaluations (no allocation per
/// evaluation). It runs only the instructions that the chosen outputs need.
#[derive(Debug, Clone)]
pub struct IntervalEvaluator<'p> {
    prog: &'p Program,
    instrs: Vec<Instr>,
    regs: Vec<Interval>,
    undef: Vec<bool>,
    wanted: Vec<bool>,
}

impl<'p> IntervalEvaluator<'p> {
    /// An evaluator of all outputs of `prog`.
    pub fn new(prog: &'p Program) -> Self {
        let all: Vec<usize> = (0..prog.n_outputs()).collect();
        Self::build(prog, &all)
    }

    /// An evaluator of the outputs `outputs` only (indices into the program's outputs).
    pub fn for_outputs(prog: &'p Program, outputs: &[usize]) -> Result<Self> {
        if let Some(&bad) = outputs.iter().find(|&&o| o >= prog.n_outputs()) {
            return Err(Error::input(format!(
                "output index {bad} out of range: the program has {} outputs",
                prog.n_outputs()
            )));
        }
        Ok(Self::build(prog, outputs))
    }

    fn build(prog: &'p Program, outputs: &[usize]) -> Self {
        // Backward liveness over registers (the tape reuses registers, so per instruction).
        let mut live = vec![false; prog.n_regs()];
        let mut wanted = vec![false; prog.n_outputs()];
        for &o in outputs {
            wanted[o] = true;
            live[prog.outputs()[o] as usize] = true;
        }
        let mut keep = vec![false; prog.instrs().len()];
        for (i, ins) in prog.instrs().iter().enumerate().rev() {
            if !live[ins.dst as usize] {
                continue;
            }
            keep[i] = true;
            live[ins.dst as usize] = false;
            match ins.op.arity() {
                Arity::Unary | Arity::IntPower => live[ins.a as usize] = true,
                Arity::Binary => {
                    live[ins.a as usize] = true;
                    live[ins.b as usize] = true;
                }
                Arity::Constant | Arity::Slot => {}
            }
        }
        let instrs = prog
            .instrs()
            .iter()
            .zip(&keep)
            .filter(|(_, &k)| k)
            .map(|(i, _)| *i)
            .collect();
        IntervalEvaluator {
            prog,
            instrs,
            regs: vec![Interval::ENTIRE; prog.n_regs()],
            undef: vec![true; prog.n_regs()],
            wanted,
        }
    }

    /// The program.
    pub fn program(&self) -> &'p Program {
        self.prog
    }

    /// Evaluates on the box `inputs` (one interval per slot, validated).
    pub fn eval(&mut self, inputs: &[Interval]) -> Result<()> {
        check_inputs(self.prog, inputs)?;
        self.eval_unchecked(inputs);
        Ok(())
    }

    /// Evaluates on `inputs`, which the caller has validated (length `n_slots`, every
    /// interval valid).
    pub(crate) fn eval_unchecked(&mut self, inputs: &[Interval]) {
        let consts = self.prog.consts();
        for ins in &self.instrs {
            let (a, b, d) = (ins.a as usize, ins.b as usize, ins.dst as usize);
            // Indices were validated with the program; the slices are sized from it.
            let (v, u) = match ins.op.arity() {
                Arity::Constant => (Some(Interval::point(consts[a])), false),
                Arity::Slot => (Some(inputs[a]), false),
                Arity::Unary | Arity::IntPower => {
                    if self.undef[a] {
                        (None, true)
                    } else {
                        (apply(ins.op, self.regs[a], Interval::ENTIRE, ins.b), false)
                    }
                }
                Arity::Binary => {
                    if self.undef[a] || self.undef[b] {
                        (None, true)
                    } else {
                        (apply(ins.op, self.regs[a], self.regs[b], 0), false)
                    }
                }
            };
            match v {
                Some(v) => {
                    self.regs[d] = v;
                    self.undef[d] = u;
                }
                None => {
                    self.regs[d] = Interval::ENTIRE;
                    self.undef[d] = true;
                }
            }
        }
    }

    /// Output `i` of the last evaluation and whether it is possibly undefined; `None` when
    /// `i` is not one of this evaluator's outputs.
    pub fn output(&self, i: usize) -> Option<(Interval, bool)> {
        if !*self.wanted.get(i)? {
            return None;
        }
        let r = self.prog.outputs()[i] as usize;
        Some((self.regs[r], self.undef[r]))
    }

    /// Output `i` (one of this evaluator's outputs) of the last evaluation.
    #[inline]
    pub(crate) fn out(&self, i: usize) -> (Interval, bool) {
        let r = self.prog.outputs()[i] as usize;
        (self.regs[r], self.undef[r])
    }
}

fn check_inputs(prog: &Program, inputs: &[Interval]) -> Result<()> {
    if inputs.len() != prog.n_slots() {
        return Err(Error::input(format!(
            "program takes {} input intervals, got {}",
            prog.n_slots(),
            inputs.len()
        )));
    }
    for (s, x) in inputs.iter().enumerate() {
        Interval::checked(x.lo, x.hi).map_err(|e| match e {
            Error::Input(m) => Error::input(format!("input slot {s}: {m}")),
            other => other,
        })?;
    }
    Ok(())
}

impl Program {
    /// Encloses every output over the box `inputs` (one interval per slot): `out[i]` contains
    /// output `i` at every point of the box, exactly evaluated and as the engine evaluates
    /// it. Returns whether some output is possibly undefined somewhere in the box (then that
    /// output is `[−∞, +∞]`); [`Program::eval_interval_flags`] gives the flag per output.
    pub fn eval_interval(&self, inputs: &[Interval], out: &mut [Interval]) -> Result<bool> {
        let mut flags = vec![false; self.n_outputs()];
        self.eval_interval_flags(inputs, out, &mut flags)?;
        Ok(flags.iter().any(|&u| u))
    }

    /// Like [`Program::eval_interval`], with `undefined[i]` telling whether output `i` is
    /// possibly undefined.
    pub fn eval_interval_flags(&self, inputs: &[Interval], out: &mut [Interval], undefined: &mut [bool]) -> Result<()> {
        if out.len() != self.n_outputs() || undefined.len() != self.n_outputs() {
            return Err(Error::input(format!(
                "program gives {} outputs, got room for {} intervals and {} flags",
                self.n_outputs(),
                out.len(),
                undefined.len()
            )));
        }
        let mut ev = IntervalEvaluator::new(self);
        ev.eval(inputs)?;
        for i in 0..self.n_outputs() {
            let (v, u) = ev.out(i);
            out[i] = v;
            undefined[i] = u;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn half_pi_enclosure_brackets_the_double() {
        assert_eq!(1.570_796_326_794_896_4f64, std::f64::consts::FRAC_PI_2.next_down());
        assert_eq!(1.570_796_326_794_896_8f64, std::f64::consts::FRAC_PI_2.next_up());
        assert_eq!(TINY, f64::from_bits(1));
        assert_eq!(TWO_52, 2f64.powi(52));
    }

    #[test]
    fn widening_handles_infinities_and_zero() {
        assert_eq!(elem_dn(f64::INFINITY), widen_dn(f64::MAX, ELEM_REL, ELEM_ABS));
        assert!(elem_dn(f64::INFINITY) < f64::MAX);
        assert_eq!(elem_up(f64::INFINITY), f64::INFINITY);
        assert_eq!(elem_dn(f64::NEG_INFINITY), f64::NEG_INFINITY);
        assert!(elem_dn(0.0) < 0.0 && elem_dn(0.0) > -1e-320);
        assert!(elem_up(0.0) > 0.0 && elem_up(0.0) < 1e-320);
        let one = elem_up(1.0);
        assert!(
            (1.0 + 4.25 * f64::EPSILON..=1.0 + 5.0 * f64::EPSILON).contains(&one),
            "{one}"
        );
    }
}
