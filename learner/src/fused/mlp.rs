//! One `in -> hidden -> hidden -> out` tanh MLP on plain slices, with its gradients and Adam
//! moments beside its parameters, so a whole PPO minibatch step runs without a tensor graph.

use headstart_policy::dense::Dense;
use headstart_policy::host_mlp::{Activations, HostMlp, layer_part};

use super::optim::{self, HostAdam};
use crate::adam::Adam;
use crate::error::LearnerError;

/// The three layers' parameters, gradients and Adam state.
pub(crate) struct FusedMlp {
    /// The parameters, as the actors' host inference holds them.
    net: HostMlp,
    /// fc1, fc2, head, shaped as the parameters.
    grads: [Dense; 3],
    adam: HostAdam,
    /// Backward-pass scratch: dL/dh2, then dL/dh1.
    dh2: Vec<f32>,
    dh1: Vec<f32>,
}

impl FusedMlp {
    /// Copies the parameters and moments of one optimiser group (its vars are one MLP's
    /// `*.fc1.*`, `*.fc2.*`, `*.head.*`).
    pub(crate) fn load(adam: &Adam) -> Result<Self, LearnerError> {
        let model = "a MiniGrid MLP";
        let params = optim::load_params(adam, 3, &layer_part, model)?;
        for (layer, p) in params.iter().enumerate() {
            if p.bias.is_empty() || p.weight.len() % p.bias.len() != 0 {
                return Err(LearnerError::config(
                    "model",
                    format!("MLP layer {layer} lacks its weight or bias"),
                ));
            }
        }
        let layers: [Dense; 3] = params.try_into().expect("three layers");
        let grads = std::array::from_fn(|i| Dense::zeros(layers[i].inputs(), layers[i].outputs()));
        Ok(Self {
            net: HostMlp { layers },
            grads,
            adam: HostAdam::load(adam, 3, &layer_part, model)?,
            dh2: Vec::new(),
            dh1: Vec::new(),
        })
    }

    /// Writes parameters, moments and the step count back into the group's vars and Adam.
    pub(crate) fn store(&self, adam: &mut Adam) -> Result<(), LearnerError> {
        self.adam.store(&self.net.layers, adam, &layer_part)
    }

    pub(crate) fn inputs(&self) -> usize {
        self.net.inputs()
    }

    /// Forward pass of `x [B, in]` into `act`, keeping what the backward pass needs.
    pub(crate) fn forward(&self, x: &[f32], batch: usize, act: &mut Activations) {
        self.net.forward(x, batch, act);
    }

    /// Backward pass from `d_out = dL/d out [B, out]` into `self.grads` (overwritten).
    /// tanh's derivative comes from its saved output: `1 - h^2`.
    pub(crate) fn backward(&mut self, x: &[f32], batch: usize, act: &Activations, d_out: &[f32]) {
        let [fc1, fc2, head] = &self.net.layers;
        let [g1, g2, g3] = &mut self.grads;
        self.dh2.resize(act.h2.len(), 0.0);
        self.dh1.resize(act.h1.len(), 0.0);
        head.backward(&act.h2, d_out, batch, g3, Some(&mut self.dh2));
        tanh_backward(&mut self.dh2, &act.h2);
        fc2.backward(&act.h1, &self.dh2, batch, g2, Some(&mut self.dh1));
        tanh_backward(&mut self.dh1, &act.h1);
        fc1.backward(x, &self.dh1, batch, g1, None);
    }

    /// The L2 norm of all gradients, clipped as [`crate::grad::clip_grad_norm`] clips
    /// ([`optim::clip_grad_norm`]).
    pub(crate) fn clip_grad_norm(&mut self, max_norm: f64) -> f64 {
        optim::clip_grad_norm(&mut self.grads, max_norm)
    }

    /// One Adam step on every parameter ([`HostAdam::step`]).
    pub(crate) fn adam_step(&mut self) {
        self.adam.step(&mut self.net.layers, &self.grads);
    }
}

#[cfg(test)]
impl FusedMlp {
    /// The gradient buffer of the parameter `name` (`*.fc1.weight`, ...).
    pub(crate) fn grad_mut(&mut self, name: &str) -> &mut Vec<f32> {
        let (layer, is_weight) = layer_part(name).expect("an MLP parameter name");
        let d = &mut self.grads[layer];
        if is_weight {
            &mut d.weight
        } else {
            &mut d.bias
        }
    }
}

/// `dh *= 1 - h^2` (the gradient through `h = tanh(pre)`).
fn tanh_backward(dh: &mut [f32], h: &[f32]) {
    for (d, &h) in dh.iter_mut().zip(h) {
        *d *= 1.0 - h * h;
    }
}
