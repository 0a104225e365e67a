//! The seven MiniGrid actions and the two index orders demonstrations come in.

use std::fmt;
use std::str::FromStr;

use crate::EnvError;

/// What the agent does, independent of how it is numbered.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Action {
    Left,
    Right,
    Forward,
    Pickup,
    Drop,
    Toggle,
    Done,
}

pub const NUM_ACTIONS: usize = 7;

/// How action indices map to actions.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum ActionOrder {
    /// Farama MiniGrid: 3 pickup, 4 drop, 5 toggle.
    #[default]
    Upstream,
    /// The paper's vendored gym-minigrid: 3 toggle, 4 pickup, 5 drop.
    Paper,
}

impl ActionOrder {
    const UPSTREAM: [Action; NUM_ACTIONS] = [
        Action::Left,
        Action::Right,
        Action::Forward,
        Action::Pickup,
        Action::Drop,
        Action::Toggle,
        Action::Done,
    ];
    const PAPER: [Action; NUM_ACTIONS] = [
        Action::Left,
        Action::Right,
        Action::Forward,
        Action::Toggle,
        Action::Pickup,
        Action::Drop,
        Action::Done,
    ];

    fn table(self) -> &'static [Action; NUM_ACTIONS] {
        match self {
            ActionOrder::Upstream => &Self::UPSTREAM,
            ActionOrder::Paper => &Self::PAPER,
        }
    }

    /// The action an index stands for, `None` past 6.
    #[inline]
    pub fn decode(self, index: u8) -> Option<Action> {
        self.table().get(usize::from(index)).copied()
    }

    /// The index of an action in this order.
    pub fn encode(self, action: Action) -> u8 {
        self.table()
            .iter()
            .position(|&a| a == action)
            .expect("every order lists all 7 actions") as u8
    }

    pub fn name(self) -> &'static str {
        match self {
            ActionOrder::Upstream => "upstream",
            ActionOrder::Paper => "paper",
        }
    }
}

impl fmt::Display for ActionOrder {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for ActionOrder {
    type Err = EnvError;

    fn from_str(text: &str) -> Result<Self, EnvError> {
        match text {
            "upstream" => Ok(ActionOrder::Upstream),
            "paper" => Ok(ActionOrder::Paper),
            other => Err(EnvError::InvalidOption {
                name: "action-order".into(),
                reason: format!("{other:?} is not one of upstream, paper"),
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_order_remaps_to_upstream_as_in_the_spec() {
        // docs/MINIGRID.md 1.3: paper index -> upstream index 3->5, 4->3, 5->4.
        let remapped: Vec<u8> = (0..7)
            .map(|i| ActionOrder::Upstream.encode(ActionOrder::Paper.decode(i).unwrap()))
            .collect();
        assert_eq!(remapped, [0, 1, 2, 5, 3, 4, 6]);
        assert_eq!(ActionOrder::Paper.decode(7), None);
    }
}
