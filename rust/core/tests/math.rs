//! Accuracy of the lane-friendly elementary functions of `robustiol_core::math`.
//!
//! `math::exp` is checked against libm's `f64::exp` (glibc's exp is accurate to about half
//! an ulp, so a measured distance of d ulp means the true error is below d + 0.5 ulp).
//! `math::powi` is checked against a double-double reference (≈ 2⁻¹⁰⁴ relative accuracy)
//! with the rigorous error bound of binary powering.

use robustiol_core::math;

mod common;
use common::Rng;

/// Distance in representable doubles between two finite non-negative doubles (0 for equal).
/// For normal numbers of the same binade this is the error in ulps; across the subnormal
/// range it is the error in units of the smallest subnormal, 2⁻¹⁰⁷⁴.
fn ulps_apart(a: f64, b: f64) -> u64 {
    assert!(a >= 0.0 && b >= 0.0, "exp must be non-negative: {a} vs {b}");
    assert!(!a.is_nan() && !b.is_nan());
    let (x, y) = (a.to_bits(), b.to_bits());
    x.max(y) - x.min(y)
}

fn next_up(x: f64) -> f64 {
    if x.is_nan() || x == f64::INFINITY {
        return x;
    }
    if x == 0.0 {
        return f64::from_bits(1);
    }
    let b = x.to_bits();
    f64::from_bits(if x > 0.0 { b + 1 } else { b - 1 })
}

fn next_down(x: f64) -> f64 {
    -next_up(-x)
}

/// Accumulates the worst error of exp over a set of points, separately for results that are
/// normal (≥ 2⁻¹⁰²²) and for results in the subnormal range.
#[derive(Default)]
struct ExpStats {
    points: u64,
    max_normal: u64,
    worst_normal: f64,
    max_sub: u64,
    worst_sub: f64,
    /// Points where exactly one of the two results is infinite or zero.
    range_mismatch: Vec<(f64, f64, f64)>,
}

impl ExpStats {
    fn check(&mut self, x: f64) {
        let got = math::exp(x);
        let want = x.exp();
        self.points += 1;
        if want.is_infinite() || got.is_infinite() {
            if got != want {
                self.range_mismatch.push((x, got, want));
            }
            return;
        }
        let d = ulps_apart(got, want);
        if want >= f64::MIN_POSITIVE && got >= f64::MIN_POSITIVE {
            if d > self.max_normal {
                self.max_normal = d;
                self.worst_normal = x;
            }
        } else if d > self.max_sub {
            self.max_sub = d;
            self.worst_sub = x;
        }
    }

    fn assert_within(&self, what: &str, normal_ulps: u64, sub_units: u64) {
        println!(
            "exp {what}: {} points, max {} ulp (normal results, at x = {:e}), max {} × 2^-1074 \
             (subnormal results, at x = {:e})",
            self.points, self.max_normal, self.worst_normal, self.max_sub, self.worst_sub
        );
        assert!(
            self.range_mismatch.is_empty(),
            "{what}: overflow/underflow differs from libm at {} points, e.g. (x, ours, libm) = {:?}",
            self.range_mismatch.len(),
            &self.range_mismatch[..self.range_mismatch.len().min(5)]
        );
        assert!(
            self.max_normal <= normal_ulps,
            "{what}: {} ulp at x = {:e} (exp = {:e}, libm = {:e})",
            self.max_normal,
            self.worst_normal,
            math::exp(self.worst_normal),
            self.worst_normal.exp()
        );
        assert!(
            self.max_sub <= sub_units,
            "{what}: {} units of 2^-1074 at x = {:e} (exp = {:e}, libm = {:e})",
            self.max_sub,
            self.worst_sub,
            math::exp(self.worst_sub),
            self.worst_sub.exp()
        );
    }
}

/// Largest x with a finite e^x, and the x below which e^x rounds to 0.
const LN_MAX: f64 = 709.782_712_893_384;
const LN_HALF_MIN_SUB: f64 = -745.133_219_101_941_1;

#[test]
fn exp_uniform_random_over_the_whole_range() {
    let mut rng = Rng(0x9E37_79B9_7F4A_7C15);
    let mut st = ExpStats::default();
    for _ in 0..1_000_000 {
        st.check(rng.uniform(-745.0, 709.8));
    }
    st.assert_within("uniform [-745, 709.8]", 2, 1);
}

