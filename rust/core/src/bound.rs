//! Certified upper bounds of a program output's maximum over a box: branch and bound on the
//! interval enclosures of [`crate::interval`].
//!
//! [`maximize`] bounds sup g over a box of the input slots, where g is one output f of a
//! program, −f or |f| ([`Objective`]); slots with `lo == hi` are fixed. It keeps a priority
//! queue of boxes ordered by their upper bound and always splits the box with the largest:
//!
//! * **upper bound of a box**: the interval enclosure of f over the box (natural extension).
//!   When the caller names the outputs that are the partial derivatives ∂f/∂slot_k of f
//!   ([`MaximizeOptions::gradient`]), it is intersected with the mean-value form
//!   f(X) ⊆ f(c) + Σ_k G_k (X_k − c_k), G_k the enclosure of ∂f/∂slot_k over the box, f(c)
//!   the enclosure at the box's centre c (the tape on the degenerate box [c, c]). The natural
//!   extension converges linearly in the box width, the mean-value form quadratically, which
//!   is what makes functions with a cancelling first-order part (the rest of a linearization)
//!   tractable. With the gradient, a slot over which s·f is monotone on the box (G_k of one
//!   sign) is fixed at the face where s·f is largest (the monotonicity test);
//! * **lower bound**: the lower end of the enclosure of g at each box's centre and at the
//!   root box's corners (up to [`MAX_CORNER_SLOTS`] varying slots), so [`Maximum::lower`] is
//!   a value g certainly reaches (at [`Maximum::argmax`]), not one rounding might have lifted;
//! * **split**: at the middle of the varying slot with the largest width × mag G_k (with the
//!   gradient), else with the largest width relative to the root box;
//! * **stop** when upper − lower ≤ max(abs_tol, rel_tol·|lower|), or when `max_boxes` boxes
//!   have been evaluated (then `converged` is false and `upper` is still valid: the largest
//!   upper bound of the boxes not yet resolved).
//!
//! Boxes whose enclosure is possibly undefined (a division by an interval containing 0, …)
//! have upper bound +∞ and are split first; if one cannot be resolved, `undefined` is true
//! and `upper` is +∞. Boxes that cannot be split further (at the resolution of doubles) keep
//! their bound. For `|f|` the box tree is searched for max f and max −f at once, with one
//! incumbent. The search is deterministic: the same program and arguments give the same
//! result bit for bit, whatever the machine's thread count.
//!
//! **Rigor.** `upper` ≥ sup g over the box for the tape as written (its `f64` constants), under
//! the rounding assumptions of [`crate::interval`]. The mean-value form and the monotonicity
//! test also rely on the gradient outputs really being ∂f/∂slot_k wherever f is defined; they
//! are applied only on boxes where f's own enclosure is defined.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use crate::error::{Error, Result};
use crate::interval::{Interval, IntervalEvaluator};
use crate::tape::Program;

/// What [`maximize`] maximizes: the output f itself, −f, or |f|.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Objective {
    /// sup f.
    Max,
    /// sup (−f) = −inf f.
    Min,
    /// sup |f|.
    Abs,
}

impl Objective {
    /// From `"max"`, `"min"` or `"abs"`.
    pub fn from_name(name: &str) -> Option<Objective> {
        match name {
            "max" => Some(Objective::Max),
            "min" => Some(Objective::Min),
            "abs" => Some(Objective::Abs),
            _ => None,
        }
    }

    /// The signs s of the searches for sup s·f.
    fn signs(self) -> &'static [f64] {
        match self {
            Objective::Max => &[1.0],
            Objective::Min => &[-1.0],
            Objective::Abs => &[1.0, -1.0],
        }
    }
}

/// Settings of [`maximize`].
#[derive(Debug, Clone, PartialEq)]
pub struct MaximizeOptions {
    pub objective: Objective,
    /// `(slot, output)` pairs: output `output` of the program is ∂f/∂slot. Empty: no
    /// gradient (natural interval extension only). Otherwise every varying slot (lo < hi) needs
    /// a pair; pairs for fixed slots are ignored.
    pub gradient: Vec<(usize, usize)>,
    pub rel_tol: f64,
    pub abs_tol: f64,
    /// Most boxes to evaluate (each split evaluates two; the root always is).
    pub max_boxes: u64,
}

impl Default for MaximizeOptions {
    fn default() -> Self {
        MaximizeOptions {
            objective: Objective::Abs,
            gradient: Vec::new(),
            rel_tol: 1e-3,
            abs_tol: 0.0,
            max_boxes: 200_000,
        }
    }
}

