//! A fused CPU path for the MiniGrid networks (two separate tanh MLPs): a PPO minibatch step
//! and a behaviour-cloning step written out on plain f32 slices, with the loss gradients at
//! the outputs derived by hand. It computes what [`crate::ppo::ppo_loss`] + candle's
//! backward + [`crate::grad::clip_grad_norm`] + [`crate::adam::Adam::step`] compute (tested
//! against them), without the tensor graph: in candle every small elementwise op of a
//! 512-row minibatch allocates, fills and frees its output, which was about a third of a
//! PPO update (perf), next to the matrix products themselves.
//!
//! The Procgen IMPALA network takes the same path ([`impala`]): its forward and backward
//! are [`headstart_policy::host_impala`]'s, the loss gradients, clipping and Adam the same
//! code as the MLPs' ([`loss`], [`optim`]); candle's graph took 13-14x longer on the CPU.
//!
//! [`crate::Learner`] copies the parameters and Adam moments in at the start of an update
//! (or a run of BC steps) and back at the end, so everything else (weights bytes,
//! checkpoints, the candle path for GPUs) sees ordinary candle vars.

mod impala;
mod loss;
mod mlp;
mod optim;

pub(crate) use loss::{PpoRowStats, PpoRows};

use headstart_policy::host_impala::pair_pool;
use headstart_policy::host_mlp::Activations;
use headstart_policy::{ModelSpec, ParamGroup};

use crate::adam::Adam;
use crate::config::PpoConfig;
use crate::error::LearnerError;
use impala::FusedImpala;
use mlp::FusedMlp;

/// One of the two networks with the buffers its half of a minibatch needs.
struct Side {
    net: FusedMlp,
    /// `[B, obs_len]` observations of the minibatch as f32 (the raw codes, as the model takes).
    x: Vec<f32>,
    act: Activations,
    /// dL/d output: logits `[B, num_actions]` (actor) or values `[B, 1]` (critic).
    d_out: Vec<f32>,
}

impl Side {
    fn new(net: FusedMlp) -> Self {
        Self {
            net,
            x: Vec::new(),
            act: Activations::default(),
            d_out: Vec::new(),
        }
    }

    /// `x` = the rows `indices` of the slot-major u8 batch `obs`, as f32.
    fn gather_obs(&mut self, obs: &[u8], indices: impl ExactSizeIterator<Item = usize>) {
        let obs_len = self.net.inputs();
        self.x.resize(indices.len() * obs_len, 0.0);
        for (dst, i) in self.x.chunks_exact_mut(obs_len).zip(indices) {
            for (d, &b) in dst.iter_mut().zip(&obs[i * obs_len..(i + 1) * obs_len]) {
                *d = f32::from(b);
            }
        }
    }

    /// Forward pass of the minibatch's rows, then `output_gradient` fills `d_out` from the
    /// outputs, then the backward pass into the gradients; returns what `output_gradient` did.
    fn gradients<T>(
        &mut self,
        obs: &[u8],
        indices: impl ExactSizeIterator<Item = usize>,
        output_gradient: impl FnOnce(&[f32], &mut Vec<f32>) -> T,
    ) -> T {
        let batch = indices.len();
        self.gather_obs(obs, indices);
        self.net.forward(&self.x, batch, &mut self.act);
        let terms = output_gradient(&self.act.out, &mut self.d_out);
        self.net.backward(&self.x, batch, &self.act, &self.d_out);
        terms
    }

    /// Clips the gradient norm to `max_grad_norm` (`None`: no clipping) and takes one Adam
    /// step; returns the norm before clipping (0 when not clipped).
    fn step(&mut self, max_grad_norm: Option<f64>) -> f64 {
        let norm = max_grad_norm.map_or(0.0, |max| self.net.clip_grad_norm(max));
        self.net.adam_step();
        norm
    }

