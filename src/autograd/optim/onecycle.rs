//! `torch.optim.lr_scheduler.OneCycleLR` (Smith & Topin, super-convergence), as PyTorch
//! computes it. With `initial = max_lr / div_factor` and `min = initial / final_div_factor`,
//! the two phases (or three with `three_phase`) end at steps
//!
//! ```text
//! two phases:   pct_start * total - 1  (initial -> max),  total - 1        (max -> min)
//! three phases: pct_start * total - 1  (initial -> max),  2 * pct * total - 2 (max -> initial),
//!               total - 1 (initial -> min)
//! ```
//! and inside a phase running from step `s0` to `s1` the rate at step `n` is
//! `anneal(start, end, (n - s0) / (s1 - s0))`, where `linear(a, b, x) = (b - a) x + a` and
//! `cos(a, b, x) = b + (a - b) / 2 (cos(pi x) + 1)`. Step 0 is the rate at construction; each
//! `step()` advances by one; stepping past `total_steps` is an error, as in PyTorch.
//! With `cycle_momentum` the momentum (Adam's beta1) runs the other way between
//! `max_momentum` and `base_momentum`.
//!
//! RAFT: `OneCycleLR(opt, lr, num_steps + 100, pct_start=0.05, cycle_momentum=False,
//! anneal_strategy='linear')`, i.e. [`OneCycleLr::raft`].

use serde::{Deserialize, Serialize};

/// How the rate moves inside a phase.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Anneal {
    Linear,
    Cos,
}

impl Anneal {
    fn apply(self, start: f64, end: f64, pct: f64) -> f64 {
        match self {
            Anneal::Linear => (end - start) * pct + start,
            Anneal::Cos => end + (start - end) / 2.0 * ((std::f64::consts::PI * pct).cos() + 1.0),
        }
    }
}

/// Stepping a schedule past its end.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("OneCycleLr: step {step} is past total_steps {total_steps}")]
pub struct ScheduleError {
    pub step: usize,
    pub total_steps: usize,
}

/// The one-cycle schedule and its position (serializable, for checkpoints).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OneCycleLr {
    pub max_lr: f64,
    pub total_steps: usize,
    pub pct_start: f64,
    pub anneal: Anneal,
    pub div_factor: f64,
    pub final_div_factor: f64,
    pub three_phase: bool,
    pub cycle_momentum: bool,
    pub base_momentum: f64,
    pub max_momentum: f64,
    /// The current step (`last_epoch` in PyTorch).
    pub step: usize,
}

/// One phase: ends at `end_step`, moving the rate from `lr.0` to `lr.1` and the momentum
/// from `momentum.0` to `momentum.1`.
struct Phase {
    end_step: f64,
    lr: (f64, f64),
    momentum: (f64, f64),
}

impl OneCycleLr {
    /// PyTorch's defaults: pct_start 0.3, cos, div_factor 25, final_div_factor 1e4, two
    /// phases, momentum cycled between 0.85 and 0.95.
    pub fn new(max_lr: f64, total_steps: usize) -> Self {
        OneCycleLr {
            max_lr,
            total_steps,
            pct_start: 0.3,
            anneal: Anneal::Cos,
            div_factor: 25.0,
            final_div_factor: 1e4,
            three_phase: false,
            cycle_momentum: true,
            base_momentum: 0.85,
            max_momentum: 0.95,
            step: 0,
        }
    }

    /// RAFT's schedule for a run of `num_steps` optimizer steps.
    pub fn raft(max_lr: f64, num_steps: usize) -> Self {
        OneCycleLr {
            pct_start: 0.05,
            anneal: Anneal::Linear,
            cycle_momentum: false,
            ..Self::new(max_lr, num_steps + 100)
        }
    }

    fn phases(&self) -> Vec<Phase> {
        let initial = self.max_lr / self.div_factor;
        let min = initial / self.final_div_factor;
        let total = self.total_steps as f64;
        let up = self.pct_start * total - 1.0;
        let (lo_m, hi_m) = (self.base_momentum, self.max_momentum);
        if self.three_phase {
            vec![
                Phase {
                    end_step: up,
                    lr: (initial, self.max_lr),
                    momentum: (hi_m, lo_m),
                },
                Phase {
                    end_step: 2.0 * self.pct_start * total - 2.0,
                    lr: (self.max_lr, initial),
                    momentum: (lo_m, hi_m),
                },
                Phase {
                    end_step: total - 1.0,
                    lr: (initial, min),
                    momentum: (hi_m, hi_m),
                },
            ]
        } else {
            vec![
                Phase {
                    end_step: up,
                    lr: (initial, self.max_lr),
                    momentum: (hi_m, lo_m),
                },
                Phase {
                    end_step: total - 1.0,
                    lr: (self.max_lr, min),
                    momentum: (lo_m, hi_m),
                },
            ]
        }
    }

    /// `(lr, momentum)` at step `n` (`None` past `total_steps`).
    fn at(&self, n: usize) -> Option<(f64, f64)> {
        if n > self.total_steps {
            return None;
        }
        let phases = self.phases();
        let mut start = 0.0;
        for (i, p) in phases.iter().enumerate() {
            if n as f64 <= p.end_step || i == phases.len() - 1 {
                // A phase of zero length (`pct_start * total_steps == 1` ends the warm-up at
                // step 0): PyTorch divides by zero and raises ZeroDivisionError; here the
                // phase is already at its end, so a 20-step RAFT run starts at the peak.
                let span = p.end_step - start;
                let pct = if span == 0.0 {
                    1.0
                } else {
                    (n as f64 - start) / span
                };
                return Some((
                    self.anneal.apply(p.lr.0, p.lr.1, pct),
                    self.anneal.apply(p.momentum.0, p.momentum.1, pct),
                ));
            }
            start = p.end_step;
        }
        None
    }

    /// The learning rate at step `n`, or `None` past `total_steps`.
    pub fn lr_at(&self, n: usize) -> Option<f64> {
        self.at(n).map(|(lr, _)| lr)
    }

    /// The learning rate for the current step. `step()` never passes `total_steps`; a state
    /// edited or deserialized past it reads the rate at `total_steps`.
    pub fn lr(&self) -> f64 {
        self.lr_at(self.step.min(self.total_steps))
            .unwrap_or(f64::NAN)
    }

    /// The momentum (SGD momentum / Adam beta1) for the current step, if it is cycled.
    pub fn momentum(&self) -> Option<f64> {
        self.cycle_momentum
            .then(|| self.at(self.step.min(self.total_steps)).map(|(_, m)| m))
            .flatten()
    }

    /// Advances one step (`scheduler.step()`).
    pub fn step(&mut self) -> Result<(), ScheduleError> {
        if self.step + 1 > self.total_steps {
            return Err(ScheduleError {
                step: self.step + 1,
                total_steps: self.total_steps,
            });
        }
        self.step += 1;
        Ok(())
    }
}
