//! Lane-friendly elementary functions.
//!
//! `f64::exp` is a call into libm that the compiler cannot vectorize; evaluated once per lane it
//! dominated the CSTR tape (three Arrhenius terms per right-hand side). [`exp`] is branch-free
//! straight-line arithmetic, so a loop over a lane array compiles to SIMD code. Accuracy: within
//! 2 ulp of libm over the whole double range (tested in `tests/math.rs`), exact at 0, correct
//! overflow to +inf, gradual underflow to 0, NaN propagated. [`ln`] is built the same way
//! (the step-size controller takes err^(−1/(q+1)) as exp(−ln(err)/(q+1)) on all lanes at
//! once), and [`powi`] is binary powering with the same multiplications on every lane.
//! [`sin`] and [`cos`] (robot and pendulum models are built from them) reduce the argument by
//! Cody–Waite's three-part π/2 with the middle rounding recovered by TwoSum and evaluate Taylor
//! polynomials on |r| ≤ π/4 (Estrin's scheme), selecting the quadrant without branches: within 1 ulp of libm on
//! 10⁶ points; beyond |x| = [`TRIG_LIMIT`] they return libm's value. [`tan`] shares their
//! reduction and kernels in double-double (within 2 ulp of libm, 1 measured), [`tanh`] is
//! e/(e + 2) with e = e^{2|x|} − 1 from [`exp`]'s kernel in double-double (within 2 ulp), and
//! [`pow`] is e^{y·ln x} with ln x in double-double (about 2⁻⁶⁶ relative) and y·ln x by
//! Dekker's product (within 2 ulp, 1 measured), libm's value outside its ordinary domain (x ≤ 0,
//! infinities, NaN, results near overflow or subnormal). The bounds are enforced on 10⁶ points
//! each in `tests/math.rs`.

/// log2(e).
pub(crate) const LOG2_E: f64 = std::f64::consts::LOG2_E;
/// ln 2 split in a high part with trailing zero bits (so k·LN2_HI is exact for |k| < 2^11)
/// and the remainder (Cody & Waite 1980).
pub(crate) const LN2_HI: f64 = 6.931_471_803_691_238_164_90e-01;
pub(crate) const LN2_LO: f64 = 1.908_214_929_270_587_700_02e-10;
/// 1.5 · 2^52: adding it rounds a double of magnitude < 2^51 to an integer in the low mantissa bits.
pub(crate) const ROUND_SHIFT: f64 = 6_755_399_441_055_744.0;
/// Above this, exp overflows; below `UNDERFLOW`, it is 0 even as a subnormal.
pub(crate) const OVERFLOW: f64 = 709.782_712_893_383_973_096;
pub(crate) const UNDERFLOW: f64 = -745.133_219_101_941_108_420;

/// Taylor coefficients 1/k! for k = 2..=13 of exp(r) on |r| ≤ ln2/2; the truncation error is
/// below 5e-18, far under half an ulp.
pub(crate) const INV_FACT: [f64; 12] = [
    1.0 / 2.0,
    1.0 / 6.0,
    1.0 / 24.0,
    1.0 / 120.0,
    1.0 / 720.0,
    1.0 / 5_040.0,
    1.0 / 40_320.0,
    1.0 / 362_880.0,
    1.0 / 3_628_800.0,
    1.0 / 39_916_800.0,
    1.0 / 479_001_600.0,
    1.0 / 6_227_020_800.0,
];

/// 2^k as a double for integer k in [-1022, 1023], from the biased exponent.
#[inline(always)]
fn pow2i(k: i64) -> f64 {
    f64::from_bits((k.wrapping_add(1023) as u64) << 52)
}

