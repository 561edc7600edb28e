//! Stack high-water mark by painting: the free RAM below the live stack is filled with [`PAINT`]
//! once; later, the lowest word that no longer holds it is the deepest point the stack has reached
//! since. The full-mode Teensy image runs it over the addresses of its linker script
//! (firmware/teensy/src/stack.rs); the functions take plain addresses so that they are tested here
//! on an ordinary buffer.

/// The paint pattern: neither 0, all ones, nor an address in flash or RAM, so a stack write
/// leaves something else behind (a word that happens to store exactly this reads as unused).
pub const PAINT: u32 = 0x5A5A_A5A5;

/// Fills the words of `[from, to)` with [`PAINT`] (`from` rounded up to a word, a partial last
/// word left alone).
///
/// # Safety
/// `[from, to)` must be writable memory that nothing else uses while this runs (on the board:
/// between the end of the statics and some margin below the caller's stack pointer).
pub unsafe fn paint(from: usize, to: usize) {
    let mut p = from.next_multiple_of(4);
    while p + 4 <= to {
        // SAFETY: the caller guarantees that [from, to) is writable and unused.
        unsafe { (p as *mut u32).write_volatile(PAINT) };
        p += 4;
    }
}

/// The lowest word-aligned address at or above `from` whose word no longer holds [`PAINT`], or
/// the end of the last whole word before `to` when all do: the stack reached down to it.
///
/// # Safety
/// `[from, to)` must be readable (on the board it includes the live stack above the paint).
pub unsafe fn lowest_used(from: usize, to: usize) -> usize {
    let mut p = from.next_multiple_of(4);
    // SAFETY: the caller guarantees that [from, to) is readable.
    while p + 4 <= to && unsafe { (p as *const u32).read_volatile() } == PAINT {
        p += 4;
    }
    p
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `n` zeroed words, accessed only through the returned pointer (as the board's RAM is).
    fn words(n: usize) -> (*mut u32, usize) {
        let p = Box::leak(vec![0u32; n].into_boxed_slice()).as_mut_ptr();
        (p, p as usize)
    }
    fn get(p: *mut u32, i: usize) -> u32 {
        // SAFETY: i is inside the allocation of `words` (the tests' indices are).
        unsafe { p.add(i).read_volatile() }
    }
    fn set(p: *mut u32, i: usize, v: u32) {
        // SAFETY: as in `get`.
        unsafe { p.add(i).write_volatile(v) }
    }

    #[test]
    fn the_lowest_overwritten_word_marks_the_peak() {
        let (p, from) = words(64);
        let to = from + 4 * 64;
        // Painted up to a two-word margin below the "stack pointer" at the top.
        unsafe { paint(from, to - 8) };
        assert!((0..62).all(|i| get(p, i) == PAINT));
        assert_eq!((get(p, 62), get(p, 63)), (0, 0));
        // Nothing used below the margin yet: the margin is the lowest unpainted word.
        assert_eq!(unsafe { lowest_used(from, to) }, to - 8);
        // The stack grew down to word 40 and came back: word 40 keeps its mark.
        set(p, 40, 0x2000_7F00);
        set(p, 41, 7);
        assert_eq!(unsafe { lowest_used(from, to) }, from + 4 * 40);
        // A deeper excursion that wrote only one word, 12, still counts.
        set(p, 12, 0);
        assert_eq!(unsafe { lowest_used(from, to) }, from + 4 * 12);
    }

    #[test]
    fn unaligned_ends_touch_whole_words_inside_only() {
        let (p, from) = words(8);
        // One byte into word 0 and one byte into word 7: words 1..7 are painted.
        unsafe { paint(from + 1, from + 29) };
        assert_eq!(get(p, 0), 0);
        assert!((1..7).all(|i| get(p, i) == PAINT));
        assert_eq!(get(p, 7), 0);
        assert_eq!(unsafe { lowest_used(from + 4, from + 28) }, from + 28);
        assert_eq!(unsafe { lowest_used(from, from + 28) }, from);
    }
}