#[test]
fn exp_near_zero() {
    let mut st = ExpStats::default();
    // Every power of two from 1 down to the smallest subnormal, both signs, and neighbours.
    let mut x = 1.0f64;
    while x > 0.0 {
        for v in [x, next_up(x), next_down(x), 3.0 * x, 0.7 * x] {
            st.check(v);
            st.check(-v);
        }
        x *= 0.5;
    }
    let mut rng = Rng(17);
    for _ in 0..100_000 {
        st.check(rng.uniform(-1e-3, 1e-3));
        st.check(rng.uniform(-0.5, 0.5));
    }
    st.assert_within("near 0", 2, 1);
    // Tiny arguments: e^x = 1 + x rounds to 1 for |x| < 2^-54 (and to 1 - 2^-53 just below 0).
    for x in [1e-300, 5e-324, 1e-20, 2f64.powi(-55)] {
        assert_eq!(math::exp(x), 1.0, "exp({x:e})");
    }
}

#[test]
fn exp_near_the_argument_reduction_boundaries() {
    // k = round(x / ln 2) changes at odd multiples of ln2/2, where |r| is largest and where
    // the reduction may pick either neighbour; at multiples of ln 2, r is near 0.
    let ln2 = std::f64::consts::LN_2;
    let mut st = ExpStats::default();
    for k in -1076i64..=1025 {
        for centre in [(k as f64 + 0.5) * ln2, k as f64 * ln2] {
            if !(-745.2..=709.8).contains(&centre) {
                continue;
            }
            let mut up = centre;
            let mut down = centre;
            for _ in 0..64 {
                st.check(up);
                st.check(down);
                up = next_up(up);
                down = next_down(down);
            }
            for d in [1e-14, 1e-12, 1e-10, 1e-8, 1e-6] {
                st.check(centre + d * centre.abs().max(1.0));
                st.check(centre - d * centre.abs().max(1.0));
            }
        }
    }
    st.assert_within("near multiples of ln2/2", 2, 1);
}

#[test]
fn exp_near_overflow() {
    let mut st = ExpStats::default();
    // Dense grid below the threshold.
    let n = 200_000;
    for i in 0..=n {
        st.check(709.0 + (LN_MAX - 709.0) * i as f64 / n as f64);
    }
    // Every double within 4096 ulp of the threshold: the switch to +inf must be at exactly the
    // same double as libm's (range_mismatch catches the difference).
    let mut up = LN_MAX;
    let mut down = LN_MAX;
    for _ in 0..4096 {
        st.check(up);
        st.check(down);
        up = next_up(up);
        down = next_down(down);
    }
    st.assert_within("near overflow", 2, 1);
    assert!(math::exp(LN_MAX).is_finite() && math::exp(LN_MAX) > 1.79e308);
    assert_eq!(math::exp(next_up(LN_MAX)), f64::INFINITY);
}

#[test]
fn exp_gradual_underflow() {
    let mut st = ExpStats::default();
    // [-745.2, -708]: results from 0 through the subnormals to the smallest normals.
    let n = 400_000;
    for i in 0..=n {
        st.check(-745.2 + (745.2 - 708.0) * i as f64 / n as f64);
    }
    let mut up = LN_HALF_MIN_SUB;
    let mut down = LN_HALF_MIN_SUB;
    for _ in 0..4096 {
        st.check(up);
        st.check(down);
        up = next_up(up);
        down = next_down(down);
    }
    // Around the normal/subnormal boundary ln(2^-1022).
    let mut x = -1022.0 * std::f64::consts::LN_2 - 1e-9;
    for _ in 0..20_000 {
        st.check(x);
        x = next_up(next_up(next_up(x)));
    }
    st.assert_within("gradual underflow", 2, 1);
    // e^-745 = 0.57 · 2^-1074 rounds up to the smallest subnormal; e^-745.2 < 2^-1075 to 0.
    assert!(math::exp(-745.0) > 0.0);
    assert_eq!(math::exp(-745.0), f64::from_bits(1));
    assert_eq!(math::exp(-745.2), 0.0);
}

