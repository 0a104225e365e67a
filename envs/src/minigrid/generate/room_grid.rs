//! minigrid's `RoomGrid`: a rows x cols lattice of square rooms sharing walls, with door
//! positions drawn for every internal wall up front (docs/MINIGRID.md 4.2).

use super::{Builder, GenerationFailed, Pos};
use crate::minigrid::object::{Cell, Color, DoorState};

/// At most 3x3 rooms in our envs.
const MAX_ROOMS: usize = 9;
/// `place_in_room` and `RoomGrid.place_agent` give up after this many rejections.
const ROOM_MAX_TRIES: u32 = 1000;
const CONNECT_MAX_ITERATIONS: u32 = 5000;

/// Wall order everywhere: 0 right, 1 down, 2 left, 3 up.
const WALL_OFFSETS: [(i64, i64); 4] = [(1, 0), (0, 1), (-1, 0), (0, -1)];

#[derive(Debug, Clone, Copy, Default)]
struct Room {
    top: Pos,
    door_pos: [Option<Pos>; 4],
    /// A door (or a removed wall) on that side connects to the neighbour.
    connected: [bool; 4],
    locked: bool,
}

/// How `add_door` chooses the colour.
#[derive(Debug, Clone, Copy)]
pub(super) enum DoorColor {
    Random,
    Fixed(Color),
}

pub(super) struct RoomGrid {
    room_size: i64,
    rows: usize,
    cols: usize,
    rooms: [Room; MAX_ROOMS],
}

impl RoomGrid {
    /// `RoomGrid._gen_grid`: walls, door positions (row-major, right then down), and the
    /// default agent position in the middle room facing right.
    pub(super) fn build(b: &mut Builder<'_>, room_size: usize, rows: usize, cols: usize) -> Self {
        debug_assert!(rows * cols <= MAX_ROOMS);
        let size = room_size as i64;
        let mut grid = RoomGrid {
            room_size: size,
            rows,
            cols,
            rooms: [Room::default(); MAX_ROOMS],
        };
        for j in 0..rows {
            for i in 0..cols {
                let top = (i as i64 * (size - 1), j as i64 * (size - 1));
                grid.rooms[j * cols + i].top = top;
                b.grid
                    .wall_rect(top.0 as usize, top.1 as usize, room_size, room_size);
            }
        }
        for j in 0..rows {
            for i in 0..cols {
                let top = grid.rooms[j * cols + i].top;
                let (x_low, y_low) = (top.0 + 1, top.1 + 1);
                let (x_max, y_max) = (top.0 + size - 1, top.1 + size - 1);
                if i + 1 < cols {
                    let y = b.rng.integers(y_low, y_max);
                    grid.room_mut(i, j).door_pos[0] = Some((x_max, y));
                }
                if j + 1 < rows {
                    let x = b.rng.integers(x_low, x_max);
                    grid.room_mut(i, j).door_pos[1] = Some((x, y_max));
                }
                if i > 0 {
                    grid.room_mut(i, j).door_pos[2] = grid.room(i - 1, j).door_pos[0];
                }
                if j > 0 {
                    grid.room_mut(i, j).door_pos[3] = grid.room(i, j - 1).door_pos[1];
                }
            }
        }
        b.agent_pos = (
            (cols as i64 / 2) * (size - 1) + size / 2,
            (rows as i64 / 2) * (size - 1) + size / 2,
        );
        b.agent_dir = 0;
        grid
    }

    fn room(&self, i: usize, j: usize) -> &Room {
        &self.rooms[j * self.cols + i]
    }

    fn room_mut(&mut self, i: usize, j: usize) -> &mut Room {
        &mut self.rooms[j * self.cols + i]
    }

    fn neighbor(&self, i: usize, j: usize, wall: usize) -> Option<(usize, usize)> {
        let (dx, dy) = WALL_OFFSETS[wall];
        let (ni, nj) = (i as i64 + dx, j as i64 + dy);
        (ni >= 0 && nj >= 0 && (ni as usize) < self.cols && (nj as usize) < self.rows)
            .then_some((ni as usize, nj as usize))
    }

    /// `place_in_room`: anywhere in the room's square (walls rejected by occupancy), not on
    /// or next to the agent's current position.
    pub(super) fn place_in_room(
        &self,
        b: &mut Builder<'_>,
        i: usize,
        j: usize,
        cell: Cell,
    ) -> Result<Pos, GenerationFailed> {
        let size = (self.room_size, self.room_size);
        b.place_obj(cell, self.room(i, j).top, size, true, Some(ROOM_MAX_TRIES))
    }

