//! The BC-only evaluation after pre-training (the paper's dashed "BC only" lines): its
//! settings, its `pretrain_eval` metrics row, and the learner service's hook that plays it.

use headstart_actor::{ActionChoice, Policy, spread_levels};
use headstart_envs::minigrid::SeedRange;
use headstart_learner::Learner;
use headstart_learner::service::{HookFuture, PretrainEvaluator};
use headstart_policy::Network;
use serde_json::{Map, Value, json};

use super::parse_range;
use super::report::Report;
use super::settings::EnvSettings;
use crate::cmd::bad_input;

/// The BC-only evaluation at the end of pre-training: the pre-trained policy on `episodes`
/// episodes of the training levels and, when set, of the test levels, sampled actions,
/// levels spread as `headstart eval` spreads them.
#[derive(Debug, Clone, PartialEq)]
pub struct PretrainEval {
    pub env: EnvSettings,
    /// None: no training-level part (a Procgen run on unlimited levels).
    pub train: Option<SeedRange>,
    pub test: Option<SeedRange>,
    pub episodes: usize,
    pub seed: u64,
}

impl PretrainEval {
    /// The settings of a run whose `--pretrain-eval-episodes` is `episodes`; None when 0.
    pub fn parse(
        env: EnvSettings,
        train: Option<&str>,
        test: Option<&str>,
        episodes: usize,
        seed: u64,
    ) -> anyhow::Result<Option<Self>> {
        let train = train
            .map(|t| parse_range("--train-levels", t))
            .transpose()?;
        let test = test.map(|t| parse_range("--test-levels", t)).transpose()?;
        if let (Some(train), Some(test)) = (train, test)
            && train.overlaps(&test)
        {
            return Err(bad_input(format!(
                "--test-levels {}..{} overlap the training levels {}..{}",
                test.start,
                test.end(),
                train.start,
                train.end()
            )));
        }
        Ok((episodes > 0).then_some(Self {
            env,
            train,
            test,
            episodes,
            seed,
        }))
    }

    /// The `pretrain_eval` metrics row of the policy `policy` after `pretrain_steps` BC
    /// steps. It carries `update` 0 and `frames` 0 (so a resume's truncation
    /// keeps it) and no `return_mean100` or `wall_s` (so curves and fps skip it).
    pub fn row(&self, policy: &Policy, pretrain_steps: usize) -> anyhow::Result<Value> {
        let mut row = json!({
            "event": "pretrain_eval",
            "update": 0,
            "frames": 0,
            "pretrain_steps": pretrain_steps,
            "policy_version": policy.version(),
            "pretrain_eval_episodes": self.episodes,
            "pretrain_eval_greedy": false,
        });
        for (range, prefix) in [
            (self.train, "pretrain_eval"),
            (self.test, "pretrain_eval_test"),
        ] {
            let Some(range) = range else { continue };
            let levels = spread_levels(range, self.episodes);
            let episodes = self
                .env
                .play(policy, &levels, self.seed, ActionChoice::Sampled)?;
            let report = Report::of(policy.version(), &episodes);
            row[format!("{prefix}_return")] = report.summary.mean_return.into();
            row[format!("{prefix}_return_std")] = report.std_return.into();
            row[format!("{prefix}_success")] = report.summary.success_rate.into();
            row[format!("{prefix}_length")] = report.summary.mean_length.into();
            row[format!("{prefix}_levels")] = json!([range.start, range.end()]);
        }
        Ok(row)
    }
}

/// The learner service's BC-only evaluation: the policy is built here, the episodes are
/// played on a blocking thread.
impl PretrainEvaluator for PretrainEval {
    fn evaluate<'a>(
        &'a self,
        learner: &'a Learner,
        version: u64,
        pretrain_steps: usize,
    ) -> HookFuture<'a, Map<String, Value>> {
        Box::pin(async move {
            let policy = learner_policy(learner, version)?;
            let eval = self.clone();
            let row =
                tokio::task::spawn_blocking(move || eval.row(&policy, pretrain_steps)).await??;
            match row {
                Value::Object(row) => Ok(row),
                other => Err(format!("the pretrain_eval row is not an object: {other}").into()),
            }
        })
    }
}

/// The policy of a learner's current parameters, as version `version` (no weights bytes;
/// the serial mode acts through the same inference network).
pub fn learner_policy(learner: &Learner, version: u64) -> anyhow::Result<Policy> {
    let network = Network::for_inference(
        &learner.config().spec,
        &learner.params().tensor_map(),
        learner.device(),
    )?;
    Ok(Policy::new(network, version))
}
