//! ObstructedMaze 1D and 2D families (docs/MINIGRID.md 4.3-4.5).

use super::room_grid::{DoorColor, RoomGrid};
use super::{Builder, GenerationFailed};
use crate::minigrid::object::{BoxContents, Cell, Color};
use crate::minigrid::task::OBSTRUCTED_MAZE_ROOM_SIZE;

const TARGET_BALL: Cell = Cell::Ball {
    color: Color::Blue,
    target: true,
};
const BLOCKING_BALL: Cell = Cell::Ball {
    color: Color::Green,
    target: false,
};
const KEY_BOX_COLOR: Color = Color::Grey;
const WALL_OFFSETS: [(i64, i64); 4] = [(1, 0), (0, 1), (-1, 0), (0, -1)];

/// The shared ObstructedMaze setup: the RoomGrid, then a random permutation of all six
/// colours for the doors (`_rand_subset(COLOR_NAMES, 6)`).
fn base(b: &mut Builder<'_>, rows: usize, cols: usize) -> (RoomGrid, [Color; 6]) {
    let rooms = RoomGrid::build(b, OBSTRUCTED_MAZE_ROOM_SIZE, rows, cols);
    let mut remaining = Color::SORTED_BY_NAME;
    let mut door_colors = [Color::Blue; 6];
    for (taken, slot) in door_colors.iter_mut().enumerate() {
        let left = remaining.len() - taken;
        let index = b.rng.index(0, left);
        *slot = remaining[index];
        // `list.remove`: close the gap, keeping the order of the rest.
        remaining.copy_within(index + 1..left, index);
    }
    (rooms, door_colors)
}

/// The variant flags: "h" hides keys in boxes, "b" blocks doors with balls.
#[derive(Debug, Clone, Copy)]
struct Obstacles {
    key_in_box: bool,
    blocked: bool,
}

const NO_OBSTACLES: Obstacles = Obstacles {
    key_in_box: false,
    blocked: false,
};

/// `ObstructedMazeEnv.add_door`: the door, an optional green ball blocking it from inside
/// room (i, j), and for a locked door its key (optionally inside a grey box) in room (i, j).
fn add_door(
    rooms: &mut RoomGrid,
    b: &mut Builder<'_>,
    (i, j): (usize, usize),
    wall: usize,
    color: Color,
    locked: bool,
    obstacles: Obstacles,
) -> Result<(), GenerationFailed> {
    let Obstacles {
        key_in_box,
        blocked,
    } = obstacles;
    let (_, (x, y)) = rooms.add_door(b, i, j, Some(wall), DoorColor::Fixed(color), Some(locked))?;
    if blocked {
        let (dx, dy) = WALL_OFFSETS[wall];
        b.set((x - dx, y - dy), BLOCKING_BALL);
    }
    if locked {
        let key = if key_in_box {
            Cell::Box {
                color: KEY_BOX_COLOR,
                contents: BoxContents::Key(color),
            }
        } else {
            Cell::Key { color }
        };
        rooms.place_in_room(b, i, j, key)?;
    }
    Ok(())
}

/// 1Dl / 1Dlh / 1Dlhb: two rooms, a locked door between them, the ball in the right room.
pub(super) fn one_dimensional(
    b: &mut Builder<'_>,
    key_in_box: bool,
    blocked: bool,
) -> Result<(), GenerationFailed> {
    let obstacles = Obstacles {
        key_in_box,
        blocked,
    };
    let (mut rooms, door_colors) = base(b, 1, 2);
    add_door(&mut rooms, b, (0, 0), 0, door_colors[0], true, obstacles)?;
    rooms.place_in_room(b, 1, 0, TARGET_BALL)?;
    rooms.place_agent(b, 0, 0)
}

/// 2Dl / 2Dlh / 2Dlhb: ObstructedMaze_Full on a 3x3 lattice with one quarter, the agent
/// starting in the side room (2, 1).
pub(super) fn two_dimensional(
    b: &mut Builder<'_>,
    key_in_box: bool,
    blocked: bool,
) -> Result<(), GenerationFailed> {
    const MIDDLE_ROOM: (usize, usize) = (1, 1);
    const SIDE_ROOMS: [(usize, usize); 4] = [(2, 1), (1, 2), (0, 1), (1, 0)];
    const CORNERS: [(usize, usize); 4] = [(2, 0), (2, 2), (0, 2), (0, 0)];
    const NUM_QUARTERS: usize = 1;
    const AGENT_ROOM: (usize, usize) = (2, 1);

    let obstacles = Obstacles {
        key_in_box,
        blocked,
    };
    let (mut rooms, door_colors) = base(b, 3, 3);
    for (i, &side_room) in SIDE_ROOMS[..NUM_QUARTERS].iter().enumerate() {
        add_door(
            &mut rooms,
            b,
            MIDDLE_ROOM,
            i,
            door_colors[i],
            false,
            NO_OBSTACLES,
        )?;
        for k in [-1i64, 1] {
            // Python's modulo: (0 - 1) % 4 == 3 and (0 - 1) % 6 == 5.
            let wall = (i as i64 + k).rem_euclid(4) as usize;
            let color = door_colors[(i as i64 + k).rem_euclid(6) as usize];
            add_door(&mut rooms, b, side_room, wall, color, true, obstacles)?;
        }
    }
    let (bi, bj) = b.rng.element(&CORNERS[..NUM_QUARTERS]);
    rooms.place_in_room(b, bi, bj, TARGET_BALL)?;
    rooms.place_agent(b, AGENT_ROOM.0, AGENT_ROOM.1)
}
