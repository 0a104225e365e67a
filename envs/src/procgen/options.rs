//! The options of a Procgen vector env, validated in Rust and encoded the way gym3's
//! `_convert_options` does (str -> UINT8 bytes, bool -> one UINT8 0/1, int -> one INT32).
//! libenv exits the process on any unknown name, wrong dtype or failed check, so nothing
//! reaches it unchecked, and every option is passed explicitly (the C defaults differ
//! from Python's: center_agent false, 4 threads).

use std::ffi::{c_char, c_int, c_void};

use super::ProcgenError;
use super::ffi::{self, LibenvOption};
use super::game::{DistributionMode, Game};

/// Procgen's action count (`len(get_combos())`, the same for all 16 games).
pub const NUM_ACTIONS: usize = 15;
/// Most env slots one handle may hold (a sanity bound; each slot costs ~0.25 MiB).
pub const MAX_ENVS_PER_HANDLE: usize = 65_536;
/// Most worker threads one handle may start.
pub const MAX_THREADS_PER_HANDLE: usize = 256;

/// How one vector env of one game is configured.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ProcgenOptions {
    pub game: Game,
    /// Env slots stepped together.
    pub num_envs: usize,
    /// 0 = unlimited levels; otherwise levels are `start_level .. start_level + num_levels`.
    pub num_levels: u32,
    pub start_level: u32,
    pub distribution_mode: DistributionMode,
    /// Seeds the generator that picks each slot's level-seed stream.
    pub rand_seed: u32,
    /// Camera follows the agent (the benchmark's setting; libenv's C default is false).
    pub center_agent: bool,
    pub use_backgrounds: bool,
    /// libenv's own worker threads for this handle; 0 steps inline in the caller's thread.
    pub num_threads: usize,
}

impl ProcgenOptions {
    /// The benchmark's settings (easy mode, centred agent, backgrounds, unlimited levels,
    /// inline stepping) for `num_envs` slots of `game`.
    pub fn new(game: Game, num_envs: usize) -> ProcgenOptions {
        ProcgenOptions {
            game,
            num_envs,
            num_levels: 0,
            start_level: 0,
            distribution_mode: DistributionMode::Easy,
            rand_seed: 0,
            center_agent: true,
            use_backgrounds: true,
            num_threads: 0,
        }
    }

    /// Checks everything libenv would otherwise `exit()` or misbehave on.
    pub fn validate(&self) -> Result<(), ProcgenError> {
        if !self.game.supports(self.distribution_mode) {
            return Err(ProcgenError::UnsupportedMode {
                game: self.game,
                mode: self.distribution_mode,
                supported: self
                    .game
                    .supported_modes()
                    .iter()
                    .map(|mode| mode.name())
                    .collect::<Vec<_>>()
                    .join(", "),
            });
        }
        if self.num_envs == 0 || self.num_envs > MAX_ENVS_PER_HANDLE {
            return Err(invalid(
                "num_envs",
                self.num_envs,
                format!("must be in 1..={MAX_ENVS_PER_HANDLE}"),
            ));
        }
        if self.num_threads > MAX_THREADS_PER_HANDLE {
            return Err(invalid(
                "num_threads",
                self.num_threads,
                format!("must be in 0..={MAX_THREADS_PER_HANDLE}"),
            ));
        }
        let i32_max = i32::MAX as u32;
        if self.start_level > i32_max {
            return Err(invalid(
                "start_level",
                self.start_level,
                format!("must be at most {i32_max}"),
            ));
        }
        if self.num_levels > i32_max {
            return Err(invalid(
                "num_levels",
                self.num_levels,
                format!("must be at most {i32_max}"),
            ));
        }
        // libenv computes start_level + num_levels in a C int.
        if self.num_levels > 0
            && u64::from(self.start_level) + u64::from(self.num_levels) > u64::from(i32_max)
        {
            return Err(invalid(
                "num_levels",
                self.num_levels,
                format!(
                    "start_level + num_levels must be at most {i32_max} (start_level is {})",
                    self.start_level
                ),
            ));
        }
        if self.rand_seed > i32_max {
            return Err(invalid(
                "rand_seed",
                self.rand_seed,
                format!("must be at most {i32_max}"),
            ));
        }
        Ok(())
    }

    /// The full libenv option list (docs/PROCGEN.md's parity recipe). Call only on validated
    /// options; `resource_root` must end in `/`.
    pub(crate) fn encode(&self, resource_root: &str) -> EncodedOptions {
        let mut encoded = EncodedOptions::default();
        encoded.push_str("env_name", self.game.name());
        encoded.push_int("num_levels", self.num_levels as i32);
        encoded.push_int("start_level", self.start_level as i32);
        encoded.push_int("num_actions", NUM_ACTIONS as i32);
        encoded.push_bool("use_sequential_levels", false);
        encoded.push_int("debug_mode", 0);
        encoded.push_int("rand_seed", self.rand_seed as i32);
        encoded.push_int("num_threads", self.num_threads as i32);
        encoded.push_bool("render_human", false);
        encoded.push_str("resource_root", resource_root);
        encoded.push_bool("center_agent", self.center_agent);
        encoded.push_bool("use_generated_assets", false);
        encoded.push_bool("use_monochrome_assets", false);
        encoded.push_bool("restrict_themes", false);
        encoded.push_bool("use_backgrounds", self.use_backgrounds);
        encoded.push_bool("paint_vel_info", false);
        encoded.push_int("distribution_mode", self.distribution_mode.libenv_value());
        encoded
    }
}

fn invalid(name: &'static str, value: impl ToString, reason: String) -> ProcgenError {
    ProcgenError::InvalidOption {
        name,
        value: value.to_string(),
        reason,
    }
}

