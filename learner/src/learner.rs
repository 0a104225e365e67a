//! The learner: parameters, one Adam per optimiser group, the seeded RNG, counters; a PPO
//! update on a rollout batch and behaviour-cloning steps on demonstrations.

use candle_core::{DType, Device, Tensor};
use headstart_policy::{ModelSpec, Network, ParamGroup, Params, encode_weights};
use rand::seq::SliceRandom;
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};

use crate::adam::Adam;
use crate::bc::{DemoSource, bc_loss};
use crate::config::{Backend, BcConfig, PpoConfig};
use crate::error::LearnerError;
use crate::fused::{FusedNets, PpoRowStats, PpoRows};
use crate::gae::{GaeInput, compute_gae};
use crate::grad::clip_grad_norm;
use crate::ppo::{Minibatch, explained_variance, normalize_advantages, ppo_loss};
use crate::rollout::Rollout;

/// Everything that defines a learner.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LearnerConfig {
    pub spec: ModelSpec,
    pub ppo: PpoConfig,
    pub bc: BcConfig,
    /// Seeds parameter init (stream 1) and the learner's sampling RNG (stream 2).
    pub seed: u64,
    /// Which code runs the steps ([`Backend`]); absent from older checkpoints: auto.
    #[serde(default)]
    pub backend: Backend,
}

impl LearnerConfig {
    pub fn validate(&self) -> Result<(), LearnerError> {
        self.ppo.validate()?;
        self.bc.validate()
    }
}

/// Progress counters (checkpointed).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Counters {
    /// PPO updates done; also the version of the current policy.
    pub updates: u64,
    /// Environment frames consumed by PPO updates.
    pub frames: u64,
    /// BC steps done (pre-training and concurrent).
    pub bc_steps: u64,
}

/// What one PPO update logs (means over its minibatches).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct PpoStats {
    pub policy_loss: f64,
    pub value_loss: f64,
    pub entropy: f64,
    pub approx_kl: f64,
    /// Approx KL of the first minibatch before any step: the policy that collected the
    /// rollout against the one this update starts from (float noise in sync mode, the policy
    /// lag in async mode; anything larger means actors and learner disagree on the policy).
    pub behaviour_kl: f64,
    pub clipfrac: f64,
    pub explained_variance: f64,
    /// Pre-clipping grad norm, mean over minibatches, per group in `spec.groups()` order.
    pub grad_norms: [f64; 2],
}

/// A seeded PCG64 stream (`stream` separates the init, learner and action RNGs of one seed).
pub fn seeded_rng(seed: u64, stream: u128) -> Pcg64 {
    Pcg64::new(seed as u128 ^ 0xcafe_f00d_d15e_a5e5, stream)
}

/// `auto` picks the fused path where it applies (the CPU: MiniGrid MLPs and the IMPALA
/// network); `fused` anywhere else is refused.
fn resolve_backend(
    asked: Backend,
    spec: &ModelSpec,
    device: &Device,
) -> Result<Backend, LearnerError> {
    let fusable = matches!(
        spec,
        ModelSpec::MinigridMlp { .. } | ModelSpec::Impala { .. }
    ) && device.is_cpu();
    match (asked, fusable) {
        (Backend::Auto, true) | (Backend::Fused, true) => Ok(Backend::Fused),
        (Backend::Auto, false) | (Backend::Candle, _) => Ok(Backend::Candle),
        (Backend::Fused, false) => Err(LearnerError::Config {
            name: "backend",
            reason: "fused runs on the CPU only (use auto or candle)".into(),
        }),
    }
}

pub struct Learner {
    config: LearnerConfig,
    device: Device,
    params: Params,
    net: Network,
    /// One Adam per group, in `spec.groups()` order.
    optims: Vec<(ParamGroup, Adam)>,
    /// Minibatch shuffles and BC row sampling.
    rng: Pcg64,
    counters: Counters,
    /// The resolved [`Backend`]: `Fused` or `Candle`, never `Auto`.
    backend: Backend,
}

/// The per-update state of the path a PPO update runs on.
enum UpdatePath {
    Fused(FusedNets),
    Candle(CandleBatch),
}

/// The whole batch as candle tensors on the device once; minibatches are index_selects of it.
struct CandleBatch {
    obs: Tensor,
    actions: Tensor,
    log_probs: Tensor,
    values: Tensor,
    returns: Tensor,
}