#[test]
fn exp_special_values() {
    assert_eq!(math::exp(0.0).to_bits(), 1.0f64.to_bits());
    assert_eq!(math::exp(-0.0).to_bits(), 1.0f64.to_bits());
    assert_eq!(math::exp(f64::INFINITY), f64::INFINITY);
    assert_eq!(math::exp(f64::NEG_INFINITY).to_bits(), 0.0f64.to_bits());
    assert!(math::exp(f64::NAN).is_nan());
    assert!(math::exp(-f64::NAN).is_nan());
    assert!(math::exp(f64::from_bits(0x7FF0_0000_0000_0001)).is_nan());
    assert_eq!(math::exp(710.0), f64::INFINITY);
    assert_eq!(math::exp(1e6), f64::INFINITY);
    assert_eq!(math::exp(f64::MAX), f64::INFINITY);
    assert_eq!(math::exp(-746.0).to_bits(), 0.0f64.to_bits());
    assert_eq!(math::exp(-1e6).to_bits(), 0.0f64.to_bits());
    assert_eq!(math::exp(f64::MIN).to_bits(), 0.0f64.to_bits());
    let e = std::f64::consts::E;
    assert!(ulps_apart(math::exp(1.0), e) <= 1, "exp(1) = {:e}", math::exp(1.0));
    assert!(ulps_apart(math::exp(-1.0), 1.0 / e) <= 1, "exp(-1) = {:e}", math::exp(-1.0));
    // Exact powers of two at multiples of ln 2 in double precision would need exact ln2, but
    // e^(ln 2) must round to within an ulp of 2.
    assert!(ulps_apart(math::exp(std::f64::consts::LN_2), 2.0) <= 1);
    assert!(ulps_apart(math::exp(std::f64::consts::LN_10), 10.0) <= 2);
}

// ---------------------------------------------------------------------------------------------
// powi

/// A double-double: the unevaluated sum hi + lo, |lo| ≤ ulp(hi)/2.
#[derive(Clone, Copy, Debug)]
struct Dd(f64, f64);

fn two_sum(a: f64, b: f64) -> Dd {
    let s = a + b;
    let bb = s - a;
    let e = (a - (s - bb)) + (b - bb);
    Dd(s, e)
}

impl Dd {
    fn mul(self, o: Dd) -> Dd {
        let p = self.0 * o.0;
        let e = self.0.mul_add(o.0, -p) + (self.0 * o.1 + self.1 * o.0);
        two_sum(p, e)
    }
    fn recip(self) -> Dd {
        // Newton step on q ≈ 1/x: q + q(1 − x q).
        let q = 1.0 / self.0;
        let r = Dd(-q, 0.0).mul(self); // −x q
        let one_minus = two_sum(1.0, r.0);
        let corr = (one_minus.0 + (one_minus.1 + r.1)) * q;
        two_sum(q, corr)
    }
}

/// x^n to about 2⁻¹⁰⁰ relative accuracy (repeated multiplication in double-double).
fn powi_reference(x: f64, n: i32) -> Dd {
    let mut acc = Dd(1.0, 0.0);
    for _ in 0..n.unsigned_abs() {
        acc = acc.mul(Dd(x, 0.0));
    }
    if n < 0 {
        acc.recip()
    } else {
        acc
    }
}

/// |got − exact| in ulps of the exact value (fractional).
fn err_ulps(got: f64, exact: Dd) -> f64 {
    let hi = exact.0;
    assert!(hi.is_finite() && hi != 0.0);
    let ulp = next_up(hi.abs()) - hi.abs();
    (((got - hi) - exact.1) / ulp).abs()
}

/// Error bound of binary powering: every computed power x^j carries at most j − 1 rounding
/// errors of relative size u = 2⁻⁵³ (a product of x^a(1+u)^(a−1) and x^b(1+u)^(b−1), rounded,
/// is x^(a+b)(1+u)^(a+b−1)); the final reciprocal of a negative exponent adds one more. A
/// relative error of m·u is at most m ulp.
fn powi_bound(n: i32) -> f64 {
    let m = (n.unsigned_abs().max(1) - 1) as f64 + if n < 0 { 1.0 } else { 0.0 };
    m + 1e-6
}

