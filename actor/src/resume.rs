//! The actor's durable state (`headstart actor --state-dir DIR`): after every rollout, before
//! any of it is sent, `DIR/actor-state.bin` is replaced (temp file, fsync, rename, directory
//! fsync) with what a restarted process needs to go on exactly where this one stood:
//!
//! - per env slot: its action generator, its level sampler's generator and current level,
//!   and the actions of the episode in progress (MiniGrid is a function of the level seed
//!   and the actions, so replaying them rebuilds the env and the partial episode);
//! - the version of that rollout and the next chunk's sequence number;
//! - the rollout itself (its finished episodes and its chunk), which the restarted actor
//!   sends again: the server drops what it had already (`buffer-server`'s staging and
//!   rollout queue), and takes what it had not.
//!
//! Layout: `HSACTOR1 | header len u64 LE | header JSON | episodes len u64 LE | EpisodeBatch
//! protobuf | chunk len u64 LE | RolloutChunk protobuf | crc32 u32 LE` of everything before.
//! The file is untrusted on load: a bad checksum, a header that does not parse, or state of
//! another actor (id, slots, task or seed) is refused with an error naming the file.

use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};

use headstart_envs::{SlotState, VecEnv};
use headstart_proto::v1::{EpisodeBatch, RolloutChunk};
use prost::Message;
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};

use crate::config::ActorConfig;
use crate::error::ActorError;
use crate::slots::{PartialEpisode, Slots};

pub const FILE_NAME: &str = "actor-state.bin";
const TEMP_NAME: &str = "actor-state.bin.tmp";
const MAGIC: &[u8; 8] = b"HSACTOR1";

