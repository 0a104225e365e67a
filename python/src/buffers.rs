//! The output arrays a [`crate::core::Core`] writes: numpy arrays the Python side allocated
//! once, held as buffer views (which also keeps numpy from resizing them) and written
//! through raw pointers while the GIL is released.

use headstart_envs::minigrid::IMAGE_BYTES;
use pyo3::buffer::{Element, ElementType, PyBuffer, PyUntypedBuffer};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

pub struct Outputs {
    image: PyBuffer<u8>,
    direction: PyBuffer<i64>,
    reward: PyBuffer<f64>,
    // numpy bool arrays (format '?'); pyo3 has no typed buffer for bool
    terminated: PyUntypedBuffer,
    truncated: PyUntypedBuffer,
}

/// Raw views of [`Outputs`] for one call; `Send` so they can cross `Python::detach`.
pub struct OutputPtrs {
    image: *mut u8,
    direction: *mut i64,
    reward: *mut f64,
    terminated: *mut bool,
    truncated: *mut bool,
    num_envs: usize,
}

// SAFETY: the pointers target buffers that `Outputs` keeps exported for the lifetime of the
// `Core`, and the `Core` is mutably borrowed for as long as an `OutputPtrs` is used.
unsafe impl Send for OutputPtrs {}

/// One env's slots in the outputs.
pub struct Row<'a> {
    pub image: &'a mut [u8; IMAGE_BYTES],
    pub direction: &'a mut i64,
    pub reward: &'a mut f64,
    pub terminated: &'a mut bool,
    pub truncated: &'a mut bool,
}

impl Outputs {
    /// Checks every array's dtype, size, contiguity and writability (`name` in errors).
    pub fn new(arrays: [&Bound<'_, PyAny>; 5], num_envs: usize) -> PyResult<Self> {
        let [image, direction, reward, terminated, truncated] = arrays;
        Ok(Self {
            image: writable(image, "image", num_envs * IMAGE_BYTES)?,
            direction: writable(direction, "direction", num_envs)?,
            reward: writable(reward, "reward", num_envs)?,
            terminated: writable_bool(terminated, "terminated", num_envs)?,
            truncated: writable_bool(truncated, "truncated", num_envs)?,
        })
    }

    pub fn pointers(&self, num_envs: usize) -> OutputPtrs {
        OutputPtrs {
            image: self.image.buf_ptr().cast(),
            direction: self.direction.buf_ptr().cast(),
            reward: self.reward.buf_ptr().cast(),
            terminated: self.terminated.buf_ptr().cast(),
            truncated: self.truncated.buf_ptr().cast(),
            num_envs,
        }
    }
}

impl OutputPtrs {
    /// The slots of env `index`.
    ///
    /// # Safety
    /// `index < num_envs`, and no two live `Row`s for the same index.
    pub unsafe fn row(&self, index: usize) -> Row<'_> {
        assert!(index < self.num_envs);
        // SAFETY: sizes were checked in `Outputs::new`; the caller keeps rows disjoint.
        unsafe {
            Row {
                image: &mut *self
                    .image
                    .add(index * IMAGE_BYTES)
                    .cast::<[u8; IMAGE_BYTES]>(),
                direction: &mut *self.direction.add(index),
                reward: &mut *self.reward.add(index),
                terminated: &mut *self.terminated.add(index),
                truncated: &mut *self.truncated.add(index),
            }
        }
    }
}

fn writable<T: Element>(array: &Bound<'_, PyAny>, name: &str, len: usize) -> PyResult<PyBuffer<T>> {
    let buffer = PyBuffer::<T>::get(array)
        .map_err(|e| PyValueError::new_err(format!("output array {name}: {e}")))?;
    check_layout(&buffer, name, len)?;
    Ok(buffer)
}

fn writable_bool(array: &Bound<'_, PyAny>, name: &str, len: usize) -> PyResult<PyUntypedBuffer> {
    let buffer = PyUntypedBuffer::get(array)
        .map_err(|e| PyValueError::new_err(format!("output array {name}: {e}")))?;
    if ElementType::from_format(buffer.format()) != ElementType::Bool || buffer.item_size() != 1 {
        return Err(PyValueError::new_err(format!(
            "output array {name} must be a bool array"
        )));
    }
    check_layout(&buffer, name, len)?;
    Ok(buffer)
}

fn check_layout(buffer: &PyUntypedBuffer, name: &str, len: usize) -> PyResult<()> {
    if buffer.readonly() || !buffer.is_c_contiguous() || buffer.item_count() != len {
        return Err(PyValueError::new_err(format!(
            "output array {name} must be writable, C-contiguous and hold {len} items"
        )));
    }
    Ok(())
}
