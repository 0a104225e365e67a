//! One `in -> hidden -> hidden -> out` tanh MLP on plain slices, with its gradients and Adam
//! moments beside its parameters, so a whole PPO minibatch step runs without a tensor graph.

use candle_core::Tensor;
use headstart_policy::dense::Dense;
use headstart_policy::host_mlp::{Activations, HostMlp, layer_part};

use crate::adam::{Adam, BETA1, BETA2};
use crate::error::LearnerError;

/// The three layers' parameters, gradients and Adam state.
pub(crate) struct FusedMlp {
    /// The parameters, as the actors' host inference holds them.
    net: HostMlp,
    /// fc1, fc2, head, shaped as the parameters.
    grads: [Dense; 3],
    first_moment: [Dense; 3],
    second_moment: [Dense; 3],
    lr: f64,
    eps: f64,
    /// Adam steps taken (the `t` of the bias corrections).
    step: u64,
    /// Backward-pass scratch: dL/dh2, then dL/dh1.
    dh2: Vec<f32>,
    dh1: Vec<f32>,
}

impl FusedMlp {
    /// Copies the parameters and moments of one optimiser group (its vars are one MLP's
    /// `*.fc1.*`, `*.fc2.*`, `*.head.*`).
    pub(crate) fn load(adam: &Adam) -> Result<Self, LearnerError> {
        let empty = || std::array::from_fn::<Dense, 3, _>(|_| Dense::empty());
        let (mut params, mut first_moment, mut second_moment) = (empty(), empty(), empty());
        for ((name, var), (_, m, v)) in adam.vars().iter().zip(adam.moments()) {
            let (layer, is_weight) = layer_part(name).ok_or_else(|| {
                LearnerError::config("model", format!("`{name}` is not a MiniGrid MLP parameter"))
            })?;
            for (dst, t) in [
                (&mut params[layer], var.as_tensor()),
                (&mut first_moment[layer], m),
                (&mut second_moment[layer], v),
            ] {
                let values = t.flatten_all()?.to_vec1::<f32>()?;
                *(if is_weight {
                    &mut dst.weight
                } else {
                    &mut dst.bias
                }) = values;
            }
        }
        for (layer, p) in params.iter().enumerate() {
            if p.bias.is_empty() || p.weight.len() % p.bias.len() != 0 {
                return Err(LearnerError::config(
                    "model",
                    format!("MLP layer {layer} lacks its weight or bias"),
                ));
            }
        }
        let grads = std::array::from_fn(|i| Dense::zeros(params[i].inputs(), params[i].outputs()));
        Ok(Self {
            net: HostMlp { layers: params },
            grads,
            first_moment,
            second_moment,
            lr: adam.lr,
            eps: adam.eps,
            step: adam.step,
            dh2: Vec::new(),
            dh1: Vec::new(),
        })
    }

    /// Writes parameters, moments and the step count back into the group's vars and Adam.
    pub(crate) fn store(&self, adam: &mut Adam) -> Result<(), LearnerError> {
        let mut first = Vec::new();
        let mut second = Vec::new();
        for (name, var) in adam.vars() {
            let (layer, is_weight) = layer_part(name).expect("checked by load");
            let pick = |d: &Dense| {
                if is_weight {
                    d.weight.clone()
                } else {
                    d.bias.clone()
                }
            };
            let shape = var.shape().clone();
            let device = var.device();
            var.set(&Tensor::from_vec(
                pick(&self.net.layers[layer]),
                shape.clone(),
                device,
            )?)?;
            first.push(Tensor::from_vec(
                pick(&self.first_moment[layer]),
                shape.clone(),
                device,
            )?);
            second.push(Tensor::from_vec(
                pick(&self.second_moment[layer]),
                shape,
                device,
            )?);
        }
        adam.restore(self.step, first, second)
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
    /// (squares summed in f64 here, a little more exact than candle's f32 sums); scaled
    /// down to `max_norm` when above.
    pub(crate) fn clip_grad_norm(&mut self, max_norm: f64) -> f64 {
        let total: f64 = self
            .grads
            .iter()
            .flat_map(|d| [&d.weight, &d.bias])
            .flat_map(|g| g.iter())
            .map(|&x| f64::from(x) * f64::from(x))
            .sum();
        let norm = total.sqrt();
        let coef = max_norm / (norm + 1e-6);
        if coef < 1.0 {
            let coef = coef as f32;
            for g in self
                .grads
                .iter_mut()
                .flat_map(|d| [&mut d.weight, &mut d.bias])
            {
                g.iter_mut().for_each(|x| *x *= coef);
            }
        }
        norm
    }

    /// One Adam step on every parameter, the same f32 arithmetic as [`Adam::step`]
    /// (candle's scalar ops cast their f64 constants to f32 first, as here).
    pub(crate) fn adam_step(&mut self) {
        self.step += 1;
        let t = self.step as i32;
        let step_size = (self.lr / (1.0 - BETA1.powi(t))) as f32;
        let inv_bias2_sqrt = (1.0 / (1.0 - BETA2.powi(t)).sqrt()) as f32;
        let (b1, one_minus_b1) = (BETA1 as f32, (1.0 - BETA1) as f32);
        let (b2, one_minus_b2) = (BETA2 as f32, (1.0 - BETA2) as f32);
        let eps = self.eps as f32;
        for layer in 0..3 {
            let tensors = [
                (
                    &mut self.net.layers[layer].weight,
                    &self.grads[layer].weight,
                    &mut self.first_moment[layer].weight,
                    &mut self.second_moment[layer].weight,
                ),
                (
                    &mut self.net.layers[layer].bias,
                    &self.grads[layer].bias,
                    &mut self.first_moment[layer].bias,
                    &mut self.second_moment[layer].bias,
                ),
            ];
            for (p, g, m, v) in tensors {
                for (((p, &g), m), v) in p
                    .iter_mut()
                    .zip(g.iter())
                    .zip(m.iter_mut())
                    .zip(v.iter_mut())
                {
                    *m = *m * b1 + g * one_minus_b1;
                    *v = *v * b2 + (g * g) * one_minus_b2;
                    let denom = v.sqrt() * inv_bias2_sqrt + eps;
                    *p -= (*m / denom) * step_size;
                }
            }
        }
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
