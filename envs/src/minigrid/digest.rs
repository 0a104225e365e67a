//! Compact fingerprints of levels and steps, computed identically by the Python fixture
//! generator (scripts/python/minigrid_conformance.py), so fixtures stay small.

use sha2::{Digest, Sha256};

use super::env::{MiniGridEnv, StepOutcome};
use super::object::{BoxContents, Cell};
use super::observation::IMAGE_BYTES;

/// sha256 (hex) of the level layout: `Grid.encode()` bytes (`[x][y][c]`), then agent x, y,
/// dir, then for every box in x-major order the encoding of its contents (`1,0,0` if none).
pub fn level_digest(env: &MiniGridEnv) -> String {
    let grid = env.grid();
    let mut hasher = Sha256::new();
    hasher.update(grid.encode());
    let (x, y) = env.agent_pos();
    hasher.update([x as u8, y as u8, env.agent_dir()]);
    for x in 0..grid.width() {
        for y in 0..grid.height() {
            if let Cell::Box { contents, .. } = grid.get(x, y) {
                let inner = match contents {
                    BoxContents::Nothing => [1, 0, 0],
                    other => Cell::from(other).encode(),
                };
                hasher.update(inner);
            }
        }
    }
    hex::encode(hasher.finalize())
}

/// First 4 bytes (hex) of sha256 over image, direction, reward (f64 little-endian bits),
/// terminated, truncated: enough to catch any divergence, 8 characters a step.
pub fn step_digest(image: &[u8; IMAGE_BYTES], direction: u8, outcome: &StepOutcome) -> String {
    let mut hasher = Sha256::new();
    hasher.update(image);
    hasher.update([direction]);
    hasher.update(outcome.reward.to_le_bytes());
    hasher.update([u8::from(outcome.terminated), u8::from(outcome.truncated)]);
    hex::encode(&hasher.finalize()[..4])
}
