//! ARM semihosting calls (`bkpt 0xAB`, operation in r0, parameter block in r1), as QEMU serves
//! them with `-semihosting-config enable=on,target=native`: files relative to QEMU's working
//! directory, the console, and the exit status.

const SYS_OPEN: u32 = 0x01;
const SYS_WRITE: u32 = 0x05;
const SYS_READ: u32 = 0x06;
const SYS_EXIT_EXTENDED: u32 = 0x20;
/// `ADP_Stopped_ApplicationExit`: with SYS_EXIT_EXTENDED the subcode becomes QEMU's exit status.
const ADP_STOPPED_APPLICATION_EXIT: u32 = 0x20026;

/// # Safety
/// `arg` must be what the operation expects (a pointer to its parameter block, or a value).
unsafe fn call(op: u32, arg: usize) -> i32 {
    let r: i32;
    // SAFETY: the debugger (QEMU) services the breakpoint and returns in r0.
    unsafe {
        core::arch::asm!("bkpt #0xab", inout("r0") op => r, in("r1") arg, options(nostack));
    }
    r
}

/// Opens `name` (NUL-terminated) for binary reading (`mode` 1 = "rb") or writing (5 = "wb");
/// returns the handle.
pub fn open(name: &core::ffi::CStr, mode: u32) -> Option<u32> {
    let block = [name.as_ptr() as usize, mode as usize, name.to_bytes().len()];
    // SAFETY: SYS_OPEN takes [name, mode, length].
    let h = unsafe { call(SYS_OPEN, block.as_ptr() as usize) };
    if h < 0 { None } else { Some(h as u32) }
}

/// Reads up to `buf.len()` bytes; returns how many were read (0 at end of file).
pub fn read(handle: u32, buf: &mut [u8]) -> usize {
    let block = [handle as usize, buf.as_mut_ptr() as usize, buf.len()];
    // SAFETY: SYS_READ takes [handle, buffer, length] and returns the bytes *not* read.
    let not_read = unsafe { call(SYS_READ, block.as_ptr() as usize) };
    buf.len().saturating_sub(not_read.max(0) as usize)
}

/// Writes all of `bytes` to `handle`.
pub fn write(handle: u32, bytes: &[u8]) {
    let block = [handle as usize, bytes.as_ptr() as usize, bytes.len()];
    // SAFETY: SYS_WRITE takes [handle, buffer, length].
    unsafe { call(SYS_WRITE, block.as_ptr() as usize) };
}

/// Ends the emulation with exit status `code`.
pub fn exit(code: u32) -> ! {
    let block = [ADP_STOPPED_APPLICATION_EXIT as usize, code as usize];
    loop {
        // SAFETY: SYS_EXIT_EXTENDED takes [reason, subcode].
        unsafe { call(SYS_EXIT_EXTENDED, block.as_ptr() as usize) };
    }
}
