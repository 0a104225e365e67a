//! Reading a batch of actions from any integer buffer (numpy array of any int dtype,
//! `array.array`, memoryview) with errors that name the dtype, shape or bad entry.

use std::ffi::CStr;

use headstart_envs::minigrid::{Action, ActionOrder, NUM_ACTIONS};
use pyo3::buffer::{ElementType, PyUntypedBuffer};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;

/// Decodes `actions` (shape `(num_envs,)`, integer dtype, each in `0..7` in `order`) into
/// `out`; on error `out` is unspecified and nothing has been stepped.
pub fn decode_batch(
    actions: &Bound<'_, PyAny>,
    num_envs: usize,
    order: ActionOrder,
    out: &mut Vec<Action>,
) -> PyResult<()> {
    let buffer = PyUntypedBuffer::get(actions).map_err(|_| {
        PyTypeError::new_err(format!(
            "actions must be an integer numpy array of shape ({num_envs},), got {}",
            type_name(actions)
        ))
    })?;
    if buffer.shape() != [num_envs] {
        return Err(PyValueError::new_err(format!(
            "actions must have shape ({num_envs},) (one per env), got {:?}",
            buffer.shape()
        )));
    }
    let format = buffer.format();
    let read: fn(*const u8) -> i128 = match ElementType::from_format(format) {
        ElementType::SignedInteger { bytes: 1 } => |p| i128::from(unsafe { *p.cast::<i8>() }),
        ElementType::SignedInteger { bytes: 2 } => |p| i128::from(read_unaligned::<i16>(p)),
        ElementType::SignedInteger { bytes: 4 } => |p| i128::from(read_unaligned::<i32>(p)),
        ElementType::SignedInteger { bytes: 8 } => |p| i128::from(read_unaligned::<i64>(p)),
        ElementType::UnsignedInteger { bytes: 1 } => |p| i128::from(unsafe { *p }),
        ElementType::UnsignedInteger { bytes: 2 } => |p| i128::from(read_unaligned::<u16>(p)),
        ElementType::UnsignedInteger { bytes: 4 } => |p| i128::from(read_unaligned::<u32>(p)),
        ElementType::UnsignedInteger { bytes: 8 } => |p| i128::from(read_unaligned::<u64>(p)),
        _ => {
            return Err(PyTypeError::new_err(format!(
                "actions must have an integer dtype, got buffer format {:?} ({})",
                format_str(format),
                dtype_name(actions)
            )));
        }
    };
    out.clear();
    let stride = buffer.strides()[0];
    let base = buffer.buf_ptr().cast::<u8>().cast_const();
    for env_index in 0..num_envs {
        // SAFETY: the exporter guarantees shape[0] elements at `base + i * stride`, and the
        // buffer is held (GIL attached) for this whole loop.
        let value = read(unsafe { base.offset(env_index as isize * stride) });
        let action = u8::try_from(value)
            .ok()
            .and_then(|index| order.decode(index))
            .ok_or_else(|| {
                PyValueError::new_err(format!(
                    "action {value} for env {env_index} is out of range 0..{NUM_ACTIONS}"
                ))
            })?;
        out.push(action);
    }
    Ok(())
}

/// One action for a single env: any Python or numpy integer in `0..7`.
pub fn decode_one(action: &Bound<'_, PyAny>, order: ActionOrder) -> PyResult<Action> {
    let value: i64 = action.extract().map_err(|_| {
        PyTypeError::new_err(format!(
            "action must be an integer in 0..{NUM_ACTIONS}, got {}",
            type_name(action)
        ))
    })?;
    u8::try_from(value)
        .ok()
        .and_then(|index| order.decode(index))
        .ok_or_else(|| {
            PyValueError::new_err(format!("action {value} is out of range 0..{NUM_ACTIONS}"))
        })
}

fn read_unaligned<T: Copy>(p: *const u8) -> T {
    // SAFETY: callers pass pointers to a buffer element of type T (strides may misalign).
    unsafe { p.cast::<T>().read_unaligned() }
}

fn format_str(format: &CStr) -> String {
    format.to_string_lossy().into_owned()
}

fn type_name(object: &Bound<'_, PyAny>) -> String {
    object
        .get_type()
        .name()
        .map(|name| name.to_string())
        .unwrap_or_else(|_| "an object of unknown type".into())
}

/// numpy's dtype name where the object has one (`float32`), else its type name.
fn dtype_name(object: &Bound<'_, PyAny>) -> String {
    object
        .getattr("dtype")
        .and_then(|dtype| dtype.str().map(|s| s.to_string()))
        .unwrap_or_else(|_| type_name(object))
}
