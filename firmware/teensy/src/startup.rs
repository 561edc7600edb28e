//! What must be in place before `main`: the flash configuration field and the watchdog disable.

/// Kinetis Flash Configuration Field, linked at 0x400 by `memory.x`: backdoor key (8 × 0xFF),
/// FPROT0–3 = 0xFF (no flash protection), FSEC = 0xFE (unsecured: SEC = 0b10; 0b11 would secure
/// the part and lock the debugger and the bootloader out), FOPT = 0xFF, FEPROT = FDPROT = 0xFF.
/// The values Teensyduino uses for the 3.2; `cargo xtask flash` checks these bytes in the image.
#[unsafe(link_section = ".flash_config")]
#[used]
#[unsafe(no_mangle)]
pub static FLASH_CONFIG: [u8; 16] = [
    0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF, // backdoor comparison key
    0xFF, 0xFF, 0xFF, 0xFF, // FPROT3..FPROT0
    0xFE, // FSEC
    0xFF, // FOPT
    0xFF, // FEPROT
    0xFF, // FDPROT
];

// Watchdog off in the first cycles after reset, before RAM is initialised (cortex-m-rt calls
// `__pre_init` from its reset handler). The WDOG runs from reset with a short timeout; it must
// be unlocked (0xC520 then 0xD928 to WDOG_UNLOCK, back to back) and reconfigured within the
// unlock window (reference manual, WDOG "Unlocking and updating the watchdog"). STCTRLH =
// ALLOWUPDATE only: disabled, but `watchdog::arm` may enable it later. Two NOPs after the unlock,
// as Teensyduino does, let the unlock take effect. Written in assembly because no Rust code may
// run before RAM (.data/.bss) is set up.
core::arch::global_asm!(
    ".section .text.__pre_init,\"ax\",%progbits",
    ".global __pre_init",
    ".type __pre_init,%function",
    ".thumb_func",
    "__pre_init:",
    "    ldr   r0, =0x4005200E", // WDOG_UNLOCK
    "    movw  r1, #0xC520",
    "    strh  r1, [r0]",
    "    movw  r1, #0xD928",
    "    strh  r1, [r0]",
    "    nop",
    "    nop",
    "    ldr   r0, =0x40052000", // WDOG_STCTRLH
    "    movs  r1, #0x10",       // ALLOWUPDATE, WDOGEN = 0
    "    strh  r1, [r0]",
    "    bx    lr",
    ".ltorg",
    ".size __pre_init, . - __pre_init",
);
