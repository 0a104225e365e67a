//! Reads the per-game episode time limit out of procgen's serialized game state
//! (`get_state`, format of `Game::serialize` in game.cpp). The limit differs by game and
//! sometimes by mode (1000 by default; bigfish 6000, jumper 2000, maze 500, ...), and
//! libenv reports no truncation flag, so reading it from the game itself is the one way
//! to tell a time-out from a death without keeping a table that could drift.

use super::ProcgenError;

/// The fields of the state prefix we need.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StateHeader {
    /// Steps after which the episode ends (`Game::timeout`).
    pub timeout: u32,
    /// Seed of the level being played (`Game::current_level_seed`), a cross-check.
    pub level_seed: i32,
}

/// A little-endian reader over the C++ `WriteBuffer` layout (4-byte ints, length-prefixed strings).
struct Reader<'a> {
    bytes: &'a [u8],
    offset: usize,
}

impl Reader<'_> {
    fn int(&mut self, what: &str) -> Result<i32, ProcgenError> {
        let end = self.offset + 4;
        let chunk = self.bytes.get(self.offset..end).ok_or_else(|| {
            ProcgenError::UnreadableState(format!(
                "state ends before {what} at byte {}",
                self.offset
            ))
        })?;
        self.offset = end;
        Ok(i32::from_ne_bytes(
            chunk.try_into().expect("slice of length 4"),
        ))
    }

    fn skip_ints(&mut self, count: usize, what: &str) -> Result<(), ProcgenError> {
        for _ in 0..count {
            self.int(what)?;
        }
        Ok(())
    }

    fn string(&mut self, what: &str) -> Result<&[u8], ProcgenError> {
        let len = usize::try_from(self.int(what)?)
            .map_err(|_| ProcgenError::UnreadableState(format!("negative length of {what}")))?;
        let end = self.offset + len;
        let text = self.bytes.get(self.offset..end).ok_or_else(|| {
            ProcgenError::UnreadableState(format!(
                "state ends inside {what} at byte {}",
                self.offset
            ))
        })?;
        self.offset = end;
        Ok(text)
    }
}

/// Parses the prefix of a serialized game; `expected_game` guards against a format change.
pub fn parse_state_header(bytes: &[u8], expected_game: &str) -> Result<StateHeader, ProcgenError> {
    let mut reader = Reader { bytes, offset: 0 };
    let version = reader.int("SERIALIZE_VERSION")?;
    if version != 0 {
        return Err(ProcgenError::UnreadableState(format!(
            "unknown SERIALIZE_VERSION {version}"
        )));
    }
    let name = reader.string("game_name")?;
    if name != expected_game.as_bytes() {
        return Err(ProcgenError::UnreadableState(format!(
            "state names game {:?}, expected {expected_game:?}",
            String::from_utf8_lossy(name)
        )));
    }
    // 12 option ints, then grid_step, level_seed_low/high, game_type, game_n.
    reader.skip_ints(12 + 5, "the options")?;
    for generator in ["level_seed_rand_gen", "rand_gen"] {
        reader.int(generator)?; // is_seeded
        reader.string(generator)?; // the mt19937 state as text
    }
    // step_data.reward (float), done, level_complete, action.
    reader.skip_ints(4, "step_data")?;
    let timeout = reader.int("timeout")?;
    let level_seed = reader.int("current_level_seed")?;
    let timeout = u32::try_from(timeout)
        .ok()
        .filter(|timeout| *timeout > 0)
        .ok_or_else(|| ProcgenError::UnreadableState(format!("implausible timeout {timeout}")))?;
    Ok(StateHeader {
        timeout,
        level_seed,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn serialized(game: &str, timeout: i32) -> Vec<u8> {
        let mut bytes = Vec::new();
        let int = |bytes: &mut Vec<u8>, value: i32| bytes.extend_from_slice(&value.to_ne_bytes());
        int(&mut bytes, 0);
        int(&mut bytes, game.len() as i32);
        bytes.extend_from_slice(game.as_bytes());
        for _ in 0..17 {
            int(&mut bytes, 7);
        }
        for _ in 0..2 {
            int(&mut bytes, 1);
            int(&mut bytes, 3);
            bytes.extend_from_slice(b"1 2");
        }
        for _ in 0..4 {
            int(&mut bytes, 0);
        }
        int(&mut bytes, timeout);
        int(&mut bytes, 42);
        bytes
    }

    #[test]
    fn reads_timeout_and_level_seed() {
        let header = parse_state_header(&serialized("ninja", 1000), "ninja").unwrap();
        assert_eq!(
            header,
            StateHeader {
                timeout: 1000,
                level_seed: 42
            }
        );
    }

    #[test]
    fn rejects_truncated_foreign_or_implausible_states() {
        let bytes = serialized("ninja", 1000);
        assert!(parse_state_header(&bytes[..bytes.len() - 6], "ninja").is_err());
        assert!(parse_state_header(&bytes, "climber").is_err());
        assert!(parse_state_header(&serialized("ninja", 0), "ninja").is_err());
        assert!(parse_state_header(&[], "ninja").is_err());
    }
}
