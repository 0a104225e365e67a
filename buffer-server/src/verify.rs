//! Replay verification of offline demonstrations. An episode can be well-formed (every
//! byte a cell the encoding can produce) and still false: another level's observations, an
//! action changed. A [`DemoVerifier`] regenerates the level from (env id, level RNG, level
//! seed), replays the actions and compares every observation and reward; the server runs it
//! on every SubmitDemos call before anything is applied. The server itself knows no
//! environment: the binary plugs one in (`buffer-server --verify-demos`), as the learner's
//! hooks are plugged in. Online episodes of the server's own actors are not replayed.

use headstart_proto::v1::Episode;

/// Why an episode does not stand as a demonstration of its level.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Unverified {
    /// The first step that differs (None: the episode as a whole cannot be replayed, e.g.
    /// an env id this verifier does not know).
    pub step: Option<usize>,
    pub problem: String,
}

pub trait DemoVerifier: Send + Sync + std::fmt::Debug {
    /// Ok when the episode replays exactly on its level.
    fn verify(&self, episode: &Episode) -> Result<(), Unverified>;
}
