//! The order a sync run's online episodes enter the table in.
//!
//! With several actors, the episodes of policy version v reach the server in arrival order,
//! and the table's outcome depends on insertion order (rank ties break by insertion id,
//! rows are sampled by storage position). In sync mode the server therefore stages
//! version v's episodes and inserts them as one batch, sorted by [`canonical_order`], when
//! the learner takes version v's rollout batch; the serial mode applies the same sort.

use std::cmp::Ordering;

use headstart_proto::v1::Episode;

/// Sorts one policy version's episodes by their content: level, length, actions, rewards,
/// observations, end flags. The set of episodes a version produces is the same whichever
/// actor ran which global env slot and whenever each call arrived, so this order is too.
/// Stable: episodes equal in all of these keep their arrival order (their rows are
/// identical, so BC sampling and ranking cannot tell them apart).
pub fn canonical_order(episodes: &mut [Episode]) {
    episodes.sort_by(compare);
}

fn compare(a: &Episode, b: &Episode) -> Ordering {
    a.level_seed
        .cmp(&b.level_seed)
        .then(a.actions.len().cmp(&b.actions.len()))
        .then_with(|| a.actions.cmp(&b.actions))
        .then_with(|| {
            a.rewards
                .iter()
                .zip(&b.rewards)
                .map(|(x, y)| x.total_cmp(y))
                .find(|o| o.is_ne())
                .unwrap_or(Ordering::Equal)
        })
        .then_with(|| a.observations.cmp(&b.observations))
        .then(a.terminated.cmp(&b.terminated))
        .then(a.truncated.cmp(&b.truncated))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn episode(level: u64, actions: &[u8], actor: u32) -> Episode {
        Episode {
            level_seed: level,
            observations: actions.iter().map(|a| a * 2).collect::<Vec<_>>().into(),
            actions: actions.to_vec().into(),
            rewards: vec![0.0; actions.len()],
            actor_id: actor,
            ..Default::default()
        }
    }

    #[test]
    fn the_order_depends_on_content_not_arrival() {
        let a = episode(3, &[1, 2], 0);
        let b = episode(1, &[4], 1);
        let c = episode(3, &[1], 1);
        let d = episode(3, &[0, 5], 0);
        let mut one = vec![a.clone(), b.clone(), c.clone(), d.clone()];
        let mut other = vec![d, c, b, a];
        canonical_order(&mut one);
        canonical_order(&mut other);
        assert_eq!(one, other);
        let levels: Vec<(u64, usize)> = one
            .iter()
            .map(|e| (e.level_seed, e.actions.len()))
            .collect();
        assert_eq!(levels, [(1, 1), (3, 1), (3, 2), (3, 2)]);
        assert_eq!(one[2].actions[..], [0, 5]);
    }
}
