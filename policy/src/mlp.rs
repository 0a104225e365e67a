//! MiniGrid networks: separate actor and critic MLPs, `obs -> 64 -> 64 (tanh) -> 7 / 1`.

use std::collections::HashMap;

use candle_core::Tensor;

use crate::error::PolicyError;

/// A fully connected layer `x W^T + b` on `[batch, in]` inputs.
///
/// The bias is added as `ones[batch, 1] x b[1, out]` rather than with a broadcast add:
/// candle's backward of a broadcast is a strided `sum_keepdim` over the batch dimension
/// (a scalar fold), which took ~28% of a MiniGrid PPO update; as a matmul the bias
/// gradient is one small gemm. The forward values are the same (`1 * b` is exact).
#[derive(Clone)]
struct Dense {
    weight: Tensor,
    bias: Tensor,
}

impl Dense {
    fn forward(&self, x: &Tensor) -> Result<Tensor, PolicyError> {
        let batch = x.dim(0)?;
        let out = self.bias.dim(0)?;
        let ones = Tensor::ones((batch, 1), x.dtype(), x.device())?;
        let bias = ones.matmul(&self.bias.reshape((1, out))?)?;
        Ok((x.matmul(&self.weight.t()?)? + bias)?)
    }
}

/// One `in -> hidden -> hidden -> out` tanh MLP.
#[derive(Clone)]
pub struct Mlp {
    fc1: Dense,
    fc2: Dense,
    head: Dense,
}

impl Mlp {
    /// Builds `prefix.{fc1,fc2,head}.{weight,bias}` from `tensors` (already checked by the caller).
    pub fn new(prefix: &str, tensors: &HashMap<String, Tensor>) -> Result<Self, PolicyError> {
        let layer = |name: &str| -> Result<Dense, PolicyError> {
            let get = |p: &str| {
                let key = format!("{prefix}.{name}.{p}");
                tensors
                    .get(&key)
                    .cloned()
                    .ok_or(PolicyError::MissingParam { name: key })
            };
            Ok(Dense {
                weight: get("weight")?,
                bias: get("bias")?,
            })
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
        self.head.forward(&h)
    }
}
