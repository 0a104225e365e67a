//! The run a `headstart train [CONFIG.toml] [section.key=value ...]` asks for: the config
//! file (or the built-in default job) with the overrides applied, checked like
//! `check-config`, plus what the service itself cannot run refused up front.

use std::path::{Path, PathBuf};

use crate::cmd::bad_input;
use crate::cmd::train::TransportArg;
use crate::config::RunConfig;

/// The default job (`headstart train` without a config).
pub const DEFAULT_CONFIG: &str = include_str!("default.toml");
/// The default job stops here unless `--target-return` says otherwise.
pub const DEFAULT_TARGET_RETURN: f64 = 0.8;

/// When a run stops early. Both are judged on full windows only: `return_mean100` is null
/// until 100 training episodes have finished, and a test return is a whole evaluation.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Targets {
    /// Stop once the training return (`return_mean100`) reaches this.
    pub train_return: Option<f64>,
    /// Stop once the evaluator's test return (`test_return`) reaches this.
    pub test_return: Option<f64>,
}

#[derive(Debug)]
pub struct Resolved {
    pub config: RunConfig,
    pub targets: Targets,
}

/// Splits the positional inputs into a config path and overrides, applies them, checks
/// (without the checks of what this process can run, see [`check_runnable`]). No path: the
/// default job. Returns the config and whether it came from a file.
pub fn load(inputs: &[String]) -> anyhow::Result<(RunConfig, bool)> {
    let (overrides, paths): (Vec<&String>, Vec<&String>) =
        inputs.iter().partition(|s| s.contains('='));
    if paths.len() > 1 {
        return Err(bad_input(format!(
            "one config file at most, got {}",
            paths.len()
        )));
    }
    let (text, shown) = match paths.first() {
        Some(path) => {
            let path = Path::new(path.as_str());
            let text = std::fs::read_to_string(path)
                .map_err(|e| bad_input(format!("cannot read {}: {e}", path.display())))?;
            (text, path.display().to_string())
        }
        None => (DEFAULT_CONFIG.to_owned(), "the default job".to_owned()),
    };
    let mut table: toml::Table = text
        .parse()
        .map_err(|e| bad_input(format!("{shown}: {e}")))?;
    for item in overrides {
        apply_override(&mut table, item)?;
    }
    let merged = toml::to_string(&table)?;
    let config = RunConfig::parse(&merged).map_err(|e| bad_input(format!("{shown}: {e}")))?;
    Ok((config, !paths.is_empty()))
}

/// [`load`], plus what a `headstart train` of it needs, and its stop targets.
pub fn resolve(inputs: &[String], asked: Targets) -> anyhow::Result<Resolved> {
    let (config, from_file) = load(inputs)?;
    check_runnable(&config)?;
    for (flag, target) in [
        ("--target-return", asked.train_return),
        ("--target-test-return", asked.test_return),
    ] {
        if target.is_some_and(|t| !t.is_finite()) {
            return Err(bad_input(format!("{flag} must be finite")));
        }
    }
    if asked.test_return.is_some()
        && (config.actors.eval_episodes == 0 || config.env.test_levels.is_none())
    {
        return Err(bad_input(
            "--target-test-return needs an evaluator: set env.test_levels and actors.eval_episodes",
        ));
    }
    let train_return = match asked.train_return {
        Some(t) => Some(t),
        None if !from_file && asked.test_return.is_none() => Some(DEFAULT_TARGET_RETURN),
        None => None,
    };
    Ok(Resolved {
        config,
        targets: Targets {
            train_return,
            test_return: asked.test_return,
        },
    })
}

