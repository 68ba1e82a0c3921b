//! A raw output pointer handed to rayon workers that write disjoint parts of one buffer
//! (the conv GEMM blocks, the implicit conv, the tap-major layouts, the weight gradient).

/// A raw pointer that may cross threads; each use says why its writes are disjoint.
#[derive(Clone, Copy)]
pub(super) struct SendPtr<F>(pub *mut F);
// SAFETY: the wrapper only moves the address between threads; every dereference is an
// `unsafe` block of its own that says why no two threads touch the same element (disjoint
// blocks of the output) and why the buffer outlives the parallel loop (it is borrowed by the
// enclosing function, which waits for the loop).
unsafe impl<F: Send + Sync> Send for SendPtr<F> {}
// SAFETY: as for `Send`: sharing `&SendPtr` only shares the address, never an access.
unsafe impl<F: Send + Sync> Sync for SendPtr<F> {}

impl<F> SendPtr<F> {
    /// The pointer (a method, so closures capture the whole `Send` wrapper).
    pub fn get(&self) -> *mut F {
        self.0
    }
}
