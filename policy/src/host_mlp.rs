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

    /// The outputs `[B, out]` of `x [B, in]` (inference: the activations are dropped).
    pub fn run(&self, x: &[f32], batch: usize) -> Vec<f32> {
        let mut act = Activations::default();
        self.forward(x, batch, &mut act);
        act.out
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

/// The raw observation codes of a u8 batch as f32 (no scaling, no one-hot, as the paper).
pub fn obs_to_f32(obs: &[u8]) -> Vec<f32> {
    obs.iter().map(|&b| f32::from(b)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layer_parts_come_from_parameter_names() {
        assert_eq!(layer_part("actor.fc1.weight"), Some((0, true)));
        assert_eq!(layer_part("critic.head.bias"), Some((2, false)));
        assert_eq!(layer_part("trunk.conv.weight"), None);
        assert_eq!(layer_part("actor.fc1.scale"), None);
    }
}
