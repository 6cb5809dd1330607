//! A global allocator that keeps a few large freed blocks for the next large request.
//!
//! Meshes and colour images are written into fresh buffers of many megabytes, which the host
//! (numpy, in the Python package) frees when it is done with them. The C allocator hands such
//! blocks back to the kernel, so every render or mesh of the same size faults its output in
//! again page by page: a fifth of a marching-cubes run on `engine.nii.gz` was the kernel
//! mapping and clearing pages, and two threads contend there. [`Recycling`] keeps up to
//! [`KEEP`] freed blocks of [`LARGE`] to [`LARGEST_KEPT`] bytes ([`KEPT_BYTES`] in all) and
//! hands one back for a request of the same size class; everything else goes to the system
//! allocator. A kept block is written before it is read, as any fresh allocation is (zeroed
//! requests are cleared).
//!
//! The kept list is guarded by a flag that is only ever tried, never waited on: a thread that
//! finds it taken goes to the system allocator for that one block. So nothing can block on it,
//! not even a process forked while another of its threads held the flag (the child's copy stays
//! taken, and the child simply never recycles).
//!
//! The Python extension installs it with `#[global_allocator]`.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::UnsafeCell;
use std::sync::atomic::{AtomicBool, Ordering};

/// Blocks this large or larger are kept when freed.
pub const LARGE: usize = 1 << 20;
/// Blocks kept at most.
pub const KEEP: usize = 8;
/// Bytes kept at most.
pub const KEPT_BYTES: usize = 128 << 20;
/// Blocks larger than this are never kept.
pub const LARGEST_KEPT: usize = 64 << 20;
/// The alignment of every large block, so that any kept block suits any large request.
const ALIGN: usize = 64;

/// The layout a large block of class `c` is allocated with.
fn block(c: usize) -> Layout {
    // SAFETY: `c` is positive and far below `isize::MAX` rounded to 64 (it is at most a
    // quarter more than a valid layout's size), and 64 is a power of two.
    unsafe { Layout::from_size_align_unchecked(c, ALIGN) }
}

/// The size class of a large request: rounded up to a quarter of its power of two, so a
/// kept block is at most a quarter larger than what it serves.
fn class(size: usize) -> usize {
    let top = usize::BITS - 1 - size.leading_zeros();
    let quarter = 1usize << (top - 2);
    size.div_ceil(quarter) * quarter
}

/// Kept blocks: `(address, class)`, oldest first.
struct Kept {
    blocks: [(usize, usize); KEEP],
    len: usize,
    bytes: usize,
}

/// The allocator (see the module docs).
pub struct Recycling {
    /// Set while one thread works on `kept`.
    busy: AtomicBool,
    kept: UnsafeCell<Kept>,
}

// SAFETY: `kept` is only reached through `with_kept`, which takes `busy` first (a successful
// compare-exchange from false, with acquire ordering) and clears it after (with release), so
// one thread at a time touches it and each sees the last one's writes.
unsafe impl Sync for Recycling {}

impl Recycling {
    /// An allocator keeping nothing yet.
    pub const fn new() -> Self {
        Recycling {
            busy: AtomicBool::new(false),
            kept: UnsafeCell::new(Kept {
                blocks: [(0, 0); KEEP],
                len: 0,
                bytes: 0,
            }),
        }
    }

    /// `f` on the kept list, or `None` (and `f` not run) when another thread has it. `f` must
    /// not allocate through this allocator or panic: neither would clear the flag.
    fn with_kept<R>(&self, f: impl FnOnce(&mut Kept) -> R) -> Option<R> {
        self.busy
            .compare_exchange(false, true, Ordering::Acquire, Ordering::Relaxed)
            .ok()?;
        // SAFETY: the flag was clear and is now ours: no other reference to `kept` exists
        // until it is cleared below (see the `Sync` impl).
        let r = f(unsafe { &mut *self.kept.get() });
        self.busy.store(false, Ordering::Release);
        Some(r)
    }

    /// Whether `layout` is served by the kept blocks, and its class.
    fn large(layout: &Layout) -> Option<usize> {
        (layout.size() >= LARGE && layout.align() <= ALIGN).then(|| class(layout.size()))
    }

