//! candle networks shared by actor and learner, action sampling, weights (de)serialisation.
//!
//! - [`ModelSpec`] names an architecture (MiniGrid separate MLPs, Procgen IMPALA ResNet) and
//!   lists its parameters with their initialisers ([`spec`]).
//! - [`Params`] holds the trainable variables, sorted by name, initialised from a seeded RNG
//!   ([`init`]); [`Network`] runs the forward pass from any name -> tensor map ([`network`]).
//! - [`weights`] turns parameters into safetensors bytes carrying a format version, the policy
//!   version and the model spec, so an actor can rebuild the network from bytes alone.
//! - [`dense`] and [`host_mlp`] run the MiniGrid MLPs on plain slices (actors' inference,
//!   the learner's fused training path); [`host_impala`] runs the Procgen IMPALA network's
//!   forward and backward on host buffers.
//! - [`sampling`] draws actions from the categorical policy with a seeded host RNG;
//!   [`slot_rng`] gives each global env slot its own generator.

pub mod dense;
pub mod device;
pub mod error;
pub mod host_impala;
pub mod host_mlp;
pub mod im2col;
pub mod impala;
pub mod init;
pub mod mlp;
pub mod network;
pub mod params;
pub mod sampling;
pub mod slot_rng;
pub mod spec;
pub mod tanh;
pub mod weights;

pub use device::{default_device, device_from_name, device_name};
pub use error::PolicyError;
pub use network::{Act, Network, NetworkOutput};
pub use params::Params;
pub use sampling::{ActionSample, greedy_actions, sample_actions};
pub use slot_rng::{eval_slot_rng, slot_rng};
pub use spec::{Init, ModelSpec, ParamGroup, ParamSpec};
pub use weights::{LoadedWeights, WEIGHTS_FORMAT_VERSION, decode_weights, encode_weights};
