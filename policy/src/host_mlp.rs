//! The MiniGrid MLPs on host slices: parameters copied out of candle tensors once, then
//! every forward pass is three [`Dense`] layers with the fast tanh, no tensor graph. Actors
//! act through this ([`crate::Network::for_inference`]), and the learner's fused training
//! path keeps its parameters in the same form.

use std::collections::HashMap;

use candle_core::Tensor;

use crate::dense::Dense;
use crate::error::PolicyError;
use crate::tanh::tanh_f32;

/// The layers of one MLP, in order: `fc1`, `fc2`, `head`.
pub const LAYERS: [&str; 3] = ["fc1", "fc2", "head"];

/// Which layer (index into [`LAYERS`]) and which tensor (weight: true, bias: false) a
/// parameter name such as `actor.fc2.weight` names.
pub fn layer_part(name: &str) -> Option<(usize, bool)> {
    let (layer, part) = name.rsplit_once('.')?;
    let layer = layer.rsplit_once('.').map_or(layer, |(_, l)| l);
    let index = LAYERS.iter().position(|&l| l == layer)?;
    match part {
        "weight" => Some((index, true)),
        "bias" => Some((index, false)),
        _ => None,
    }
}

/// One `in -> hidden -> hidden -> out` tanh MLP.
#[derive(Clone, Debug, PartialEq)]
pub struct HostMlp {
    pub layers: [Dense; 3],
}

/// What a forward pass computes, sized for its batch (kept for a backward pass).
#[derive(Clone, Debug, Default)]
pub struct Activations {
    /// `[B, hidden]` tanh outputs of fc1 and fc2.
    pub h1: Vec<f32>,
    pub h2: Vec<f32>,
    /// `[B, out]` head outputs.
    pub out: Vec<f32>,
}

impl HostMlp {
    /// Copies `prefix.{fc1,fc2,head}.{weight,bias}` out of `tensors` (already checked
    /// against the model spec by the caller).
    pub fn from_tensors(
        prefix: &str,
        tensors: &HashMap<String, Tensor>,
    ) -> Result<Self, PolicyError> {
        let copy = |name: String| -> Result<Vec<f32>, PolicyError> {
            let t = tensors
                .get(&name)
                .ok_or(PolicyError::MissingParam { name: name.clone() })?;
            Ok(t.flatten_all()?.to_vec1::<f32>()?)
        };
        let layer = |l: &str| -> Result<Dense, PolicyError> {
            Ok(Dense {
                weight: copy(format!("{prefix}.{l}.weight"))?,
                bias: copy(format!("{prefix}.{l}.bias"))?,
            })
        };
        Ok(Self {
            layers: [layer(LAYERS[0])?, layer(LAYERS[1])?, layer(LAYERS[2])?],
        })
    }

    pub fn inputs(&self) -> usize {
        self.layers[0].inputs()
    }

    pub fn outputs(&self) -> usize {
        self.layers[2].outputs()
    }

    /// The outputs `[B, out]` of `x [B, in]` (inference: the activations are dropped), one
    /// row at a time through [`matvec`], so a row's outputs are the same bits whatever batch
    /// it came in and wherever in it. A `gemm` product would not give that: its kernel, and
    /// so its rounding, depends on the product's shape (up to 4 rows x 64 units a
    /// dot-product kernel, more a packed micro-kernel), so a global env slot would get other
    /// log-probabilities, values and, now and then, actions in an actor with 4 envs than in
    /// one with 8, and sync-mode weights would depend on the actor split (README,
    /// "Determinism"). Row by row is also the fast way for the batches actors run (1-16
    /// rows): `gemm`'s micro-kernel at one row spent half of a 1-env actor's time.
    pub fn run(&self, x: &[f32], batch: usize) -> Vec<f32> {
        let [fc1, fc2, head] = &self.layers;
        let (inputs, outputs) = (self.inputs(), self.outputs());
        assert_eq!(
            x.len(),
            batch * inputs,
            "a batch of {batch} x {inputs} inputs"
        );
        let mut out = vec![0f32; batch * outputs];
        let mut h1 = vec![0f32; fc1.outputs()];
        let mut h2 = vec![0f32; fc2.outputs()];
        for (row, y) in x.chunks_exact(inputs).zip(out.chunks_exact_mut(outputs)) {
            matvec(fc1, row, &mut h1);
            h1.iter_mut().for_each(|h| *h = tanh_f32(*h));
            matvec(fc2, &h1, &mut h2);
            h2.iter_mut().for_each(|h| *h = tanh_f32(*h));
            matvec(head, &h2, y);
        }
        out
    }