#[test]
fn powi_matches_reference_within_the_binary_powering_bound() {
    let mut bases = vec![
        0.1, 0.3, 1.1, 1.0 / 3.0, 2.0 / 3.0, 0.999_999_9, 1.000_000_1, std::f64::consts::PI,
        std::f64::consts::E, 7.123_456_789, 13.7, 55.5, 1e-3, 123.456, 1e5 + 0.1, 0.017,
    ];
    let mut rng = Rng(2024);
    for _ in 0..2000 {
        bases.push(rng.uniform(-20.0, 20.0));
        bases.push(rng.uniform(0.9, 1.1));
    }
    let negatives: Vec<f64> = bases.iter().map(|b| -b).collect();
    bases.extend(negatives);
    let mut worst = vec![0.0f64; 20];
    for &x in &bases {
        if x == 0.0 {
            continue;
        }
        let mut rep = 1.0f64;
        for n in -7i32..=12 {
            let got = math::powi(x, n);
            let exact = powi_reference(x, n);
            let e = err_ulps(got, exact);
            worst[(n + 7) as usize] = worst[(n + 7) as usize].max(e);
            assert!(
                e <= powi_bound(n),
                "powi({x:e}, {n}) = {got:e}, exact {:e} + {:e}: {e} ulp > {}",
                exact.0,
                exact.1,
                powi_bound(n)
            );
            // The sign of an exact power.
            if x < 0.0 && n % 2 != 0 {
                assert!(got < 0.0);
            } else {
                assert!(got > 0.0);
            }
            // Repeated multiplication has a (n − 1)-rounding bound as well, and libm/compiler-rt's
            // f64::powi the same as binary powering: both within the sum of the bounds.
            if n >= 0 {
                if n > 0 {
                    rep *= x;
                }
                let d = err_ulps(got, Dd(rep, 0.0)).max(0.0);
                assert!(d <= 2.0 * powi_bound(n) + 1.0, "powi({x}, {n}) = {got:e} vs x·…·x = {rep:e}");
            } else {
                let mut r = 1.0;
                for _ in 0..-n {
                    r *= x;
                }
                let r = 1.0 / r;
                assert!(
                    err_ulps(got, Dd(r, 0.0)) <= 2.0 * powi_bound(n) + 1.0,
                    "powi({x}, {n}) = {got:e} vs 1/(x·…·x) = {r:e}"
                );
            }
            let std = x.powi(n);
            assert!(
                err_ulps(got, Dd(std, 0.0)) <= 2.0 * powi_bound(n) + 1.0,
                "powi({x}, {n}) = {got:e} vs f64::powi = {std:e}"
            );
        }
    }
    println!("powi max ulp error by exponent -7..=12: {worst:.3?}");
}

#[test]
fn powi_is_exact_where_the_result_is_representable() {
    assert_eq!(math::powi(3.0, 5), 243.0);
    assert_eq!(math::powi(-3.0, 5), -243.0);
    assert_eq!(math::powi(-3.0, 4), 81.0);
    assert_eq!(math::powi(2.0, -3), 0.125);
    assert_eq!(math::powi(-2.0, -3), -0.125);
    assert_eq!(math::powi(0.5, 10), 1.0 / 1024.0);
    assert_eq!(math::powi(0.5, -10), 1024.0);
    assert_eq!(math::powi(10.0, 12), 1e12);
    assert_eq!(math::powi(10.0, 15), 1e15);
    assert_eq!(math::powi(1.5, 7), 17.0859375);
    assert_eq!(math::powi(2.0, 1023), f64::from_bits(0x7FE0_0000_0000_0000));
    assert_eq!(math::powi(2.0, -1022), f64::MIN_POSITIVE);
    assert_eq!(math::powi(7.0, 18), 1_628_413_597_910_449.0);
    for &x in &[0.1, -0.7, 3.3, 1e200, -1e-200, 123.456] {
        assert_eq!(math::powi(x, 1).to_bits(), x.to_bits());
        assert_eq!(math::powi(x, 2).to_bits(), (x * x).to_bits());
        assert_eq!(math::powi(x, -1).to_bits(), (1.0 / x).to_bits());
        assert_eq!(math::powi(x, 0).to_bits(), 1.0f64.to_bits());
    }
    for i in -30i32..=30 {
        for n in 0..=5 {
            // |i|^5 ≤ 30^5 < 2^53: every product is exact.
            let want = (i as i64).pow(n as u32) as f64;
            assert_eq!(math::powi(i as f64, n), want, "{i}^{n}");
        }
    }
}