/// x = k·ln 2 + r for |x| < 2¹⁰ (k by the shift trick, no float→int rounding instruction
/// needed): (k, k as a double, r) with |r| ≤ ln2/2 + ε, r = (x − k·LN2_HI) − k·LN2_LO (the
/// first product is exact).
#[inline(always)]
fn reduce_ln2(x: f64) -> (i64, f64, f64) {
    let kd = x * LOG2_E + ROUND_SHIFT;
    let k = (kd.to_bits() as i64).wrapping_sub(ROUND_SHIFT.to_bits() as i64);
    let kf = kd - ROUND_SHIFT;
    (k, kf, (x - kf * LN2_HI) - kf * LN2_LO)
}

/// e^r − 1 − r = r²·P(r) on |r| ≲ 0.35, P(r) = Σ_{i<12} r^i/(i+2)!, by Estrin's scheme: a
/// dependency chain of depth 4 instead of Horner's 12, so the lanes' multiplies overlap. P is
/// scaled by r² ≤ 0.12 against r, so its own rounding stays far below the ulp of e^r − 1.
#[inline(always)]
fn expm1_tail(r: f64) -> f64 {
    let c = &INV_FACT;
    let r2 = r * r;
    let r4 = r2 * r2;
    let r8 = r4 * r4;
    let q0 = c[0] + c[1] * r;
    let q1 = c[2] + c[3] * r;
    let q2 = c[4] + c[5] * r;
    let q3 = c[6] + c[7] * r;
    let q4 = c[8] + c[9] * r;
    let q5 = c[10] + c[11] * r;
    let s0 = q0 + q1 * r2;
    let s1 = q2 + q3 * r2;
    let s2 = q4 + q5 * r2;
    let p = (s0 + s1 * r4) + s2 * r8;
    r2 * p
}

/// e^r·2^k for e^r = `er` ∈ [0.7, 1.42] and k ∈ [−1076, 1025], scaled in two halves so that
/// results near overflow and in the subnormal range are formed without an intermediate
/// overflow (only the last multiplication rounds). k1 ≈ k/2 by the same shift trick (SSE2 has
/// no 64-bit arithmetic shift to vectorize `k >> 1`); any split with both halves in range is
/// exact.
#[inline(always)]
fn scale_pow2(er: f64, k: i64, kf: f64) -> f64 {
    let k1d = kf * 0.5 + ROUND_SHIFT;
    let k1 = (k1d.to_bits() as i64).wrapping_sub(ROUND_SHIFT.to_bits() as i64);
    er * pow2i(k1) * pow2i(k.wrapping_sub(k1))
}

/// e^x, branch-free (see the module documentation).
#[inline(always)]
pub fn exp(x: f64) -> f64 {
    // Clamp so that every intermediate stays finite; the true result is patched in below.
    let xc = x.clamp(UNDERFLOW - 1.0, OVERFLOW + 1.0);
    let (k, kf, r) = reduce_ln2(xc);
    let y = scale_pow2(1.0 + (r + expm1_tail(r)), k, kf);
    let y = if x > OVERFLOW { f64::INFINITY } else { y };
    let y = if x < UNDERFLOW { 0.0 } else { y };
    if x.is_nan() {
        x
    } else {
        y
    }
}

/// x^n for an integer n by binary powering; the same sequence of multiplications for every
/// lane, so it vectorizes. Negative n computes 1 / x^|n|.
#[inline(always)]
pub fn powi(x: f64, n: i32) -> f64 {
    let mut e = n.unsigned_abs();
    let mut base = x;
    let mut acc = 1.0;
    while e > 0 {
        if e & 1 == 1 {
            acc *= base;
        }
        e >>= 1;
        if e > 0 {
            base *= base;
        }
    }
    if n < 0 {
        1.0 / acc
    } else {
        acc
    }
}

/// sqrt(2), the upper end of the reduced mantissa range of [`ln`].
pub(crate) const SQRT_2: f64 = std::f64::consts::SQRT_2;
/// 2^54, to lift subnormal arguments of [`ln`] into the normal range.
pub(crate) const TWO_54: f64 = 18_014_398_509_481_984.0;