/// Whose state it is: a file of another actor or run is refused.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Owner {
    actor_id: u32,
    slots: Vec<u32>,
    task: String,
    seed: u64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct SavedSlot {
    action_rng: Pcg64,
    env: SlotState,
    /// The episode in progress: its actions since its level began.
    actions: Vec<u8>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Header {
    owner: Owner,
    /// The version the saved rollout was collected with.
    version: u64,
    next_sequence: u64,
    slots: Vec<SavedSlot>,
}

/// What a restarted actor takes up: its slots are restored in place; this is the rest.
#[derive(Debug)]
pub struct Restored {
    pub version: u64,
    pub episodes: Option<EpisodeBatch>,
    pub chunk: RolloutChunk,
}

fn owner(config: &ActorConfig, slots: &Slots) -> Owner {
    Owner {
        actor_id: config.actor_id,
        slots: slots.global.clone(),
        task: config.task.clone(),
        seed: config.seed,
    }
}

fn io(what: &str, path: &Path) -> impl FnOnce(std::io::Error) -> ActorError + use<> {
    let message = format!("{what} {}", path.display());
    move |e| ActorError::State(format!("{message}: {e}"))
}

/// Replaces `dir/actor-state.bin` with the state after a rollout of `version` whose
/// finished episodes and chunk are given.
pub fn save(
    dir: &Path,
    config: &ActorConfig,
    env: &dyn VecEnv,
    slots: &Slots,
    version: u64,
    episodes: Option<&EpisodeBatch>,
    chunk: &RolloutChunk,
) -> Result<(), ActorError> {
    let states = env.slot_states().ok_or_else(|| {
        ActorError::Config(format!(
            "--state-dir: {} cannot be restored after a restart (only MiniGrid can)",
            config.task
        ))
    })?;
    let header = Header {
        owner: owner(config, slots),
        version,
        next_sequence: slots.next_sequence,
        slots: states
            .into_iter()
            .zip(&slots.rngs)
            .zip(&slots.episodes)
            .map(|((env, rng), episode)| SavedSlot {
                action_rng: rng.clone(),
                env,
                actions: episode.actions.clone(),
            })
            .collect(),
    };
    let header = serde_json::to_vec(&header)
        .map_err(|e| ActorError::Internal(format!("encoding the actor state: {e}")))?;
    let episodes = episodes.map(Message::encode_to_vec).unwrap_or_default();
    let chunk = chunk.encode_to_vec();
    let mut bytes = Vec::with_capacity(8 + 24 + 4 + header.len() + episodes.len() + chunk.len());
    bytes.extend_from_slice(MAGIC);
    for section in [&header, &episodes, &chunk] {
        bytes.extend_from_slice(&(section.len() as u64).to_le_bytes());
        bytes.extend_from_slice(section);
    }
    let crc = crc32fast::hash(&bytes);
    bytes.extend_from_slice(&crc.to_le_bytes());
    std::fs::create_dir_all(dir).map_err(io("creating", dir))?;
    let temp = dir.join(TEMP_NAME);
    let mut file = File::create(&temp).map_err(io("creating", &temp))?;
    file.write_all(&bytes).map_err(io("writing", &temp))?;
    file.sync_all().map_err(io("syncing", &temp))?;
    let path = dir.join(FILE_NAME);
    std::fs::rename(&temp, &path).map_err(io("renaming into", &path))?;
    File::open(dir)
        .and_then(|d| d.sync_all())
        .map_err(io("syncing", dir))?;
    Ok(())
}

/// `dir/actor-state.bin`, if there is one.
pub fn path(dir: &Path) -> PathBuf {
    dir.join(FILE_NAME)
}

/// Loads `dir/actor-state.bin` (None: there is none, a first start) into `env` and
/// `slots`, which must be freshly built from `config` and reset.
pub fn load(
    dir: &Path,
    config: &ActorConfig,
    env: &mut dyn VecEnv,
    slots: &mut Slots,
) -> Result<Option<Restored>, ActorError> {
    let path = path(dir);
    let bytes = match std::fs::read(&path) {
        Ok(bytes) => bytes,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(io("reading", &path)(e)),
    };
    let bad = |reason: String| {
        ActorError::State(format!(
            "{}: {reason}; remove it to start this actor's slots over",
            path.display()
        ))
    };
    let [header, episodes, chunk] = split(&bytes).map_err(bad)?;
    let header: Header = serde_json::from_slice(header).map_err(|e| bad(format!("header: {e}")))?;
    let mine = owner(config, slots);
    if header.owner != mine {
        return Err(bad(format!(
            "it holds the state of actor {} (slots {:?}, task {}, seed {}), not of actor {} \
             (slots {:?}, task {}, seed {})",
            header.owner.actor_id,
            header.owner.slots,
            header.owner.task,
            header.owner.seed,
            mine.actor_id,
            mine.slots,
            mine.task,
            mine.seed
        )));
    }
    if header.slots.len() != slots.len() {
        return Err(bad(format!(
            "{} saved slots for {} envs",
            header.slots.len(),
            slots.len()
        )));
    }
    let episodes = if episodes.is_empty() {
        None
    } else {
        Some(EpisodeBatch::decode(episodes).map_err(|e| bad(format!("episodes: {e}")))?)
    };
    let chunk = RolloutChunk::decode(chunk).map_err(|e| bad(format!("chunk: {e}")))?;
    for (index, saved) in header.slots.iter().enumerate() {
        let replayed = env
            .restore_slot(index, &saved.env, &saved.actions)
            .map_err(|e| bad(e.to_string()))?;
        slots.rngs[index] = saved.action_rng.clone();
        slots.episodes[index] = PartialEpisode {
            observations: replayed.observations,
            actions: saved.actions.clone(),
            rewards: replayed.rewards,
        };
    }
    slots.next_sequence = header.next_sequence;
    Ok(Some(Restored {
        version: header.version,
        episodes,
        chunk,
    }))
}

/// The three sections of a state file whose magic and checksum hold.
fn split(bytes: &[u8]) -> Result<[&[u8]; 3], String> {
    let body_len = bytes
        .len()
        .checked_sub(4)
        .filter(|&n| n >= MAGIC.len())
        .ok_or_else(|| format!("{} bytes is too short", bytes.len()))?;
    let (body, crc) = bytes.split_at(body_len);
    if &body[..MAGIC.len()] != MAGIC {
        return Err("not an actor state file (bad magic)".into());
    }
    let crc = u32::from_le_bytes(crc.try_into().expect("4 bytes"));
    if crc32fast::hash(body) != crc {
        return Err("checksum mismatch (damaged)".into());
    }
    let mut rest = &body[MAGIC.len()..];
    let mut sections = [&[][..]; 3];
    for (index, section) in sections.iter_mut().enumerate() {
        if rest.len() < 8 {
            return Err(format!("section {index}: truncated length"));
        }
        let (len, tail) = rest.split_at(8);
        let len = u64::from_le_bytes(len.try_into().expect("8 bytes"));
        let len = usize::try_from(len)
            .ok()
            .filter(|&n| n <= tail.len())
            .ok_or_else(|| format!("section {index}: {len} bytes past the end"))?;
        let (data, tail) = tail.split_at(len);
        *section = data;
        rest = tail;
    }
    if !rest.is_empty() {
        return Err(format!("{} bytes after the last section", rest.len()));
    }
    Ok(sections)
}