    /// A kept block of class `c`, if there is one.
    fn take(&self, c: usize) -> Option<*mut u8> {
        self.with_kept(|k| {
            let len = k.len;
            let i = k.blocks[..len].iter().position(|&(_, size)| size == c)?;
            let (addr, _) = k.blocks[i];
            k.blocks.copy_within(i + 1..len, i);
            k.len -= 1;
            k.bytes -= c;
            Some(addr as *mut u8)
        })
        .flatten()
    }

    /// Keep block `p` of class `c`, freeing the oldest kept blocks to make room; false when
    /// it is not kept (the caller frees it).
    fn keep(&self, p: *mut u8, c: usize) -> bool {
        if c > LARGEST_KEPT {
            return false;
        }
        self.with_kept(|k| {
            while k.len == KEEP || k.bytes + c > KEPT_BYTES {
                let (addr, size) = k.blocks[0];
                let len = k.len;
                k.blocks.copy_within(1..len, 0);
                k.len -= 1;
                k.bytes -= size;
                // SAFETY: a kept block came from `System` with `block(size)`, and nobody
                // else holds it.
                unsafe { System.dealloc(addr as *mut u8, block(size)) };
            }
            let len = k.len;
            k.blocks[len] = (p as usize, c);
            k.len += 1;
            k.bytes += c;
        })
        .is_some()
    }
}

impl Default for Recycling {
    fn default() -> Self {
        Self::new()
    }
}