/// x = 2^k·m with m ∈ [√2/2, √2) for finite x > 0 (subnormals lifted by 2⁵⁴ first): (k, m).
#[inline(always)]
fn ln_split(x: f64) -> (f64, f64) {
    let sub = x < f64::MIN_POSITIVE;
    let xs = if sub { x * TWO_54 } else { x };
    let bits = xs.to_bits();
    let e = ((bits >> 52) & 0x7ff) as i64 - 1023 - if sub { 54 } else { 0 };
    let mant = f64::from_bits((bits & 0x000f_ffff_ffff_ffff) | 0x3ff0_0000_0000_0000);
    let big = mant > SQRT_2;
    let m = if big { mant * 0.5 } else { mant };
    ((e + big as i64) as f64, m)
}

/// ln x, branch-free like [`exp`]: x = 2^k·m with m ∈ [√2/2, √2), s = (m − 1)/(m + 1),
/// ln m = 2 atanh s = 2s(1 + s²/3 + s⁴/5 + …) (|s| ≤ 0.1716, terms to s²²); the result is
/// k·ln2_hi + (k·ln2_lo + ln m). Within 2 ulp of libm; ln 0 = −inf, ln x<0 = NaN,
/// ln inf = inf, subnormals handled.
#[inline(always)]
pub fn ln(x: f64) -> f64 {
    let (k, m) = ln_split(x);
    let f = m - 1.0;
    let s = f / (2.0 + f);
    let z = s * s;
    // 1 + z/3 + z²/5 + … + z¹¹/23, Horner.
    let mut p = 1.0 / 23.0;
    let mut d = 21.0;
    while d > 2.0 {
        p = p * z + 1.0 / d;
        d -= 2.0;
    }
    let lnm = 2.0 * s * (p * z) + 2.0 * s;
    let y = k * LN2_HI + (k * LN2_LO + lnm);
    let y = if x == 0.0 { f64::NEG_INFINITY } else { y };
    let y = if x == f64::INFINITY { x } else { y };
    if x < 0.0 || x.is_nan() {
        f64::NAN
    } else {
        y
    }
}

/// π/2 = PIO2_1 + PIO2_2 + PIO2_3 (to 10⁻³⁷): the first two parts have 33 significant bits, so
/// k·PIO2_1 and k·PIO2_2 are exact for |k| < 2²⁰ (Cody & Waite 1980's reduction).
pub(crate) const PIO2_1: f64 = 1.570_796_326_734_125_6;
pub(crate) const PIO2_2: f64 = 6.077_100_506_303_966e-11;
pub(crate) const PIO2_3: f64 = 2.022_266_248_795_950_6e-21;

/// |x| up to which [`sin`] and [`cos`] reduce the argument themselves (k < 2¹⁹
/// quarter turns); beyond it, and for non-finite x, they return libm's value (whose reduction
/// handles any magnitude). The lane evaluator applies the same rule per lane.
pub const TRIG_LIMIT: f64 = 8.0e5;

/// x = k·π/2 + r with |r| ≲ π/4 (for |x| ≤ [`TRIG_LIMIT`]): r to within about an ulp of its
/// own (x − k·PIO2_1 is exact, the next subtraction's rounding error is recovered by TwoSum),
/// and the bits of k + 1.5·2⁵² (whose lowest two are k mod 4: the shift's are zero).
#[inline(always)]
fn reduce_quarter_turns(x: f64) -> (f64, u64) {
    let (s, c, kbits) = reduce_quarter_turns_parts(x);
    (s + c, kbits)
}

/// [`reduce_quarter_turns`] before its last addition: r = s + c with |c| ≪ |s| (the TwoSum
/// head and its correction), and the bits of k + 1.5·2⁵².
#[inline(always)]
fn reduce_quarter_turns_parts(x: f64) -> (f64, f64, u64) {
    let kd = x * std::f64::consts::FRAC_2_PI + ROUND_SHIFT;
    let kf = kd - ROUND_SHIFT;
    let t = x - kf * PIO2_1;
    let w = kf * PIO2_2;
    // TwoSum: s + err = t − w exactly.
    let s = t - w;
    let bb = s - t;
    let err = (t - (s - bb)) + (-w - bb);
    (s, err - kf * PIO2_3, kd.to_bits())
}

