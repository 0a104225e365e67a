//! The RAPID episode score (docs/METHOD.md 1.1):
//! `S = w0*S_ext + w1*S_local + w2*S_global`, one value per episode, shared by its rows.

use super::counts::{ObsId, VisitCounts};

/// The weights of the three terms.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Weights {
    pub w0: f64,
    pub w1: f64,
    pub w2: f64,
}

/// An episode's observations as ids: per step, and distinct ids with their multiplicity
/// (first-occurrence order, so sums are evaluated in a fixed order).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ObsProfile {
    pub steps: usize,
    pub distinct: Vec<(ObsId, u32)>,
}

impl ObsProfile {
    /// The profile of `steps` rows whose observations are not counted (no ids).
    pub fn uncounted(steps: usize) -> Self {
        Self {
            steps,
            distinct: Vec::new(),
        }
    }

    pub fn new(ids: &[ObsId]) -> Self {
        let mut distinct: Vec<(ObsId, u32)> = Vec::new();
        let mut position: std::collections::HashMap<ObsId, usize> =
            std::collections::HashMap::with_capacity(ids.len());
        for &id in ids {
            match position.get(&id) {
                Some(&at) => distinct[at].1 += 1,
                None => {
                    position.insert(id, distinct.len());
                    distinct.push((id, 1));
                }
            }
        }
        Self {
            steps: ids.len(),
            distinct,
        }
    }
}

/// S_ext: the undiscounted return (sum of rewards, summed in f64).
pub fn extrinsic(rewards: &[f32]) -> f64 {
    rewards.iter().map(|&r| f64::from(r)).sum()
}

/// S_local, discrete case: exactly-unique observations divided by the length.
pub fn local(profile: &ObsProfile) -> f64 {
    profile.distinct.len() as f64 / profile.steps as f64
}

/// S_global: mean over the steps of 1/sqrt(N(o_t)), with N the current global counts.
/// Every stored episode has been counted, so N >= 1 for each of its observations.
pub fn global(profile: &ObsProfile, counts: &VisitCounts) -> f64 {
    let sum: f64 = profile
        .distinct
        .iter()
        .map(|&(id, times)| f64::from(times) / (counts.count(id) as f64).sqrt())
        .sum();
    sum / profile.steps as f64
}

/// The weighted total.
pub fn total(weights: Weights, ext: f64, local: f64, global: f64) -> f64 {
    weights.w0 * ext + weights.w1 * local + weights.w2 * global
}