// SAFETY: large blocks are allocated by `System` with `block(class)`: at least the request's
// size and alignment (which is at most `ALIGN`), and go back to `System` or to the kept list on `dealloc`, which
// sees the same layout (`GlobalAlloc`'s contract), hence the same class. A kept block is handed
// to one caller at a time (taken under the lock). Small requests go straight to `System`.
unsafe impl GlobalAlloc for Recycling {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        match Self::large(&layout) {
            Some(c) => match self.take(c) {
                Some(p) => p,
                // SAFETY: `block(c)` is a valid, non-zero layout.
                None => unsafe { System.alloc(block(c)) },
            },
            // SAFETY: the caller's contract is `System`'s.
            None => unsafe { System.alloc(layout) },
        }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        match Self::large(&layout) {
            Some(c) => match self.take(c) {
                Some(p) => {
                    // SAFETY: the kept block holds at least `c >= layout.size()` bytes.
                    unsafe { std::ptr::write_bytes(p, 0, layout.size()) };
                    p
                }
                // SAFETY: as in `alloc`.
                None => unsafe { System.alloc_zeroed(block(c)) },
            },
            // SAFETY: the caller's contract is `System`'s.
            None => unsafe { System.alloc_zeroed(layout) },
        }
    }

    unsafe fn dealloc(&self, p: *mut u8, layout: Layout) {
        match Self::large(&layout) {
            Some(c) => {
                if !self.keep(p, c) {
                    // SAFETY: `p` came from `System` with `block(c)` (see `alloc`).
                    unsafe { System.dealloc(p, block(c)) }
                }
            }
            // SAFETY: the caller's contract is `System`'s.
            None => unsafe { System.dealloc(p, layout) },
        }
    }

    unsafe fn realloc(&self, p: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        // SAFETY (all three arms): the caller's contract; `new_size` with the old alignment
        // is a valid layout, as `GlobalAlloc::realloc` requires of its caller.
        let new = unsafe { Layout::from_size_align_unchecked(new_size, layout.align()) };
        match (Self::large(&layout), Self::large(&new)) {
            (None, None) => unsafe { System.realloc(p, layout, new_size) },
            // The same class: the block already holds `new_size` bytes.
            (Some(a), Some(b)) if a == b => p,
            _ => unsafe {
                let q = self.alloc(new);
                if !q.is_null() {
                    std::ptr::copy_nonoverlapping(p, q, layout.size().min(new_size));
                    self.dealloc(p, layout);
                }
                q
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn classes_cover_the_request_within_a_quarter() {
        for size in [
            LARGE,
            LARGE + 1,
            3 << 20,
            (5 << 20) + 7,
            1 << 30,
            (1 << 30) + 1,
        ] {
            let c = class(size);
            assert!(c >= size && (c - size) * 4 <= size, "{size} -> {c}");
        }
        assert_eq!(class(7 << 20), 7 << 20);
    }

    /// Freed large blocks come back for requests of their class, cleared when asked; small
    /// ones and reallocations keep their bytes; the kept list stays within its bounds.
    #[test]
    fn large_blocks_come_back_and_the_bytes_survive() {
        let a = Recycling::new();
        let big = Layout::from_size_align(3 << 20, 8).unwrap();
        // SAFETY: every pointer is used within its layout and freed once, with that layout.
        unsafe {
            let p = a.alloc(big);
            assert!(!p.is_null());
            p.write_bytes(0xAB, big.size());
            a.dealloc(p, big);
            // Same class: the same block, and zeroed on request.
            let q = a.alloc_zeroed(Layout::from_size_align(big.size() - 100, 8).unwrap());
            assert_eq!(q, p);
            assert!(std::slice::from_raw_parts(q, big.size() - 100)
                .iter()
                .all(|&b| b == 0));
            // Growing within the class keeps the block; beyond it moves the bytes.
            q.write_bytes(7, 1000);
            let r = a.realloc(
                q,
                Layout::from_size_align(big.size() - 100, 8).unwrap(),
                big.size(),
            );
            assert_eq!(r, q);
            let s = a.realloc(r, big, 16 << 20);
            assert!(std::slice::from_raw_parts(s, 1000).iter().all(|&b| b == 7));
            a.dealloc(s, Layout::from_size_align(16 << 20, 8).unwrap());
            // Small requests go to the system allocator.
            let small = Layout::from_size_align(64, 8).unwrap();
            let t = a.alloc(small);
            t.write_bytes(1, 64);
            let t = a.realloc(t, small, 4096);
            assert!(std::slice::from_raw_parts(t, 64).iter().all(|&b| b == 1));
            a.dealloc(t, Layout::from_size_align(4096, 8).unwrap());
            // Many frees: at most KEEP blocks and KEPT_BYTES bytes are held.
            let ps: Vec<_> = (0..KEEP + 4)
                .map(|i| {
                    let l = Layout::from_size_align((2 + i) << 20, 64).unwrap();
                    (a.alloc(l), l)
                })
                .collect();
            for (p, l) in ps {
                assert!(!p.is_null() && (p as usize).is_multiple_of(64));
                a.dealloc(p, l);
            }
            let (len, bytes, sum) = a
                .with_kept(|k| {
                    let sum = k.blocks[..k.len].iter().map(|b| b.1).sum::<usize>();
                    (k.len, k.bytes, sum)
                })
                .unwrap();
            assert!(len <= KEEP && bytes <= KEPT_BYTES);
            assert_eq!(bytes, sum);
        }
    }

    /// With the kept list's flag left taken (as in a child forked while another thread of its
    /// parent held it), large requests neither block nor fail: they go to the system, and
    /// their blocks back to it; once the flag is free, blocks are kept again.
    #[test]
    fn a_taken_list_is_stepped_around() {
        let a = Recycling::new();
        let big = Layout::from_size_align(2 << 20, 8).unwrap();
        // SAFETY: every pointer is used within its layout and freed once, with that layout.
        unsafe {
            let p = a.alloc(big);
            a.dealloc(p, big);
            a.busy.store(true, Ordering::Relaxed);
            let q = a.alloc_zeroed(big);
            assert!(!q.is_null() && q != p, "the kept block is out of reach");
            assert!(std::slice::from_raw_parts(q, big.size())
                .iter()
                .all(|&b| b == 0));
            a.dealloc(q, big);
            a.busy.store(false, Ordering::Relaxed);
            assert_eq!(a.with_kept(|k| k.len), Some(1), "q went back to the system");
            let r = a.alloc(big);
            assert_eq!(r, p);
            a.dealloc(r, big);
        }
        // Many threads at once: every block is either kept or freed, the list stays sound.
        std::thread::scope(|s| {
            for t in 0..4 {
                let a = &a;
                s.spawn(move || {
                    for i in 0..200 {
                        let l = Layout::from_size_align((1 + (i + t) % 5) << 20, 64).unwrap();
                        // SAFETY: as above.
                        unsafe {
                            let p = a.alloc(l);
                            assert!(!p.is_null());
                            p.write_bytes(t as u8, 4096);
                            assert!(std::slice::from_raw_parts(p, 4096)
                                .iter()
                                .all(|&b| b == t as u8));
                            a.dealloc(p, l);
                        }
                    }
                });
            }
        });
        let (len, bytes, sum) = a
            .with_kept(|k| {
                (
                    k.len,
                    k.bytes,
                    k.blocks[..k.len].iter().map(|b| b.1).sum::<usize>(),
                )
            })
            .unwrap();
        assert!(len <= KEEP && bytes <= KEPT_BYTES && bytes == sum);
    }
}
