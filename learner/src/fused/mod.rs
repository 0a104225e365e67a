//! A fused CPU path for the MiniGrid networks (two separate tanh MLPs): a PPO minibatch step
//! and a behaviour-cloning step written out on plain f32 slices, with the loss gradients at
//! the outputs derived by hand. It computes what [`crate::ppo::ppo_loss`] + candle's
//! backward + [`crate::grad::clip_grad_norm`] + [`crate::adam::Adam::step`] compute (tested
//! against them), without the tensor graph: in candle every small elementwise op of a
//! 512-row minibatch allocates, fills and frees its output, which was about a third of a
//! PPO update (perf), next to the matrix products themselves.
//!
//! [`crate::Learner`] copies the parameters and Adam moments in at the start of an update
//! (or a run of BC steps) and back at the end, so everything else (weights bytes,
//! checkpoints, the candle path for IMPALA and GPUs) sees ordinary candle vars.

mod loss;
mod mlp;

pub(crate) use loss::{PpoRowStats, PpoRows};

use headstart_policy::ParamGroup;
use headstart_policy::host_mlp::Activations;

use crate::adam::Adam;
use crate::config::PpoConfig;
use crate::error::LearnerError;
use mlp::FusedMlp;

/// The actor and critic MLPs of one learner, with the buffers one minibatch needs.
pub(crate) struct FusedMlps {
    actor: FusedMlp,
    critic: FusedMlp,
    /// `[B, obs_len]` observations of the minibatch as f32 (the raw codes, as the model takes).
    x: Vec<f32>,
    actor_act: Activations,
    critic_act: Activations,
    /// dL/d logits `[B, num_actions]` and dL/d value `[B, 1]`.
    d_logits: Vec<f32>,
    d_values: Vec<f32>,
}

impl FusedMlps {
    /// Copies both groups (MiniGrid: actor, critic) out of their optimisers.
    pub(crate) fn load(optims: &[(ParamGroup, Adam)]) -> Result<Self, LearnerError> {
        let group = |g: ParamGroup| {
            optims
                .iter()
                .find(|(group, _)| *group == g)
                .map(|(_, adam)| adam)
                .ok_or_else(|| LearnerError::config("model", format!("no {g:?} optimiser group")))
        };
        Ok(Self {
            actor: FusedMlp::load(group(ParamGroup::Actor)?)?,
            critic: FusedMlp::load(group(ParamGroup::Critic)?)?,
            x: Vec::new(),
            actor_act: Activations::default(),
            critic_act: Activations::default(),
            d_logits: Vec::new(),
            d_values: Vec::new(),
        })
    }

    /// Writes both groups back into their vars and optimisers.
    pub(crate) fn store(&self, optims: &mut [(ParamGroup, Adam)]) -> Result<(), LearnerError> {
        for (group, adam) in optims.iter_mut() {
            match group {
                ParamGroup::Actor => self.actor.store(adam)?,
                ParamGroup::Critic => self.critic.store(adam)?,
                ParamGroup::Shared => {}
            }
        }
        Ok(())
    }

    /// `x` = the rows `indices` of the slot-major u8 batch `obs`, as f32.
    fn gather_obs(&mut self, obs: &[u8], indices: impl ExactSizeIterator<Item = usize>) {
        let obs_len = self.actor.inputs();
        self.x.resize(indices.len() * obs_len, 0.0);
        for (dst, i) in self.x.chunks_exact_mut(obs_len).zip(indices) {
            for (d, &b) in dst.iter_mut().zip(&obs[i * obs_len..(i + 1) * obs_len]) {
                *d = f32::from(b);
            }
        }
    }

    /// One PPO minibatch: [`Self::ppo_gradients`], then per group: clip the gradient norm
    /// to `max_grad_norm` and take one Adam step. Returns the minibatch's loss terms and the
    /// two pre-clipping grad norms (actor, critic).
    pub(crate) fn ppo_minibatch(
        &mut self,
        rows: &PpoRows,
        cfg: &PpoConfig,
    ) -> (PpoRowStats, [f64; 2]) {
        let stats = self.ppo_gradients(rows, cfg);
        let mut norms = [0.0; 2];
        for (k, net) in [&mut self.actor, &mut self.critic].into_iter().enumerate() {
            norms[k] = net.clip_grad_norm(cfg.max_grad_norm);
            net.adam_step();
        }
        (stats, norms)
    }

    /// Forward both networks on the minibatch, the loss gradient at their outputs, and the
    /// backward passes into each network's gradients.
    pub(crate) fn ppo_gradients(&mut self, rows: &PpoRows, cfg: &PpoConfig) -> PpoRowStats {
        let batch = rows.indices.len();
        self.gather_obs(rows.obs, rows.indices.iter().map(|&i| i as usize));
        self.actor.forward(&self.x, batch, &mut self.actor_act);
        self.critic.forward(&self.x, batch, &mut self.critic_act);
        let stats = loss::ppo_output_gradients(
            rows,
            cfg,
            &self.actor_act.out,
            &self.critic_act.out,
            &mut self.d_logits,
            &mut self.d_values,
        );
        self.actor
            .backward(&self.x, batch, &self.actor_act, &self.d_logits);
        self.critic
            .backward(&self.x, batch, &self.critic_act, &self.d_values);
        stats
    }

    /// One behaviour-cloning step on demonstrated rows: cross-entropy of the demo action
    /// through the actor, one Adam step of the actor group, no clipping (as
    /// [`crate::Learner::bc_step`]). Returns the loss before the step.
    pub(crate) fn bc_step(&mut self, obs: &[u8], actions: &[u8]) -> f32 {
        let loss = self.bc_gradients(obs, actions);
        self.actor.adam_step();
        loss
    }

    /// The BC loss on the rows and its gradient in the actor's gradients.
    pub(crate) fn bc_gradients(&mut self, obs: &[u8], actions: &[u8]) -> f32 {
        let batch = actions.len();
        self.gather_obs(obs, 0..batch);
        self.actor.forward(&self.x, batch, &mut self.actor_act);
        let loss = loss::bc_output_gradients(actions, &self.actor_act.out, &mut self.d_logits);
        self.actor
            .backward(&self.x, batch, &self.actor_act, &self.d_logits);
        loss
    }

    /// The network a parameter name (`actor.*` / `critic.*`) belongs to.
    #[cfg(test)]
    fn net_mut(&mut self, name: &str) -> &mut FusedMlp {
        if name.starts_with("actor.") {
            &mut self.actor
        } else {
            &mut self.critic
        }
    }
}

#[cfg(test)]
mod tests;
