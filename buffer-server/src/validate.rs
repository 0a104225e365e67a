//! Checks on every submitted episode and rollout chunk, before anything is applied.
//!
//! Errors say what and where (`episode 3, step 17: reward is NaN`). The schema (env id,
//! observation shape, action count) comes from the config, or else from the first data the
//! server ever accepted; a call that disagrees with it is rejected whole.

use headstart_proto::v1::{Episode, ObsDtype, ObsSpec, RolloutChunk};

use crate::config::ValidationConfig;

/// What every submission must match.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Schema {
    pub env_id: String,
    pub obs_shape: Vec<u32>,
    pub num_actions: u32,
}

impl Schema {
    /// Bytes of one observation; saturates (a shape from untrusted input can overflow, and
    /// no observation that large can match the bytes a call carries).
    pub fn obs_len(&self) -> usize {
        self.obs_shape
            .iter()
            .try_fold(1usize, |len, &d| len.checked_mul(d as usize))
            .unwrap_or(usize::MAX)
    }

    /// MiniGrid's partial view (`MiniGrid-*` with 7 x 7 x 3 observations): every byte is
    /// checked against the object, colour and state encoding.
    pub fn is_minigrid_view(&self) -> bool {
        self.env_id.starts_with("MiniGrid-") && self.obs_shape == [7, 7, 3]
    }
}

/// A rejected submission: where (the field or the episode, step and env) and what is wrong.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{at}: {problem}")]
pub struct ValidationError {
    /// `episode 3, step 17`, `rollout, step 2, env 5`, `weights chunk 1 (version 2)`, ...
    pub at: String,
    pub problem: String,
}

impl ValidationError {
    pub fn new(at: impl Into<String>, problem: impl Into<String>) -> Self {
        Self {
            at: at.into(),
            problem: problem.into(),
        }
    }
}

fn fail<T>(at: impl Into<String>, problem: impl Into<String>) -> Result<T, ValidationError> {
    Err(ValidationError::new(at, problem))
}

/// The action count implied by an env id when the config does not give one.
pub fn default_num_actions(env_id: &str) -> u32 {
    if env_id.starts_with("MiniGrid") {
        7
    } else if env_id.contains("procgen") {
        15
    } else {
        256
    }
}

#[derive(Debug, Clone)]
pub struct Validator {
    config: ValidationConfig,
    /// Fixed by the config or by the first accepted call.
    schema: Option<Schema>,
}

impl Validator {
    pub fn new(config: ValidationConfig) -> Self {
        let schema = match (&config.env_id, &config.obs_shape) {
            (Some(env_id), Some(shape)) => Some(Schema {
                env_id: env_id.clone(),
                obs_shape: shape.clone(),
                num_actions: config
                    .num_actions
                    .unwrap_or_else(|| default_num_actions(env_id)),
            }),
            _ => None,
        };
        Self { config, schema }
    }

    pub fn schema(&self) -> Option<&Schema> {
        self.schema.as_ref()
    }

    pub fn config(&self) -> &ValidationConfig {
        &self.config
    }

    /// Fixes the schema once a call that established it has been applied.
    pub fn adopt(&mut self, schema: Schema) {
        if self.schema.is_none() {
            self.schema = Some(schema);
        }
    }

    /// The schema a call is checked against: the fixed one, or the one its first item set.
    fn expect_schema(
        &self,
        candidate: &mut Option<Schema>,
        env_id: &str,
        spec: &ObsSpec,
        place: &str,
    ) -> Result<Schema, ValidationError> {
        if env_id.is_empty() {
            return fail(place, "env_id is empty");
        }
        if spec.dtype != ObsDtype::U8 as i32 {
            return fail(
                place,
                format!(
                    "obs_spec.dtype is {} (only OBS_DTYPE_U8 is accepted)",
                    spec.dtype
                ),
            );
        }
        if spec.shape.is_empty() || spec.shape.contains(&0) {
            return fail(
                place,
                format!(
                    "obs_spec.shape {:?} must be non-empty with no zero dimension",
                    spec.shape
                ),
            );
        }
        let schema = match self.schema.as_ref().or(candidate.as_ref()) {
            Some(schema) => schema.clone(),
            None => {
                if let Some(wanted) = &self.config.env_id
                    && wanted != env_id
                {
                    return fail(
                        place,
                        format!("env_id {env_id:?} but this server takes {wanted:?}"),
                    );
                }
                let schema = Schema {
                    env_id: env_id.to_owned(),
                    obs_shape: self
                        .config
                        .obs_shape
                        .clone()
                        .unwrap_or_else(|| spec.shape.clone()),
                    num_actions: self
                        .config
                        .num_actions
                        .unwrap_or_else(|| default_num_actions(env_id)),
                };
                *candidate = Some(schema.clone());
                schema
            }
        };
        if schema.env_id != env_id {
            return fail(
                place,
                format!(
                    "env_id {env_id:?} but this server takes {:?}",
                    schema.env_id
                ),
            );
        }
        if schema.obs_shape != spec.shape {
            return fail(
                place,
                format!(
                    "obs_spec.shape {:?} but this server takes {:?}",
                    spec.shape, schema.obs_shape
                ),
            );
        }
        Ok(schema)
    }

