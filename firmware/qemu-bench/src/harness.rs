//! The harness shared by the two binaries: it reads `mcu-bench-input.bin` by semihosting
//! (written by `tools/inlock-mcu-bench`), runs every input through the binary's estimator
//! ([`Bench`]) and writes `mcu-bench-output.txt`:
//!
//! ```text
//! CAL <ticks for LOOP_INSNS instructions> <ticks of an empty measurement>
//! E <t_us> <22 f32 words as hex bits> <health hex> <optical ticks> <imu ticks> <imu samples>
//! ...
//! END <estimates> <stack peak bytes>
//! ```
//!
//! Ticks are SysTick counts on the processor clock (src/systick.rs). The CAL line measures a
//! loop of known length so the host checks the instructions per tick.

use crate::estimate_words::estimate_words;
use crate::line::Line;
use crate::semihosting;
use crate::systick::{self, elapsed, now};
use core::fmt::Write;
use inlock_core::{
    Calibration, Config, Estimate, Health, ImuSample, MAX_LEDS, OpticalFrame, PD_COUNT,
};

/// The estimator a binary measures: the same surface as `inlock_core`'s estimators.
pub trait Bench: Sized {
    /// The estimator for this configuration and calibration, or why there is none.
    fn new(cfg: &Config, cal: &Calibration) -> Result<Self, &'static str>;
    /// One IMU sample.
    fn push_imu(&mut self, s: &ImuSample) -> Health;
    /// One optical frame.
    fn push_optical(&mut self, f: &OpticalFrame) -> Estimate;
}

const INPUT: &core::ffi::CStr = c"mcu-bench-input.bin";
const OUTPUT: &core::ffi::CStr = c"mcu-bench-output.txt";
const MAGIC: &[u8; 8] = b"ILBENCH1";
/// Instructions in the calibration loop: 2 per iteration (`subs`, `bne`) + 1 (`mov`).
const LOOP_ITERATIONS: u32 = 100_000;
/// Stack paint pattern for the peak-stack measurement.
const PAINT: u32 = 0xA5A5_5A5A;

/// Buffered sequential reader over a semihosting file.
struct Input {
    handle: u32,
    buf: [u8; 4096],
    pos: usize,
    len: usize,
}

impl Input {
    fn fill(&mut self) -> bool {
        if self.pos < self.len {
            return true;
        }
        self.len = semihosting::read(self.handle, &mut self.buf);
        self.pos = 0;
        self.len > 0
    }
    fn bytes<const N: usize>(&mut self) -> Option<[u8; N]> {
        let mut out = [0u8; N];
        for b in out.iter_mut() {
            if !self.fill() {
                return None;
            }
            *b = self.buf[self.pos];
            self.pos += 1;
        }
        Some(out)
    }
    fn u8(&mut self) -> Option<u8> {
        self.bytes::<1>().map(|b| b[0])
    }
    fn u32(&mut self) -> Option<u32> {
        self.bytes::<4>().map(u32::from_le_bytes)
    }
    fn u64(&mut self) -> Option<u64> {
        self.bytes::<8>().map(u64::from_le_bytes)
    }
    fn f32(&mut self) -> Option<f32> {
        self.bytes::<4>().map(f32::from_le_bytes)
    }
    fn blob<'a>(&mut self, store: &'a mut [u8]) -> Option<&'a [u8]> {
        let n = self.u32()? as usize;
        let dst = store.get_mut(..n)?;
        for b in dst.iter_mut() {
            *b = self.u8()?;
        }
        Some(dst)
    }
}

fn fail(out: Option<u32>, msg: &str) -> ! {
    if let Some(h) = out {
        semihosting::write(h, b"ERROR ");
        semihosting::write(h, msg.as_bytes());
        semihosting::write(h, b"\n");
    }
    semihosting::exit(2)
}

#[inline(never)]
fn known_loop() {
    // SAFETY: a register-only countdown loop.
    unsafe {
        core::arch::asm!(
            "mov {n}, {iters}",
            "1:",
            "subs {n}, {n}, #1",
            "bne 1b",
            iters = in(reg) LOOP_ITERATIONS,
            n = out(reg) _,
            options(nomem, nostack),
        );
    }
}

unsafe extern "C" {
    static __sheap: u32;
}

/// Paints the free stack between the statics and the current stack pointer (less a margin).
fn paint_stack() -> (usize, usize) {
    let bottom = (&raw const __sheap) as usize;
    let sp = cortex_m::register::msp::read() as usize - 256;
    let mut p = bottom;
    while p < sp {
        // SAFETY: [__sheap, sp - 256) is unused RAM below the live stack (no heap in this binary).
        unsafe { (p as *mut u32).write_volatile(PAINT) };
        p += 4;
    }
    (bottom, sp)
}

/// Bytes of stack ever used below the painting point.
fn stack_peak(bottom: usize, painted_top: usize) -> usize {
    let mut p = bottom;
    // SAFETY: reading the region painted above.
    while p < painted_top && unsafe { (p as *const u32).read_volatile() } == PAINT {
        p += 4;
    }
    let top = 0x2000_0000usize + 64 * 1024;
    top - p
}