/// sin x (quarter = 0) or cos x (quarter = 1) from the reduction: the kernel value of the
/// right parity, its sign flipped in the lower half-turns. Integer masks only (AND, shift,
/// XOR, negate), so it vectorizes even without 64-bit compares (SSE2).
#[inline(always)]
fn sincos_select(x: f64, quarter: u64) -> f64 {
    let (r, kbits) = reduce_quarter_turns(x);
    let (s, c) = sincos_kernel(r);
    let q = kbits.wrapping_add(quarter);
    let odd = (q & 1).wrapping_neg(); // all ones in odd quadrants
    let v = (c.to_bits() & odd) | (s.to_bits() & !odd);
    f64::from_bits(v ^ ((q & 2) << 62))
}

/// Taylor coefficients (−1)^i/(2i+1)! of sin, i = 1 … 8 (to r¹⁷; the remainder on |r| ≤ π/4
/// is below 10⁻¹⁹ relative).
pub(crate) const SIN_C: [f64; 8] = [
    -1.0 / 6.0,
    1.0 / 120.0,
    -1.0 / 5_040.0,
    1.0 / 362_880.0,
    -1.0 / 39_916_800.0,
    1.0 / 6_227_020_800.0,
    -1.0 / 1_307_674_368_000.0,
    1.0 / 355_687_428_096_000.0,
];
/// Taylor coefficients (−1)^i/(2i)! of cos, i = 2 … 9 (to r¹⁸).
pub(crate) const COS_C: [f64; 8] = [
    1.0 / 24.0,
    -1.0 / 720.0,
    1.0 / 40_320.0,
    -1.0 / 3_628_800.0,
    1.0 / 479_001_600.0,
    -1.0 / 87_178_291_200.0,
    1.0 / 20_922_789_888_000.0,
    -1.0 / 6_402_373_705_728_000.0,
];

/// Σ c_i z^i by Estrin's scheme (a dependency chain of depth 3 instead of Horner's 7, so the
/// lanes' multiplies overlap; the terms are scaled by z ≤ 0.62 against the kernel's leading
/// ones, so their rounding stays far below the result's ulp).
#[inline(always)]
fn estrin(c: &[f64; 8], z: f64) -> f64 {
    let z2 = z * z;
    let z4 = z2 * z2;
    let a = (c[0] + c[1] * z) + z2 * (c[2] + c[3] * z);
    let b = (c[4] + c[5] * z) + z2 * (c[6] + c[7] * z);
    a + z4 * b
}

/// (sin r, cos r) on |r| ≲ π/4: sin r = r + r·z·P(z) and cos r = 1 − z/2 + z²·Q(z), z = r²,
/// the rounding of 1 − z/2 recovered exactly (1 − w is exact for w ∈ [½, 1]).
#[inline(always)]
fn sincos_kernel(r: f64) -> (f64, f64) {
    let z = r * r;
    let s = r + (r * z) * estrin(&SIN_C, z);
    let hz = 0.5 * z;
    let w = 1.0 - hz;
    let c = w + (((1.0 - w) - hz) + (z * z) * estrin(&COS_C, z));
    (s, c)
}

/// sin x for |x| ≤ [`TRIG_LIMIT`], branch-free (selects only), so a loop over lanes
/// vectorizes; within 1 ulp of libm on 10⁶ points (`tests/math.rs`). Use [`sin`] for any x.
#[inline(always)]
pub fn sin_reduced(x: f64) -> f64 {
    let v = sincos_select(x, 0);
    // sin(±0) = ±0 (the reduction's TwoSum turns −0 into +0).
    if x == 0.0 {
        x
    } else {
        v
    }
}