    /// The actor's half of a PPO minibatch's gradients: policy + entropy.
    fn policy_gradients(&mut self, rows: &PpoRows, cfg: &PpoConfig) -> PpoRowStats {
        self.gradients(
            rows.obs,
            rows.indices.iter().map(|&i| i as usize),
            |logits, d| loss::policy_output_gradients(rows, cfg, logits, d),
        )
    }

    /// The critic's half: the value loss and its gradients.
    fn value_gradients(&mut self, rows: &PpoRows, cfg: &PpoConfig) -> f32 {
        self.gradients(
            rows.obs,
            rows.indices.iter().map(|&i| i as usize),
            |values, d| loss::value_output_gradients(rows, cfg, values, d),
        )
    }
}

/// The actor and critic MLPs of one learner.
///
/// The two share no parameter and no optimiser, and each loss term reaches only one of
/// them (policy and entropy the actor, value the critic), so a PPO update is two
/// independent sequences of minibatch steps over the same rows: [`Self::ppo_minibatches`]
/// runs them on two threads at once. Each thread does exactly the arithmetic one thread
/// would, so the result does not depend on it.
pub(crate) struct FusedMlps {
    actor: Side,
    critic: Side,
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
            actor: Side::new(FusedMlp::load(group(ParamGroup::Actor)?)?),
            critic: Side::new(FusedMlp::load(group(ParamGroup::Critic)?)?),
        })
    }

    /// Writes both groups back into their vars and optimisers.
    pub(crate) fn store(&self, optims: &mut [(ParamGroup, Adam)]) -> Result<(), LearnerError> {
        for (group, adam) in optims.iter_mut() {
            match group {
                ParamGroup::Actor => self.actor.net.store(adam)?,
                ParamGroup::Critic => self.critic.net.store(adam)?,
                ParamGroup::Shared => {}
            }
        }
        Ok(())
    }

    /// PPO minibatch steps in order, per minibatch: forward, loss gradients and backward
    /// of each network, then per network: clip the gradient norm to `max_grad_norm` and
    /// take one Adam step. The two networks' sequences run side by side on the process's pair
    /// of threads ([`pair_pool`]).
    /// Returns per minibatch its loss terms and the two pre-clipping grad norms (actor,
    /// critic).
    pub(crate) fn ppo_minibatches(
        &mut self,
        minibatches: &[PpoRows],
        cfg: &PpoConfig,
    ) -> Vec<(PpoRowStats, [f64; 2])> {
        let (actor, critic) = (&mut self.actor, &mut self.critic);
        let mut actor_steps = move || {
            minibatches
                .iter()
                .map(|rows| {
                    let terms = actor.policy_gradients(rows, cfg);
                    (terms, actor.step(Some(cfg.max_grad_norm)))
                })
                .collect::<Vec<_>>()
        };
        let mut critic_steps = move || {
            minibatches
                .iter()
                .map(|rows| {
                    let value_loss = critic.value_gradients(rows, cfg);
                    (value_loss, critic.step(Some(cfg.max_grad_norm)))
                })
                .collect::<Vec<_>>()
        };
        let (policy, value) = match pair_pool() {
            Some(pool) => pool.install(|| rayon::join(actor_steps, critic_steps)),
            None => (actor_steps(), critic_steps()),
        };
        policy
            .into_iter()
            .zip(value)
            .map(|((terms, actor_norm), (value_loss, critic_norm))| {
                (
                    PpoRowStats {
                        value_loss,
                        ..terms
                    },
                    [actor_norm, critic_norm],
                )
            })
            .collect()
    }

    /// Forward both networks on the minibatch, the loss gradient at their outputs, and the
    /// backward passes into each network's gradients (no step).
    #[cfg(test)]
    pub(crate) fn ppo_gradients(&mut self, rows: &PpoRows, cfg: &PpoConfig) -> PpoRowStats {
        let terms = self.actor.policy_gradients(rows, cfg);
        let value_loss = self.critic.value_gradients(rows, cfg);
        PpoRowStats {
            value_loss,
            ..terms
        }
    }

    /// One behaviour-cloning step on demonstrated rows: cross-entropy of the demo action
    /// through the actor, one Adam step of the actor group, no clipping (as
    /// [`crate::Learner::bc_step`]). Returns the loss before the step.
    pub(crate) fn bc_step(&mut self, obs: &[u8], actions: &[u8]) -> f32 {
        let loss = self.bc_gradients(obs, actions);
        self.actor.step(None);
        loss
    }

    /// The BC loss on the rows and its gradient in the actor's gradients.
    pub(crate) fn bc_gradients(&mut self, obs: &[u8], actions: &[u8]) -> f32 {
        self.actor.gradients(obs, 0..actions.len(), |logits, d| {
            loss::bc_output_gradients(actions, logits, d)
        })
    }

    /// The network a parameter name (`actor.*` / `critic.*`) belongs to.
    #[cfg(test)]
    fn net_mut(&mut self, name: &str) -> &mut FusedMlp {
        if name.starts_with("actor.") {
            &mut self.actor.net
        } else {
            &mut self.critic.net
        }
    }
}