impl Learner {
    /// A fresh learner: parameters drawn from the seed, Adam moments zero.
    pub fn new(config: LearnerConfig, device: &Device) -> Result<Self, LearnerError> {
        config.validate()?;
        let params = Params::init(&config.spec, &mut seeded_rng(config.seed, 1), device)?;
        let rng = seeded_rng(config.seed, 2);
        Self::assemble(config, device, params, rng, Counters::default())
    }

    pub(crate) fn assemble(
        config: LearnerConfig,
        device: &Device,
        params: Params,
        rng: Pcg64,
        counters: Counters,
    ) -> Result<Self, LearnerError> {
        let net = Network::new(&config.spec, &params.tensor_map(), device)?;
        let mut optims = Vec::new();
        for g in config.spec.groups() {
            // Adam with eps 1e-5 and no weight decay (candle's AdamW default decays 0.01).
            optims.push((
                g,
                Adam::new(params.group(g), config.ppo.lr, config.ppo.adam_eps)?,
            ));
        }
        let backend = resolve_backend(config.backend, &config.spec, device)?;
        Ok(Self {
            config,
            device: device.clone(),
            params,
            net,
            optims,
            rng,
            counters,
            backend,
        })
    }

    /// The backend this learner runs on (`learner.backend` resolved: fused or candle).
    pub fn backend(&self) -> Backend {
        self.backend
    }

    pub fn config(&self) -> &LearnerConfig {
        &self.config
    }
    pub fn network(&self) -> &Network {
        &self.net
    }
    pub fn params(&self) -> &Params {
        &self.params
    }
    pub fn counters(&self) -> Counters {
        self.counters
    }
    pub fn device(&self) -> &Device {
        &self.device
    }
    pub(crate) fn rng(&self) -> &Pcg64 {
        &self.rng
    }
    pub(crate) fn optims(&self) -> &[(ParamGroup, Adam)] {
        &self.optims
    }
    pub(crate) fn optims_mut(&mut self) -> &mut [(ParamGroup, Adam)] {
        &mut self.optims
    }

    /// The current policy as weights bytes (version = PPO updates done).
    pub fn weights_bytes(&self) -> Result<Vec<u8>, LearnerError> {
        Ok(encode_weights(
            &self.config.spec,
            self.counters.updates,
            &self.params.tensor_map(),
        )?)
    }

    /// sha256 of [`Learner::weights_bytes`]: the learner role's `weights_sha256` of the
    /// version it publishes after this many updates.
    pub fn weights_sha256(&self) -> Result<String, LearnerError> {
        use sha2::Digest;
        Ok(hex::encode(sha2::Sha256::digest(self.weights_bytes()?)))
    }

