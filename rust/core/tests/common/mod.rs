//! Helpers shared by the integration tests: a deterministic generator and a builder of
//! straight-line tape programs. Each test crate uses part of them (hence `dead_code`).
#![allow(dead_code)]

use robustiol_core::{Instr, Op, Program};

/// xorshift64* (Vigna 2016): deterministic values, no dependency. The tuple field is the
/// state (any nonzero value); [`Rng::new`] mixes a seed into a nonzero state.
pub struct Rng(pub u64);

impl Rng {
    /// A generator from any seed (0 included).
    pub fn new(seed: u64) -> Self {
        Rng(seed ^ 0x9E37_79B9_7F4A_7C15 | 1)
    }
    pub fn next_u64(&mut self) -> u64 {
        let mut x = self.0;
        x ^= x >> 12;
        x ^= x << 25;
        x ^= x >> 27;
        self.0 = x;
        x.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    /// Uniform in 0..n (n > 0; modulo bias is irrelevant here).
    pub fn below(&mut self, n: u64) -> u64 {
        self.next_u64() % n
    }
    /// Uniform in [0, 1) with 53 random bits.
    pub fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    /// Uniform in [lo, hi).
    pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }
}

/// A straight-line program built one instruction (and one register) at a time.
#[derive(Default)]
pub struct Builder {
    consts: Vec<f64>,
    instrs: Vec<Instr>,
}

impl Builder {
    pub fn push(&mut self, op: Op, a: u32, b: u32) -> u32 {
        let dst = self.instrs.len() as u32;
        self.instrs.push(Instr::new(op, dst, a, b));
        dst
    }
    pub fn load(&mut self, slot: u32) -> u32 {
        self.push(Op::Load, slot, 0)
    }
    pub fn c(&mut self, v: f64) -> u32 {
        self.consts.push(v);
        self.push(Op::Const, self.consts.len() as u32 - 1, 0)
    }
    pub fn un(&mut self, op: Op, a: u32) -> u32 {
        self.push(op, a, 0)
    }
    pub fn bin(&mut self, op: Op, a: u32, b: u32) -> u32 {
        self.push(op, a, b)
    }
    pub fn powi(&mut self, a: u32, n: i32) -> u32 {
        self.push(Op::PowI, a, n as u32)
    }
    pub fn build(self, n_slots: u32, outputs: Vec<u32>) -> Program {
        let n = self.instrs.len() as u32;
        Program::new(n_slots, n, self.consts, self.instrs, outputs).expect("valid program")
    }
}
