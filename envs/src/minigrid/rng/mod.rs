//! The two seed-exact RNG backends levels are generated with, behind one small type.

mod gym021;
mod numpy;

pub use gym021::Gym021Mt19937;
pub use numpy::NumpyPcg64;

use std::fmt;
use std::str::FromStr;

use crate::EnvError;

/// Which Python RNG a level seed is interpreted with.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum RngKind {
    /// minigrid 3.x: `env.reset(seed=s)` (SeedSequence + PCG64 + `Generator.integers`).
    #[default]
    Numpy,
    /// The paper's gym 0.21 + gym-minigrid 1.0.x: `env.seed(s); env.reset()`.
    Gym021,
}

impl RngKind {
    pub fn name(self) -> &'static str {
        match self {
            RngKind::Numpy => "numpy",
            RngKind::Gym021 => "gym021",
        }
    }
}

impl fmt::Display for RngKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for RngKind {
    type Err = EnvError;

    fn from_str(text: &str) -> Result<Self, EnvError> {
        match text {
            "numpy" => Ok(RngKind::Numpy),
            "gym021" => Ok(RngKind::Gym021),
            other => Err(EnvError::InvalidOption {
                name: "rng".into(),
                reason: format!("{other:?} is not one of numpy, gym021"),
            }),
        }
    }
}

/// `integers(low, high)` of one concrete backend, so hot generator loops (MultiRoom: ~70k
/// draws per reset) can be monomorphised instead of matching on the backend per draw.
pub trait IntegerSource {
    fn integers(&mut self, low: i64, high: i64) -> i64;
}

impl IntegerSource for NumpyPcg64 {
    #[inline(always)]
    fn integers(&mut self, low: i64, high: i64) -> i64 {
        NumpyPcg64::integers(self, low, high)
    }
}

impl IntegerSource for Gym021Mt19937 {
    #[inline(always)]
    fn integers(&mut self, low: i64, high: i64) -> i64 {
        self.randint(low, high)
    }
}

/// A seeded level generator stream: `integers(low, high)` is the only primitive the
/// MiniGrid generators use.
#[derive(Debug, Clone)]
pub enum LevelRng {
    Numpy(NumpyPcg64),
    Gym021(Box<Gym021Mt19937>),
}

impl LevelRng {
    pub fn new(kind: RngKind, seed: u64) -> Self {
        match kind {
            RngKind::Numpy => LevelRng::Numpy(NumpyPcg64::from_seed(seed)),
            RngKind::Gym021 => LevelRng::Gym021(Box::new(Gym021Mt19937::from_seed(seed))),
        }
    }

    /// Reseeds in place (no allocation for either backend once created).
    pub fn reseed(&mut self, kind: RngKind, seed: u64) {
        match (kind, &mut *self) {
            (RngKind::Gym021, LevelRng::Gym021(rng)) => **rng = Gym021Mt19937::from_seed(seed),
            _ => *self = LevelRng::new(kind, seed),
        }
    }

    /// Uniform integer in `low..high` (Python's half-open `integers`/`randint`).
    #[inline]
    pub fn integers(&mut self, low: i64, high: i64) -> i64 {
        match self {
            LevelRng::Numpy(rng) => rng.integers(low, high),
            LevelRng::Gym021(rng) => rng.randint(low, high),
        }
    }

    /// `_rand_int` for non-negative ranges used as indices and coordinates.
    #[inline]
    pub fn index(&mut self, low: usize, high: usize) -> usize {
        self.integers(low as i64, high as i64) as usize
    }

    /// `_rand_bool`: true when the draw is 0.
    pub fn boolean(&mut self) -> bool {
        self.integers(0, 2) == 0
    }

    /// `_rand_elem`.
    pub fn element<T: Copy>(&mut self, items: &[T]) -> T {
        items[self.index(0, items.len())]
    }
}