    /// One PPO update on `rollout`: GAE, then `epochs` passes of shuffled minibatches.
    pub fn ppo_update(&mut self, rollout: &Rollout) -> Result<PpoStats, LearnerError> {
        let cfg = self.config.ppo.clone();
        rollout.validate(self.config.spec.num_actions())?;
        if rollout.obs_len != self.config.spec.obs_len() {
            return Err(LearnerError::Rollout(format!(
                "observations of {} bytes, the model takes {}",
                rollout.obs_len,
                self.config.spec.obs_len()
            )));
        }
        let batch = rollout.len();
        if !batch.is_multiple_of(cfg.minibatches) {
            return Err(LearnerError::config(
                "minibatches",
                format!(
                    "{} does not divide the batch of {batch} steps",
                    cfg.minibatches
                ),
            ));
        }
        let mb_size = batch / cfg.minibatches;

        // GAE over the whole rollout, with done masks, bootstrapped from V(s_T).
        let (advantages, returns) = compute_gae(&GaeInput {
            num_envs: rollout.num_envs,
            rewards: &rollout.rewards,
            values: &rollout.values,
            terminated: &rollout.terminated,
            truncated: &rollout.truncated,
            truncation_values: &rollout.truncation_values,
            last_values: &rollout.last_values,
            gamma: cfg.gamma as f32,
            lambda: cfg.gae_lambda as f32,
            bootstrap_on_timeout: cfg.bootstrap_on_timeout,
        });

        let mut path = if self.backend == Backend::Fused {
            UpdatePath::Fused(FusedNets::load(&self.config.spec, &self.optims)?)
        } else {
            UpdatePath::Candle(self.candle_batch(rollout, &returns)?)
        };
        // Every epoch's minibatches up front: a fresh shuffle of the batch per epoch from
        // the seeded RNG, advantages normalised per minibatch.
        let mut minibatches: Vec<(Vec<u32>, Vec<f32>)> =
            Vec::with_capacity(cfg.epochs * cfg.minibatches);
        let mut order: Vec<u32> = (0..batch as u32).collect();
        for _epoch in 0..cfg.epochs {
            order.shuffle(&mut self.rng);
            for chunk in order.chunks(mb_size) {
                let adv: Vec<f32> = chunk.iter().map(|&i| advantages[i as usize]).collect();
                minibatches.push((chunk.to_vec(), normalize_advantages(&adv)));
            }
        }
        let steps: Vec<(PpoRowStats, [f64; 2])> = match &mut path {
            UpdatePath::Fused(fused) => {
                let rows: Vec<PpoRows> = minibatches
                    .iter()
                    .map(|(indices, adv)| PpoRows {
                        obs: &rollout.obs,
                        indices,
                        actions: &rollout.actions,
                        old_log_probs: &rollout.log_probs,
                        old_values: &rollout.values,
                        returns: &returns,
                        advantages: adv,
                    })
                    .collect();
                fused.ppo_minibatches(&rows, &cfg)?
            }
            UpdatePath::Candle(all) => minibatches
                .into_iter()
                .map(|(indices, adv)| self.candle_minibatch(all, &indices, adv, &cfg))
                .collect::<Result<_, _>>()?,
        };
        let mut sums = PpoStats::default();
        for (loss, norms) in &steps {
            sums.grad_norms[0] += norms[0];
            sums.grad_norms[1] += norms[1];
            sums.policy_loss += loss.policy_loss as f64;
            sums.value_loss += loss.value_loss as f64;
            sums.entropy += loss.entropy as f64;
            sums.approx_kl += loss.approx_kl as f64;
            sums.clipfrac += loss.clipfrac as f64;
        }
        let count = steps.len();
        if let UpdatePath::Fused(fused) = &path {
            fused.store(&mut self.optims)?;
        }
        let c = count as f64;
        self.counters.updates += 1;
        self.counters.frames += batch as u64;
        Ok(PpoStats {
            policy_loss: sums.policy_loss / c,
            value_loss: sums.value_loss / c,
            entropy: sums.entropy / c,
            approx_kl: sums.approx_kl / c,
            behaviour_kl: steps.first().map_or(0.0, |(loss, _)| loss.approx_kl as f64),
            clipfrac: sums.clipfrac / c,
            explained_variance: explained_variance(&rollout.values, &returns),
            grad_norms: [sums.grad_norms[0] / c, sums.grad_norms[1] / c],
        })
    }

    fn candle_batch(
        &self,
        rollout: &Rollout,
        returns: &[f32],
    ) -> Result<CandleBatch, LearnerError> {
        let (dev, batch) = (&self.device, rollout.len());
        let actions: Vec<u32> = rollout.actions.iter().map(|&a| a as u32).collect();
        Ok(CandleBatch {
            obs: self.net.obs_tensor(&rollout.obs)?,
            actions: Tensor::from_vec(actions, batch, dev)?,
            log_probs: Tensor::from_slice(&rollout.log_probs, batch, dev)?,
            values: Tensor::from_slice(&rollout.values, batch, dev)?,
            returns: Tensor::from_slice(returns, batch, dev)?,
        })
    }

    /// One PPO minibatch through candle's graph: the loss, one backward pass through both
    /// networks, then each group clipped to max_grad_norm on its own and stepped by its own
    /// Adam (the paper's separate actor/critic optimisers; Procgen has one shared group).
    fn candle_minibatch(
        &mut self,
        all: &CandleBatch,
        chunk: &[u32],
        advantages: Vec<f32>,
        cfg: &PpoConfig,
    ) -> Result<(PpoRowStats, [f64; 2]), LearnerError> {
        let dev = &self.device;
        let idx = Tensor::from_slice(chunk, chunk.len(), dev)?;
        let mb = Minibatch {
            obs: all.obs.index_select(&idx, 0)?,
            actions: all.actions.index_select(&idx, 0)?,
            old_log_probs: all.log_probs.index_select(&idx, 0)?,
            old_values: all.values.index_select(&idx, 0)?,
            advantages: Tensor::from_vec(advantages, chunk.len(), dev)?,
            returns: all.returns.index_select(&idx, 0)?,
        };
        let loss = ppo_loss(&self.net, &mb, cfg)?;
        let mut grads = loss.total.backward()?;
        let mut norms = [0.0; 2];
        for (k, (_, adam)) in self.optims.iter_mut().enumerate() {
            norms[k] = clip_grad_norm(adam.vars(), &mut grads, cfg.max_grad_norm)?;
            adam.step(&grads)?;
        }
        let terms = PpoRowStats {
            policy_loss: loss.policy_loss,
            value_loss: loss.value_loss,
            entropy: loss.entropy,
            approx_kl: loss.approx_kl,
            clipfrac: loss.clipfrac,
        };
        Ok((terms, norms))
    }