#[test]
fn powi_special_values() {
    // IEEE 754 pown: x^0 = 1 for every x, NaN included.
    assert_eq!(math::powi(f64::NAN, 0), 1.0);
    assert_eq!(math::powi(f64::INFINITY, 0), 1.0);
    assert_eq!(math::powi(0.0, 0), 1.0);
    assert!(math::powi(f64::NAN, 3).is_nan());
    assert_eq!(math::powi(0.0, -1), f64::INFINITY);
    assert_eq!(math::powi(-0.0, -1), f64::NEG_INFINITY);
    assert_eq!(math::powi(-0.0, -2), f64::INFINITY);
    assert_eq!(math::powi(-0.0, 3).to_bits(), (-0.0f64).to_bits());
    assert_eq!(math::powi(-0.0, 2).to_bits(), 0.0f64.to_bits());
    assert_eq!(math::powi(f64::INFINITY, -2).to_bits(), 0.0f64.to_bits());
    assert_eq!(math::powi(f64::NEG_INFINITY, 3), f64::NEG_INFINITY);
    assert_eq!(math::powi(f64::NEG_INFINITY, -3).to_bits(), (-0.0f64).to_bits());
    assert_eq!(math::powi(1e200, 2), f64::INFINITY);
    assert_eq!(math::powi(-1.0, i32::MAX), -1.0);
    assert_eq!(math::powi(-1.0, i32::MIN), 1.0);
    assert_eq!(math::powi(1.0, i32::MIN), 1.0);
    assert_eq!(math::powi(2.0, i32::MIN), 0.0);
}

// ---------------------------------------------------------------------------------------------
// ln (used by the tape's `log` and by the step-size controller)

/// ulps between two finite doubles of the same sign (ln changes sign at 1, where both are 0).
fn ulps_signed(a: f64, b: f64) -> u64 {
    assert!(a.is_finite() && b.is_finite(), "{a} vs {b}");
    if a == b {
        return 0;
    }
    assert_eq!(a.is_sign_negative(), b.is_sign_negative(), "{a} vs {b}");
    ulps_apart(a.abs(), b.abs())
}

fn worst_ln(points: impl Iterator<Item = f64>) -> (u64, f64) {
    let mut worst = (0, f64::NAN);
    for x in points {
        let d = ulps_signed(math::ln(x), x.ln());
        if d > worst.0 || worst.1.is_nan() {
            worst = (d.max(worst.0), if d >= worst.0 { x } else { worst.1 });
        }
    }
    worst
}

#[test]
fn ln_within_two_ulp_over_the_whole_range() {
    let mut rng = Rng(0x1234_5678_9abc_def1);
    // Log-uniform over the normal and subnormal range: random exponent and mantissa bits.
    let random = (0..1_000_000).map(|_| {
        let bits = rng.next_u64() & 0x7fef_ffff_ffff_ffff; // finite, non-negative
        f64::from_bits(bits.max(1))
    });
    let (d, at) = worst_ln(random);
    println!("ln over all positive doubles: max {d} ulp (at x = {at:e})");
    assert!(d <= 2, "{d} ulp at {at:e}");
    // Near 1, where ln x ≈ x − 1 is small and relative accuracy is hardest; and around the
    // reduction boundary √2 and its neighbours in other binades.
    let mut rng = Rng(42);
    let near_one = (0..200_000).map(|_| 1.0 + rng.uniform(-0.3, 0.3));
    let (d1, at1) = worst_ln(near_one);
    let mut rng = Rng(7);
    let boundary = (0..200_000).map(|i| {
        let k = (i % 41) as i32 - 20;
        std::f64::consts::SQRT_2 * (1.0 + rng.uniform(-1e-6, 1e-6)) * 2f64.powi(k)
    });
    let (d2, at2) = worst_ln(boundary);
    println!("ln near 1: max {d1} ulp (at {at1:e}); near √2·2^k: max {d2} ulp (at {at2:e})");
    assert!(d1 <= 2 && d2 <= 2);
    for x in [1.0 + f64::EPSILON, 1.0 - f64::EPSILON / 2.0, next_up(1.0), next_down(1.0)] {
        assert!(ulps_signed(math::ln(x), x.ln()) <= 1, "{x:e}");
    }
}

