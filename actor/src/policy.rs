//! The actor's copy of the policy: a network built from plain tensors decoded from the
//! published safetensors bytes (no `Var`s, so inference records no graph), run on the CPU,
//! batched over the actor's envs, with one seeded generator per env slot for sampling.

use candle_core::Device;
use headstart_policy::{Act, ModelSpec, Network, decode_weights};
use rand_pcg::Pcg64;

use crate::error::ActorError;

/// A network and the policy version it holds.
#[derive(Clone)]
pub struct Policy {
    network: Network,
    version: u64,
}

impl Policy {
    /// Wraps a network that acts as policy `version`.
    pub fn new(network: Network, version: u64) -> Self {
        Self { network, version }
    }

    /// Rebuilds the network from weights bytes ([`headstart_policy::encode_weights`]); the
    /// version inside the bytes must be `version`, the one the server published them as.
    pub fn from_safetensors(version: u64, bytes: &[u8]) -> Result<Self, ActorError> {
        let loaded = decode_weights(bytes, &Device::Cpu)?;
        if loaded.policy_version != version {
            return Err(ActorError::Weights(format!(
                "published as version {version} but the safetensors header says {}",
                loaded.policy_version
            )));
        }
        let network = Network::for_inference(&loaded.spec, &loaded.tensors, &Device::Cpu)?;
        Ok(Self::new(network, version))
    }

    pub fn version(&self) -> u64 {
        self.version
    }

    pub fn spec(&self) -> &ModelSpec {
        self.network.spec()
    }

    pub fn network(&self) -> &Network {
        &self.network
    }

    /// Checks that the network takes these envs' observations and actions.
    pub fn check_fits(&self, obs_len: usize, num_actions: usize) -> Result<(), ActorError> {
        let spec = self.spec();
        if spec.obs_len() != obs_len || spec.num_actions() != num_actions {
            return Err(ActorError::Weights(format!(
                "version {}: the model takes {}-byte observations and {} actions, the envs give {obs_len} and {num_actions}",
                self.version,
                spec.obs_len(),
                spec.num_actions()
            )));
        }
        Ok(())
    }

    /// One forward pass over the slot-major batch `obs`, then row `e`'s action drawn from
    /// `rngs[e]` (so each slot's stream only depends on that slot).
    pub fn act(&self, obs: &[u8], rngs: &mut [Pcg64]) -> Result<Act, ActorError> {
        Ok(self.network.act_per_slot(obs, rngs)?)
    }

    /// One forward pass over the slot-major batch `obs`, then every row's most likely action
    /// (the greedy policy; evaluations only).
    pub fn act_greedy(&self, obs: &[u8]) -> Result<Act, ActorError> {
        Ok(self.network.act_greedy(obs)?)
    }

    /// V(s) of every observation in the slot-major batch `obs`.
    pub fn values(&self, obs: &[u8]) -> Result<Vec<f32>, ActorError> {
        Ok(self.network.values(obs)?)
    }
}