    /// Forward pass of `x [B, in]` into `act` (resized to the batch).
    pub fn forward(&self, x: &[f32], batch: usize, act: &mut Activations) {
        let [fc1, fc2, head] = &self.layers;
        act.h1.resize(batch * fc1.outputs(), 0.0);
        act.h2.resize(batch * fc2.outputs(), 0.0);
        act.out.resize(batch * head.outputs(), 0.0);
        fc1.forward(x, batch, &mut act.h1);
        act.h1.iter_mut().for_each(|h| *h = tanh_f32(*h));
        fc2.forward(&act.h1, batch, &mut act.h2);
        act.h2.iter_mut().for_each(|h| *h = tanh_f32(*h));
        head.forward(&act.h2, batch, &mut act.out);
    }
}

/// `y = W x + b` for one input row: every output a dot product over `x` in a fixed order
/// (eight running sums over the inputs eight at a time, added in a fixed tree, then the
/// tail), so the bits depend on nothing but `W`, `b` and `x`. Plain multiplies and adds
/// (no fused multiply-add, which Rust never forms by itself) keep them the same on every
/// x86-64 CPU, with or without AVX; the eight sums let the compiler use vector registers.
pub fn matvec(layer: &Dense, x: &[f32], y: &mut [f32]) {
    let inputs = x.len();
    assert_eq!(
        layer.weight.len(),
        y.len() * inputs,
        "weights of {} x {inputs}",
        y.len()
    );
    for ((out, w), b) in y
        .iter_mut()
        .zip(layer.weight.chunks_exact(inputs))
        .zip(&layer.bias)
    {
        let mut lanes = [0f32; 8];
        let (w8, w_tail) = w.split_at(inputs - inputs % 8);
        let (x8, x_tail) = x.split_at(inputs - inputs % 8);
        for (wc, xc) in w8.chunks_exact(8).zip(x8.chunks_exact(8)) {
            for lane in 0..8 {
                lanes[lane] += wc[lane] * xc[lane];
            }
        }
        let mut sum = ((lanes[0] + lanes[4]) + (lanes[1] + lanes[5]))
            + ((lanes[2] + lanes[6]) + (lanes[3] + lanes[7]));
        for (wi, xi) in w_tail.iter().zip(x_tail) {
            sum += wi * xi;
        }
        *out = b + sum;
    }
}

/// The raw observation codes of a u8 batch as f32 (no scaling, no one-hot, as the paper).
pub fn obs_to_f32(obs: &[u8]) -> Vec<f32> {
    obs.iter().map(|&b| f32::from(b)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A MiniGrid-sized MLP (147 -> 64 -> 64 -> `out`) with values that are not round.
    fn mlp(out: usize) -> HostMlp {
        let dense = |inputs: usize, outputs: usize, salt: f32| Dense {
            weight: (0..inputs * outputs)
                .map(|i| (i as f32 * 0.377 + salt).sin() * 0.2)
                .collect(),
            bias: (0..outputs)
                .map(|i| (i as f32 * 0.91 + salt).cos() * 0.1)
                .collect(),
        };
        HostMlp {
            layers: [dense(147, 64, 0.1), dense(64, 64, 0.2), dense(64, out, 0.3)],
        }
    }

    /// Sync-mode determinism across actor splits (README, "Determinism") needs every row's
    /// outputs to be the same bits whatever batch it was run in and wherever in it: an actor
    /// with 4 envs and one with 8 run a global slot in batches of 4 and 8.
    #[test]
    fn run_gives_each_row_the_same_bits_in_any_batch() {
        let rows = 24;
        let x: Vec<f32> = (0..rows * 147).map(|i| ((i * 7919) % 11) as f32).collect();
        for out in [7, 1] {
            let net = mlp(out);
            let whole = net.run(&x, rows);
            for size in [1, 2, 3, 4, 5, 8, 16] {
                for start in [0, 1, 3, 8] {
                    let end = (start + size).min(rows);
                    let part = net.run(&x[start * 147..end * 147], end - start);
                    for (r, got) in part.chunks_exact(out).enumerate() {
                        let want = &whole[(start + r) * out..(start + r + 1) * out];
                        let bits = |v: &[f32]| v.iter().map(|f| f.to_bits()).collect::<Vec<_>>();
                        assert_eq!(
                            bits(got),
                            bits(want),
                            "row {} run in a batch of {} from row {start}",
                            start + r,
                            end - start
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn layer_parts_come_from_parameter_names() {
        assert_eq!(layer_part("actor.fc1.weight"), Some((0, true)));
        assert_eq!(layer_part("critic.head.bias"), Some((2, false)));
        assert_eq!(layer_part("trunk.conv.weight"), None);
        assert_eq!(layer_part("actor.fc1.scale"), None);
    }
}
