//! The Procgen IMPALA network's PPO minibatch and BC steps on host buffers: the forward and
//! backward of [`headstart_policy::host_impala`], the loss gradients at the outputs of
//! [`super::loss`], clipping and Adam of [`super::optim`]. One shared group (trunk and both
//! heads), so one loss, one norm, one optimiser, as the candle path.

use std::collections::HashMap;

use candle_core::Tensor;
use headstart_policy::ModelSpec;
use headstart_policy::dense::Dense;
use headstart_policy::host_impala::{HostImpala, ImpalaWork, layer};

use super::loss::{self, PpoRowStats, PpoRows};
use super::optim::{AdamMoments, adam_step, clip_grad_norm};
use crate::adam::Adam;
use crate::config::PpoConfig;
use crate::error::LearnerError;

pub(crate) struct FusedImpala {
    net: HostImpala,
    work: ImpalaWork,
    grads: Vec<Dense>,
    first_moment: Vec<Dense>,
    second_moment: Vec<Dense>,
    lr: f64,
    eps: f64,
    step: u64,
    /// The minibatch's observations, gathered; the gradients at the outputs.
    obs: Vec<u8>,
    d_logits: Vec<f32>,
    d_values: Vec<f32>,
}

/// The layers of `spec` filled from one tensor per parameter name.
fn layers(spec: &ModelSpec, tensors: HashMap<String, Tensor>) -> Result<Vec<Dense>, LearnerError> {
    Ok(HostImpala::from_tensors(spec, &tensors)?.layers)
}

impl FusedImpala {
    /// Copies the parameters and moments of the shared group out of its optimiser.
    pub(crate) fn load(spec: &ModelSpec, adam: &Adam) -> Result<Self, LearnerError> {
        let vars = adam
            .vars()
            .iter()
            .map(|(n, v)| (n.clone(), v.as_tensor().clone()));
        let net = HostImpala::from_tensors(spec, &vars.collect())?;
        let first = adam.moments().map(|(n, m, _)| (n.to_owned(), m.clone()));
        let second = adam.moments().map(|(n, _, v)| (n.to_owned(), v.clone()));
        Ok(Self {
            grads: net.zero_grads(),
            first_moment: layers(spec, first.collect())?,
            second_moment: layers(spec, second.collect())?,
            net,
            work: ImpalaWork::new(true),
            lr: adam.lr,
            eps: adam.eps,
            step: adam.step,
            obs: Vec::new(),
            d_logits: Vec::new(),
            d_values: Vec::new(),
        })
    }

    /// Writes parameters, moments and the step count back into the group's vars and Adam.
    pub(crate) fn store(&self, adam: &mut Adam) -> Result<(), LearnerError> {
        let slots = layer::param_slots(self.net.stages());
        let pick = |layers: &[Dense], name: &str| -> Result<Vec<f32>, LearnerError> {
            let &(index, is_weight) = slots.get(name).ok_or_else(|| {
                LearnerError::config("model", format!("`{name}` is not an IMPALA parameter"))
            })?;
            let d = &layers[index];
            Ok(if is_weight {
                d.weight.clone()
            } else {
                d.bias.clone()
            })
        };
        let (mut first, mut second) = (Vec::new(), Vec::new());
        for (name, var) in adam.vars() {
            let (shape, device) = (var.shape().clone(), var.device());
            var.set(&Tensor::from_vec(
                pick(&self.net.layers, name)?,
                shape.clone(),
                device,
            )?)?;
            first.push(Tensor::from_vec(
                pick(&self.first_moment, name)?,
                shape.clone(),
                device,
            )?);
            second.push(Tensor::from_vec(
                pick(&self.second_moment, name)?,
                shape,
                device,
            )?);
        }
        adam.restore(self.step, first, second)
    }

    /// Forward of the rows `indices` of the slot-major batch `obs`.
    fn forward(
        &mut self,
        obs: &[u8],
        indices: impl Iterator<Item = usize>,
    ) -> Result<(), LearnerError> {
        let obs_len = self.net.obs_len();
        self.obs.clear();
        for i in indices {
            self.obs
                .extend_from_slice(&obs[i * obs_len..(i + 1) * obs_len]);
        }
        self.net.forward(&self.obs, &mut self.work)?;
        Ok(())
    }

    /// The PPO loss on the minibatch and its gradients in `self.grads` (no step).
    pub(crate) fn ppo_gradients(
        &mut self,
        rows: &PpoRows,
        cfg: &PpoConfig,
    ) -> Result<PpoRowStats, LearnerError> {
        self.forward(rows.obs, rows.indices.iter().map(|&i| i as usize))?;
        let terms =
            loss::policy_output_gradients(rows, cfg, self.work.logits(), &mut self.d_logits);
        let value_loss =
            loss::value_output_gradients(rows, cfg, self.work.values(), &mut self.d_values);
        self.net.backward(
            &mut self.work,
            &self.d_logits,
            &self.d_values,
            &mut self.grads,
        );
        Ok(PpoRowStats {
            value_loss,
            ..terms
        })
    }

    /// One PPO minibatch step: gradients, clipping to `max_grad_norm`, one Adam step.
    /// Returns the loss terms and the norm before clipping.
    pub(crate) fn ppo_minibatch(
        &mut self,
        rows: &PpoRows,
        cfg: &PpoConfig,
    ) -> Result<(PpoRowStats, f64), LearnerError> {
        let terms = self.ppo_gradients(rows, cfg)?;
        let norm = clip_grad_norm(&mut self.grads, cfg.max_grad_norm);
        self.adam_step();
        Ok((terms, norm))
    }

    /// The BC loss (cross-entropy of the demo actions) and its gradients (no step).
    pub(crate) fn bc_gradients(&mut self, obs: &[u8], actions: &[u8]) -> Result<f32, LearnerError> {
        self.forward(obs, 0..actions.len())?;
        let loss = loss::bc_output_gradients(actions, self.work.logits(), &mut self.d_logits);
        self.d_values.clear();
        self.d_values.resize(actions.len(), 0.0);
        self.net.backward(
            &mut self.work,
            &self.d_logits,
            &self.d_values,
            &mut self.grads,
        );
        Ok(loss)
    }

    /// One BC step, no clipping (as the candle path); returns the loss before the step.
    pub(crate) fn bc_step(&mut self, obs: &[u8], actions: &[u8]) -> Result<f32, LearnerError> {
        let loss = self.bc_gradients(obs, actions)?;
        self.adam_step();
        Ok(loss)
    }

    fn adam_step(&mut self) {
        let moments = AdamMoments {
            first: &mut self.first_moment,
            second: &mut self.second_moment,
            lr: self.lr,
            eps: self.eps,
            step: &mut self.step,
        };
        adam_step(&mut self.net.layers, &self.grads, moments);
    }
}

#[cfg(test)]
impl FusedImpala {
    /// The gradient of the parameter `name` from the last backward pass.
    pub(crate) fn grad(&self, name: &str) -> &[f32] {
        let (index, is_weight) = layer::param_slots(self.net.stages())[name];
        let g = &self.grads[index];
        if is_weight { &g.weight } else { &g.bias }
    }
}
