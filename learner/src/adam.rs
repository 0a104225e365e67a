//! Adam, written out so its moments can be checkpointed (candle's `AdamW` keeps them private,
//! and its default has weight decay 0.01, which is not the paper's Adam).
//!
//! The update is PyTorch's `torch.optim.Adam` (no weight decay, no amsgrad):
//! `m = b1 m + (1-b1) g`, `v = b2 v + (1-b2) g^2`,
//! `p -= (lr / (1 - b1^t)) * m / (sqrt(v) / sqrt(1 - b2^t) + eps)`.

use candle_core::backprop::GradStore;
use candle_core::{Tensor, Var};

use crate::error::LearnerError;

pub const BETA1: f64 = 0.9;
pub const BETA2: f64 = 0.999;

/// One optimiser over a name-sorted list of vars.
pub struct Adam {
    pub lr: f64,
    pub eps: f64,
    /// Steps taken (the `t` of the bias corrections).
    pub step: u64,
    vars: Vec<(String, Var)>,
    /// First and second moments, in the order of `vars`.
    m: Vec<Tensor>,
    v: Vec<Tensor>,
}

impl Adam {
    pub fn new(vars: Vec<(String, Var)>, lr: f64, eps: f64) -> Result<Self, LearnerError> {
        let m = vars
            .iter()
            .map(|(_, v)| v.zeros_like())
            .collect::<Result<Vec<_>, _>>()?;
        let v = vars
            .iter()
            .map(|(_, v)| v.zeros_like())
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self {
            lr,
            eps,
            step: 0,
            vars,
            m,
            v,
        })
    }

    pub fn vars(&self) -> &[(String, Var)] {
        &self.vars
    }

    /// (name, first moment, second moment) for every var, in name order.
    pub fn moments(&self) -> impl Iterator<Item = (&str, &Tensor, &Tensor)> {
        self.vars
            .iter()
            .zip(self.m.iter().zip(&self.v))
            .map(|((n, _), (m, v))| (n.as_str(), m, v))
    }

    /// Restores moments and the step count (shapes checked).
    pub fn restore(
        &mut self,
        step: u64,
        m: Vec<Tensor>,
        v: Vec<Tensor>,
    ) -> Result<(), LearnerError> {
        if m.len() != self.vars.len() || v.len() != self.vars.len() {
            return Err(LearnerError::Checkpoint {
                path: String::new(),
                reason: format!(
                    "optimiser state has {} moments, the model {} vars",
                    m.len(),
                    self.vars.len()
                ),
            });
        }
        for (((name, var), m), v) in self.vars.iter().zip(&m).zip(&v) {
            if m.dims() != var.dims() || v.dims() != var.dims() {
                return Err(LearnerError::Checkpoint {
                    path: String::new(),
                    reason: format!(
                        "moment of `{name}` has shape {:?}, the var {:?}",
                        m.dims(),
                        var.dims()
                    ),
                });
            }
        }
        self.step = step;
        self.m = m;
        self.v = v;
        Ok(())
    }

    /// One Adam step on every var that has a gradient in `grads`.
    pub fn step(&mut self, grads: &GradStore) -> Result<(), LearnerError> {
        self.step += 1;
        let t = self.step as i32;
        let bias1 = 1.0 - BETA1.powi(t);
        let bias2_sqrt = (1.0 - BETA2.powi(t)).sqrt();
        let step_size = self.lr / bias1;
        for (i, (_, var)) in self.vars.iter().enumerate() {
            let Some(g) = grads.get(var.as_tensor()) else {
                continue;
            };
            let m = ((&self.m[i] * BETA1)? + (g * (1.0 - BETA1))?)?;
            let v = ((&self.v[i] * BETA2)? + (g.sqr()? * (1.0 - BETA2))?)?;
            let denom = ((v.sqrt()? / bias2_sqrt)? + self.eps)?;
            let update = ((&m / &denom)? * step_size)?;
            var.set(&var.as_tensor().sub(&update)?)?;
            self.m[i] = m;
            self.v[i] = v;
        }
        Ok(())
    }
}
