//! headstart's buffer server (docs/ARCHITECTURE.md, "The cycle"): the rendezvous of actors and
//! learner. Three tables behind one tonic service:
//!
//! - `rollouts` ([`rollouts`]): on-policy chunks by policy version, sync or async;
//! - `demos` ([`demos`], [`store`]): RAPID-ranked (s,a) rows with the global visit counts,
//!   durable (write-ahead log + atomic snapshots, [`persist`]);
//! - `weights` ([`weights`]): the latest policy, streamed to every actor;
//! - the actors' liveness and frames from their heartbeats ([`roster`]), and the actor ids
//!   leased to holders without an ordinal of their own ([`lease`]).
//!
//! [`server::prepare`] restores them from the data directory and binds the optional bulk
//! uplink over shared memory ([`shm`]); [`server::serve`] serves them over gRPC (plus health
//! and reflection) until shutdown.

pub mod auth;
pub use headstart_proto::client;
pub mod config;
pub mod demos;
pub mod error;
pub mod lease;
pub mod persist;
pub mod rollouts;
pub mod roster;
pub mod server;
pub mod service;
pub mod shm;
pub mod store;
pub mod validate;
pub mod verify;
pub mod weights;

pub use error::Error;