#[test]
fn ln_special_values() {
    assert_eq!(math::ln(1.0), 0.0);
    assert_eq!(math::ln(0.0), f64::NEG_INFINITY);
    assert_eq!(math::ln(-0.0), f64::NEG_INFINITY);
    assert_eq!(math::ln(f64::INFINITY), f64::INFINITY);
    assert!(math::ln(-1.0).is_nan());
    assert!(math::ln(f64::NEG_INFINITY).is_nan());
    assert!(math::ln(f64::NAN).is_nan());
    assert!(ulps_signed(math::ln(std::f64::consts::E), 1.0) <= 1);
    assert!(ulps_signed(math::ln(f64::MIN_POSITIVE), f64::MIN_POSITIVE.ln()) <= 1);
    assert!(ulps_signed(math::ln(f64::from_bits(1)), f64::from_bits(1).ln()) <= 1);
    assert!(ulps_signed(math::ln(f64::MAX), f64::MAX.ln()) <= 1);
}

/// Distance in representable doubles between two finite doubles of any sign (the number of
/// doubles between them; across 0 the two signs' counts add up).
fn ulps_across_zero(a: f64, b: f64) -> u64 {
    fn key(x: f64) -> i64 {
        let b = x.to_bits() as i64;
        if b < 0 {
            i64::MIN - b
        } else {
            b
        }
    }
    key(a).abs_diff(key(b))
}

/// The largest distance in ulps between `ours` and libm's `theirs` over `xs`, with its x.
fn worst(xs: impl Iterator<Item = f64>, ours: fn(f64) -> f64, theirs: fn(f64) -> f64) -> (u64, f64, usize) {
    let (mut d_max, mut at, mut n) = (0u64, 0.0f64, 0usize);
    for x in xs {
        let (a, b) = (ours(x), theirs(x));
        n += 1;
        assert_eq!(a.is_nan(), b.is_nan(), "NaN at x = {x:e}: {a} vs {b}");
        if a.is_nan() {
            continue;
        }
        let d = ulps_across_zero(a, b);
        if d > d_max {
            d_max = d;
            at = x;
        }
    }
    (d_max, at, n)
}

/// sin and cos against libm on 10⁶ points each: uniform over a few turns, over ±10⁵ (the
/// reduction's hard part: r = x − k·π/2 near a multiple), and near 0 (powers of two and their
/// neighbours). The bound docs/architecture.md states: within 1 ulp of libm; at and beyond
/// `math::TRIG_LIMIT`, and for non-finite x, libm's own value.
#[test]
fn sin_and_cos_against_libm() {
    let mut rng = Rng(0x5EED_0F_7A1C);
    let mut turns: Vec<f64> = (0..600_000).map(|_| rng.uniform(-20.0, 20.0)).collect();
    turns.extend((0..350_000).map(|_| rng.uniform(-1e5, 1e5)));
    let mut x = 1.0f64;
    while x > 1e-300 {
        for v in [x, next_up(x), next_down(x), 3.0 * x, -x, -0.7 * x] {
            turns.push(v);
        }
        x *= 0.5;
    }
    while turns.len() < 1_000_000 {
        turns.push(rng.uniform(-std::f64::consts::PI, std::f64::consts::PI));
    }
    let cases: [(&str, fn(f64) -> f64, fn(f64) -> f64, u64); 2] = [("sin", math::sin, f64::sin, 1), ("cos", math::cos, f64::cos, 1)];
    for (name, ours, theirs, bound) in cases {
        let (d, at, n) = worst(turns.iter().copied(), ours, theirs);
        println!("{name}: {n} points, max {d} ulp from libm (at x = {at:e})");
        assert!(d <= bound, "{name}: {d} ulp at x = {at:e}: {} vs libm {}", ours(at), theirs(at));
    }
    // Special values: signed zeros kept, NaN and ±inf as libm, the limit and beyond by libm.
    for v in [0.0, -0.0] {
        assert_eq!(math::sin(v).to_bits(), v.to_bits());
        assert_eq!(math::cos(v), 1.0);
    }
    for v in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        assert!(math::sin(v).is_nan() && math::cos(v).is_nan());
    }
    for v in [math::TRIG_LIMIT * 1.5, 1e10, -3e300] {
        assert_eq!(math::sin(v).to_bits(), v.sin().to_bits());
        assert_eq!(math::cos(v).to_bits(), v.cos().to_bits());
    }
}