/// cos x for |x| ≤ [`TRIG_LIMIT`], like [`sin_reduced`] a quarter turn on.
#[inline(always)]
pub fn cos_reduced(x: f64) -> f64 {
    sincos_select(x, 1)
}

/// sin x for every x: [`sin_reduced`], libm's beyond [`TRIG_LIMIT`] and for non-finite x.
#[inline(always)]
pub fn sin(x: f64) -> f64 {
    if x.abs() <= TRIG_LIMIT {
        sin_reduced(x)
    } else {
        x.sin()
    }
}

/// cos x for every x (see [`sin`]).
#[inline(always)]
pub fn cos(x: f64) -> f64 {
    if x.abs() <= TRIG_LIMIT {
        cos_reduced(x)
    } else {
        x.cos()
    }
}

/// tan x for |x| ≤ [`TRIG_LIMIT`], branch-free: the reduction of [`sin_reduced`] kept as a
/// double-double r = rh + rl, sin r and cos r as double-doubles from the same Taylor kernels
/// (the heads' roundings recovered by TwoSum, rl entering to first order), then sin r / cos r
/// in even quadrants and −cos r / sin r in odd ones: one division of double-doubles, its
/// operands selected by integer masks, its remainder recovered by Dekker's product. Within
/// 2 ulp of libm on 10⁶ points (`tests/math.rs`). Use [`tan`] for any x.
#[inline(always)]
pub fn tan_reduced(x: f64) -> f64 {
    let (r0, r1, kbits) = reduce_quarter_turns_parts(x);
    let (rh, rl) = fast_two_sum(r0, r1);
    let (zh, zl) = two_prod(rh, rh);
    let zl = zl + 2.0 * rh * rl;
    let z = zh + zl;
    // sin r = r + r·z·P(z).
    let (sh, sl) = fast_two_sum(rh, (rh * z) * estrin(&SIN_C, z));
    let sl = sl + rl;
    // cos r = 1 − z/2 + z²·Q(z) with z/2 = zh/2 + zl/2 (zh/2 exact).
    let hz = 0.5 * zh;
    let w = 1.0 - hz;
    let (ch, cl) = fast_two_sum(
        w,
        (((1.0 - w) - hz) - 0.5 * zl) + (z * z) * estrin(&COS_C, z),
    );
    let cl = cl - rl * sh;
    let odd = (kbits & 1).wrapping_neg();
    let pick = |a: f64, b: f64| f64::from_bits((a.to_bits() & odd) | (b.to_bits() & !odd));
    let (nh, nl) = (pick(-ch, sh), pick(-cl, sl));
    let (dh, dl) = (pick(sh, ch), pick(sl, cl));
    let q = nh / dh;
    let (p, pe) = two_prod(q, dh);
    let v = q + ((((nh - p) - pe) + nl) - q * dl) / dh;
    // tan(±0) = ±0.
    if x == 0.0 {
        x
    } else {
        v
    }
}

/// tan x for every x: [`tan_reduced`], libm's beyond [`TRIG_LIMIT`] and for non-finite x.
#[inline(always)]
pub fn tan(x: f64) -> f64 {
    if x.abs() <= TRIG_LIMIT {
        tan_reduced(x)
    } else {
        x.tan()
    }
}

/// The sign bit of a double.
const SIGN: u64 = 1 << 63;

/// Beyond this |x|, tanh x rounds to ±1 (1 − tanh 22 ≈ 1.6·10⁻¹⁹ < 2⁻⁵³).
pub(crate) const TANH_SATURATION: f64 = 22.0;

