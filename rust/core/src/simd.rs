//! Which SIMD instruction set the hot loop runs on.
//!
//! The engine is built for the portable x86-64 baseline (SSE2). On CPUs with AVX2 the sweep
//! runs a second copy of the same code compiled with AVX2 enabled: twice as many lanes per
//! instruction. FMA is deliberately *not* enabled: a fused multiply-add rounds once where the
//! portable code rounds twice, and results must be bitwise identical on every machine of a
//! cluster (tested in `tests/simd.rs`). `ROBUSTIOL_SIMD=portable` forces the baseline.

use std::sync::OnceLock;

/// An instruction-set level of the hot loop.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Level {
    /// SSE2 on x86-64, or whatever the target's baseline is elsewhere.
    Portable,
    /// AVX2 (x86-64 only).
    Avx2,
}

impl Level {
    pub fn name(self) -> &'static str {
        match self {
            Level::Portable => "portable",
            Level::Avx2 => "avx2",
        }
    }
}

static LEVEL: OnceLock<Level> = OnceLock::new();
static FORCED: std::sync::atomic::AtomicU8 = std::sync::atomic::AtomicU8::new(0);

/// The level in use: forced by [`force`], else `ROBUSTIOL_SIMD`, else the best the CPU has.
pub fn level() -> Level {
    match FORCED.load(std::sync::atomic::Ordering::Relaxed) {
        1 => return Level::Portable,
        2 => return detected(),
        _ => {}
    }
    *LEVEL.get_or_init(|| match std::env::var("ROBUSTIOL_SIMD").as_deref() {
        Ok("portable") => Level::Portable,
        _ => detected(),
    })
}

/// The best level this CPU supports.
pub fn detected() -> Level {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        return Level::Avx2;
    }
    Level::Portable
}

/// Forces a level for the whole process (`None`: back to the default). For tests and
/// benchmarks that compare the two builds.
pub fn force(level: Option<Level>) {
    let v = match level {
        None => 0,
        Some(Level::Portable) => 1,
        Some(Level::Avx2) => 2,
    };
    FORCED.store(v, std::sync::atomic::Ordering::Relaxed);
}
