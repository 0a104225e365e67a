//! Generalised advantage estimation over a `[T, N]` rollout (step-major, index `t * N + n`).

/// Inputs of [`compute_gae`], all step-major `[T * N]` except `last_values` (`[N]`).
pub struct GaeInput<'a> {
    pub num_envs: usize,
    pub rewards: &'a [f32],
    /// V(s_t) from the rollout.
    pub values: &'a [f32],
    /// The step ended the episode by the task (goal, death): no bootstrap.
    pub terminated: &'a [bool],
    /// The step ended the episode by the time limit.
    pub truncated: &'a [bool],
    /// V(final observation) at truncated steps (ignored elsewhere, and unless `bootstrap_on_timeout`).
    pub truncation_values: &'a [f32],
    /// V(s_T) of the observation after the last step, per env.
    pub last_values: &'a [f32],
    pub gamma: f32,
    pub lambda: f32,
    /// Timeouts bootstrap from V(final obs) (`true`) or are terminal like the paper (`false`).
    pub bootstrap_on_timeout: bool,
}

/// Returns (advantages, returns = advantages + values).
pub fn compute_gae(input: &GaeInput) -> (Vec<f32>, Vec<f32>) {
    let n = input.num_envs;
    let len = input.rewards.len();
    let steps = len / n;
    let mut advantages = vec![0f32; len];
    let mut last_gae = vec![0f32; n];
    for t in (0..steps).rev() {
        for (e, last) in last_gae.iter_mut().enumerate() {
            let i = t * n + e;
            // Done masks: an episode boundary after step t cuts both the bootstrap and the
            // advantage recursion (the next state belongs to a new episode).
            let done = input.terminated[i] || input.truncated[i];
            let next_nonterminal = if done { 0.0 } else { 1.0 };
            // Bootstrap from V(s_{t+1}), or V(s_T) after the last step.
            let next_value = if t + 1 == steps {
                input.last_values[e]
            } else {
                input.values[i + n]
            };
            let mut delta =
                input.rewards[i] + input.gamma * next_value * next_nonterminal - input.values[i];
            // Time-out handling: with the switch on, a truncated step still bootstraps, from
            // the value of the observation the episode was cut at.
            if input.truncated[i] && !input.terminated[i] && input.bootstrap_on_timeout {
                delta += input.gamma * input.truncation_values[i];
            }
            *last = delta + input.gamma * input.lambda * next_nonterminal * *last;
            advantages[i] = *last;
        }
    }
    let returns = advantages
        .iter()
        .zip(input.values)
        .map(|(a, v)| a + v)
        .collect();
    (advantages, returns)
}
