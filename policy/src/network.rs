//! A network built from a name -> tensor map: from [`crate::Params`] for training (gradients
//! flow into the vars) or from decoded weights bytes for inference (plain tensors, no graph).

use std::collections::HashMap;
use std::sync::Arc;

use candle_core::{D, DType, Device, Tensor};

use crate::error::PolicyError;
use crate::host_mlp::{HostMlp, obs_to_f32};
use crate::impala::Impala;
use crate::mlp::Mlp;
use crate::params::check_tensors;
use crate::sampling::{greedy_actions, sample_actions};
use crate::spec::ModelSpec;

/// Output of one forward pass.
pub struct NetworkOutput {
    /// `[B, num_actions]` unnormalised action scores.
    pub logits: Tensor,
    /// `[B]` state values.
    pub values: Tensor,
}

#[derive(Clone)]
enum Body {
    Minigrid { actor: Mlp, critic: Mlp },
    Impala(Impala),
}

/// What an actor needs per step: sampled actions, their log-probabilities, the values.
#[derive(Debug, Clone, PartialEq)]
pub struct Act {
    pub actions: Vec<u8>,
    pub log_probs: Vec<f32>,
    pub values: Vec<f32>,
}

/// Host copies of the MiniGrid actor and critic, for inference without a tensor graph.
struct HostMlps {
    actor: HostMlp,
    critic: HostMlp,
}

/// Actor + critic of one [`ModelSpec`].
#[derive(Clone)]
pub struct Network {
    spec: ModelSpec,
    body: Body,
    device: Device,
    /// Set by [`Network::for_inference`] (MiniGrid on the CPU): the acting methods run on
    /// these copies instead of candle.
    host: Option<Arc<HostMlps>>,
}

impl Network {
    /// Builds the network from `tensors` (checked against `spec`).
    pub fn new(
        spec: &ModelSpec,
        tensors: &HashMap<String, Tensor>,
        device: &Device,
    ) -> Result<Self, PolicyError> {
        check_tensors(spec, tensors)?;
        let body = match spec {
            ModelSpec::MinigridMlp { .. } => Body::Minigrid {
                actor: Mlp::new("actor", tensors)?,
                critic: Mlp::new("critic", tensors)?,
            },
            ModelSpec::Impala { depths, .. } => Body::Impala(Impala::new(depths.len(), tensors)?),
        };
        Ok(Self {
            spec: spec.clone(),
            body,
            device: device.clone(),
            host: None,
        })
    }

    /// A network for acting only: as [`Network::new`], and for the MiniGrid MLPs on the CPU
    /// the parameters are also copied to the host once, so [`Network::act`],
    /// [`Network::act_per_slot`] and [`Network::values`] skip candle (about 30 small tensor
    /// ops per step, each allocating its output). Later changes to `tensors` are not seen:
    /// build one per weights version. Logits agree with [`Network::forward`] to float
    /// rounding (tested); every actor and the serial mode act through this, so their
    /// actions agree bit for bit.
    pub fn for_inference(
        spec: &ModelSpec,
        tensors: &HashMap<String, Tensor>,
        device: &Device,
    ) -> Result<Self, PolicyError> {
        let mut net = Self::new(spec, tensors, device)?;
        if matches!(spec, ModelSpec::MinigridMlp { .. }) && device.is_cpu() {
            net.host = Some(Arc::new(HostMlps {
                actor: HostMlp::from_tensors("actor", tensors)?,
                critic: HostMlp::from_tensors("critic", tensors)?,
            }));
        }
        Ok(net)
    }

    pub fn spec(&self) -> &ModelSpec {
        &self.spec
    }

    pub fn device(&self) -> &Device {
        &self.device
    }

    /// A `[B, ...]` f32 tensor from a slot-major u8 observation batch, the raw codes as f32
    /// (MiniGrid: no scaling, no one-hot, as the paper; Procgen scales inside the model).
    pub fn obs_tensor(&self, obs: &[u8]) -> Result<Tensor, PolicyError> {
        let obs_len = self.spec.obs_len();
        let batch = self.batch_of(obs)?;
        let values = obs_to_f32(obs);
        let t = match &self.spec {
            ModelSpec::MinigridMlp { .. } => {
                Tensor::from_vec(values, (batch, obs_len), &self.device)?
            }
            ModelSpec::Impala {
                height,
                width,
                channels,
                ..
            } => Tensor::from_vec(values, (batch, *height, *width, *channels), &self.device)?,
        };
        Ok(t)
    }