/// tanh x = sign(x)·e/(e + 2) with e = e^{2|x|} − 1, branch-free for every x. e comes from
/// [`exp`]'s reduction and polynomial without the cancellation of e^{2|x|} − 1: with
/// 2|x| = k·ln 2 + r, e = 2^k·(e^r − 1) + (2^k − 1), where e^r − 1 is the polynomial itself and
/// 2^k − 1 is exact (k ≤ 53 once |x| ≤ 18; beyond, its rounding is below 2⁻⁵³ relative). r,
/// e^r − 1, e, e + 2 and the quotient are carried as double-doubles (TwoSum, Dekker's product),
/// so only the polynomial's own rounding and the last addition remain. |x| is clamped at
/// [`TANH_SATURATION`], where the quotient rounds to 1. Signed zeros kept, NaN propagated;
/// within 2 ulp of libm on 10⁶ points (`tests/math.rs`).
#[inline(always)]
pub fn tanh(x: f64) -> f64 {
    let a = x.abs();
    // (A comparison, not `min`, so that NaN stays NaN.)
    let a = if a > TANH_SATURATION {
        TANH_SATURATION
    } else {
        a
    };
    let u = 2.0 * a;
    let kd = u * LOG2_E + ROUND_SHIFT;
    let k = (kd.to_bits() as i64).wrapping_sub(ROUND_SHIFT.to_bits() as i64);
    let kf = kd - ROUND_SHIFT;
    // r = (u − k·LN2_HI) − k·LN2_LO = rh + rl (the first difference is exact).
    let (rh, rl) = two_sum(u - kf * LN2_HI, -(kf * LN2_LO));
    // e^r − 1 = rh + rh²·P(rh) + rl·e^rh (to first order in rl).
    let (qh, ql) = fast_two_sum(rh, expm1_tail(rh));
    let ql = ql + rl * (1.0 + rh);
    let p = pow2i(k);
    let (eh, el) = two_sum(p * qh, p - 1.0);
    let el = el + p * ql;
    let (dh, dl) = two_sum(eh, 2.0);
    let dl = dl + el;
    let t = eh / dh;
    let (pp, pe) = two_prod(t, dh);
    let t = t + ((((eh - pp) - pe) + el) - t * dl) / dh;
    let t = f64::from_bits(t.to_bits() | (x.to_bits() & SIGN));
    if x.is_nan() {
        x
    } else {
        t
    }
}

// --- double-double arithmetic (Dekker 1971), without fused multiply-add ----------------------

/// 2²⁷ + 1: Veltkamp's splitting constant for doubles.
const SPLIT: f64 = 134_217_729.0;

/// a = hi + lo with hi holding the upper 26 bits (|a| < 2⁹⁹⁶).
#[inline(always)]
fn split(a: f64) -> (f64, f64) {
    let c = SPLIT * a;
    let hi = c - (c - a);
    (hi, a - hi)
}

/// a·b = p + e exactly (barring underflow), by Dekker's product.
#[inline(always)]
fn two_prod(a: f64, b: f64) -> (f64, f64) {
    let p = a * b;
    let (ah, al) = split(a);
    let (bh, bl) = split(b);
    (p, ((ah * bh - p) + ah * bl + al * bh) + al * bl)
}

/// a + b = s + e exactly, for |a| ≥ |b| (or a = 0).
#[inline(always)]
fn fast_two_sum(a: f64, b: f64) -> (f64, f64) {
    let s = a + b;
    (s, b - (s - a))
}

/// a + b = s + e exactly, for any a, b (Knuth's TwoSum).
#[inline(always)]
fn two_sum(a: f64, b: f64) -> (f64, f64) {
    let s = a + b;
    let bb = s - a;
    (s, (a - (s - bb)) + (b - bb))
}

/// 2/3 as a double-double.
const TWO_THIRDS: (f64, f64) = (0.666_666_666_666_666_6, 3.700_743_415_417_188e-17);