/// A learner's networks on the fused path.
pub(crate) enum FusedNets {
    /// MiniGrid: the separate actor and critic MLPs.
    Mlps(Box<FusedMlps>),
    /// Procgen: the IMPALA network, one shared group.
    Impala(Box<FusedImpala>),
}

impl FusedNets {
    /// Copies the parameters and moments of `spec`'s groups out of their optimisers.
    pub(crate) fn load(
        spec: &ModelSpec,
        optims: &[(ParamGroup, Adam)],
    ) -> Result<Self, LearnerError> {
        match spec {
            ModelSpec::MinigridMlp { .. } => Ok(Self::Mlps(Box::new(FusedMlps::load(optims)?))),
            ModelSpec::Impala { .. } => {
                let adam = optims
                    .iter()
                    .find(|(g, _)| *g == ParamGroup::Shared)
                    .map(|(_, adam)| adam)
                    .ok_or_else(|| LearnerError::config("model", "no Shared optimiser group"))?;
                Ok(Self::Impala(Box::new(FusedImpala::load(spec, adam)?)))
            }
        }
    }

    /// Writes the groups back into their vars and optimisers.
    pub(crate) fn store(&self, optims: &mut [(ParamGroup, Adam)]) -> Result<(), LearnerError> {
        match self {
            Self::Mlps(mlps) => mlps.store(optims),
            Self::Impala(net) => optims
                .iter_mut()
                .filter(|(g, _)| *g == ParamGroup::Shared)
                .try_for_each(|(_, adam)| net.store(adam)),
        }
    }

    /// PPO minibatch steps in order; per minibatch its loss terms and the pre-clipping grad
    /// norms per group in `spec.groups()` order (IMPALA: the shared group's, then 0, as the
    /// candle path reports one group).
    pub(crate) fn ppo_minibatches(
        &mut self,
        minibatches: &[PpoRows],
        cfg: &PpoConfig,
    ) -> Result<Vec<(PpoRowStats, [f64; 2])>, LearnerError> {
        match self {
            Self::Mlps(mlps) => Ok(mlps.ppo_minibatches(minibatches, cfg)),
            Self::Impala(net) => minibatches
                .iter()
                .map(|rows| {
                    let (terms, norm) = net.ppo_minibatch(rows, cfg)?;
                    Ok((terms, [norm, 0.0]))
                })
                .collect(),
        }
    }

    /// One behaviour-cloning step (the actor, or the shared IMPALA network); the loss
    /// before the step.
    pub(crate) fn bc_step(&mut self, obs: &[u8], actions: &[u8]) -> Result<f32, LearnerError> {
        match self {
            Self::Mlps(mlps) => Ok(mlps.bc_step(obs, actions)),
            Self::Impala(net) => net.bc_step(obs, actions),
        }
    }
}

#[cfg(test)]
mod impala_tests;
#[cfg(test)]
mod test_case;
#[cfg(test)]
mod tests;
