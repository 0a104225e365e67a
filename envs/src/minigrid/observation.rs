//! The agent's egocentric 7x7 view (docs/MINIGRID.md 2): `image[vx][vy][c]`, agent at view
//! cell (3, 6) looking towards vy = 0, occlusion by `process_vis`, the agent's own cell
//! showing what it carries.

use super::grid::Grid;
use super::object::Cell;

/// Side of the square view (minigrid's `agent_view_size`).
pub const VIEW_SIZE: usize = 7;
/// Bytes of one observation image.
pub const IMAGE_BYTES: usize = VIEW_SIZE * VIEW_SIZE * 3;

/// DIR_TO_VEC: 0 east, 1 south, 2 west, 3 north (x right, y down).
pub const DIRECTION_VECTORS: [(i32, i32); 4] = [(1, 0), (0, 1), (-1, 0), (0, -1)];

const HALF: i32 = (VIEW_SIZE / 2) as i32;
const AGENT_VIEW_X: usize = VIEW_SIZE / 2;
const AGENT_VIEW_Y: usize = VIEW_SIZE - 1;

/// Writes the observation image of an agent at `pos` facing `dir` into `out`.
pub fn render_image(
    grid: &Grid,
    pos: (usize, usize),
    dir: u8,
    carrying: Cell,
    see_through_walls: bool,
    out: &mut [u8; IMAGE_BYTES],
) {
    let (fx, fy) = DIRECTION_VECTORS[usize::from(dir & 3)];
    let (rx, ry) = (-fy, fx);
    let (ax, ay) = (pos.0 as i32, pos.1 as i32);

    // view[vx][vy]: world cell A + F*(V-1-vy) + R*(vx-V/2); outside the grid is wall.
    let mut view = [[Cell::Empty; VIEW_SIZE]; VIEW_SIZE];
    for (vx, column) in view.iter_mut().enumerate() {
        let side = vx as i32 - HALF;
        for (vy, cell) in column.iter_mut().enumerate() {
            let ahead = (VIEW_SIZE - 1 - vy) as i32;
            *cell = grid.get_or_wall(ax + fx * ahead + rx * side, ay + fy * ahead + ry * side);
        }
    }

    let visible = if see_through_walls {
        [[true; VIEW_SIZE]; VIEW_SIZE]
    } else {
        visibility(&view)
    };
    view[AGENT_VIEW_X][AGENT_VIEW_Y] = carrying;

    for vx in 0..VIEW_SIZE {
        for vy in 0..VIEW_SIZE {
            let offset = (vx * VIEW_SIZE + vy) * 3;
            let encoded = if visible[vx][vy] {
                view[vx][vy].encode()
            } else {
                [0, 0, 0]
            };
            out[offset..offset + 3].copy_from_slice(&encoded);
        }
    }
}

/// `Grid.process_vis`: light spreads from the agent row by row towards the far edge, left to
/// right then right to left, and stops at opaque cells (which are themselves visible).
fn visibility(view: &[[Cell; VIEW_SIZE]; VIEW_SIZE]) -> [[bool; VIEW_SIZE]; VIEW_SIZE] {
    let mut mask = [[false; VIEW_SIZE]; VIEW_SIZE];
    mask[AGENT_VIEW_X][AGENT_VIEW_Y] = true;
    for j in (0..VIEW_SIZE).rev() {
        for i in 0..VIEW_SIZE - 1 {
            if !mask[i][j] || !view[i][j].see_behind() {
                continue;
            }
            mask[i + 1][j] = true;
            if j > 0 {
                mask[i + 1][j - 1] = true;
                mask[i][j - 1] = true;
            }
        }
        for i in (1..VIEW_SIZE).rev() {
            if !mask[i][j] || !view[i][j].see_behind() {
                continue;
            }
            mask[i - 1][j] = true;
            if j > 0 {
                mask[i - 1][j - 1] = true;
                mask[i][j - 1] = true;
            }
        }
    }
    mask
}
