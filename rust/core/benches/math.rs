//! The engine's elementary functions over lane arrays against libm's, per value.
//!
//! Each function is applied to 4096 blocks of 8 lanes (the sweep's lane count) exactly as the
//! interpreter applies a tape instruction, through the lane-array forms of
//! `robustiol_core::math` (`exp_lanes`, …, `pow_lanes`: the fast path vectorized over the
//! block, then libm on the rare lanes outside its domain), built for SSE2 and in the AVX2 copy
//! the sweep runs on CPUs that have it; libm's row is one call per value.
//! Prints ns per value and the ratios to libm, medians of 21 interleaved rounds. The inputs
//! are the ranges a model uses: angles in ±4 for the trigonometric functions, ±20 for exp and
//! tanh, (0.01, 10) for ln and pow's base, ±10 for pow's exponent.
//!
//! ```text
//! cargo bench -p robustiol-core --bench math
//! ```

use std::hint::black_box;
use std::time::Instant;

use robustiol_core::math;

const LANES: usize = 8;
const BLOCKS: usize = 4096;
const ROUNDS: usize = 21;

type Block = [f64; LANES];

/// A deterministic uniform sample in [lo, hi) (xorshift; no dependency for a bench input).
fn inputs(seed: u64, lo: f64, hi: f64) -> Vec<Block> {
    let mut s = seed | 1;
    let mut next = move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        lo + (hi - lo) * ((s >> 11) as f64 / (1u64 << 53) as f64)
    };
    (0..BLOCKS).map(|_| std::array::from_fn(|_| next())).collect()
}

/// `f` (a lane-array function of `robustiol_core::math`, as the interpreter applies it) on
/// every block.
#[inline(always)]
fn run(xs: &[Block], out: &mut [Block], f: impl Fn(&Block) -> Block) {
    for (o, x) in out.iter_mut().zip(xs) {
        *o = f(x);
    }
}

/// libm's `f` on every lane of every block.
#[inline(always)]
fn run_libm(xs: &[Block], out: &mut [Block], f: impl Fn(f64) -> f64) {
    for (o, x) in out.iter_mut().zip(xs) {
        for l in 0..LANES {
            o[l] = f(x[l]);
        }
    }
}

/// [`run`] compiled with AVX2 enabled (without FMA), as the sweep's second copy is.
///
/// # Safety
/// The CPU must support AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn run_avx2(xs: &[Block], out: &mut [Block], f: impl Fn(&Block) -> Block) {
    run(xs, out, f)
}

#[inline(always)]
fn run_pow(pairs: &[(Block, Block)], out: &mut [Block]) {
    for (o, (x, y)) in out.iter_mut().zip(pairs) {
        *o = math::pow_lanes(x, y);
    }
}

/// [`run_pow`] compiled with AVX2 enabled.
///
/// # Safety
/// The CPU must support AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn run_pow_avx2(pairs: &[(Block, Block)], out: &mut [Block]) {
    run_pow(pairs, out)
}

fn ns_per_value(f: impl FnOnce()) -> f64 {
    let t = Instant::now();
    f();
    t.elapsed().as_secs_f64() * 1e9 / (BLOCKS * LANES) as f64
}

fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn report(name: &str, ours: Vec<f64>, avx2: Vec<f64>, libm: Vec<f64>) {
    let (a, v, b) = (median(ours), median(avx2), median(libm));
    println!("{name:<6} {a:>10.2} {v:>10.2} {b:>10.2} {:>14.2} {:>12.2}", a / b, v / b);
}

fn main() {
    if std::env::args().any(|a| a == "--list" || a == "--test") {
        return;
    }
    #[cfg(target_arch = "x86_64")]
    let has_avx2 = std::arch::is_x86_feature_detected!("avx2");
    #[cfg(not(target_arch = "x86_64"))]
    let has_avx2 = false;
    let angles = inputs(1, -4.0, 4.0);
    let args = inputs(2, -20.0, 20.0);
    let bases = inputs(3, 0.01, 10.0);
    let expos = inputs(4, -10.0, 10.0);
    let mut out = vec![[0.0; LANES]; BLOCKS];
    println!("{:<6} {:>10} {:>10} {:>10} {:>14} {:>12}", "fn", "engine ns", "AVX2 ns", "libm ns", "engine / libm", "AVX2 / libm");
    // A macro, not a table of function pointers: each function must be inlined into its own
    // copy of the loop, as the interpreter's instruction loop has it.
    macro_rules! bench {
        ($name:expr, $xs:expr, $ours:expr, $libm:expr) => {{
            let (mut a, mut v, mut b) = (Vec::new(), Vec::new(), Vec::new());
            for _ in 0..ROUNDS {
                a.push(ns_per_value(|| run(black_box($xs), &mut out, $ours)));
                if has_avx2 {
                    // SAFETY: AVX2 was detected.
                    #[cfg(target_arch = "x86_64")]
                    v.push(ns_per_value(|| unsafe { run_avx2(black_box($xs), &mut out, $ours) }));
                }
                b.push(ns_per_value(|| run_libm(black_box($xs), &mut out, $libm)));
            }
            black_box(&out);
            report($name, a, v, b);
        }};
    }
    bench!("exp", &args, |x: &Block| math::exp_lanes(x), f64::exp);
    bench!("ln", &bases, |x: &Block| math::ln_lanes(x), f64::ln);
    bench!("sin", &angles, |x: &Block| math::sin_lanes(x), f64::sin);
    bench!("cos", &angles, |x: &Block| math::cos_lanes(x), f64::cos);
    bench!("tan", &angles, |x: &Block| math::tan_lanes(x), f64::tan);
    bench!("tanh", &args, |x: &Block| math::tanh_lanes(x), f64::tanh);
    // pow: the base and the exponent interleaved in one block pair per step.
    let pairs: Vec<(Block, Block)> = bases.iter().copied().zip(expos.iter().copied()).collect();
    let (mut a, mut v, mut b) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..ROUNDS {
        a.push(ns_per_value(|| run_pow(black_box(&pairs), &mut out)));
        if has_avx2 {
            // SAFETY: AVX2 was detected.
            #[cfg(target_arch = "x86_64")]
            v.push(ns_per_value(|| unsafe { run_pow_avx2(black_box(&pairs), &mut out) }));
        }
        b.push(ns_per_value(|| {
            for (o, (x, y)) in out.iter_mut().zip(black_box(&pairs)) {
                for l in 0..LANES {
                    o[l] = x[l].powf(y[l]);
                }
            }
        }));
    }
    black_box(&out);
    report("pow", a, v, b);
}