/// tan against libm on 10⁶ points: a few turns, ±10⁵, near every pole and zero of the first
/// hundred half-turns (where one of sin r, cos r is tiny), and near 0. The bound docs/architecture.md
/// states: within 2 ulp of libm; beyond `math::TRIG_LIMIT`, and for non-finite x, libm's value.
#[test]
fn tan_against_libm() {
    let mut rng = Rng(0x7A4_0F_5EED);
    let mut xs: Vec<f64> = (0..400_000).map(|_| rng.uniform(-20.0, 20.0)).collect();
    xs.extend((0..250_000).map(|_| rng.uniform(-1e5, 1e5)));
    for k in -100..=100 {
        let c = k as f64 * std::f64::consts::FRAC_PI_2;
        let (mut lo, mut hi) = (c, c);
        for _ in 0..400 {
            lo = next_down(lo);
            hi = next_up(hi);
            xs.push(lo);
            xs.push(hi);
        }
        for _ in 0..400 {
            xs.push(c + rng.uniform(-1e-6, 1e-6));
        }
    }
    let mut x = 1.0f64;
    while x > 1e-300 {
        for v in [x, next_up(x), -x, 0.7 * x] {
            xs.push(v);
        }
        x *= 0.5;
    }
    while xs.len() < 1_000_000 {
        xs.push(rng.uniform(-std::f64::consts::PI, std::f64::consts::PI));
    }
    let (d, at, n) = worst(xs.iter().copied(), math::tan, f64::tan);
    println!("tan: {n} points, max {d} ulp from libm (at x = {at:e})");
    assert!(
        d <= 2,
        "tan: {d} ulp at x = {at:e}: {} vs libm {}",
        math::tan(at),
        at.tan()
    );
    for v in [0.0, -0.0] {
        assert_eq!(math::tan(v).to_bits(), v.to_bits());
    }
    for v in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        assert!(math::tan(v).is_nan());
    }
    for v in [math::TRIG_LIMIT * 1.5, 1e10, -3e300] {
        assert_eq!(math::tan(v).to_bits(), v.tan().to_bits());
    }
}

/// tanh against libm on 10⁶ points: uniform over ±25 (through the saturation at ±22), over
/// ±1 (where e^{2|x|} − 1 is small), near the first few multiples of ln2/2 (where the
/// reduction changes k), and near 0 (powers of two). The bound docs/architecture.md states: within 2 ulp
/// of libm.
#[test]
fn tanh_against_libm() {
    let mut rng = Rng(0x7A_4B_5EED);
    let mut xs: Vec<f64> = (0..400_000).map(|_| rng.uniform(-25.0, 25.0)).collect();
    xs.extend((0..300_000).map(|_| rng.uniform(-1.0, 1.0)));
    for k in 1..100 {
        let c = k as f64 * std::f64::consts::LN_2 / 4.0;
        for _ in 0..1000 {
            let v = c + rng.uniform(-1e-9, 1e-9);
            xs.push(v);
            xs.push(-v);
        }
    }
    let mut x = 1.0f64;
    while x > 1e-300 {
        for v in [x, next_up(x), next_down(x), -x, 0.7 * x, -1.3 * x] {
            xs.push(v);
        }
        x *= 0.5;
    }
    while xs.len() < 1_000_000 {
        xs.push(rng.uniform(-4.0, 4.0));
    }
    let (d, at, n) = worst(xs.iter().copied(), math::tanh, f64::tanh);
    println!("tanh: {n} points, max {d} ulp from libm (at x = {at:e})");
    assert!(
        d <= 2,
        "tanh: {d} ulp at x = {at:e}: {} vs libm {}",
        math::tanh(at),
        at.tanh()
    );
    for v in [
        0.0,
        -0.0,
        f64::from_bits(1),
        -f64::from_bits(1),
        f64::MIN_POSITIVE,
    ] {
        assert_eq!(math::tanh(v).to_bits(), v.to_bits(), "tanh({v:e})");
    }
    for (v, t) in [
        (f64::INFINITY, 1.0),
        (f64::NEG_INFINITY, -1.0),
        (1e300, 1.0),
        (-22.0, -1.0),
        (30.0, 1.0),
    ] {
        assert_eq!(math::tanh(v), t, "tanh({v:e})");
    }
    assert!(math::tanh(f64::NAN).is_nan());
}