    /// One BC step: sample `bc.batch_size` rows, cross-entropy on the demo action, one step of
    /// the BC groups' own Adam (MiniGrid: the actor's; Procgen: the shared one); no clipping.
    /// Returns the loss before the step.
    pub fn bc_step(&mut self, demos: &mut dyn DemoSource) -> Result<f32, LearnerError> {
        Ok(self.bc_steps(demos, 1)? as f32)
    }

    /// `steps` BC steps; returns the mean loss (NaN for 0 steps). On the fused path the
    /// parameters are copied in once for all of them.
    pub fn bc_steps(
        &mut self,
        demos: &mut dyn DemoSource,
        steps: usize,
    ) -> Result<f64, LearnerError> {
        let mut fused = if self.backend == Backend::Fused {
            Some(FusedNets::load(&self.config.spec, &self.optims)?)
        } else {
            None
        };
        let mut run = || -> Result<f64, LearnerError> {
            let mut total = 0.0;
            for _ in 0..steps {
                total += self.one_bc_step(demos, fused.as_mut())? as f64;
            }
            Ok(total)
        };
        let total = run();
        // Steps taken before an error stand (the counter says so): store them either way.
        if let Some(fused) = &fused {
            fused.store(&mut self.optims)?;
        }
        let total = total?;
        Ok(if steps == 0 {
            f64::NAN
        } else {
            total / steps as f64
        })
    }

    fn one_bc_step(
        &mut self,
        demos: &mut dyn DemoSource,
        fused: Option<&mut FusedNets>,
    ) -> Result<f32, LearnerError> {
        if demos.num_rows() == 0 {
            return Err(LearnerError::Demos(
                "behaviour cloning needs demonstrations, the source has none".into(),
            ));
        }
        if demos.obs_len() != self.config.spec.obs_len() {
            return Err(LearnerError::Demos(format!(
                "demo observations have {} bytes, the model takes {}",
                demos.obs_len(),
                self.config.spec.obs_len()
            )));
        }
        let batch = demos.sample(self.config.bc.batch_size, &mut self.rng)?;
        let actions: Vec<u32> = batch.actions.iter().map(|&a| a as u32).collect();
        if let Some(a) = actions
            .iter()
            .find(|&&a| a as usize >= self.config.spec.num_actions())
        {
            return Err(LearnerError::Demos(format!(
                "demo action {a} is out of range"
            )));
        }
        if let Some(fused) = fused {
            let loss = fused.bc_step(&batch.obs, &batch.actions)?;
            self.counters.bc_steps += 1;
            return Ok(loss);
        }
        let obs = self.net.obs_tensor(&batch.obs)?;
        let actions = Tensor::from_vec(actions, batch.actions.len(), &self.device)?;
        let loss = bc_loss(&self.net, &obs, &actions)?;
        let value = loss.to_dtype(DType::F32)?.to_scalar::<f32>()?;
        let grads = loss.backward()?;
        let bc_groups = self.config.spec.bc_groups();
        for (g, adam) in self.optims.iter_mut() {
            if bc_groups.contains(g) {
                adam.step(&grads)?;
            }
        }
        self.counters.bc_steps += 1;
        Ok(value)
    }
}

/// Serde for a `Pcg64` inside JSON that may pass through `serde_json::Value` (which cannot
/// hold its u128 fields): the generator's own JSON, as a string.
pub(crate) mod rng_json {
    use rand_pcg::Pcg64;
    use serde::{Deserialize, Deserializer, Serializer, de::Error as _, ser::Error as _};

    pub fn serialize<S: Serializer>(rng: &Pcg64, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&serde_json::to_string(rng).map_err(S::Error::custom)?)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Pcg64, D::Error> {
        let text = String::deserialize(d)?;
        serde_json::from_str(&text).map_err(D::Error::custom)
    }
}
