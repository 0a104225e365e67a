//! Just enough of the NPY format (v1.0, also v2.0/3.0 which only widen the header length)
//! to read and write a 2-D little-endian float64 matrix. The header is a Python dict
//! literal; it is parsed here as plain text, and object (pickle) arrays are refused, so
//! nothing from the file is ever executed.

use std::io::Write;
use std::path::Path;

use super::error::{DatasetError, Result};

const MAGIC: &[u8; 6] = b"\x93NUMPY";

/// A C-order 2-D float64 matrix.
#[derive(Debug, Clone, PartialEq)]
pub struct F64Matrix {
    pub rows: usize,
    pub cols: usize,
    pub values: Vec<f64>,
}

impl F64Matrix {
    pub fn row(&self, index: usize) -> &[f64] {
        &self.values[index * self.cols..(index + 1) * self.cols]
    }
}

/// Reads a `.npy` file holding a 2-D `<f8` C-order array.
pub fn read_f64_matrix(path: &Path) -> Result<F64Matrix> {
    let bytes = std::fs::read(path).map_err(|error| DatasetError::io(path, error))?;
    parse_f64_matrix(path, &bytes)
}

/// Parses `.npy` bytes (`path` labels errors).
pub fn parse_f64_matrix(path: &Path, bytes: &[u8]) -> Result<F64Matrix> {
    let bad = |detail: String| DatasetError::BadNpy {
        path: path.to_owned(),
        detail,
    };
    if bytes.len() < 10 || &bytes[..6] != MAGIC {
        return Err(bad("missing the \\x93NUMPY magic".to_owned()));
    }
    let (major, minor) = (bytes[6], bytes[7]);
    let (header_len, header_start) = match major {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 | 3 if bytes.len() >= 12 => (
            u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
            12,
        ),
        _ => return Err(bad(format!("unsupported NPY version {major}.{minor}"))),
    };
    let data_start = header_start + header_len;
    if bytes.len() < data_start {
        return Err(DatasetError::Truncated {
            path: path.to_owned(),
            detail: format!("NPY header needs {header_len} bytes, the file ends first"),
        });
    }
    let header = std::str::from_utf8(&bytes[header_start..data_start])
        .map_err(|_| bad("header is not ASCII/UTF-8 text".to_owned()))?;
    let dict = parse_header_dict(header)
        .map_err(|detail| bad(format!("header {:?}: {detail}", header.trim_end())))?;
    if dict.descr != "<f8" {
        let hint = if dict.descr.contains('O') {
            " (object arrays need pickle, which is never executed)"
        } else {
            ""
        };
        return Err(bad(format!(
            "dtype {:?} is not little-endian float64 '<f8'{hint}",
            dict.descr
        )));
    }
    if dict.fortran_order {
        return Err(bad(
            "Fortran-order arrays are not supported (expected C order)".to_owned(),
        ));
    }
    let [rows, cols] = dict.shape[..] else {
        return Err(bad(format!("shape {:?} is not 2-D", dict.shape)));
    };
    let expected = rows
        .checked_mul(cols)
        .and_then(|n| n.checked_mul(8))
        .ok_or_else(|| bad("shape overflows".to_owned()))?;
    let data = &bytes[data_start..];
    if data.len() < expected {
        return Err(DatasetError::Truncated {
            path: path.to_owned(),
            detail: format!(
                "shape ({rows}, {cols}) needs {expected} data bytes, the file holds {}",
                data.len()
            ),
        });
    }
    if data.len() > expected {
        return Err(bad(format!(
            "{} bytes after the ({rows}, {cols}) array",
            data.len() - expected
        )));
    }
    let values = data
        .chunks_exact(8)
        .map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes")))
        .collect();
    Ok(F64Matrix { rows, cols, values })
}

/// Writes a 2-D `<f8` matrix as NPY v1.0.
pub fn write_f64_matrix(path: &Path, matrix: &F64Matrix) -> Result<()> {
    let io = |error| DatasetError::io(path, error);
    let mut header = format!(
        "{{'descr': '<f8', 'fortran_order': False, 'shape': ({}, {}), }}",
        matrix.rows, matrix.cols
    );
    // Pad so the data starts 64-byte aligned, newline-terminated, as numpy does.
    let unpadded = MAGIC.len() + 2 + 2 + header.len() + 1;
    header.push_str(&" ".repeat(unpadded.next_multiple_of(64) - unpadded));
    header.push('\n');
    let header_len = u16::try_from(header.len()).expect("a 2-D header is far below 64 KiB");
    let file = std::fs::File::create(path).map_err(io)?;
    let mut out = std::io::BufWriter::new(file);
    out.write_all(MAGIC).map_err(io)?;
    out.write_all(&[1, 0]).map_err(io)?;
    out.write_all(&header_len.to_le_bytes()).map_err(io)?;
    out.write_all(header.as_bytes()).map_err(io)?;
    for value in &matrix.values {
        out.write_all(&value.to_le_bytes()).map_err(io)?;
    }
    out.flush().map_err(io)
}

