//! Level generators, each a line-by-line port of its minigrid 3.2.0 `_gen_grid` so that the
//! RNG is consumed in exactly the same order (docs/MINIGRID.md 4).

mod multi_room;
mod obstructed_maze;
mod room_grid;
mod simple;

use super::grid::Grid;
use super::object::Cell;
use super::rng::LevelRng;
use super::task::Generator;

pub(crate) use multi_room::MultiRoomScratch;

/// Why a generator gave up (Python raises RecursionError in the same places).
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct GenerationFailed(pub &'static str);

/// A grid position, signed because Python's generators compute negative candidates.
pub(crate) type Pos = (i64, i64);

/// Where the agent is while a level is built: `(-1, -1)` until placed, as in Python.
pub(crate) const UNPLACED: Pos = (-1, -1);

/// The world under construction plus the stream it draws from.
pub(crate) struct Builder<'a> {
    pub grid: &'a mut Grid,
    pub rng: &'a mut LevelRng,
    pub agent_pos: Pos,
    pub agent_dir: u8,
}

impl Builder<'_> {
    fn width(&self) -> i64 {
        self.grid.width() as i64
    }

    fn height(&self) -> i64 {
        self.grid.height() as i64
    }

    fn get(&self, (x, y): Pos) -> Cell {
        self.grid.get(x as usize, y as usize)
    }

    fn set(&mut self, (x, y): Pos, cell: Cell) {
        self.grid.set(x as usize, y as usize, cell);
    }

    /// `MiniGridEnv.place_obj`: rejection-samples x then y inside the rectangle (clamped to
    /// the grid) until the cell is empty, not the agent, and (optionally) not next to it.
    /// `cell` may be `Empty` (that is how the agent is placed).
    fn place_obj(
        &mut self,
        cell: Cell,
        top: Pos,
        size: Pos,
        reject_next_to_agent: bool,
        max_tries: Option<u32>,
    ) -> Result<Pos, GenerationFailed> {
        let top = (top.0.max(0), top.1.max(0));
        let x_end = (top.0 + size.0).min(self.width());
        let y_end = (top.1 + size.1).min(self.height());
        let mut tries = 0u32;
        loop {
            if max_tries.is_some_and(|max| tries > max) {
                return Err(GenerationFailed("rejection sampling failed in place_obj"));
            }
            tries += 1;
            let x = self.rng.integers(top.0, x_end);
            let y = self.rng.integers(top.1, y_end);
            let pos = (x, y);
            if !self.get(pos).is_empty() || pos == self.agent_pos {
                continue;
            }
            if reject_next_to_agent
                && (self.agent_pos.0 - x).abs() + (self.agent_pos.1 - y).abs() < 2
            {
                continue;
            }
            self.set(pos, cell);
            return Ok(pos);
        }
    }

    /// `MiniGridEnv.place_agent` with a random direction.
    fn place_agent(
        &mut self,
        top: Pos,
        size: Pos,
        max_tries: Option<u32>,
    ) -> Result<Pos, GenerationFailed> {
        self.agent_pos = UNPLACED;
        let pos = self.place_obj(Cell::Empty, top, size, false, max_tries)?;
        self.agent_pos = pos;
        self.agent_dir = self.rng.integers(0, 4) as u8;
        Ok(pos)
    }
}

/// Builds a fresh level for `generator` into `builder` (whose grid must be cleared).
pub(crate) fn generate(
    generator: Generator,
    builder: &mut Builder<'_>,
    multi_room: &mut MultiRoomScratch,
) -> Result<(), GenerationFailed> {
    match generator {
        Generator::Empty { .. } => simple::empty(builder),
        Generator::DoorKey { .. } => simple::door_key(builder),
        Generator::KeyCorridor {
            room_size,
            num_rows,
        } => simple::key_corridor(builder, room_size, num_rows),
        Generator::MultiRoom {
            min_rooms,
            max_rooms,
            max_room_size,
        } => multi_room::generate(builder, multi_room, min_rooms, max_rooms, max_room_size),
        Generator::ObstructedMaze1D {
            key_in_box,
            blocked,
        } => obstructed_maze::one_dimensional(builder, key_in_box, blocked),
        Generator::ObstructedMaze2D {
            key_in_box,
            blocked,
        } => obstructed_maze::two_dimensional(builder, key_in_box, blocked),
    }
}