/// The outcome of [`maximize`].
#[derive(Debug, Clone, PartialEq)]
pub struct Maximum {
    /// Certified: ≥ the supremum of the objective over the box (+∞ when `undefined`).
    pub upper: f64,
    /// Certified: the objective at `argmax` is ≥ this, so it is ≤ the supremum (−∞ when no
    /// point of the search had a defined value).
    pub lower: f64,
    /// The best point found (all slots; the root box's centre if none was defined).
    pub argmax: Vec<f64>,
    /// Boxes evaluated (for `Abs`, a box counts once for f and once for −f).
    pub boxes: u64,
    /// Whether upper − lower ≤ max(abs_tol, rel_tol·|lower|).
    pub converged: bool,
    /// Whether a box stayed possibly undefined (then `upper` is +∞).
    pub undefined: bool,
}

/// A box of the varying slots waiting in the queue, for the search of sup s·f.
#[derive(Debug)]
struct Node {
    ub: f64,
    seq: u64,
    sign: f64,
    undefined: bool,
    /// The varying slot (index into `vars`) to split at, or `None` if it cannot be split.
    split: Option<usize>,
    boxv: Box<[Interval]>,
}

impl PartialEq for Node {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other) == Ordering::Equal
    }
}
impl Eq for Node {}
impl PartialOrd for Node {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Node {
    /// The largest upper bound first; among equal ones the older box.
    fn cmp(&self, other: &Self) -> Ordering {
        self.ub.total_cmp(&other.ub).then_with(|| other.seq.cmp(&self.seq))
    }
}

/// What evaluating one box gave.
struct Evaluated {
    ub: f64,
    undefined: bool,
    split: Option<usize>,
}

struct Search<'p> {
    output: usize,
    /// The varying slots.
    vars: Vec<usize>,
    root_width: Vec<f64>,
    /// Per varying slot, the output holding ∂f/∂slot (empty: no gradient).
    grad: Vec<usize>,
    /// Inputs of the program: the fixed slots stay, the varying ones are written per box.
    full: Vec<Interval>,
    box_ev: IntervalEvaluator<'p>,
    point_ev: IntervalEvaluator<'p>,
    g: Vec<Interval>,
    centre: Vec<f64>,
    lower: f64,
    argmax: Vec<f64>,
    boxes: u64,
}

impl Search<'_> {
    /// Evaluates the box `b` (varying slots, possibly narrowed in place by the monotonicity
    /// test) for sup s·f; updates the incumbent.
    fn evaluate(&mut self, b: &mut [Interval], s: f64) -> Evaluated {
        self.boxes += 1;
        let (f, f_undef, gdef) = loop {
            for (k, &slot) in self.vars.iter().enumerate() {
                self.full[slot] = b[k];
            }
            self.box_ev.eval_unchecked(&self.full);
            let (f, f_undef) = self.box_ev.out(self.output);
            let mut gdef = !self.grad.is_empty() && !f_undef;
            if gdef {
                for (g, &o) in self.g.iter_mut().zip(&self.grad) {
                    let (v, u) = self.box_ev.out(o);
                    *g = v;
                    gdef &= !u;
                }
            }
            // Monotonicity: where s·∂f/∂x_k has one sign on the box, sup s·f is on a face.
            let mut narrowed = false;
            if gdef {
                for (x, g) in b.iter_mut().zip(&self.g) {
                    if x.lo == x.hi {
                        continue;
                    }
                    let (glo, ghi) = if s > 0.0 { (g.lo, g.hi) } else { (-g.hi, -g.lo) };
                    if glo >= 0.0 {
                        *x = Interval::point(x.hi);
                        narrowed = true;
                    } else if ghi <= 0.0 {
                        *x = Interval::point(x.lo);
                        narrowed = true;
                    }
                }
            }
            if !narrowed {
                break (f, f_undef, gdef);
            }
        };
        // The centre: a rigorous value of f there (incumbent and mean-value form).
        for (k, &slot) in self.vars.iter().enumerate() {
            let c = b[k].mid();
            self.centre[k] = c;
            self.full[slot] = Interval::point(c);
        }
        let (fc, fc_undef) = self.try_point(&[s]);
        let split = self.choose_split(b, gdef);
        if f_undef {
            return Evaluated {
                ub: f64::INFINITY,
                undefined: true,
                split,
            };
        }
        let mut enc = f;
        if gdef && !fc_undef {
            let mut mv = fc;
            for ((g, x), &c) in self.g.iter().zip(b.iter()).zip(&self.centre) {
                mv = mv + *g * (*x - Interval::point(c));
            }
            if let Some(i) = enc.intersect(&mv) {
                enc = i;
            }
        }
        let ub = if s > 0.0 { enc.hi } else { -enc.lo };
        Evaluated {
            ub: if ub.is_nan() { f64::INFINITY } else { ub },
            undefined: false,
            split,
        }
    }

    /// Evaluates f on the degenerate box `self.full` (every slot a point, the varying ones at
    /// `self.centre`) and takes it as the incumbent if s·f there, for a sign s of `signs`,
    /// is certainly larger.
    fn try_point(&mut self, signs: &[f64]) -> (Interval, bool) {
        self.point_ev.eval_unchecked(&self.full);
        let (fc, fc_undef) = self.point_ev.out(self.output);
        if !fc_undef {
            for &s in signs {
                let val = if s > 0.0 { fc.lo } else { -fc.hi };
                if val > self.lower {
                    self.lower = val;
                    for (k, &slot) in self.vars.iter().enumerate() {
                        self.argmax[slot] = self.centre[k];
                    }
                }
            }
        }
        (fc, fc_undef)
    }

    /// The corners of the box `b` as incumbents (maxima on the boundary are common, and box
    /// centres only approach them).
    fn try_corners(&mut self, b: &[Interval], signs: &[f64]) {
        let nv = self.vars.len();
        for mask in 0u32..1 << nv {
            for (k, &slot) in self.vars.iter().enumerate() {
                let c = if mask >> k & 1 == 1 { b[k].hi } else { b[k].lo };
                self.centre[k] = c;
                self.full[slot] = Interval::point(c);
            }
            self.try_point(signs);
        }
    }

    /// The varying slot to split `b` at: largest width × mag G_k with the gradient (when some
    /// score is positive), else largest width relative to the root; `None` if no slot can be
    /// halved any more.
    fn choose_split(&self, b: &[Interval], gdef: bool) -> Option<usize> {
        let splittable = |k: usize| {
            let m = b[k].mid();
            b[k].lo < m && m < b[k].hi
        };
        let pick = |score: &dyn Fn(usize) -> f64| -> Option<(usize, f64)> {
            let mut best: Option<(usize, f64)> = None;
            for k in 0..b.len() {
                if !splittable(k) {
                    continue;
                }
                let v = score(k);
                let v = if v.is_nan() { f64::INFINITY } else { v };
                if best.is_none_or(|(_, bv)| v > bv) {
                    best = Some((k, v));
                }
            }
            best
        };
        if gdef {
            if let Some((k, v)) = pick(&|k| b[k].width() * self.g[k].mag()) {
                if v > 0.0 {
                    return Some(k);
                }
            }
        }
        pick(&|k| b[k].width() / self.root_width[k]).map(|(k, _)| k)
    }
}

