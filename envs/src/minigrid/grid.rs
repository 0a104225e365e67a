//! The level's cell grid, column-major like Python's `grid.get(x, y)` with x right, y down.

use serde::{Deserialize, Serialize};

use super::object::Cell;

#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Grid {
    width: usize,
    height: usize,
    /// Row-major: `cells[y * width + x]`.
    cells: Vec<Cell>,
}

impl Grid {
    pub fn new(width: usize, height: usize) -> Self {
        Self {
            width,
            height,
            cells: vec![Cell::Empty; width * height],
        }
    }

    /// Rebuilds from row-major cells (`cells[y * width + x]`); `None` if the count is wrong.
    pub fn from_cells(width: usize, height: usize, cells: Vec<Cell>) -> Option<Self> {
        (cells.len() == width * height).then_some(Self {
            width,
            height,
            cells,
        })
    }

    pub fn width(&self) -> usize {
        self.width
    }

    pub fn height(&self) -> usize {
        self.height
    }

    /// All cells, row-major (`[y * width + x]`).
    pub fn cells(&self) -> &[Cell] {
        &self.cells
    }

    /// Empties every cell, keeping the allocation (resets reuse the grid).
    pub fn clear(&mut self) {
        self.cells.fill(Cell::Empty);
    }

    #[inline]
    pub fn get(&self, x: usize, y: usize) -> Cell {
        self.cells[y * self.width + x]
    }

    /// Cells outside the grid read as a wall, as in Python's `Grid.slice`.
    #[inline]
    pub fn get_or_wall(&self, x: i32, y: i32) -> Cell {
        if x < 0 || y < 0 || x as usize >= self.width || y as usize >= self.height {
            Cell::Wall
        } else {
            self.cells[y as usize * self.width + x as usize]
        }
    }

    #[inline]
    pub fn set(&mut self, x: usize, y: usize, cell: Cell) {
        self.cells[y * self.width + x] = cell;
    }

    pub fn horizontal_wall(&mut self, x: usize, y: usize, length: usize) {
        for i in 0..length {
            self.set(x + i, y, Cell::Wall);
        }
    }

    pub fn vertical_wall(&mut self, x: usize, y: usize, length: usize) {
        for j in 0..length {
            self.set(x, y + j, Cell::Wall);
        }
    }

    /// `Grid.wall_rect`: the outline of a `w` x `h` rectangle.
    pub fn wall_rect(&mut self, x: usize, y: usize, w: usize, h: usize) {
        self.horizontal_wall(x, y, w);
        self.horizontal_wall(x, y + h - 1, w);
        self.vertical_wall(x, y, h);
        self.vertical_wall(x + w - 1, y, h);
    }

    /// Python's `Grid.encode()`: `[x][y][c]` bytes, `width * height * 3` long.
    pub fn encode(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(self.cells.len() * 3);
        for x in 0..self.width {
            for y in 0..self.height {
                out.extend_from_slice(&self.get(x, y).encode());
            }
        }
        out
    }
}
