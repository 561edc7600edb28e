//! Panics and hard faults are reported over the link as an Error log frame, then the chip resets.
//! The report bypasses the transmit ring (its interrupt may be what failed) and starts with a
//! delimiter so the host's decoder drops any half-sent frame before it.

use core::fmt::Write;
use core::sync::atomic::{AtomicU32, Ordering};
use inlock_wire::{
    DEVICE_MAX_FRAME_LEN, DeviceMsg, FRAME_DELIMITER, Frame, LOG_TEXT_MAX, Log, LogLevel,
};

/// Milliseconds since start as last seen by the main loop (the report's time stamp).
pub static NOW_MS: AtomicU32 = AtomicU32::new(0);

fn report_and_reset(args: core::fmt::Arguments<'_>) -> ! {
    cortex_m::interrupt::disable();
    let mut text = heapless::String::<LOG_TEXT_MAX>::new();
    let _ = text.write_fmt(args); // cut at LOG_TEXT_MAX
    let frame = Frame {
        seq: u32::MAX,
        msg: DeviceMsg::Log(Log {
            t_us: u64::from(NOW_MS.load(Ordering::Relaxed)) * 1000,
            level: LogLevel::Error,
            text,
        }),
    };
    let mut buf = [0u8; DEVICE_MAX_FRAME_LEN];
    crate::uart::write_blocking(&[FRAME_DELIMITER]);
    if let Ok(bytes) = inlock_wire::encode(&frame, &mut buf) {
        crate::uart::write_blocking(bytes);
    }
    cortex_m::peripheral::SCB::sys_reset()
}

#[panic_handler]
fn panic(info: &core::panic::PanicInfo<'_>) -> ! {
    match info.location() {
        Some(l) => report_and_reset(format_args!(
            "panic at {}:{}: {}",
            l.file(),
            l.line(),
            info.message()
        )),
        None => report_and_reset(format_args!("panic: {}", info.message())),
    }
}

#[cortex_m_rt::exception]
unsafe fn HardFault(frame: &cortex_m_rt::ExceptionFrame) -> ! {
    report_and_reset(format_args!(
        "hard fault at pc {:#010x}, lr {:#010x}",
        frame.pc(),
        frame.lr()
    ))
}