fn write_estimate(out: u32, e: &Estimate, opt_ticks: u32, imu_ticks: u32, n_imu: u32) {
    let mut line = Line::new();
    let _ = write!(line, "E {}", e.t_us);
    for w in estimate_words(e) {
        let _ = write!(line, " {w:08x}");
    }
    let _ = writeln!(line, " {:08x} {opt_ticks} {imu_ticks} {n_imu}", e.health.0);
    semihosting::write(out, line.bytes());
}

/// Runs the whole benchmark with estimator `E` and exits QEMU.
pub fn run<E: Bench>() -> ! {
    let (stack_bottom, painted_top) = paint_stack();
    let Some(out) = semihosting::open(OUTPUT, 5) else {
        fail(None, "cannot open output")
    };
    let Some(handle) = semihosting::open(INPUT, 1) else {
        fail(Some(out), "cannot open mcu-bench-input.bin")
    };
    let mut input = Input {
        handle,
        buf: [0; 4096],
        pos: 0,
        len: 0,
    };

    let mut cp = match cortex_m::Peripherals::take() {
        Some(cp) => cp,
        None => fail(Some(out), "core peripherals taken"),
    };
    systick::start(&mut cp.SYST);

    // Calibration: a loop of known instruction count, and the cost of a bare measurement.
    let t0 = now();
    known_loop();
    let t1 = now();
    let t2 = now();
    let t3 = now();
    let mut line = Line::new();
    let _ = writeln!(
        line,
        "CAL {} {} {}",
        2 * LOOP_ITERATIONS + 1,
        elapsed(t0, t1),
        elapsed(t2, t3)
    );
    semihosting::write(out, line.bytes());

    if input.bytes::<8>().as_ref() != Some(MAGIC) {
        fail(Some(out), "bad magic");
    }
    let mut cfg_store = [0u8; 2048];
    let mut cal_store = [0u8; 2048];
    let Some(cfg_bytes) = input.blob(&mut cfg_store) else {
        fail(Some(out), "config truncated")
    };
    let Ok(cfg) = postcard::from_bytes::<Config>(cfg_bytes) else {
        fail(Some(out), "config does not decode")
    };
    let Some(cal_bytes) = input.blob(&mut cal_store) else {
        fail(Some(out), "calibration truncated")
    };
    let Ok(cal) = postcard::from_bytes::<Calibration>(cal_bytes) else {
        fail(Some(out), "calibration does not decode")
    };
    let Some(count) = input.u32() else {
        fail(Some(out), "count missing")
    };

    let mut est = match E::new(&cfg, &cal) {
        Ok(e) => e,
        Err(msg) => fail(Some(out), msg),
    };
    let (mut imu_ticks, mut n_imu, mut n_est) = (0u32, 0u32, 0u32);
    for _ in 0..count {
        match input.u8() {
            Some(1) => {
                let (Some(t_us), Some(g0), Some(g1), Some(g2), Some(a0), Some(a1), Some(a2)) = (
                    input.u64(),
                    input.f32(),
                    input.f32(),
                    input.f32(),
                    input.f32(),
                    input.f32(),
                    input.f32(),
                ) else {
                    fail(Some(out), "IMU record truncated")
                };
                let s = ImuSample {
                    t_us,
                    gyro_rad_s: [g0, g1, g2],
                    accel_m_s2: [a0, a1, a2],
                };
                // black_box on the input after t0 and on the result before t1: the call can
                // be neither hoisted above nor sunk below the two SysTick reads.
                let t0 = now();
                let h = est.push_imu(core::hint::black_box(&s));
                core::hint::black_box(&h);
                let t1 = now();
                imu_ticks += elapsed(t0, t1);
                n_imu += 1;
            }
            Some(2) => {
                let (Some(t_us), Some(led_count)) = (input.u64(), input.u8()) else {
                    fail(Some(out), "optical record truncated")
                };
                let mut amplitude_v = [[0.0f32; MAX_LEDS]; PD_COUNT];
                for row in amplitude_v.iter_mut() {
                    for a in row.iter_mut() {
                        let Some(v) = input.f32() else {
                            fail(Some(out), "optical record truncated")
                        };
                        *a = v;
                    }
                }
                let f = OpticalFrame {
                    t_us,
                    amplitude_v,
                    led_count,
                };
                let t0 = now();
                let e = est.push_optical(core::hint::black_box(&f));
                core::hint::black_box(&e);
                let t1 = now();
                write_estimate(out, &e, elapsed(t0, t1), imu_ticks, n_imu);
                imu_ticks = 0;
                n_imu = 0;
                n_est += 1;
            }
            _ => fail(Some(out), "bad record tag"),
        }
    }
    let mut line = Line::new();
    let _ = writeln!(
        line,
        "END {n_est} {}",
        stack_peak(stack_bottom, painted_top)
    );
    semihosting::write(out, line.bytes());
    semihosting::exit(0)
}

#[panic_handler]
fn panic(info: &core::panic::PanicInfo<'_>) -> ! {
    let mut line = Line::new();
    let _ = writeln!(line, "PANIC {}", info.message());
    if let Some(h) = semihosting::open(OUTPUT, 9) {
        semihosting::write(h, line.bytes());
    }
    semihosting::exit(3)
}
