//! Empty, DoorKey and KeyCorridor (docs/MINIGRID.md 4.7).

use super::room_grid::{DoorColor, RoomGrid};
use super::{Builder, GenerationFailed};
use crate::minigrid::object::{Cell, Color, DoorState};

pub(super) fn empty(b: &mut Builder<'_>) -> Result<(), GenerationFailed> {
    let (w, h) = (b.grid.width(), b.grid.height());
    b.grid.wall_rect(0, 0, w, h);
    b.grid.set(w - 2, h - 2, Cell::Goal);
    b.agent_pos = (1, 1);
    b.agent_dir = 0;
    Ok(())
}

pub(super) fn door_key(b: &mut Builder<'_>) -> Result<(), GenerationFailed> {
    let (w, h) = (b.width(), b.height());
    b.grid.wall_rect(0, 0, w as usize, h as usize);
    b.set((w - 2, h - 2), Cell::Goal);
    let split = b.rng.integers(2, w - 2);
    b.grid.vertical_wall(split as usize, 0, h as usize);
    b.place_agent((0, 0), (split, h), None)?;
    let door_y = b.rng.integers(1, h - 2);
    b.set(
        (split, door_y),
        Cell::Door {
            color: Color::Yellow,
            state: DoorState::Locked,
        },
    );
    b.place_obj(
        Cell::Key {
            color: Color::Yellow,
        },
        (0, 0),
        (split, h),
        false,
        None,
    )?;
    Ok(())
}

pub(super) fn key_corridor(
    b: &mut Builder<'_>,
    room_size: usize,
    num_rows: usize,
) -> Result<(), GenerationFailed> {
    let mut rooms = RoomGrid::build(b, room_size, num_rows, 3);
    // Connect the middle column into a hallway.
    for j in 1..num_rows {
        rooms.remove_wall(b, 1, j, 3);
    }
    let room = b.rng.index(0, num_rows);
    let (door_color, _) = rooms.add_door(b, 2, room, Some(2), DoorColor::Random, Some(true))?;
    let ball_color = Color::SORTED_BY_NAME[b.rng.index(0, 6)];
    rooms.place_in_room(
        b,
        2,
        room,
        Cell::Ball {
            color: ball_color,
            target: true,
        },
    )?;
    let key_room = b.rng.index(0, num_rows);
    rooms.place_in_room(b, 0, key_room, Cell::Key { color: door_color })?;
    rooms.place_agent(b, 1, num_rows / 2)?;
    rooms.connect_all(b)
}