/// pow against libm on 10⁶ points: x log-uniform over the whole positive range with y drawn so
/// that |y ln x| is up to the domain limit (the hard case for the accuracy of ln x), x near 1
/// with large y, small integer and half-integer y, and the boundary of the ordinary domain.
/// The bound docs/architecture.md states: within 2 ulp of libm on the ordinary domain (x > 0 finite,
/// |y| < 2⁶⁰, |y ln x| ≤ 708), libm's own value everywhere else.
#[test]
fn pow_against_libm() {
    let mut rng = Rng(0x90_3F_5EED);
    let mut pts: Vec<(f64, f64)> = Vec::with_capacity(1_000_000);
    for _ in 0..400_000 {
        let x = 2f64.powf(rng.uniform(-1074.0, 1024.0));
        let w = rng.uniform(-708.0, 708.0);
        pts.push((x, w / x.ln()));
    }
    for _ in 0..200_000 {
        let x = 1.0 + rng.uniform(-1e-3, 1e-3);
        pts.push((x, rng.uniform(-7e5, 7e5)));
    }
    for _ in 0..200_000 {
        let x = rng.uniform(0.0, 10.0);
        let y = (rng.below(41) as f64 - 20.0) * 0.5;
        pts.push((x, y));
    }
    for _ in 0..100_000 {
        let x = 2f64.powf(rng.uniform(-20.0, 20.0));
        pts.push((x, rng.uniform(-30.0, 30.0)));
    }
    while pts.len() < 1_000_000 {
        // Around the domain's edge: |y ln x| near 708 on either side.
        let x = rng.uniform(1.5, 1e3);
        let w = 708.0 * (1.0 + rng.uniform(-1e-6, 1e-6));
        let w = if rng.below(2) == 0 { w } else { -w };
        pts.push((x, w / x.ln()));
    }
    let (mut d_max, mut at, mut libm_used) = (0u64, (0.0, 0.0), 0usize);
    for &(x, y) in &pts {
        let (a, b) = (math::pow(x, y), x.powf(y));
        if math::pow_ordinary(x, y).is_nan() {
            libm_used += 1;
            assert_eq!(
                a.to_bits(),
                b.to_bits(),
                "pow({x:e}, {y:e}) outside the domain is libm's"
            );
            continue;
        }
        let d = ulps_apart(a, b);
        if d > d_max {
            d_max = d;
            at = (x, y);
        }
    }
    println!(
        "pow: {} points ({libm_used} outside the ordinary domain), max {d_max} ulp from libm (at {at:?})",
        pts.len()
    );
    assert!(
        libm_used > 10_000 && libm_used < 120_000,
        "the edge cases reach both sides: {libm_used}"
    );
    assert!(
        d_max <= 2,
        "pow{at:?}: {d_max} ulp: {} vs libm {}",
        math::pow(at.0, at.1),
        at.0.powf(at.1)
    );
    // Exact cases and libm's special values.
    for (x, y, want) in [
        (2.0, 10.0, 1024.0),
        (4.0, 0.5, 2.0),
        (1.0, 1e300, 1.0),
        (0.25, -1.5, 8.0),
    ] {
        assert_eq!(math::pow(x, y), want, "pow({x}, {y})");
    }
    for (x, y) in [
        (0.0, 2.0),
        (-0.0, 3.0),
        (-2.0, 3.0),
        (-2.0, 0.5),
        (f64::INFINITY, -1.0),
        (f64::NAN, 0.0),
        (1.0, f64::NAN),
        (2.0, f64::INFINITY),
        (0.5, f64::NEG_INFINITY),
        (10.0, 400.0),
        (10.0, -400.0),
    ] {
        let (a, b) = (math::pow(x, y), x.powf(y));
        assert!(
            a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan()),
            "pow({x}, {y}): {a} vs {b}"
        );
    }
}
