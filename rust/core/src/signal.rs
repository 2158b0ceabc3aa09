//! Signals of time in a closed loop: references, disturbances and drifting parameters.
//!
//! A closed loop's [`Signals`] are a vector w(t) of functions of time — the outputs of a
//! program of t (smooth references given as expressions, with the derivatives a relative
//! degree r > 1 needs computed symbolically), then piecewise polynomials ([`Pieces`]: set-point
//! steps and sequences, ramps, splines through sampled references) — and [`Channel`]s that
//! add them, scaled, to what the loop uses:
//!
//! * [`Target::ZRef`] — z_ref(t) of the outer loop v = y_ref^(r)(t) + K(z − z_ref(t)) + K_i ξ;
//! * [`Target::Feedforward`] — the y_ref,i^(r_i)(t) term of that law;
//! * [`Target::YRef`] — y_ref(t) of the integral action ξ̇ = y − y_ref(t) and of the metrics;
//! * [`Target::Input`] — a disturbance d(t) on input j: the plant receives u_j + d_j(t);
//! * [`Target::Slot`] — a disturbance or drift of an uncertain parameter or a constant of the
//!   tape: θ_k(t) = clip(θ_k + c·w(t), lo, hi) (drift within the box).
//!
//! A channel's scale c is 1 or one of the sample's *scenario values*: extra columns of θ after
//! the model's p parameters (a disturbance's size, a drift rate, a reference's amplitude, and
//! the sample time, [`Signals::sample_time_column`]), so each is a Monte Carlo dimension that
//! goes through the deterministic sweep like θ. [`Signals::breaks`] are the times where the
//! right-hand side may jump (a step, a ramp's start): an integration step never crosses them
//! (see [`crate::LaneProblem::next_event`]).

use crate::error::{Error, Result};
use crate::spec::check_finite;
use crate::tape::Program;

/// A piecewise polynomial of time: on [starts[k], starts[k+1]) the value is
/// Σ_j coeffs[k·(d+1) + j] (t − starts[k])^j; before starts[0] segment 0 applies, after the
/// last start the last segment.
#[derive(Debug, Clone, PartialEq)]
pub struct Pieces {
    pub starts: Vec<f64>,
    /// Degree d of every segment.
    pub degree: usize,
    /// (d + 1) coefficients per segment, lowest power first.
    pub coeffs: Vec<f64>,
}

impl Pieces {
    fn validate(&self, i: usize) -> Result<()> {
        let name = format!("signal {i}");
        if self.starts.is_empty() {
            return Err(Error::input(format!("{name}: a piecewise polynomial needs at least one segment")));
        }
        check_finite(&format!("{name} starts"), &self.starts)?;
        if let Some(k) = self.starts.windows(2).position(|w| w[1] <= w[0]) {
            return Err(Error::input(format!(
                "{name}: segment starts must increase, got {} then {}",
                self.starts[k],
                self.starts[k + 1]
            )));
        }
        let want = self.starts.len().checked_mul(self.degree + 1);
        if want != Some(self.coeffs.len()) {
            return Err(Error::input(format!(
                "{name}: {} segments of degree {} need {} coefficients, got {}",
                self.starts.len(),
                self.degree,
                self.starts.len() * (self.degree + 1),
                self.coeffs.len()
            )));
        }
        check_finite(&format!("{name} coefficients"), &self.coeffs)
    }

    /// The value at `t` (Horner's rule in t − starts[k]).
    #[inline]
    pub fn value(&self, t: f64) -> f64 {
        self.value_before(t, f64::INFINITY)
    }

    /// The value at `t` of the segments that start before `limit`: at t = limit, a jump there
    /// is not yet taken (the left limit), which is what a step ending at a break evaluates.
    #[inline]
    pub fn value_before(&self, t: f64, limit: f64) -> f64 {
        let k = self.starts.partition_point(|&s| s <= t && s < limit).saturating_sub(1);
        let d = self.degree;
        let c = &self.coeffs[k * (d + 1)..(k + 1) * (d + 1)];
        let tau = t - self.starts[k];
        let mut acc = c[d];
        for &cj in c[..d].iter().rev() {
            acc = acc * tau + cj;
        }
        acc
    }
}

/// What a [`Channel`] adds its signal to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Target {
    /// Entry j of z_ref (of r).
    ZRef(usize),
    /// The feedforward y_ref,i^(r_i) of output i (of m), added to v_i.
    Feedforward(usize),
    /// Entry i of y_ref (of m): the integral action's and the metrics' reference.
    YRef(usize),
    /// Input j (of m): the plant receives u_j + d_j(t) (after the limits).
    Input(usize),
    /// Tape slot n + k: parameter k (k < p) or constant k − p.
    Slot(usize),
}

/// target += scale · w[signal]; a [`Target::Slot`] is then clipped to [lo, hi].
#[derive(Debug, Clone, PartialEq)]
pub struct Channel {
    pub target: Target,
    pub signal: usize,
    /// Scenario column whose value scales the signal (`None`: 1).
    pub scale: Option<usize>,
    pub lo: f64,
    pub hi: f64,
}

/// The signals of time of a closed loop and where they go (see the module documentation).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Signals {
    /// A program of one slot (t) whose outputs are signals 0 … q − 1.
    pub program: Option<Program>,
    /// Signals q, q + 1, …
    pub pieces: Vec<Pieces>,
    pub channels: Vec<Channel>,
    /// Sorted times where the right-hand side may jump; steps end there.
    pub breaks: Vec<f64>,
    /// Scenario values per sample: columns p … p + n_scenario − 1 of θ.
    pub n_scenario: usize,
    /// The scenario column holding each sample's sample time T_s (sampled-data loops), which
    /// then replaces the spec's fixed one.
    pub sample_time_column: Option<usize>,
}

