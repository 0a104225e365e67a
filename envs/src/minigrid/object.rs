//! What a grid cell can hold, and its 3-byte observation encoding (docs/MINIGRID.md 1).

use serde::{Deserialize, Serialize};

/// Object colours. The discriminant is the observation encoding (COLOR_TO_IDX).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Color {
    Red = 0,
    Green = 1,
    Blue = 2,
    Purple = 3,
    Yellow = 4,
    Grey = 5,
}

impl Color {
    /// Python's COLOR_NAMES order (alphabetical): every random colour choice indexes this
    /// list, never the encoding order.
    pub const SORTED_BY_NAME: [Color; 6] = [
        Color::Blue,
        Color::Green,
        Color::Grey,
        Color::Purple,
        Color::Red,
        Color::Yellow,
    ];

    /// Python's colour name (a `COLOR_NAMES` entry), as missions spell it.
    pub fn name(self) -> &'static str {
        match self {
            Color::Red => "red",
            Color::Green => "green",
            Color::Blue => "blue",
            Color::Purple => "purple",
            Color::Yellow => "yellow",
            Color::Grey => "grey",
        }
    }

    pub fn index(self) -> u8 {
        self as u8
    }

    pub fn from_index(index: u8) -> Option<Color> {
        [
            Color::Red,
            Color::Green,
            Color::Blue,
            Color::Purple,
            Color::Yellow,
            Color::Grey,
        ]
        .get(usize::from(index))
        .copied()
    }
}

/// A door's state; the discriminant is the observation's state channel.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DoorState {
    Open = 0,
    Closed = 1,
    Locked = 2,
}

/// Object type indices (OBJECT_TO_IDX).
pub mod type_index {
    pub const UNSEEN: u8 = 0;
    pub const EMPTY: u8 = 1;
    pub const WALL: u8 = 2;
    pub const FLOOR: u8 = 3;
    pub const DOOR: u8 = 4;
    pub const KEY: u8 = 5;
    pub const BALL: u8 = 6;
    pub const BOX: u8 = 7;
    pub const GOAL: u8 = 8;
    pub const LAVA: u8 = 9;
}

/// What a box can hold (in our envs: a key, or nothing).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BoxContents {
    Nothing,
    Key(Color),
    Ball { color: Color, target: bool },
}

/// One grid cell (or the carried object). `Empty` is Python's `None`.
///
/// `target` marks the one ball whose pickup ends ObstructedMaze/KeyCorridor episodes; Python
/// compares that object by identity, so the flag travels with the ball when carried or dropped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase", tag = "type")]
pub enum Cell {
    #[default]
    Empty,
    Wall,
    Floor,
    Goal,
    Lava,
    Door {
        color: Color,
        state: DoorState,
    },
    Key {
        color: Color,
    },
    Ball {
        color: Color,
        target: bool,
    },
    Box {
        color: Color,
        contents: BoxContents,
    },
}

impl Cell {
    /// The (type, colour, state) triple of the observation; default colours as in Python's
    /// constructors (wall grey, goal green, lava red, floor blue).
    #[inline]
    pub fn encode(self) -> [u8; 3] {
        use type_index::*;
        match self {
            Cell::Empty => [EMPTY, 0, 0],
            Cell::Wall => [WALL, Color::Grey as u8, 0],
            Cell::Floor => [FLOOR, Color::Blue as u8, 0],
            Cell::Goal => [GOAL, Color::Green as u8, 0],
            Cell::Lava => [LAVA, Color::Red as u8, 0],
            Cell::Door { color, state } => [DOOR, color as u8, state as u8],
            Cell::Key { color } => [KEY, color as u8, 0],
            Cell::Ball { color, .. } => [BALL, color as u8, 0],
            Cell::Box { color, .. } => [BOX, color as u8, 0],
        }
    }

    pub fn is_empty(self) -> bool {
        self == Cell::Empty
    }

    /// The agent may stand here.
    #[inline]
    pub fn can_overlap(self) -> bool {
        matches!(
            self,
            Cell::Empty
                | Cell::Floor
                | Cell::Goal
                | Cell::Lava
                | Cell::Door {
                    state: DoorState::Open,
                    ..
                }
        )
    }

    /// Light passes through (empty cells included).
    #[inline]
    pub fn see_behind(self) -> bool {
        match self {
            Cell::Wall => false,
            Cell::Door { state, .. } => state == DoorState::Open,
            _ => true,
        }
    }

    pub fn can_pickup(self) -> bool {
        matches!(
            self,
            Cell::Key { .. } | Cell::Ball { .. } | Cell::Box { .. }
        )
    }
}

impl From<BoxContents> for Cell {
    fn from(contents: BoxContents) -> Cell {
        match contents {
            BoxContents::Nothing => Cell::Empty,
            BoxContents::Key(color) => Cell::Key { color },
            BoxContents::Ball { color, target } => Cell::Ball { color, target },
        }
    }
}