/// Coefficients 2/(2i + 5), i = 0 … 11, of ln m = 2s + (2/3)s³ + s⁵·Σ c_i s^{2i} (to s²⁷: the
/// first omitted term is below 10⁻²³ of ln m for |s| ≤ 0.1716).
const LN_TAIL: [f64; 12] = [
    2.0 / 5.0,
    2.0 / 7.0,
    2.0 / 9.0,
    2.0 / 11.0,
    2.0 / 13.0,
    2.0 / 15.0,
    2.0 / 17.0,
    2.0 / 19.0,
    2.0 / 21.0,
    2.0 / 23.0,
    2.0 / 25.0,
    2.0 / 27.0,
];

/// ln x as a double-double hi + lo for finite x > 0, to about 2⁻⁶³ relative: x = 2^k·m as in
/// [`ln`], s = (m − 1)/(m + 1) as a double-double (the quotient's remainder recovered by
/// Dekker's product), ln m = 2s + (2/3)s³ in double-double plus s⁵·P(s²) in double (at most
/// 1.8·10⁻⁴ of ln m, so its own rounding stays near 2⁻⁶³ of the total), and k·ln 2 with the
/// exact k·LN2_HI.
#[inline(always)]
fn ln_dd(x: f64) -> (f64, f64) {
    let (k, m) = ln_split(x);
    let f = m - 1.0;
    let (dh, dl) = fast_two_sum(2.0, f);
    let sh = f / dh;
    let (p, pe) = two_prod(sh, dh);
    // f − p is exact (Sterbenz: p is within an ulp of f).
    let sl = (((f - p) - pe) - sh * dl) / dh;
    let (q, qe) = two_prod(sh, sh);
    let qe = qe + 2.0 * sh * sl;
    let (t, te) = two_prod(q, sh);
    let te = te + (q * sl + qe * sh);
    let (u, ue) = two_prod(TWO_THIRDS.0, t);
    let ue = ue + (TWO_THIRDS.0 * te + TWO_THIRDS.1 * t);
    let mut poly = LN_TAIL[11];
    for &c in LN_TAIL[..11].iter().rev() {
        poly = poly * q + c;
    }
    let rest = (t * q) * poly;
    let (h, e) = fast_two_sum(2.0 * sh, u);
    let lo = e + ((2.0 * sl + ue) + rest);
    let (h2, e2) = two_sum(k * LN2_HI, h);
    fast_two_sum(h2, e2 + (lo + k * LN2_LO))
}

/// Beyond this |y·ln x|, [`pow`] leaves the value to libm (its result would be near overflow
/// or subnormal).
pub(crate) const POW_EXPONENT_LIMIT: f64 = 708.0;
/// Beyond this |y|, [`pow`] leaves the value to libm (Dekker's split needs |y| well below 2⁹⁹⁶).
pub(crate) const POW_Y_LIMIT: f64 = 1_152_921_504_606_846_976.0; // 2⁶⁰

/// x^y = e^{y·ln x} on its ordinary domain, branch-free, NaN elsewhere (where [`pow`] takes
/// libm's value): x > 0 finite, |y| < 2⁶⁰ and |y·ln x| ≤ 708 (a normal result). ln x comes as a
/// double-double ([`ln_dd`]); w = y·ln x = wh + wl by Dekker's product; e^w is [`exp`]'s
/// reduction of wh with wl added to the reduced argument, so the error of a large exponent
/// (|w| up to 708, i.e. 2⁹·ulp(w) of absolute error if w were rounded once) does not reach
/// the result. Within 2 ulp of libm on 10⁶ points (`tests/math.rs`).
#[inline(always)]
pub fn pow_ordinary(x: f64, y: f64) -> f64 {
    let xs = if x > 0.0 && x < f64::INFINITY { x } else { 1.0 };
    let ys = if y.abs() < POW_Y_LIMIT { y } else { 0.0 };
    let (lh, ll) = ln_dd(xs);
    let (wh, we) = two_prod(ys, lh);
    let wl = we + ys * ll;
    let inside = wh.abs() <= POW_EXPONENT_LIMIT;
    let whc = if inside { wh } else { 0.0 };
    let (k, kf, r) = reduce_ln2(whc);
    let r = r + wl;
    let v = scale_pow2(1.0 + (r + expm1_tail(r)), k, kf);
    let ordinary = inside && x > 0.0 && x < f64::INFINITY && y.abs() < POW_Y_LIMIT;
    if ordinary {
        v
    } else {
        f64::NAN
    }
}

