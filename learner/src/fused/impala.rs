//! The Procgen IMPALA network's PPO minibatch and BC steps on host buffers: the forward and
//! backward of [`headstart_policy::host_impala`], the loss gradients at the outputs of
//! [`super::loss`], clipping and Adam of [`super::optim`]. One shared group (trunk and both
//! heads), so one loss, one norm, one optimiser, as the candle path.

use headstart_policy::ModelSpec;
use headstart_policy::dense::Dense;
use headstart_policy::host_impala::{HostImpala, ImpalaWork, layer};

use super::loss::{self, PpoRowStats, PpoRows};
use super::optim::{HostAdam, Slot, clip_grad_norm};
use crate::adam::Adam;
use crate::config::PpoConfig;
use crate::error::LearnerError;

pub(crate) struct FusedImpala {
    net: HostImpala,
    work: ImpalaWork,
    grads: Vec<Dense>,
    adam: HostAdam,
    /// The minibatch's observations, gathered; the gradients at the outputs.
    obs: Vec<u8>,
    d_logits: Vec<f32>,
    d_values: Vec<f32>,
}

/// Where each IMPALA parameter name lives among the network's dense layers.
fn slots(net: &HostImpala) -> impl Fn(&str) -> Option<Slot> {
    let slots = layer::param_slots(net.stages());
    move |name| slots.get(name).copied()
}

impl FusedImpala {
    /// Copies the parameters and moments of the shared group out of its optimiser.
    pub(crate) fn load(spec: &ModelSpec, adam: &Adam) -> Result<Self, LearnerError> {
        let vars = adam
            .vars()
            .iter()
            .map(|(n, v)| (n.clone(), v.as_tensor().clone()));
        // Built from the tensors so that every shape is checked against the spec.
        let net = HostImpala::from_tensors(spec, &vars.collect())?;
        let adam = HostAdam::load(adam, net.layers.len(), &slots(&net), "an IMPALA")?;
        Ok(Self {
            grads: net.zero_grads(),
            adam,
            net,
            work: ImpalaWork::new(true),
            obs: Vec::new(),
            d_logits: Vec::new(),
            d_values: Vec::new(),
        })
    }

    /// Writes parameters, moments and the step count back into the group's vars and Adam.
    pub(crate) fn store(&self, adam: &mut Adam) -> Result<(), LearnerError> {
        self.adam.store(&self.net.layers, adam, &slots(&self.net))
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
        self.adam.step(&mut self.net.layers, &self.grads);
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