    /// Checks episode `index` of a call. `candidate` carries the schema set by an earlier
    /// episode of the same call when none is fixed yet.
    pub fn check_episode(
        &self,
        index: usize,
        episode: &Episode,
        candidate: &mut Option<Schema>,
    ) -> Result<(), ValidationError> {
        let place = format!("episode {index}");
        let Some(spec) = &episode.obs_spec else {
            if episode.env_id.is_empty() {
                return fail(&place, "env_id is empty");
            }
            return fail(&place, "obs_spec is missing");
        };
        let schema = self.expect_schema(candidate, &episode.env_id, spec, &place)?;
        let steps = episode.actions.len();
        if steps == 0 {
            return fail(&place, "no steps (actions is empty)");
        }
        if steps > self.config.max_episode_steps {
            return fail(
                &place,
                format!(
                    "{steps} steps, more than the limit of {}",
                    self.config.max_episode_steps
                ),
            );
        }
        let want = steps.saturating_mul(schema.obs_len());
        if episode.observations.len() != want {
            return fail(
                &place,
                format!(
                    "observations hold {} bytes, expected {steps} steps x {} = {want}",
                    episode.observations.len(),
                    schema.obs_len()
                ),
            );
        }
        if episode.rewards.len() != steps {
            return fail(
                &place,
                format!("{} rewards for {steps} actions", episode.rewards.len()),
            );
        }
        if let Some(step) = episode
            .actions
            .iter()
            .position(|&a| u32::from(a) >= schema.num_actions)
        {
            return fail(
                format!("{place}, step {step}"),
                format!(
                    "action {} out of range 0..{}",
                    episode.actions[step], schema.num_actions
                ),
            );
        }
        if let Some(step) = episode.rewards.iter().position(|r| !r.is_finite()) {
            return fail(
                format!("{place}, step {step}"),
                format!("reward {} is not finite", episode.rewards[step]),
            );
        }
        if schema.is_minigrid_view()
            && let Some((byte, problem)) = first_bad_minigrid_cell(&episode.observations)
        {
            let (step, cell) = (byte / MINIGRID_VIEW_BYTES, byte % MINIGRID_VIEW_BYTES / 3);
            return fail(
                format!(
                    "{place}, step {step}, view cell ({}, {})",
                    cell / 7,
                    cell % 7
                ),
                problem,
            );
        }
        Ok(())
    }

    /// Checks a whole call's episodes; returns the schema to adopt once it is applied.
    pub fn check_episodes(&self, episodes: &[Episode]) -> Result<Option<Schema>, ValidationError> {
        if episodes.is_empty() {
            return fail("episodes", "the call holds no episodes");
        }
        self.check_call_size(
            episodes.len(),
            episodes.iter().map(|e| e.observations.len()).sum(),
        )?;
        let mut candidate = None;
        for (index, episode) in episodes.iter().enumerate() {
            self.check_episode(index, episode, &mut candidate)?;
        }
        Ok(candidate)
    }

    /// Size limits of one call.
    pub fn check_call_size(&self, episodes: usize, bytes: usize) -> Result<(), ValidationError> {
        if episodes > self.config.max_episodes_per_call {
            return fail(
                "episodes",
                format!(
                    "{episodes} in one call, more than the limit of {}",
                    self.config.max_episodes_per_call
                ),
            );
        }
        if bytes > self.config.max_bytes_per_call {
            return fail(
                "episodes",
                format!(
                    "{bytes} observation bytes in one call, more than the limit of {}",
                    self.config.max_bytes_per_call
                ),
            );
        }
        Ok(())
    }

