//! Breadth-first search over [`PlanState`]s: the first winning state found is reached by a
//! shortest action sequence (every action costs one step), so bot demos are optimal up to
//! the model's pruned actions (no closing doors, no carrying boxes).

use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};

use super::model::{PlanState, World};
use crate::minigrid::Action;

/// Actions the planner tries, in this order (ties between equally short plans go to the
/// earlier action, which keeps plans deterministic).
const PLANNED_ACTIONS: [Action; 6] = [
    Action::Forward,
    Action::Left,
    Action::Right,
    Action::Pickup,
    Action::Drop,
    Action::Toggle,
];

/// Why no plan came back.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum SearchFailure {
    /// Every reachable state was explored within the step budget; none wins.
    NoPlan { explored: usize },
    /// The state budget ran out first.
    TooManyStates { explored: usize },
}

/// Shortest winning action sequence from `start` of at most `max_len` actions.
pub fn shortest_plan(
    world: &World,
    start: PlanState,
    max_len: u32,
    max_states: usize,
) -> Result<Vec<Action>, SearchFailure> {
    // nodes[i] = (state, parent index, action from parent); the frontier is a FIFO window
    // of `nodes`, so the whole search is one Vec plus one hash map.
    let mut nodes: Vec<(PlanState, u32, Action)> = vec![(start, u32::MAX, Action::Done)];
    let mut seen: HashMap<PlanState, (), BuildHasherDefault<StateHasher>> = HashMap::default();
    seen.insert(start, ());
    let (mut level_start, mut depth) = (0usize, 0u32);
    while level_start < nodes.len() && depth < max_len {
        let level_end = nodes.len();
        for index in level_start..level_end {
            let state = nodes[index].0;
            for action in PLANNED_ACTIONS {
                let Some((next, wins)) = world.successor(&state, action) else {
                    continue;
                };
                if wins {
                    return Ok(backtrack(&nodes, index, action));
                }
                if seen.insert(next, ()).is_none() {
                    if nodes.len() >= max_states {
                        return Err(SearchFailure::TooManyStates {
                            explored: nodes.len(),
                        });
                    }
                    nodes.push((next, index as u32, action));
                }
            }
        }
        level_start = level_end;
        depth += 1;
    }
    Err(SearchFailure::NoPlan {
        explored: nodes.len(),
    })
}

fn backtrack(nodes: &[(PlanState, u32, Action)], mut index: usize, last: Action) -> Vec<Action> {
    let mut plan = vec![last];
    while nodes[index].1 != u32::MAX {
        plan.push(nodes[index].2);
        index = nodes[index].1 as usize;
    }
    plan.reverse();
    plan
}

/// A fast multiplicative hasher (FxHash-style): states are small integers, so SipHash's
/// DoS resistance buys nothing and costs most of the search time.
#[derive(Default)]
struct StateHasher(u64);

impl Hasher for StateHasher {
    fn finish(&self) -> u64 {
        self.0
    }

    fn write(&mut self, bytes: &[u8]) {
        for chunk in bytes.chunks(8) {
            let mut word = [0u8; 8];
            word[..chunk.len()].copy_from_slice(chunk);
            self.write_u64(u64::from_le_bytes(word));
        }
    }

    fn write_u8(&mut self, value: u8) {
        self.write_u64(u64::from(value));
    }

    fn write_u16(&mut self, value: u16) {
        self.write_u64(u64::from(value));
    }

    fn write_u32(&mut self, value: u32) {
        self.write_u64(u64::from(value));
    }

    fn write_u64(&mut self, value: u64) {
        self.0 = (self.0.rotate_left(5) ^ value).wrapping_mul(0x51_7c_c1_b7_27_22_0a_95);
    }

    fn write_usize(&mut self, value: usize) {
        self.write_u64(value as u64);
    }
}