    /// `RoomGrid.add_door` with the wall given or drawn; returns the door's colour and position.
    pub(super) fn add_door(
        &mut self,
        b: &mut Builder<'_>,
        i: usize,
        j: usize,
        wall: Option<usize>,
        color: DoorColor,
        locked: Option<bool>,
    ) -> Result<(Color, Pos), GenerationFailed> {
        let wall = match wall {
            Some(wall) => wall,
            None => loop {
                let wall = b.rng.index(0, 4);
                if self.neighbor(i, j, wall).is_some() && !self.room(i, j).connected[wall] {
                    break wall;
                }
            },
        };
        let color = match color {
            DoorColor::Fixed(color) => color,
            DoorColor::Random => b.rng.element(&Color::SORTED_BY_NAME),
        };
        let locked = match locked {
            Some(locked) => locked,
            None => b.rng.boolean(),
        };
        let (ni, nj) = self
            .neighbor(i, j, wall)
            .ok_or(GenerationFailed("door on an outer wall"))?;
        let pos = self.room(i, j).door_pos[wall]
            .ok_or(GenerationFailed("no door position on that wall"))?;
        if self.room(i, j).connected[wall] {
            return Err(GenerationFailed("door already exists"));
        }
        let state = if locked {
            DoorState::Locked
        } else {
            DoorState::Closed
        };
        b.set(pos, Cell::Door { color, state });
        let room = self.room_mut(i, j);
        room.locked = locked;
        room.connected[wall] = true;
        self.room_mut(ni, nj).connected[(wall + 2) % 4] = true;
        Ok((color, pos))
    }

    /// `remove_wall`: opens the inner cells of a wall; counts as a connection. No RNG.
    pub(super) fn remove_wall(&mut self, b: &mut Builder<'_>, i: usize, j: usize, wall: usize) {
        let top = self.room(i, j).top;
        let size = self.room_size;
        for k in 1..size - 1 {
            let pos = match wall {
                0 => (top.0 + size - 1, top.1 + k),
                1 => (top.0 + k, top.1 + size - 1),
                2 => (top.0, top.1 + k),
                _ => (top.0 + k, top.1),
            };
            b.set(pos, Cell::Empty);
        }
        if let Some((ni, nj)) = self.neighbor(i, j, wall) {
            self.room_mut(i, j).connected[wall] = true;
            self.room_mut(ni, nj).connected[(wall + 2) % 4] = true;
        }
    }

    /// `RoomGrid.place_agent(i, j)`: retry (x, y, dir) until the agent does not face an object.
    pub(super) fn place_agent(
        &self,
        b: &mut Builder<'_>,
        i: usize,
        j: usize,
    ) -> Result<(), GenerationFailed> {
        let size = (self.room_size, self.room_size);
        loop {
            let pos = b.place_agent(self.room(i, j).top, size, Some(ROOM_MAX_TRIES))?;
            let (dx, dy) = WALL_OFFSETS[usize::from(b.agent_dir)];
            let front = b.get((pos.0 + dx, pos.1 + dy));
            if front.is_empty() || front == Cell::Wall {
                return Ok(());
            }
        }
    }

    /// `connect_all`: add random unlocked doors until every room is reachable from the agent's.
    pub(super) fn connect_all(&mut self, b: &mut Builder<'_>) -> Result<(), GenerationFailed> {
        let size = self.room_size - 1;
        let start = (
            (b.agent_pos.0 / size) as usize,
            (b.agent_pos.1 / size) as usize,
        );
        let mut iterations = 0;
        loop {
            if iterations > CONNECT_MAX_ITERATIONS {
                return Err(GenerationFailed("connect_all failed"));
            }
            iterations += 1;
            if self.reachable_rooms(start) == self.rows * self.cols {
                return Ok(());
            }
            let i = b.rng.index(0, self.cols);
            let j = b.rng.index(0, self.rows);
            let wall = b.rng.index(0, 4);
            let room = self.room(i, j);
            if room.door_pos[wall].is_none() || room.connected[wall] {
                continue;
            }
            let Some((ni, nj)) = self.neighbor(i, j, wall) else {
                continue;
            };
            if room.locked || self.room(ni, nj).locked {
                continue;
            }
            let color = b.rng.element(&Color::SORTED_BY_NAME);
            self.add_door(b, i, j, Some(wall), DoorColor::Fixed(color), Some(false))?;
        }
    }

    /// Rooms reachable from `start` through doors and removed walls (locked doors included).
    fn reachable_rooms(&self, start: (usize, usize)) -> usize {
        let mut seen = [false; MAX_ROOMS];
        // Every room pushes at most 4 neighbours, once.
        let mut stack = [(0usize, 0usize); MAX_ROOMS * 4 + 1];
        let mut depth = 1;
        stack[0] = start;
        let mut count = 0;
        while depth > 0 {
            depth -= 1;
            let (i, j) = stack[depth];
            if std::mem::replace(&mut seen[j * self.cols + i], true) {
                continue;
            }
            count += 1;
            for wall in 0..4 {
                if self.room(i, j).connected[wall]
                    && let Some(next) = self.neighbor(i, j, wall)
                    && !seen[next.1 * self.cols + next.0]
                {
                    stack[depth] = next;
                    depth += 1;
                }
            }
        }
        count
    }
}
