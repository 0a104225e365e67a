//! MultiRoom: a chain of randomly sized rooms joined by doors (docs/MINIGRID.md 4.6).
//! MN12S10 needs ~70k draws per reset, so the room lists are reused across resets.

use super::{Builder, GenerationFailed, Pos, UNPLACED};
use crate::minigrid::object::{Cell, Color, DoorState};
use crate::minigrid::rng::{IntegerSource, LevelRng};

const MIN_ROOM_SIZE: i64 = 4;
/// Exit walls tried per room before giving up on its successor.
const EXIT_ATTEMPTS: usize = 8;

#[derive(Debug, Clone, Copy)]
struct Room {
    top: Pos,
    size: Pos,
    entry_door: Pos,
}

/// Room lists kept between resets so generation does not allocate.
#[derive(Debug, Clone, Default)]
pub(crate) struct MultiRoomScratch {
    best: Vec<Room>,
    current: Vec<Room>,
}

pub(super) fn generate(
    b: &mut Builder<'_>,
    scratch: &mut MultiRoomScratch,
    min_rooms: usize,
    max_rooms: usize,
    max_room_size: usize,
) -> Result<(), GenerationFailed> {
    let num_rooms = b.rng.index(min_rooms, max_rooms + 1);
    let area = (b.width(), b.height());
    // The room search is the hot loop: run it on the concrete backend.
    match &mut *b.rng {
        LevelRng::Numpy(rng) => search_layout(rng, area, scratch, num_rooms, max_room_size as i64),
        LevelRng::Gym021(rng) => {
            search_layout(&mut **rng, area, scratch, num_rooms, max_room_size as i64)
        }
    }
    let best = &scratch.best;

    let mut previous_color: Option<Color> = None;
    for (index, room) in best.iter().enumerate() {
        let (x, y) = (room.top.0 as usize, room.top.1 as usize);
        b.grid
            .wall_rect(x, y, room.size.0 as usize, room.size.1 as usize);
        if index > 0 {
            // A random colour other than the previous door's, from the sorted names.
            let mut choices = [Color::Blue; 6];
            let mut count = 0;
            for color in Color::SORTED_BY_NAME {
                if Some(color) != previous_color {
                    choices[count] = color;
                    count += 1;
                }
            }
            let color = b.rng.element(&choices[..count]);
            b.set(
                room.entry_door,
                Cell::Door {
                    color,
                    state: DoorState::Closed,
                },
            );
            previous_color = Some(color);
        }
    }
    let (first, last) = (best[0], best[best.len() - 1]);
    b.agent_pos = UNPLACED;
    b.place_agent(first.top, first.size, None)?;
    b.place_obj(Cell::Goal, last.top, last.size, false, None)?;
    Ok(())
}

/// The outer loop of `_gen_grid`: random entry points until a chain of `num_rooms` rooms fits
/// (the longest chain so far is kept).
fn search_layout<R: IntegerSource>(
    rng: &mut R,
    area: Pos,
    scratch: &mut MultiRoomScratch,
    num_rooms: usize,
    max_size: i64,
) {
    let MultiRoomScratch { best, current } = scratch;
    best.clear();
    while best.len() < num_rooms {
        current.clear();
        // Python uses the width for both coordinates.
        let entry = (rng.integers(0, area.0 - 2), rng.integers(0, area.0 - 2));
        place_room(rng, area, current, num_rooms, max_size, 2, entry);
        if current.len() > best.len() {
            std::mem::swap(best, current);
        }
    }
}

/// `_placeRoom`: tries to add a room entered through `entry` on `entry_wall`, then
/// recursively its successors. Returns whether this room itself fit; rooms are never removed.
fn place_room<R: IntegerSource>(
    rng: &mut R,
    area: Pos,
    rooms: &mut Vec<Room>,
    rooms_left: usize,
    max_size: i64,
    entry_wall: usize,
    entry: Pos,
) -> bool {
    let size_x = rng.integers(MIN_ROOM_SIZE, max_size + 1);
    let size_y = rng.integers(MIN_ROOM_SIZE, max_size + 1);
    let (ex, ey) = entry;
    let (top_x, top_y) = if rooms.is_empty() {
        entry
    } else {
        match entry_wall {
            0 => (ex - size_x + 1, rng.integers(ey - size_y + 2, ey)),
            1 => (rng.integers(ex - size_x + 2, ex), ey - size_y + 1),
            2 => (ex, rng.integers(ey - size_y + 2, ey)),
            _ => (rng.integers(ex - size_x + 2, ex), ey),
        }
    };
    if top_x < 0 || top_y < 0 || top_x + size_x > area.0 || top_y + size_y >= area.1 {
        return false;
    }
    // The parent (last room) may share the wall with the door; no other room may touch.
    let others = &rooms[..rooms.len().saturating_sub(1)];
    let overlaps = others.iter().any(|room| {
        !(top_x + size_x < room.top.0
            || room.top.0 + room.size.0 <= top_x
            || top_y + size_y < room.top.1
            || room.top.1 + room.size.1 <= top_y)
    });
    if overlaps {
        return false;
    }
    rooms.push(Room {
        top: (top_x, top_y),
        size: (size_x, size_y),
        entry_door: entry,
    });
    if rooms_left == 1 {
        return true;
    }
    // sorted({0,1,2,3} - {entry_wall})
    let mut walls = [0usize; 3];
    let mut count = 0;
    for wall in 0..4 {
        if wall != entry_wall {
            walls[count] = wall;
            count += 1;
        }
    }
    for _ in 0..EXIT_ATTEMPTS {
        let exit_wall = walls[rng.integers(0, 3) as usize];
        let exit = match exit_wall {
            0 => (top_x + size_x - 1, top_y + rng.integers(1, size_y - 1)),
            1 => (top_x + rng.integers(1, size_x - 1), top_y + size_y - 1),
            2 => (top_x, top_y + rng.integers(1, size_y - 1)),
            _ => (top_x + rng.integers(1, size_x - 1), top_y),
        };
        if place_room(
            rng,
            area,
            rooms,
            rooms_left - 1,
            max_size,
            (exit_wall + 2) % 4,
            exit,
        ) {
            break;
        }
    }
    true
}