impl Signals {
    /// Number of signals: the program's outputs, then the pieces.
    pub fn n_signals(&self) -> usize {
        self.program.as_ref().map_or(0, |p| p.n_outputs()) + self.pieces.len()
    }

    /// Whether any signal reaches the loop (a loop without is computed exactly as before
    /// signals existed).
    pub fn active(&self) -> bool {
        !self.channels.is_empty()
    }

    /// Checks every index against the loop's sizes (n states, m inputs, r coordinates, p
    /// parameters, `n_const` constants).
    pub fn validate(&self, m: usize, r: usize, p: usize, n_const: usize) -> Result<()> {
        if let Some(prog) = &self.program {
            if prog.n_slots() != 1 {
                return Err(Error::input(format!(
                    "the signal program must read one slot (t), it reads {}",
                    prog.n_slots()
                )));
            }
        }
        for (i, pc) in self.pieces.iter().enumerate() {
            pc.validate(self.program.as_ref().map_or(0, |p| p.n_outputs()) + i)?;
        }
        let q = self.n_signals();
        for (i, ch) in self.channels.iter().enumerate() {
            let (what, index, len) = match ch.target {
                Target::ZRef(j) => ("z_ref", j, r),
                Target::Feedforward(j) => ("feedforward", j, m),
                Target::YRef(j) => ("y_ref", j, m),
                Target::Input(j) => ("input", j, m),
                Target::Slot(k) => ("parameter or constant", k, p + n_const),
            };
            if index >= len {
                return Err(Error::input(format!(
                    "channel {i}: {what} index {index} is out of range (there are {len})"
                )));
            }
            if ch.signal >= q {
                return Err(Error::input(format!(
                    "channel {i}: signal {} does not exist (there are {q})",
                    ch.signal
                )));
            }
            if let Some(c) = ch.scale {
                if c >= self.n_scenario {
                    return Err(Error::input(format!(
                        "channel {i}: scenario column {c} does not exist (there are {})",
                        self.n_scenario
                    )));
                }
            }
            if ch.lo.is_nan() || ch.hi.is_nan() || ch.lo > ch.hi {
                return Err(Error::input(format!(
                    "channel {i}: clip range [{}, {}] must be ordered",
                    ch.lo, ch.hi
                )));
            }
        }
        check_finite("breaks", &self.breaks)?;
        if let Some(k) = self.breaks.windows(2).position(|w| w[1] <= w[0]) {
            return Err(Error::input(format!(
                "breaks must increase, got {} then {}",
                self.breaks[k],
                self.breaks[k + 1]
            )));
        }
        if let Some(c) = self.sample_time_column {
            if c >= self.n_scenario {
                return Err(Error::input(format!(
                    "the sample-time column {c} does not exist (there are {} scenario columns)",
                    self.n_scenario
                )));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pieces_evaluate_by_segment() {
        // 1 before t = 2 (and extrapolated before 0), then 3 + 0.5 (t − 2)² from t = 2.
        let p = Pieces { starts: vec![0.0, 2.0], degree: 2, coeffs: vec![1.0, 0.0, 0.0, 3.0, 0.0, 0.5] };
        p.validate(0).unwrap();
        assert_eq!(p.value(-1.0), 1.0);
        assert_eq!(p.value(1.999), 1.0);
        assert_eq!(p.value(2.0), 3.0);
        assert_eq!(p.value(4.0), 5.0);
        // A step ending at the break sees the left limit there.
        assert_eq!(p.value_before(2.0, 2.0), 1.0);
        assert_eq!(p.value_before(2.0, 3.0), 3.0);
        let bad = Pieces { starts: vec![0.0, 0.0], degree: 0, coeffs: vec![1.0, 2.0] };
        assert!(bad.validate(0).is_err());
        let short = Pieces { starts: vec![0.0], degree: 1, coeffs: vec![1.0] };
        assert!(short.validate(0).is_err());
    }

    #[test]
    fn channels_are_checked_against_the_loop() {
        let one = Pieces { starts: vec![0.0], degree: 0, coeffs: vec![1.0] };
        let ch = |target, signal, scale| Channel { target, signal, scale, lo: f64::NEG_INFINITY, hi: f64::INFINITY };
        let good = Signals { pieces: vec![one], channels: vec![ch(Target::Input(0), 0, Some(0))], n_scenario: 1, ..Signals::default() };
        good.validate(1, 2, 1, 0).unwrap();
        for (s, want) in [
            (Signals { channels: vec![ch(Target::Input(1), 0, None)], ..good.clone() }, "input index 1"),
            (Signals { channels: vec![ch(Target::ZRef(0), 1, None)], ..good.clone() }, "signal 1 does not exist"),
            (Signals { channels: vec![ch(Target::Slot(0), 0, Some(1))], ..good.clone() }, "scenario column 1"),
            (Signals { breaks: vec![1.0, 1.0], ..good.clone() }, "breaks must increase"),
            (Signals { sample_time_column: Some(2), ..good.clone() }, "sample-time column 2"),
        ] {
            match s.validate(1, 2, 1, 0) {
                Err(Error::Input(msg)) => assert!(msg.contains(want), "{msg:?} lacks {want:?}"),
                other => panic!("{want}: {other:?}"),
            }
        }
    }
}