/// One option's value bytes, owned until `libenv_make` has copied them.
enum OptionValue {
    Bytes(Vec<u8>),
    Int(Box<i32>),
}

/// Owns the option values and builds the `libenv_option` array that points into them.
#[derive(Default)]
pub(crate) struct EncodedOptions {
    entries: Vec<(&'static str, OptionValue)>,
    items: Vec<LibenvOption>,
}

impl EncodedOptions {
    fn push_str(&mut self, name: &'static str, value: &str) {
        self.entries
            .push((name, OptionValue::Bytes(value.as_bytes().to_vec())));
    }

    fn push_bool(&mut self, name: &'static str, value: bool) {
        self.entries
            .push((name, OptionValue::Bytes(vec![u8::from(value)])));
    }

    fn push_int(&mut self, name: &'static str, value: i32) {
        self.entries.push((name, OptionValue::Int(Box::new(value))));
    }

    /// The `libenv_options` value to pass to `libenv_make`; it borrows `self`, which must
    /// stay alive (and unmodified) until that call returns.
    pub(crate) fn as_libenv(&mut self) -> ffi::LibenvOptions {
        let items: Vec<LibenvOption> = self
            .entries
            .iter_mut()
            .map(|(name, value)| {
                let mut c_name = [0 as c_char; ffi::LIBENV_MAX_NAME_LEN];
                // Names are our own short ASCII literals (< 128 bytes), NUL-terminated by the zero fill.
                for (slot, byte) in c_name.iter_mut().zip(name.bytes()) {
                    *slot = byte as c_char;
                }
                let (dtype, count, data) = match value {
                    OptionValue::Bytes(bytes) => (
                        ffi::LIBENV_DTYPE_UINT8,
                        bytes.len() as c_int,
                        bytes.as_mut_ptr().cast::<c_void>(),
                    ),
                    OptionValue::Int(int) => (
                        ffi::LIBENV_DTYPE_INT32,
                        1,
                        (&mut **int as *mut i32).cast::<c_void>(),
                    ),
                };
                LibenvOption {
                    name: c_name,
                    dtype,
                    count,
                    data,
                }
            })
            .collect();
        self.items = items;
        ffi::LibenvOptions {
            items: self.items.as_mut_ptr(),
            count: self.items.len() as c_int,
        }
    }

    #[cfg(test)]
    fn names(&self) -> Vec<&'static str> {
        self.entries.iter().map(|(name, _)| *name).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_the_benchmark_settings_and_validate() {
        let options = ProcgenOptions::new(Game::Ninja, 4);
        assert!(options.center_agent && options.use_backgrounds);
        assert_eq!(options.distribution_mode, DistributionMode::Easy);
        options.validate().unwrap();
    }

    #[test]
    fn every_out_of_range_option_is_rejected_by_name() {
        let base = ProcgenOptions::new(Game::Ninja, 4);
        let cases: Vec<(ProcgenOptions, &str)> = vec![
            (
                ProcgenOptions {
                    num_envs: 0,
                    ..base.clone()
                },
                "num_envs",
            ),
            (
                ProcgenOptions {
                    num_envs: MAX_ENVS_PER_HANDLE + 1,
                    ..base.clone()
                },
                "num_envs",
            ),
            (
                ProcgenOptions {
                    num_threads: MAX_THREADS_PER_HANDLE + 1,
                    ..base.clone()
                },
                "num_threads",
            ),
            (
                ProcgenOptions {
                    start_level: 1 << 31,
                    ..base.clone()
                },
                "start_level",
            ),
            (
                ProcgenOptions {
                    num_levels: 1 << 31,
                    ..base.clone()
                },
                "num_levels",
            ),
            (
                ProcgenOptions {
                    start_level: i32::MAX as u32,
                    num_levels: 1,
                    ..base.clone()
                },
                "num_levels",
            ),
            (
                ProcgenOptions {
                    rand_seed: u32::MAX,
                    ..base.clone()
                },
                "rand_seed",
            ),
        ];
        for (options, name) in cases {
            match options.validate() {
                Err(ProcgenError::InvalidOption { name: got, .. }) => assert_eq!(got, name),
                other => panic!("{options:?}: expected InvalidOption {name}, got {other:?}"),
            }
        }
    }

    #[test]
    fn an_unsupported_mode_names_the_supported_ones() {
        let options = ProcgenOptions {
            distribution_mode: DistributionMode::Extreme,
            ..ProcgenOptions::new(Game::Ninja, 1)
        };
        let error = options.validate().unwrap_err().to_string();
        assert!(
            error.contains("ninja") && error.contains("easy, hard"),
            "{error}"
        );
    }

    #[test]
    fn encoding_passes_every_option_gym3_passes() {
        let mut encoded = ProcgenOptions::new(Game::Climber, 2).encode("/x/assets/");
        assert_eq!(encoded.names().len(), 17);
        assert!(encoded.names().contains(&"center_agent"));
        let raw = encoded.as_libenv();
        assert_eq!(raw.count, 17);
        // SAFETY: `raw.items` points at `raw.count` options owned by `encoded`, alive here.
        let items = unsafe { std::slice::from_raw_parts(raw.items, raw.count as usize) };
        let env_name = &items[0];
        assert_eq!(env_name.dtype, ffi::LIBENV_DTYPE_UINT8);
        assert_eq!(env_name.count, 7);
        // SAFETY: the env_name option's data points at its 7 owned bytes.
        let bytes = unsafe { std::slice::from_raw_parts(env_name.data.cast::<u8>(), 7) };
        assert_eq!(bytes, b"climber");
    }
}
