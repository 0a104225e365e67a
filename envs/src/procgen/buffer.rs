//! A heap buffer at a fixed address, handed to C as a raw pointer. It is kept as a raw
//! pointer (not a `Box`/`Vec` field) so that libenv writing through the pointer it was given
//! never aliases a live Rust unique reference; Rust only looks at it through short-lived
//! slices while libenv is idle.

use std::ptr::NonNull;

pub(crate) struct FixedBuffer<T> {
    ptr: NonNull<T>,
    len: usize,
}

impl<T> FixedBuffer<T> {
    pub(crate) fn from_vec(values: Vec<T>) -> FixedBuffer<T> {
        let len = values.len();
        let raw: *mut [T] = Box::into_raw(values.into_boxed_slice());
        // A Box never holds a null pointer (for an empty slice it is dangling but non-null).
        let ptr = NonNull::new(raw.cast::<T>()).expect("Box::into_raw is never null");
        FixedBuffer { ptr, len }
    }

    pub(crate) fn as_ptr(&self) -> *mut T {
        self.ptr.as_ptr()
    }

    pub(crate) fn as_slice(&self) -> &[T] {
        // SAFETY: `ptr` came from a boxed slice of `len` initialised elements that lives
        // until `drop`; libenv writes only inside `act`/`observe`/`set_buffers`, which take
        // `&mut` on the owning handle, so no shared slice is alive while it writes.
        unsafe { std::slice::from_raw_parts(self.ptr.as_ptr(), self.len) }
    }

    pub(crate) fn as_mut_slice(&mut self) -> &mut [T] {
        // SAFETY: as in `as_slice`, and `&mut self` makes this the only Rust view.
        unsafe { std::slice::from_raw_parts_mut(self.ptr.as_ptr(), self.len) }
    }
}

impl<T: Clone> FixedBuffer<T> {
    pub(crate) fn filled(value: T, len: usize) -> FixedBuffer<T> {
        FixedBuffer::from_vec(vec![value; len])
    }
}

impl<T> Drop for FixedBuffer<T> {
    fn drop(&mut self) {
        let raw = std::ptr::slice_from_raw_parts_mut(self.ptr.as_ptr(), self.len);
        // SAFETY: reconstructs exactly the boxed slice `from_vec` leaked, once.
        drop(unsafe { Box::from_raw(raw) });
    }
}
