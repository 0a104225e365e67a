//! MiniGrid networks: separate actor and critic MLPs, `obs -> 64 -> 64 (tanh) -> 7 / 1`.

use std::collections::HashMap;

use candle_core::{Module, Tensor};
use candle_nn::Linear;

use crate::error::PolicyError;

/// One `in -> hidden -> hidden -> out` tanh MLP.
#[derive(Clone)]
pub struct Mlp {
    fc1: Linear,
    fc2: Linear,
    head: Linear,
}

impl Mlp {
    /// Builds `prefix.{fc1,fc2,head}.{weight,bias}` from `tensors` (already checked by the caller).
    pub fn new(prefix: &str, tensors: &HashMap<String, Tensor>) -> Result<Self, PolicyError> {
        let layer = |name: &str| -> Result<Linear, PolicyError> {
            let get = |p: &str| {
                let key = format!("{prefix}.{name}.{p}");
                tensors
                    .get(&key)
                    .cloned()
                    .ok_or(PolicyError::MissingParam { name: key })
            };
            Ok(Linear::new(get("weight")?, Some(get("bias")?)))
        };
        Ok(Self {
            fc1: layer("fc1")?,
            fc2: layer("fc2")?,
            head: layer("head")?,
        })
    }

    /// `x` is `[batch, in]` f32; returns `[batch, out]`.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor, PolicyError> {
        let h = crate::tanh::tanh(&self.fc1.forward(x)?)?;
        let h = crate::tanh::tanh(&self.fc2.forward(&h)?)?;
        Ok(self.head.forward(&h)?)
    }
}
