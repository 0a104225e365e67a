//! The training-return window every role reports as `return_mean100`: the last 100
//! finished training episodes, and nothing until 100 have finished.
//!
//! Why a full window: episodes that finish early are the short ones, and in the sparse-reward
//! tasks of the paper the short ones are the successes (an O1Dlhb failure runs to its 288-step
//! limit). A mean over "the episodes that happened to finish so far" is therefore biased
//! upwards at the start of a run, and a stop rule on it fires on luck. The paper's own deque
//! starts with a fake 0 instead (docs/METHOD.md 6), which biases the other way.

use std::collections::VecDeque;

use serde::{Deserialize, Serialize};

/// Episodes a full window holds (the paper's `rewmean100`).
pub const WINDOW_EPISODES: usize = 100;

/// The last `capacity` finished training episodes' returns and successes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReturnWindow {
    capacity: usize,
    returns: VecDeque<f64>,
    successes: VecDeque<bool>,
    /// Every episode ever pushed.
    pub total: u64,
}

impl Default for ReturnWindow {
    fn default() -> Self {
        Self::new(WINDOW_EPISODES)
    }
}

impl ReturnWindow {
    pub fn new(capacity: usize) -> Self {
        assert!(capacity > 0, "a return window holds at least one episode");
        Self {
            capacity,
            returns: VecDeque::with_capacity(capacity),
            successes: VecDeque::with_capacity(capacity),
            total: 0,
        }
    }

    pub fn push(&mut self, episode_return: f64, success: bool) {
        if self.returns.len() == self.capacity {
            self.returns.pop_front();
            self.successes.pop_front();
        }
        self.returns.push_back(episode_return);
        self.successes.push_back(success);
        self.total += 1;
    }

    /// The returns in the window, oldest first.
    pub fn returns(&self) -> impl Iterator<Item = f64> + '_ {
        self.returns.iter().copied()
    }

    /// Episodes in the window now (at most the capacity).
    pub fn len(&self) -> usize {
        self.returns.len()
    }

    pub fn is_empty(&self) -> bool {
        self.returns.is_empty()
    }

    pub fn is_full(&self) -> bool {
        self.returns.len() == self.capacity
    }

    /// Mean return of a full window; `None` before `capacity` episodes have finished.
    pub fn mean_return(&self) -> Option<f64> {
        self.is_full()
            .then(|| self.returns.iter().sum::<f64>() / self.returns.len() as f64)
    }

    /// Fraction of successes in a full window; `None` before it is full.
    pub fn success_rate(&self) -> Option<f64> {
        self.is_full().then(|| {
            self.successes.iter().filter(|&&s| s).count() as f64 / self.successes.len() as f64
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_partial_window_has_no_mean() {
        let mut window = ReturnWindow::new(3);
        window.push(1.0, true);
        window.push(1.0, true);
        assert_eq!((window.len(), window.mean_return()), (2, None));
        assert_eq!(window.success_rate(), None);
        window.push(0.0, false);
        assert_eq!(window.mean_return(), Some(2.0 / 3.0));
        window.push(0.0, false);
        assert_eq!(window.mean_return(), Some(1.0 / 3.0));
        assert_eq!((window.len(), window.total), (3, 4));
        assert_eq!(window.success_rate(), Some(1.0 / 3.0));
    }
}