/// `learner.total_frames=20000`: the value is TOML (`"text"` or bare text for strings).
fn apply_override(table: &mut toml::Table, item: &str) -> anyhow::Result<()> {
    let (key, raw) = item.split_once('=').expect("partitioned on '='");
    let key = key.trim();
    let parts: Vec<&str> = key.split('.').collect();
    if parts.iter().any(|p| p.is_empty()) {
        return Err(bad_input(format!(
            "override {item:?}: expected section.key=value"
        )));
    }
    let value = parse_value(raw.trim());
    let (last, sections) = parts.split_last().expect("split yields one part");
    let mut here = table;
    for section in sections {
        let entry = here
            .entry(section.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        here = entry
            .as_table_mut()
            .ok_or_else(|| bad_input(format!("override {item:?}: `{section}` is not a section")))?;
    }
    here.insert(last.to_string(), value);
    Ok(())
}

fn parse_value(raw: &str) -> toml::Value {
    format!("v = {raw}")
        .parse::<toml::Table>()
        .ok()
        .and_then(|mut t| t.remove("v"))
        .unwrap_or_else(|| toml::Value::String(raw.to_owned()))
}

/// What the run needs before any process starts: the demos dataset must exist.
pub(super) fn check_runnable(config: &RunConfig) -> anyhow::Result<()> {
    if let Some(dataset) = config.dataset()
        && !dataset.is_file()
    {
        return Err(bad_input(format!(
            "demos.dataset {}: no such file (paths are relative to the working directory){}",
            dataset.display(),
            how_to_make(dataset)
        )));
    }
    Ok(())
}

/// For a missing `data/paper/<Task>_<quality>.safetensors`: the command that collects it.
fn how_to_make(dataset: &Path) -> String {
    let Some(stem) = dataset.file_stem().and_then(|s| s.to_str()) else {
        return String::new();
    };
    let Some((task, _quality)) = stem.split_once('_') else {
        return String::new();
    };
    let config = format!("configs/rapid-{}.toml", task.to_lowercase());
    if Path::new(&config).is_file() {
        format!(
            "; collect it with `headstart collect {config} --out-dir {}`",
            dataset.parent().unwrap_or(Path::new(".")).display()
        )
    } else {
        String::new()
    }
}

/// The shm uplink's name for a run in `run_dir` (None: `--transport grpc`): this process's
/// id and a hash of the run dir, so two runs on one host never share a name, and a
/// restarted buffer server of the same run binds the same one.
pub fn uplink_name(transport: TransportArg, run_dir: &Path) -> Option<String> {
    use std::hash::{Hash, Hasher};
    match transport {
        TransportArg::Grpc => None,
        TransportArg::Shm => {
            let dir = std::fs::canonicalize(run_dir).unwrap_or_else(|_| run_dir.to_owned());
            // SipHash with fixed keys: the same dir gives the same hash in every process.
            let mut hasher = std::hash::DefaultHasher::new();
            dir.hash(&mut hasher);
            Some(format!(
                "headstart-{}-{:08x}",
                std::process::id(),
                hasher.finish() as u32
            ))
        }
    }
}

/// The run dir's `config.toml`: the resolved config, headed by the transport as a comment
/// (it is a command-line choice, not a config key, so the file still loads as a config).
pub fn resolved_toml(config: &RunConfig, shm: Option<&str>) -> anyhow::Result<String> {
    let transport = match shm {
        Some(name) => format!("shm (shm://{name})"),
        None => "grpc".to_owned(),
    };
    Ok(format!(
        "# transport = {transport}: how the actors sent episodes and rollout chunks (--transport)\n{}",
        toml::to_string(config)?
    ))
}

/// `--run-dir`, or `runs/<name>`.
pub fn run_dir(config: &RunConfig, given: Option<&Path>) -> PathBuf {
    given
        .map(Path::to_path_buf)
        .unwrap_or_else(|| Path::new("runs").join(&config.name))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn strings(items: &[&str]) -> Vec<String> {
        items.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn the_default_job_and_overrides() {
        let run = resolve(&[], Targets::default()).unwrap();
        assert_eq!(run.config.actors.count, 2);
        assert_eq!(run.targets.train_return, Some(DEFAULT_TARGET_RETURN));
        let run = resolve(
            &strings(&[
                "actors.count=4",
                "learner.total_frames=4096",
                "env.task=DoorKey-5x5",
            ]),
            Targets {
                train_return: Some(0.5),
                test_return: None,
            },
        )
        .unwrap();
        assert_eq!(run.config.actors.count, 4);
        assert_eq!(run.config.learner.total_frames, 4096);
        assert_eq!(run.config.env.task, "DoorKey-5x5");
        assert_eq!(run.targets.train_return, Some(0.5));
    }

    #[test]
    fn mistakes_are_bad_input() {
        for bad in [
            &["actors.countt=2"][..],
            &["actors.count=3"],
            &["a.toml", "b.toml"],
            &["learner.gammma=0.9"],
            &["env=3", "env.task=x"],
            &["=3"],
        ] {
            let error = resolve(&strings(bad), Targets::default()).unwrap_err();
            assert!(
                error.chain().any(|c| c.is::<crate::cmd::BadInput>()),
                "{bad:?}: {error:#}"
            );
        }
    }
}
