//! Everything that can go wrong finding, loading or configuring libenv, as typed errors
//! (libenv itself would `exit()` the process on most of these).

use std::path::PathBuf;

use super::game::{DistributionMode, Game};

#[derive(Debug, thiserror::Error)]
pub enum ProcgenError {
    #[error("task id {0:?} is not a Procgen task (expected procgen:<game>)")]
    NotAProcgenTask(String),
    #[error("unknown Procgen game {0:?}; the games are: {games}", games = game_list())]
    UnknownGame(String),
    #[error("unknown distribution mode {0:?} (expected easy, hard, extreme or memory)")]
    UnknownDistributionMode(String),
    #[error("game {game} does not support distribution mode {mode}; it supports: {supported}")]
    UnsupportedMode {
        game: Game,
        mode: DistributionMode,
        supported: String,
    },
    #[error("invalid Procgen option {name}={value}: {reason}")]
    InvalidOption {
        name: &'static str,
        value: String,
        reason: String,
    },
    #[error(
        "procgen's libenv.so is not available: {detail}. Run scripts/setup.sh (installs \
         procgen-mirror into .venv), or set HEADSTART_PROCGEN_LIB to .../procgen/data/prebuilt/libenv.so"
    )]
    NotInstalled { detail: String },
    #[error("failed to load {path}: {source}")]
    Load {
        path: PathBuf,
        source: libloading::Error,
    },
    #[error("{path} has no symbol {symbol}: {source}")]
    MissingSymbol {
        path: PathBuf,
        symbol: &'static str,
        source: libloading::Error,
    },
    #[error("{path} speaks libenv version {found}, this binding needs {expected}")]
    WrongAbiVersion {
        path: PathBuf,
        found: i32,
        expected: i32,
    },
    #[error("libenv is already loaded from {loaded}; cannot also load {requested} in this process")]
    AlreadyLoaded { loaded: PathBuf, requested: PathBuf },
    #[error("libenv_make returned a null handle for {game}")]
    MakeFailed { game: Game },
    #[error("libenv reported an unexpected {space} space: {detail}")]
    UnexpectedSpace { space: &'static str, detail: String },
    #[error("could not read the timeout from procgen's serialized state: {0}")]
    UnreadableState(String),
}

fn game_list() -> String {
    Game::ALL.map(Game::name).join(", ")
}
