//! The engine's elementary functions over lane arrays against libm's, per value.
//!
//! Each function is applied to 4096 blocks of 8 lanes (the sweep's lane count), as the
//! interpreter applies a tape instruction; the engine's version is the loop rustc vectorizes
//! (SSE2 here, without the AVX2 copy the sweep adds), libm's is one call per value. Prints ns
//! per value for both and their ratio, medians of 21 interleaved rounds; the inputs are the
//! ranges a model uses (angles for the trigonometric functions, |y ln x| ≤ 50 for pow).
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

/// A deterministic uniform sample in [lo, hi) (xorshift; no dependency for a bench input).
fn inputs(seed: u64, lo: f64, hi: f64) -> Vec<[f64; LANES]> {
    let mut s = seed | 1;
    let mut next = move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        lo + (hi - lo) * ((s >> 11) as f64 / (1u64 << 53) as f64)
    };
    (0..BLOCKS)
        .map(|_| std::array::from_fn(|_| next()))
        .collect()
}

#[inline(never)]
fn run1(xs: &[[f64; LANES]], out: &mut [[f64; LANES]], f: impl Fn(f64) -> f64) {
    for (o, x) in out.iter_mut().zip(xs) {
        for l in 0..LANES {
            o[l] = f(x[l]);
        }
    }
}

#[inline(never)]
fn run2(
    xs: &[[f64; LANES]],
    ys: &[[f64; LANES]],
    out: &mut [[f64; LANES]],
    f: impl Fn(f64, f64) -> f64,
) {
    for ((o, x), y) in out.iter_mut().zip(xs).zip(ys) {
        for l in 0..LANES {
            o[l] = f(x[l], y[l]);
        }
    }
}

fn ns_per_value(mut f: impl FnMut()) -> f64 {
    let t = Instant::now();
    f();
    t.elapsed().as_secs_f64() * 1e9 / (BLOCKS * LANES) as f64
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    if std::env::args().any(|a| a == "--list" || a == "--test") {
        return;
    }
    let angles = inputs(1, -4.0, 4.0);
    let args = inputs(2, -20.0, 20.0);
    let bases = inputs(3, 0.01, 10.0);
    let expos = inputs(4, -10.0, 10.0);
    let mut out = vec![[0.0; LANES]; BLOCKS];
    type Unary = (&'static str, fn(f64) -> f64, fn(f64) -> f64, bool);
    let unary: [Unary; 6] = [
        ("exp", math::exp, f64::exp, false),
        ("ln", math::ln, f64::ln, false),
        ("sin", math::sin, f64::sin, true),
        ("cos", math::cos, f64::cos, true),
        ("tan", math::tan, f64::tan, true),
        ("tanh", math::tanh, f64::tanh, false),
    ];
    println!(
        "{:<6} {:>12} {:>12} {:>14}",
        "fn", "engine ns", "libm ns", "engine / libm"
    );
    for (name, ours, theirs, trig) in unary {
        let xs = if trig {
            &angles
        } else if name == "ln" {
            &bases
        } else {
            &args
        };
        let (mut a, mut b) = (Vec::new(), Vec::new());
        for _ in 0..ROUNDS {
            a.push(ns_per_value(|| run1(black_box(xs), &mut out, ours)));
            b.push(ns_per_value(|| run1(black_box(xs), &mut out, theirs)));
        }
        black_box(&out);
        let (a, b) = (median(a), median(b));
        println!("{name:<6} {a:>12.2} {b:>12.2} {:>14.2}", a / b);
    }
    let (mut a, mut b) = (Vec::new(), Vec::new());
    for _ in 0..ROUNDS {
        a.push(ns_per_value(|| {
            run2(black_box(&bases), black_box(&expos), &mut out, math::pow)
        }));
        b.push(ns_per_value(|| {
            run2(black_box(&bases), black_box(&expos), &mut out, f64::powf)
        }));
    }
    black_box(&out);
    let (a, b) = (median(a), median(b));
    println!("{:<6} {a:>12.2} {b:>12.2} {:>14.2}", "pow", a / b);
}
