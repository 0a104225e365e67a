//! A `RolloutBatch` of the buffer server (chunks ordered by (actor, slot)) as one learner
//! [`Rollout`].

use headstart_proto::v1::RolloutBatch;

use crate::{LearnerError, Rollout};

/// Stacks the chunks env-wise: every chunk must have the same `num_steps`; env `e` of the
/// rollout is the chunks' env slots in batch order.
pub fn rollout_from_batch(batch: &RolloutBatch, obs_len: usize) -> Result<Rollout, LearnerError> {
    let Some(first) = batch.chunks.first() else {
        return Err(LearnerError::Rollout("the batch holds no chunks".into()));
    };
    let num_steps = first.num_steps as usize;
    if let Some(c) = batch
        .chunks
        .iter()
        .find(|c| c.num_steps as usize != num_steps)
    {
        return Err(LearnerError::Rollout(format!(
            "chunk of actor {} has {} steps, the first chunk {num_steps}",
            c.actor_id, c.num_steps
        )));
    }
    let num_envs: usize = batch.chunks.iter().map(|c| c.env_slots.len()).sum();
    let mut r = Rollout::with_capacity(num_steps, num_envs, obs_len);
    for c in &batch.chunks {
        let envs = c.env_slots.len();
        let n = num_steps * envs;
        if c.observations.len() != n * obs_len
            || [
                c.actions.len(),
                c.log_probs.len(),
                c.values.len(),
                c.rewards.len(),
            ]
            .iter()
            .chain(&[c.dones.len(), c.truncated.len(), c.truncation_values.len()])
            .any(|&len| len != n)
            || c.bootstrap_values.len() != envs
        {
            return Err(LearnerError::Rollout(format!(
                "chunk {} of actor {}: columns do not match {num_steps} steps x {envs} envs",
                c.sequence, c.actor_id
            )));
        }
        r.last_values.extend_from_slice(&c.bootstrap_values);
    }
    for t in 0..num_steps {
        for c in &batch.chunks {
            let envs = c.env_slots.len();
            let rows = t * envs..(t + 1) * envs;
            r.obs
                .extend_from_slice(&c.observations[rows.start * obs_len..rows.end * obs_len]);
            r.actions.extend_from_slice(&c.actions[rows.clone()]);
            r.log_probs.extend_from_slice(&c.log_probs[rows.clone()]);
            r.values.extend_from_slice(&c.values[rows.clone()]);
            r.rewards.extend_from_slice(&c.rewards[rows.clone()]);
            for i in rows.clone() {
                r.terminated.push(c.dones[i] && !c.truncated[i]);
            }
            r.truncated.extend_from_slice(&c.truncated[rows.clone()]);
            r.truncation_values
                .extend_from_slice(&c.truncation_values[rows]);
        }
    }
    Ok(r)
}

/// Env steps in the batch (all envs of all chunks).
pub fn rollout_steps(batch: &RolloutBatch) -> u64 {
    batch
        .chunks
        .iter()
        .map(|c| u64::from(c.num_steps) * c.env_slots.len() as u64)
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use headstart_proto::v1::RolloutChunk;

    /// A chunk whose every value encodes (actor, step, env) so the stacking can be read back.
    fn chunk(actor: u32, slots: Vec<u32>, steps: u32) -> RolloutChunk {
        let envs = slots.len();
        let n = steps as usize * envs;
        let tag = |i: usize| (actor as usize * 1000 + (i / envs) * 10 + i % envs) as f32;
        RolloutChunk {
            actor_id: actor,
            env_slots: slots,
            num_steps: steps,
            observations: (0..n)
                .flat_map(|i| [tag(i) as u8; 2])
                .collect::<Vec<_>>()
                .into(),
            actions: vec![1; n].into(),
            log_probs: (0..n).map(tag).collect(),
            values: (0..n).map(tag).collect(),
            rewards: (0..n).map(tag).collect(),
            dones: (0..n).map(|i| i % 3 == 0).collect(),
            truncated: (0..n).map(|i| i % 6 == 0).collect(),
            truncation_values: vec![0.0; n],
            level_seeds: vec![0; n],
            bootstrap_values: (0..envs).map(|e| (actor * 100 + e as u32) as f32).collect(),
            ..Default::default()
        }
    }

    #[test]
    fn chunks_stack_env_wise_step_by_step() {
        let batch = RolloutBatch {
            chunks: vec![chunk(0, vec![0, 1], 3), chunk(1, vec![2], 3)],
            ..Default::default()
        };
        let r = rollout_from_batch(&batch, 2).unwrap();
        assert_eq!((r.num_steps, r.num_envs), (3, 3));
        // Row t*3 + e: envs 0,1 from actor 0 then env 0 of actor 1.
        let want: Vec<f32> = (0..3)
            .flat_map(|t| {
                [
                    t as f32 * 10.0,
                    t as f32 * 10.0 + 1.0,
                    1000.0 + t as f32 * 10.0,
                ]
            })
            .collect();
        assert_eq!(r.values, want);
        assert_eq!(r.log_probs, want);
        assert_eq!(r.last_values, vec![0.0, 1.0, 100.0]);
        assert_eq!(r.obs.len(), 9 * 2);
        assert_eq!(r.obs[2], 1, "row 1 is actor 0, env 1 at step 0");
        // terminated = done and not truncated.
        let c0 = &batch.chunks[0];
        assert_eq!(r.terminated[0], c0.dones[0] && !c0.truncated[0]);
        assert!(r.validate(7).is_ok());
    }

    #[test]
    fn unequal_or_empty_batches_are_refused() {
        let batch = RolloutBatch {
            chunks: vec![chunk(0, vec![0], 3), chunk(1, vec![1], 4)],
            ..Default::default()
        };
        assert!(rollout_from_batch(&batch, 2).is_err());
        assert!(rollout_from_batch(&RolloutBatch::default(), 2).is_err());
        let mut bad = chunk(0, vec![0], 3);
        bad.values.pop();
        let batch = RolloutBatch {
            chunks: vec![bad],
            ..Default::default()
        };
        assert!(rollout_from_batch(&batch, 2).is_err());
    }
}