/// Up to this many varying slots, the root box's 2^n corners are tried as incumbents.
pub const MAX_CORNER_SLOTS: usize = 10;

fn tolerance(lower: f64, rel_tol: f64, abs_tol: f64) -> f64 {
    abs_tol.max(rel_tol * lower.abs())
}

/// Bounds the maximum of `opts.objective` applied to output `output` of `prog` over the box
/// `lo ≤ slots ≤ hi` (see the module documentation).
///
/// Errors ([`Error::Input`]): `lo`/`hi` not of length `n_slots`, non-finite, or `lo > hi`;
/// `output` or a gradient entry out of range; a varying slot without a gradient entry when a
/// gradient is given; a slot named twice in the gradient; tolerances negative or NaN;
/// `max_boxes` zero.
pub fn maximize(prog: &Program, output: usize, lo: &[f64], hi: &[f64], opts: &MaximizeOptions) -> Result<Maximum> {
    let ns = prog.n_slots();
    if lo.len() != ns || hi.len() != ns {
        return Err(Error::input(format!(
            "the box must have one bound per slot: the program has {ns} slots, got lo of length {} and hi of length {}",
            lo.len(),
            hi.len()
        )));
    }
    for s in 0..ns {
        if !lo[s].is_finite() || !hi[s].is_finite() {
            return Err(Error::input(format!(
                "the box must be finite: slot {s} has bounds [{}, {}]",
                lo[s], hi[s]
            )));
        }
        if lo[s] > hi[s] {
            return Err(Error::input(format!("slot {s}: lo = {} > hi = {}", lo[s], hi[s])));
        }
    }
    let no = prog.n_outputs();
    if output >= no {
        return Err(Error::input(format!(
            "output index {output} out of range: the program has {no} outputs"
        )));
    }
    let bad_tol = |t: f64| t.is_nan() || t < 0.0;
    if bad_tol(opts.rel_tol) || bad_tol(opts.abs_tol) {
        return Err(Error::input(format!(
            "rel_tol and abs_tol must be ≥ 0, got {} and {}",
            opts.rel_tol, opts.abs_tol
        )));
    }
    if opts.max_boxes == 0 {
        return Err(Error::input("max_boxes must be at least 1"));
    }
    let vars: Vec<usize> = (0..ns).filter(|&s| lo[s] < hi[s]).collect();
    let mut grad_of_slot: Vec<Option<usize>> = vec![None; ns];
    for &(slot, out) in &opts.gradient {
        if slot >= ns {
            return Err(Error::input(format!(
                "gradient entry ({slot}, {out}): slot {slot} out of range (n_slots = {ns})"
            )));
        }
        if out >= no {
            return Err(Error::input(format!(
                "gradient entry ({slot}, {out}): output {out} out of range (n_outputs = {no})"
            )));
        }
        if grad_of_slot[slot].replace(out).is_some() {
            return Err(Error::input(format!("gradient names slot {slot} twice")));
        }
    }
    let grad: Vec<usize> = if opts.gradient.is_empty() {
        Vec::new()
    } else {
        let mut g = Vec::with_capacity(vars.len());
        for &s in &vars {
            match grad_of_slot[s] {
                Some(o) => g.push(o),
                None => {
                    return Err(Error::input(format!(
                        "gradient has no entry for slot {s}, which varies over [{}, {}] (give every varying slot its derivative output)",
                        lo[s], hi[s]
                    )))
                }
            }
        }
        g
    };
    let mut wanted = vec![output];
    wanted.extend(&grad);
    let nv = vars.len();
    let mut search = Search {
        output,
        root_width: vars.iter().map(|&s| Interval::new(lo[s], hi[s]).width()).collect(),
        grad,
        full: (0..ns).map(|s| Interval::new(lo[s], hi[s])).collect(),
        box_ev: IntervalEvaluator::for_outputs(prog, &wanted)?,
        point_ev: IntervalEvaluator::for_outputs(prog, &[output])?,
        g: vec![Interval::ENTIRE; nv],
        centre: vec![0.0; nv],
        lower: f64::NEG_INFINITY,
        argmax: (0..ns).map(|s| Interval::new(lo[s], hi[s]).mid()).collect(),
        boxes: 0,
        vars,
    };
    let tol = |lower: f64| tolerance(lower, opts.rel_tol, opts.abs_tol);
    let done = |upper: f64, lower: f64| lower > f64::NEG_INFINITY && upper - lower <= tol(lower);

    let mut heap: BinaryHeap<Node> = BinaryHeap::new();
    let mut seq = 0u64;
    // Largest upper bound of the boxes no longer in the queue (pruned or unsplittable).
    let mut settled = f64::NEG_INFINITY;
    let mut open_undefined = 0usize;
    let mut settled_undefined = false;
    let root: Vec<Interval> = search.vars.iter().map(|&s| Interval::new(lo[s], hi[s])).collect();
    if nv <= MAX_CORNER_SLOTS {
        search.try_corners(&root, opts.objective.signs());
    }
    let mut pending: Vec<(Box<[Interval]>, f64)> = opts
        .objective
        .signs()
        .iter()
        .map(|&s| (root.clone().into_boxed_slice(), s))
        .collect();
    let mut converged = false;
    loop {
        // Evaluate the new boxes and queue (or settle) them.
        for (mut b, s) in pending.drain(..) {
            let e = search.evaluate(&mut b, s);
            let threshold = if search.lower > f64::NEG_INFINITY {
                search.lower + tol(search.lower)
            } else {
                f64::NEG_INFINITY
            };
            if e.undefined || e.ub > threshold {
                open_undefined += e.undefined as usize;
                heap.push(Node {
                    ub: e.ub,
                    seq,
                    sign: s,
                    undefined: e.undefined,
                    split: e.split,
                    boxv: b,
                });
                seq += 1;
            } else {
                settled = settled.max(e.ub);
            }
        }
        let top_ub = heap.peek().map_or(f64::NEG_INFINITY, |n| n.ub);
        let upper = top_ub.max(settled).max(search.lower);
        if done(upper, search.lower) {
            converged = true;
            break;
        }
        if settled_undefined || heap.is_empty() || search.boxes + 2 > opts.max_boxes {
            break;
        }
        let Some(node) = heap.pop() else { break };
        open_undefined -= node.undefined as usize;
        match node.split {
            None => {
                settled = settled.max(node.ub);
                settled_undefined |= node.undefined;
            }
            Some(k) => {
                let mut left = node.boxv;
                let mut right = left.clone();
                let m = left[k].mid();
                left[k].hi = m;
                right[k].lo = m;
                pending.push((left, node.sign));
                pending.push((right, node.sign));
            }
        }
    }
    let top_ub = heap.peek().map_or(f64::NEG_INFINITY, |n| n.ub);
    let undefined = settled_undefined || open_undefined > 0;
    let mut upper = top_ub.max(settled).max(search.lower);
    if undefined {
        upper = f64::INFINITY;
        converged = false;
    }
    Ok(Maximum {
        upper,
        lower: search.lower,
        argmax: search.argmax,
        boxes: search.boxes,
        converged,
        undefined,
    })
}