    /// Checks a rollout chunk; returns the schema to adopt once it is applied.
    pub fn check_rollout(&self, chunk: &RolloutChunk) -> Result<Option<Schema>, ValidationError> {
        let Some(spec) = &chunk.obs_spec else {
            if chunk.env_id.is_empty() {
                return fail("rollout", "env_id is empty");
            }
            return fail("rollout", "obs_spec is missing");
        };
        let mut candidate = None;
        let schema = self.expect_schema(&mut candidate, &chunk.env_id, spec, "rollout")?;
        let envs = chunk.env_slots.len();
        if envs == 0 {
            return fail("rollout", "env_slots is empty");
        }
        if chunk.num_steps == 0 {
            return fail("rollout", "num_steps is 0");
        }
        let steps = chunk.num_steps as usize;
        if steps > self.config.max_episode_steps {
            return fail(
                "rollout",
                format!(
                    "num_steps {steps} over the limit of {}",
                    self.config.max_episode_steps
                ),
            );
        }
        let n = steps.saturating_mul(envs);
        if chunk.observations.len() != n.saturating_mul(schema.obs_len()) {
            return fail(
                "rollout",
                format!(
                    "observations hold {} bytes, expected {steps} steps x {envs} envs x {} = {}",
                    chunk.observations.len(),
                    schema.obs_len(),
                    n.saturating_mul(schema.obs_len())
                ),
            );
        }
        let lengths = [
            ("actions", chunk.actions.len()),
            ("log_probs", chunk.log_probs.len()),
            ("values", chunk.values.len()),
            ("rewards", chunk.rewards.len()),
            ("dones", chunk.dones.len()),
            ("truncated", chunk.truncated.len()),
            ("truncation_values", chunk.truncation_values.len()),
            ("level_seeds", chunk.level_seeds.len()),
        ];
        for (name, len) in lengths {
            if len != n {
                return fail(
                    "rollout",
                    format!("{name} has {len} entries, expected num_steps x envs = {n}"),
                );
            }
        }
        if chunk.bootstrap_values.len() != envs {
            return fail(
                "rollout",
                format!(
                    "bootstrap_values has {} entries, expected one per env ({envs})",
                    chunk.bootstrap_values.len()
                ),
            );
        }
        let at = |i: usize| format!("step {}, env {}", i / envs, i % envs);
        if let Some(i) = chunk
            .actions
            .iter()
            .position(|&a| u32::from(a) >= schema.num_actions)
        {
            return fail(
                format!("rollout, {}", at(i)),
                format!(
                    "action {} out of range 0..{}",
                    chunk.actions[i], schema.num_actions
                ),
            );
        }
        for (name, column) in [
            ("log_prob", &chunk.log_probs),
            ("value", &chunk.values),
            ("reward", &chunk.rewards),
            ("truncation_value", &chunk.truncation_values),
        ] {
            if let Some(i) = column.iter().position(|v| !v.is_finite()) {
                return fail(
                    format!("rollout, {}", at(i)),
                    format!("{name} {} is not finite", column[i]),
                );
            }
        }
        if let Some(e) = chunk.bootstrap_values.iter().position(|v| !v.is_finite()) {
            return fail(format!("rollout, env {e}"), "bootstrap_value is not finite");
        }
        if schema.is_minigrid_view()
            && let Some((byte, problem)) = first_bad_minigrid_cell(&chunk.observations)
        {
            let (row, cell) = (byte / MINIGRID_VIEW_BYTES, byte % MINIGRID_VIEW_BYTES / 3);
            return fail(
                format!(
                    "rollout, {}, view cell ({}, {})",
                    at(row),
                    cell / 7,
                    cell % 7
                ),
                problem,
            );
        }
        Ok(candidate)
    }
}

/// Bytes of one MiniGrid observation: the agent's 7 x 7 view, 3 bytes per cell.
const MINIGRID_VIEW_BYTES: usize = 7 * 7 * 3;

/// The first cell of `observations` (back-to-back 7 x 7 x 3 views) that MiniGrid's encoding
/// cannot produce, as its first byte's index and what is wrong. A view cell is (object,
/// colour, state) with: unseen (0, 0, 0); empty (1, 0, 0); wall, floor, key, ball, box, goal
/// or lava (2-9 but door) with a colour 0-5 and state 0; a door (4, colour 0-5, state 0
/// open / 1 closed / 2 locked). The agent (10) never appears in its own view.
fn first_bad_minigrid_cell(observations: &[u8]) -> Option<(usize, String)> {
    observations
        .chunks_exact(3)
        .enumerate()
        .find_map(|(i, cell)| {
            let (object, colour, state) = (cell[0], cell[1], cell[2]);
            let problem = match object {
                0 | 1 if colour != 0 || state != 0 => Some(format!(
                    "({object}, {colour}, {state}) is not a cell: an {} cell is ({object}, 0, 0)",
                    if object == 0 { "unseen" } else { "empty" }
                )),
                0 | 1 => None,
                2..=9 if colour > 5 => Some(format!(
                    "({object}, {colour}, {state}): colour {colour} is not one of MiniGrid's 0-5"
                )),
                4 if state > 2 => Some(format!(
                    "({object}, {colour}, {state}): a door's state is 0 open, 1 closed or 2 locked"
                )),
                2..=9 if object != 4 && state != 0 => Some(format!(
                    "({object}, {colour}, {state}): only doors have a state, this object's is 0"
                )),
                2..=9 => None,
                _ => Some(format!(
                    "({object}, {colour}, {state}): object {object} is not one MiniGrid shows \
                     (0-9; the agent, 10, is never in its own view)"
                )),
            };
            problem.map(|p| (i * 3, p))
        })
}