/// x^y for every x, y: [`pow_ordinary`] on its domain, libm's `pow` elsewhere (negative or
/// zero x, infinities, NaN, results near overflow or subnormal).
#[inline(always)]
pub fn pow(x: f64, y: f64) -> f64 {
    let v = pow_ordinary(x, y);
    if v.is_nan() {
        x.powf(y)
    } else {
        v
    }
}

// --- lane arrays -----------------------------------------------------------------------------
//
// The forms the interpreter applies to a register of `L` lanes. Each calls its function
// directly inside the loop over lanes: passed as a function item through a closure parameter,
// a function as large as `pow_ordinary` or `tan_reduced` is called once per lane instead of
// inlined (measured: `benches/math.rs`), and the loop is not vectorized.

/// `f` on every lane of `x`, the call inlined into the loop.
macro_rules! lanes {
    // The loop itself, written once: `$f` called directly on every lane of `$x`.
    (@map $f:path, $x:expr) => {{
        let mut out = [0.0; L];
        for l in 0..L {
            out[l] = $f($x[l]);
        }
        out
    }};
    ($(#[$m:meta])* $name:ident = $f:path) => {
        $(#[$m])*
        #[inline(always)]
        pub fn $name<const L: usize>(x: &[f64; L]) -> [f64; L] {
            lanes!(@map $f, x)
        }
    };
    ($(#[$m:meta])* $name:ident = $f:path, beyond TRIG_LIMIT $libm:path) => {
        $(#[$m])*
        #[inline(always)]
        pub fn $name<const L: usize>(x: &[f64; L]) -> [f64; L] {
            let mut out = lanes!(@map $f, x);
            for l in 0..L {
                if !(x[l].abs() <= TRIG_LIMIT) {
                    out[l] = $libm(x[l]);
                }
            }
            out
        }
    };
}

lanes!(
    /// [`exp`] on every lane.
    exp_lanes = exp
);
lanes!(
    /// [`ln`] on every lane.
    ln_lanes = ln
);
lanes!(
    /// [`tanh`] on every lane.
    tanh_lanes = tanh
);
lanes!(
    /// [`sin`] on every lane: [`sin_reduced`] vectorized, libm's on the rare lanes beyond
    /// [`TRIG_LIMIT`].
    sin_lanes = sin_reduced, beyond TRIG_LIMIT f64::sin
);
lanes!(
    /// [`cos`] on every lane (see [`sin_lanes`]).
    cos_lanes = cos_reduced, beyond TRIG_LIMIT f64::cos
);
lanes!(
    /// [`tan`] on every lane (see [`sin_lanes`]).
    tan_lanes = tan_reduced, beyond TRIG_LIMIT f64::tan
);

/// [`powi`] on every lane.
#[inline(always)]
pub fn powi_lanes<const L: usize>(x: &[f64; L], n: i32) -> [f64; L] {
    let mut out = [0.0; L];
    for l in 0..L {
        out[l] = powi(x[l], n);
    }
    out
}

/// [`pow`] on every lane: [`pow_ordinary`] vectorized, libm's on the rare lanes outside its
/// domain (where it says NaN).
#[inline(always)]
pub fn pow_lanes<const L: usize>(x: &[f64; L], y: &[f64; L]) -> [f64; L] {
    let mut out = [0.0; L];
    for l in 0..L {
        out[l] = pow_ordinary(x[l], y[l]);
    }
    for l in 0..L {
        if out[l].is_nan() {
            out[l] = x[l].powf(y[l]);
        }
    }
    out
}
