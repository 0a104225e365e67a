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

#[derive(Debug)]
pub struct Resolved {
    pub config: RunConfig,
    /// Stop once the server's return_mean100 reaches this.
    pub target_return: Option<f64>,
}

/// Splits the positional inputs into a config path and overrides, applies them, checks.
pub fn resolve(inputs: &[String], target_return: Option<f64>) -> anyhow::Result<Resolved> {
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
    check_runnable(&config)?;
    let target_return = match target_return {
        Some(t) if !t.is_finite() => return Err(bad_input("--target-return must be finite")),
        Some(t) => Some(t),
        None if paths.is_empty() => Some(DEFAULT_TARGET_RETURN),
        None => None,
    };
    Ok(Resolved {
        config,
        target_return,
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
    if let Some(demos) = &config.demos
        && !demos.dataset.is_file()
    {
        return Err(bad_input(format!(
            "demos.dataset {}: no such file (paths are relative to the working directory)",
            demos.dataset.display()
        )));
    }
    Ok(())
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
        let run = resolve(&[], None).unwrap();
        assert_eq!(run.config.actors.count, 2);
        assert_eq!(run.target_return, Some(DEFAULT_TARGET_RETURN));
        let run = resolve(
            &strings(&[
                "actors.count=4",
                "learner.total_frames=4096",
                "env.task=DoorKey-5x5",
            ]),
            Some(0.5),
        )
        .unwrap();
        assert_eq!(run.config.actors.count, 4);
        assert_eq!(run.config.learner.total_frames, 4096);
        assert_eq!(run.config.env.task, "DoorKey-5x5");
        assert_eq!(run.target_return, Some(0.5));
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
            let error = resolve(&strings(bad), None).unwrap_err();
            assert!(
                error.chain().any(|c| c.is::<crate::cmd::BadInput>()),
                "{bad:?}: {error:#}"
            );
        }
    }
}
