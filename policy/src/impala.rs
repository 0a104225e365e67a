//! Procgen network: the IMPALA ResNet (Espeholt et al. 2018) with a shared trunk.
//!
//! Per ConvSequence: conv3x3 (pad 1) -> max-pool 3x3 stride 2 pad 1 -> 2 residual blocks
//! (relu-conv-relu-conv + skip). Then flatten -> relu -> linear -> relu -> actor/critic heads.

use std::collections::HashMap;

use candle_core::{D, Module, Tensor};
use candle_nn::{Conv2d, Conv2dConfig, Linear};

use crate::error::PolicyError;

/// Spatial size after `stages` max-pools of 3x3 stride 2 pad 1: `out = (n - 1) / 2 + 1`.
pub fn trunk_out_hw(height: usize, width: usize, stages: usize) -> (usize, usize) {
    let pool = |n: usize| (n - 1) / 2 + 1;
    (0..stages).fold((height, width), |(h, w), _| (pool(h), pool(w)))
}

/// `MaxPool2d(kernel 3, stride 2, padding 1)` on `[B, C, H, W]`, built from differentiable ops
/// because candle's `max_pool2d` has no padding and its backward needs kernel == stride.
/// Padding repeats the edge (`pad_with_same`): every window touching the pad also holds the
/// edge value it repeats, so the max equals PyTorch's -inf padding. Separable: rows then columns.
pub fn max_pool_3x3_s2_p1(x: &Tensor) -> Result<Tensor, PolicyError> {
    let x = pool_dim(x, 2)?;
    pool_dim(&x, 3)
}

fn pool_dim(x: &Tensor, dim: usize) -> Result<Tensor, PolicyError> {
    let n = x.dim(dim)?;
    let out = (n - 1) / 2 + 1;
    // Left pad 1 (the window's padding); right pad so that every shifted slice of length
    // 2*out exists (one extra row when n is odd; never part of a kept window).
    let right = 1 + (2 * out).saturating_sub(n);
    let padded = x.pad_with_same(dim, 1, right)?;
    let mut best: Option<Tensor> = None;
    for shift in 0..3 {
        // Elements shift, shift+2, ..., shift+2*(out-1): narrow to 2*out, split into pairs,
        // keep the first of each pair.
        let s = padded.narrow(dim, shift, 2 * out)?.contiguous()?;
        let mut dims = s.dims().to_vec();
        dims[dim] = out;
        dims.insert(dim + 1, 2);
        let s = s.reshape(dims)?.narrow(dim + 1, 0, 1)?.squeeze(dim + 1)?;
        best = Some(match best {
            None => s,
            Some(b) => b.maximum(&s)?,
        });
    }
    Ok(best.expect("three shifts"))
}

#[derive(Clone)]
struct ResBlock {
    conv0: Conv3x3,
    conv1: Conv3x3,
}

impl ResBlock {
    fn forward(&self, x: &Tensor) -> Result<Tensor, PolicyError> {
        let h = self.conv0.forward(&x.relu()?)?;
        let h = self.conv1.forward(&h.relu()?)?;
        Ok((x + h)?)
    }
}

#[derive(Clone)]
struct ConvSequence {
    conv: Conv3x3,
    res: [ResBlock; 2],
}

impl ConvSequence {
    fn forward(&self, x: &Tensor) -> Result<Tensor, PolicyError> {
        let h = self.conv.forward(x)?;
        let h = max_pool_3x3_s2_p1(&h)?;
        let h = self.res[0].forward(&h)?;
        self.res[1].forward(&h)
    }
}

/// The IMPALA trunk + heads.
#[derive(Clone)]
pub struct Impala {
    seqs: Vec<ConvSequence>,
    fc: Linear,
    actor_head: Linear,
    critic_head: Linear,
}

fn get(tensors: &HashMap<String, Tensor>, key: String) -> Result<Tensor, PolicyError> {
    tensors
        .get(&key)
        .cloned()
        .ok_or(PolicyError::MissingParam { name: key })
}

