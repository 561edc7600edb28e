//! Stack high-water mark on the board (feature `full`: the full estimator's image needs about
//! 22 KB of stack, a static bound; this measures what a run really used). The free RAM between
//! the statics (`__sheap`) and the stack pointer is painted at start; [`peak_bytes`] finds the
//! deepest word written since, and the main loop logs it whenever it grows.

/// The paint pattern.
const PAINT: u32 = 0x5A5A_A5A5;
/// Bytes below the stack pointer left unpainted when painting (the painting call's own frame).
const MARGIN: usize = 64;

unsafe extern "C" {
    /// End of the statics (cortex-m-rt's link.x: the heap would start here; there is none).
    static __sheap: u32;
    /// Initial stack pointer (memory.x: top of SRAM_U).
    static _stack_start: u32;
}

fn bottom() -> usize {
    (&raw const __sheap) as usize
}

fn top() -> usize {
    (&raw const _stack_start) as usize
}

/// Paints `[__sheap, sp - MARGIN)`. Call once, first thing in `main`.
pub fn paint() {
    let end = cortex_m::register::msp::read() as usize - MARGIN;
    let mut p = bottom();
    while p < end {
        // SAFETY: the words between the end of the statics and below the live stack are unused
        // (no heap); nothing else reads or writes them.
        unsafe { (p as *mut u32).write_volatile(PAINT) };
        p += 4;
    }
}

/// Bytes of stack used at the deepest point since [`paint`] (counted from the top of RAM, so
/// `main`'s own frame is included).
pub fn peak_bytes() -> usize {
    let mut p = bottom();
    let top = top();
    // SAFETY: reads of the region painted above (and, past its end, of the live stack).
    while p < top && unsafe { (p as *const u32).read_volatile() } == PAINT {
        p += 4;
    }
    top - p
}

/// Bytes the stack can grow to before it reaches the statics.
pub fn capacity() -> usize {
    top() - bottom()
}
