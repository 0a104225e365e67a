//! The libenv C ABI (LIBENV_VERSION 1) as `#[repr(C)]` Rust types, written from the layout in
//! docs/PROCGEN.md section 1 (offsets checked against the header there). Nothing here is
//! safe to call directly; [`super::library`] and [`super::handle`] wrap it.

use std::ffi::{c_char, c_int, c_void};

/// The only ABI version this binding understands.
pub const LIBENV_VERSION: c_int = 1;
pub const LIBENV_MAX_NAME_LEN: usize = 128;
pub const LIBENV_MAX_NDIM: usize = 16;

/// `enum libenv_dtype`.
pub const LIBENV_DTYPE_UINT8: c_int = 1;
pub const LIBENV_DTYPE_INT32: c_int = 2;

/// `enum libenv_scalar_type`.
pub const LIBENV_SCALAR_TYPE_DISCRETE: c_int = 2;

/// `enum libenv_space_name`.
pub const LIBENV_SPACE_OBSERVATION: c_int = 1;
pub const LIBENV_SPACE_ACTION: c_int = 2;
pub const LIBENV_SPACE_INFO: c_int = 3;

/// `struct libenv_option`: one named option; `data` points at `count` values of `dtype`.
#[repr(C)]
pub struct LibenvOption {
    pub name: [c_char; LIBENV_MAX_NAME_LEN],
    pub dtype: c_int,
    pub count: c_int,
    pub data: *mut c_void,
}

/// `struct libenv_options`, passed to `libenv_make` by value.
#[repr(C)]
#[derive(Clone, Copy)]
pub struct LibenvOptions {
    pub items: *mut LibenvOption,
    pub count: c_int,
}

/// `union libenv_value`.
#[repr(C)]
#[derive(Clone, Copy)]
pub union LibenvValue {
    pub uint8: u8,
    pub int32: i32,
    pub float32: f32,
}

/// `struct libenv_tensortype`: the description of one tensor of a space.
#[repr(C)]
#[derive(Clone, Copy)]
pub struct LibenvTensortype {
    pub name: [c_char; LIBENV_MAX_NAME_LEN],
    pub scalar_type: c_int,
    pub dtype: c_int,
    pub shape: [c_int; LIBENV_MAX_NDIM],
    pub ndim: c_int,
    pub low: LibenvValue,
    pub high: LibenvValue,
}

/// `struct libenv_buffers`: pointer arrays indexed `[space * num + env]`, all caller-owned.
#[repr(C)]
pub struct LibenvBuffers {
    pub ob: *mut *mut c_void,
    pub rew: *mut f32,
    pub first: *mut u8,
    pub info: *mut *mut c_void,
    pub ac: *mut *mut c_void,
}

pub type VersionFn = unsafe extern "C" fn() -> c_int;
pub type MakeFn = unsafe extern "C" fn(num: c_int, options: LibenvOptions) -> *mut c_void;
pub type GetTensortypesFn =
    unsafe extern "C" fn(handle: *mut c_void, space: c_int, out: *mut LibenvTensortype) -> c_int;
pub type SetBuffersFn = unsafe extern "C" fn(handle: *mut c_void, buffers: *mut LibenvBuffers);
pub type HandleFn = unsafe extern "C" fn(handle: *mut c_void);
/// procgen's extra `get_state(handle, env_idx, buf, len) -> bytes written`.
pub type GetStateFn = unsafe extern "C" fn(
    handle: *mut c_void,
    env_idx: c_int,
    buf: *mut c_char,
    len: c_int,
) -> c_int;

#[cfg(test)]
mod tests {
    use super::*;
    use std::mem::{offset_of, size_of};

    /// The sizes and offsets docs/PROCGEN.md measured with ctypes on x86-64.
    #[test]
    fn struct_layouts_match_the_c_header() {
        assert_eq!(size_of::<LibenvOption>(), 144);
        assert_eq!(offset_of!(LibenvOption, dtype), 128);
        assert_eq!(offset_of!(LibenvOption, count), 132);
        assert_eq!(offset_of!(LibenvOption, data), 136);
        assert_eq!(size_of::<LibenvOptions>(), 16);
        assert_eq!(size_of::<LibenvValue>(), 4);
        assert_eq!(size_of::<LibenvTensortype>(), 212);
        assert_eq!(offset_of!(LibenvTensortype, shape), 136);
        assert_eq!(offset_of!(LibenvTensortype, ndim), 200);
        assert_eq!(offset_of!(LibenvTensortype, low), 204);
        assert_eq!(offset_of!(LibenvTensortype, high), 208);
        assert_eq!(size_of::<LibenvBuffers>(), 40);
        assert_eq!(offset_of!(LibenvBuffers, ac), 32);
    }
}