    /// Rows in a slot-major u8 observation batch (an error unless whole and non-empty).
    fn batch_of(&self, obs: &[u8]) -> Result<usize, PolicyError> {
        let obs_len = self.spec.obs_len();
        if obs.is_empty() || !obs.len().is_multiple_of(obs_len) {
            return Err(PolicyError::ObsShape {
                len: obs.len(),
                obs_len,
            });
        }
        Ok(obs.len() / obs_len)
    }

    /// Logits `[B * num_actions]` and values `[B]` of a u8 batch, on the host copies when
    /// there are some, else through [`Network::forward`].
    fn infer(&self, obs: &[u8]) -> Result<(Vec<f32>, Vec<f32>), PolicyError> {
        let Some(host) = &self.host else {
            let out = self.forward(&self.obs_tensor(obs)?)?;
            return Ok((out.logits.flatten_all()?.to_vec1()?, out.values.to_vec1()?));
        };
        let batch = self.batch_of(obs)?;
        let x = obs_to_f32(obs);
        Ok((host.actor.run(&x, batch), host.critic.run(&x, batch)))
    }

    /// V(s) of every observation in the slot-major u8 batch `obs` (the critic only, where
    /// the network is separate).
    pub fn values(&self, obs: &[u8]) -> Result<Vec<f32>, PolicyError> {
        let Some(host) = &self.host else {
            return Ok(self.forward(&self.obs_tensor(obs)?)?.values.to_vec1()?);
        };
        let batch = self.batch_of(obs)?;
        Ok(host.critic.run(&obs_to_f32(obs), batch))
    }

    /// Logits and values for an f32 observation tensor made by [`Network::obs_tensor`]
    /// (or an `index_select` of one).
    pub fn forward(&self, obs: &Tensor) -> Result<NetworkOutput, PolicyError> {
        let obs = if obs.dtype() == DType::F32 {
            obs.clone()
        } else {
            obs.to_dtype(DType::F32)?
        };
        match &self.body {
            Body::Minigrid { actor, critic } => {
                let logits = actor.forward(&obs)?;
                let values = critic.forward(&obs)?.squeeze(D::Minus1)?;
                Ok(NetworkOutput { logits, values })
            }
            Body::Impala(net) => {
                let (logits, values) = net.forward(&obs)?;
                Ok(NetworkOutput { logits, values })
            }
        }
    }

    /// Only the policy logits (MiniGrid skips the critic; used by behaviour cloning).
    pub fn logits(&self, obs: &Tensor) -> Result<Tensor, PolicyError> {
        match &self.body {
            Body::Minigrid { actor, .. } => actor.forward(obs),
            Body::Impala(net) => Ok(net.forward(obs)?.0),
        }
    }

    /// One acting step on a slot-major u8 observation batch: forward pass, then one action
    /// per row sampled on the host with the seeded `rng`.
    pub fn act(&self, obs: &[u8], rng: &mut rand_pcg::Pcg64) -> Result<Act, PolicyError> {
        let (logits, values) = self.infer(obs)?;
        let sample = sample_actions(&logits, self.spec.num_actions(), rng)?;
        Ok(Act {
            actions: sample.actions,
            log_probs: sample.log_probs,
            values,
        })
    }

    /// One acting step that takes every row's most likely action (no sampling; ties go to
    /// the lowest index), on the same inference path as [`Network::act`].
    pub fn act_greedy(&self, obs: &[u8]) -> Result<Act, PolicyError> {
        let (logits, values) = self.infer(obs)?;
        let chosen = greedy_actions(&logits, self.spec.num_actions())?;
        Ok(Act {
            actions: chosen.actions,
            log_probs: chosen.log_probs,
            values,
        })
    }

    /// One acting step with one generator per env slot: forward pass over the slot-major
    /// batch `obs`, then row `e`'s action drawn from `rngs[e]`, so each slot's stream only
    /// depends on that slot (actors and the serial learner both act through this).
    pub fn act_per_slot(
        &self,
        obs: &[u8],
        rngs: &mut [rand_pcg::Pcg64],
    ) -> Result<Act, PolicyError> {
        let (logits, values) = self.infer(obs)?;
        let num_actions = self.spec.num_actions();
        if logits.len() != rngs.len() * num_actions {
            return Err(PolicyError::SlotCount {
                rows: logits.len() / num_actions.max(1),
                generators: rngs.len(),
            });
        }
        let mut actions = Vec::with_capacity(rngs.len());
        let mut log_probs = Vec::with_capacity(rngs.len());
        for (row, rng) in logits.chunks_exact(num_actions).zip(rngs.iter_mut()) {
            let sample = sample_actions(row, num_actions, rng)?;
            actions.extend_from_slice(&sample.actions);
            log_probs.extend_from_slice(&sample.log_probs);
        }
        Ok(Act {
            actions,
            log_probs,
            values,
        })
    }
}