/// A 3x3 convolution, stride 1, zero padding 1 (keeps the spatial size), weight
/// `[Cout, Cin, 3, 3]` as PyTorch.
#[derive(Clone)]
pub struct Conv3x3 {
    weight: Tensor,
    bias: Tensor,
    native: Conv2d,
}

impl Conv3x3 {
    pub fn new(weight: Tensor, bias: Tensor) -> Self {
        let cfg = Conv2dConfig {
            padding: 1,
            ..Default::default()
        };
        let native = Conv2d::new(weight.clone(), Some(bias.clone()), cfg);
        Self {
            weight,
            bias,
            native,
        }
    }

    /// On CPU: im2col (a custom op with a col2im backward) + one batched matmul. candle's
    /// CPU conv2d backward is a naive loop (IMPALA fwd+bwd at batch 256 took 18 s against
    /// PyTorch's 0.65 s). Elsewhere (CUDA): candle's own conv2d.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor, PolicyError> {
        if !x.device().is_cpu() {
            return Ok(self.native.forward(x)?);
        }
        let (b, c, h, w) = x.dims4()?;
        let cout = self.weight.dim(0)?;
        // [B, C * 9, H * W], rows in the weight's [Cin, kh, kw] order.
        let cols = crate::im2col::im2col_3x3(x)?;
        let weight = self.weight.reshape((cout, c * 9))?.broadcast_left(b)?;
        let out = weight.matmul(&cols)?.reshape((b, cout, h, w))?;
        Ok(out.broadcast_add(&self.bias.reshape((1, cout, 1, 1))?)?)
    }
}

fn conv(tensors: &HashMap<String, Tensor>, prefix: &str) -> Result<Conv3x3, PolicyError> {
    Ok(Conv3x3::new(
        get(tensors, format!("{prefix}.weight"))?,
        get(tensors, format!("{prefix}.bias"))?,
    ))
}

fn linear(tensors: &HashMap<String, Tensor>, prefix: &str) -> Result<Linear, PolicyError> {
    Ok(Linear::new(
        get(tensors, format!("{prefix}.weight"))?,
        Some(get(tensors, format!("{prefix}.bias"))?),
    ))
}

impl Impala {
    pub fn new(stages: usize, tensors: &HashMap<String, Tensor>) -> Result<Self, PolicyError> {
        let mut seqs = Vec::new();
        for s in 0..stages {
            let p = format!("trunk.seq{s}");
            let block = |b: usize| -> Result<ResBlock, PolicyError> {
                Ok(ResBlock {
                    conv0: conv(tensors, &format!("{p}.res{b}.conv0"))?,
                    conv1: conv(tensors, &format!("{p}.res{b}.conv1"))?,
                })
            };
            seqs.push(ConvSequence {
                conv: conv(tensors, &format!("{p}.conv"))?,
                res: [block(0)?, block(1)?],
            });
        }
        Ok(Self {
            seqs,
            fc: linear(tensors, "trunk.fc")?,
            actor_head: linear(tensors, "actor_head")?,
            critic_head: linear(tensors, "critic_head")?,
        })
    }

    /// `x` is `[B, H, W, C]` f32 in 0..=255 (NHWC as Procgen gives it). Returns
    /// (`[B, actions]` logits, `[B]` values).
    pub fn forward(&self, x: &Tensor) -> Result<(Tensor, Tensor), PolicyError> {
        // Input scaling obs/255 and NHWC -> NCHW, as the paper's model does.
        let mut h = (x.permute((0, 3, 1, 2))?.contiguous()? / 255.0)?;
        for seq in &self.seqs {
            h = seq.forward(&h)?;
        }
        // Flatten -> ReLU -> Linear -> ReLU.
        let h = h.flatten_from(1)?.relu()?;
        let h = self.fc.forward(&h)?.relu()?;
        let logits = self.actor_head.forward(&h)?;
        let values = self.critic_head.forward(&h)?.squeeze(D::Minus1)?;
        Ok((logits, values))
    }
}
