//! A counting global allocator, for checking that a time loop allocates nothing.
//!
//! The contract asks every participant for a time loop without heap allocation (docs/PROTOCOL.md;
//! iceoryx2's own one allocation per sample sent is the known exception). A Rust participant, or
//! a test of one, checks that with this allocator installed as the binary's global allocator:
//!
//! ```ignore
//! use protocol::allocation_count::CountingAllocator;
//!
//! #[global_allocator]
//! static COUNTER: CountingAllocator = CountingAllocator::new();
//!
//! let before = COUNTER.total();
//! run_the_steps();
//! assert_eq!(COUNTER.total(), before);
//! ```
//!
//! Each test binary needs its own `#[global_allocator]` static; this module gives them one type
//! instead of one copy each. It counts calls of `alloc`, `alloc_zeroed` and `realloc` (a grown
//! buffer counts, a freed one does not) three ways:
//! - [`CountingAllocator::total`]: every thread of the process;
//! - [`CountingAllocator::watched`]: only threads that called [`watch_this_thread`] (a measured
//!   rayon pool's workers, say, and not the test harness formatting other tests' reports);
//! - [`this_thread`]: the calling thread only, for tests that run beside others.
//!
//! Allocation itself is forwarded to [`System`].

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};

thread_local! {
    /// Allocations made by this thread.
    static THIS_THREAD: Cell<usize> = const { Cell::new(0) };
    /// Whether this thread's allocations also count in [`CountingAllocator::watched`].
    static WATCHED: Cell<bool> = const { Cell::new(false) };
}

/// A global allocator that counts heap allocations and forwards them to [`System`].
#[derive(Debug, Default)]
pub struct CountingAllocator {
    /// Allocations of every thread.
    total: AtomicUsize,
    /// Allocations of the threads that called [`watch_this_thread`].
    watched: AtomicUsize,
}

impl CountingAllocator {
    /// A counter at zero (`const`, for a `static`).
    pub const fn new() -> Self {
        Self {
            total: AtomicUsize::new(0),
            watched: AtomicUsize::new(0),
        }
    }

    /// Allocations so far, of every thread.
    pub fn total(&self) -> usize {
        self.total.load(Ordering::Relaxed)
    }

    /// Allocations so far of the threads that called [`watch_this_thread`].
    pub fn watched(&self) -> usize {
        self.watched.load(Ordering::Relaxed)
    }

    fn count(&self) {
        self.total.fetch_add(1, Ordering::Relaxed);
        // `try_with`: during a thread's teardown its locals are gone; those allocations count
        // in the total only.
        let _ = THIS_THREAD.try_with(|n| n.set(n.get() + 1));
        if WATCHED.try_with(Cell::get).unwrap_or(false) {
            self.watched.fetch_add(1, Ordering::Relaxed);
        }
    }
}

/// From now on, the calling thread's allocations also count in [`CountingAllocator::watched`].
pub fn watch_this_thread() {
    WATCHED.with(|w| w.set(true));
}

/// Allocations so far made by the calling thread (counted only while a [`CountingAllocator`] is
/// the global allocator).
pub fn this_thread() -> usize {
    THIS_THREAD.with(Cell::get)
}

// SAFETY: every call is forwarded unchanged to `System`; the counting touches only atomics and
// const-initialised thread-locals, neither of which allocates.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        self.count();
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        self.count();
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        self.count();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Not installed as the global allocator: called directly, so that only these calls count.
    #[test]
    fn counts_allocations_reallocations_and_watched_threads() {
        let counter = CountingAllocator::new();
        let layout = Layout::from_size_align(64, 8).expect("layout");
        unsafe {
            let a = counter.alloc(layout);
            let b = counter.alloc_zeroed(layout);
            assert!(!a.is_null() && !b.is_null());
            assert_eq!(*b, 0);
            let a = counter.realloc(a, layout, 256);
            counter.dealloc(a, Layout::from_size_align(256, 8).expect("layout"));
            counter.dealloc(b, layout);
        }
        assert_eq!(
            counter.total(),
            3,
            "alloc, alloc_zeroed and realloc count; dealloc not"
        );
        assert_eq!(counter.watched(), 0, "this thread is not watched yet");

        std::thread::scope(|s| {
            s.spawn(|| {
                watch_this_thread();
                let before = this_thread();
                unsafe {
                    let p = counter.alloc(layout);
                    counter.dealloc(p, layout);
                }
                assert_eq!(this_thread() - before, 1);
            });
        });
        assert_eq!(counter.total(), 4);
        assert_eq!(counter.watched(), 1, "only the watched thread's call");
    }
}