#[derive(Debug, Default)]
struct HeaderDict {
    descr: String,
    fortran_order: bool,
    shape: Vec<usize>,
}

/// Parses `{'descr': '<f8', 'fortran_order': False, 'shape': (3, 307), }`: string keys,
/// and values that are strings, booleans or tuples of integers.
fn parse_header_dict(text: &str) -> std::result::Result<HeaderDict, String> {
    let mut cursor = Cursor {
        text: text.trim().as_bytes(),
        at: 0,
    };
    cursor.expect(b'{')?;
    let (mut descr, mut fortran, mut shape) = (None, None, None);
    loop {
        cursor.skip_space();
        if cursor.eat(b'}') {
            break;
        }
        let key = cursor.string()?;
        cursor.skip_space();
        cursor.expect(b':')?;
        cursor.skip_space();
        match key.as_str() {
            "descr" => descr = Some(cursor.string()?),
            "fortran_order" => fortran = Some(cursor.boolean()?),
            "shape" => shape = Some(cursor.int_tuple()?),
            other => return Err(format!("unexpected key {other:?}")),
        }
        cursor.skip_space();
        if !cursor.eat(b',') {
            cursor.skip_space();
            cursor.expect(b'}')?;
            break;
        }
    }
    Ok(HeaderDict {
        descr: descr.ok_or("missing 'descr'")?,
        fortran_order: fortran.ok_or("missing 'fortran_order'")?,
        shape: shape.ok_or("missing 'shape'")?,
    })
}

struct Cursor<'a> {
    text: &'a [u8],
    at: usize,
}

impl Cursor<'_> {
    fn peek(&self) -> Option<u8> {
        self.text.get(self.at).copied()
    }

    fn skip_space(&mut self) {
        while self.peek().is_some_and(|c| c.is_ascii_whitespace()) {
            self.at += 1;
        }
    }

    fn eat(&mut self, c: u8) -> bool {
        let hit = self.peek() == Some(c);
        if hit {
            self.at += 1;
        }
        hit
    }

    fn expect(&mut self, c: u8) -> std::result::Result<(), String> {
        if self.eat(c) {
            Ok(())
        } else {
            Err(format!("expected {:?} at offset {}", c as char, self.at))
        }
    }

    fn string(&mut self) -> std::result::Result<String, String> {
        let quote = self
            .peek()
            .filter(|&q| q == b'\'' || q == b'"')
            .ok_or(format!("expected a string at offset {}", self.at))?;
        self.at += 1;
        let start = self.at;
        while self.peek().is_some_and(|c| c != quote) {
            self.at += 1;
        }
        let value = String::from_utf8_lossy(&self.text[start..self.at]).into_owned();
        self.expect(quote)?;
        Ok(value)
    }

    fn boolean(&mut self) -> std::result::Result<bool, String> {
        for (word, value) in [("True", true), ("False", false)] {
            if self.text[self.at..].starts_with(word.as_bytes()) {
                self.at += word.len();
                return Ok(value);
            }
        }
        Err(format!("expected True or False at offset {}", self.at))
    }

    fn int_tuple(&mut self) -> std::result::Result<Vec<usize>, String> {
        self.expect(b'(')?;
        let mut values = Vec::new();
        loop {
            self.skip_space();
            if self.eat(b')') {
                return Ok(values);
            }
            let start = self.at;
            while self.peek().is_some_and(|c| c.is_ascii_digit()) {
                self.at += 1;
            }
            let digits = std::str::from_utf8(&self.text[start..self.at]).expect("digits are ASCII");
            values.push(
                digits
                    .parse()
                    .map_err(|_| format!("expected a dimension at offset {start}"))?,
            );
            self.skip_space();
            if !self.eat(b',') {
                self.skip_space();
                self.expect(b')')?;
                return Ok(values);
            }
        }
    }
}
