//! The receiver's slot lock on QEMU's `mps2-an386` (Cortex-M4, the Teensy's target and release
//! profile): `inlock_fw_logic::slot_lock` and `settled` fed with a three-LED beacon's envelopes
//! synthesised on the chip (first-order envelopes, 100 ppm clock error, a little deterministic
//! noise), timed per sample with SysTick. Prints one line to the semihosting console:
//!
//! ```text
//! LOCK <state> samples <n> locked_at <sample> mean_sample_insns <x> max_sample_insns <y>
//!      mean_frame_insns <z> max_frame_insns <w>
//! ```
//!
//! A frame is the 240 samples of one 60 ms beacon frame (the lock's search or tracking step runs
//! in the sample that ends it, so the maximum per sample is that step). Instructions are SysTick
//! ticks × 40 under `-icount shift=0` (src/systick.rs). Run by `cargo xtask mcu-bench --lock`.
#![no_std]
#![no_main]

mod line;
// Shared with the estimator harness, which also reads input files.
#[allow(dead_code)]
mod semihosting;
mod systick;

// Linked for its interrupt vector table only (see Cargo.toml).
use mk20d7_pac as _;

use core::fmt::Write;
use inlock_fw_logic::beacon::{Multiplexing, SLOT_US, SlotSequence};
use inlock_fw_logic::settled::SettledAverage;
use inlock_fw_logic::slot_lock::{LockState, MAX_POSITIONS, SAMPLE_US, SlotLock};
use line::Line;
use systick::elapsed;

/// Instructions per SysTick tick under `-icount shift=0` (1 ns per instruction, 25 MHz SysTick).
const INSNS_PER_TICK: u32 = 40;
/// Samples run: 10 s at 4 kHz.
const SAMPLES: u32 = 40_000;

#[cortex_m_rt::entry]
fn main() -> ! {
    let Some(out) = semihosting::open(c":tt", 4) else {
        semihosting::exit(2)
    };
    let Some(mut cp) = cortex_m::Peripherals::take() else {
        semihosting::exit(2)
    };
    systick::start(&mut cp.SYST);

    let seq = SlotSequence::new(3, Multiplexing::Time);
    let mut lock = SlotLock::new(seq, 0.1);
    let mut avg = SettledAverage::<9>::new();
    // Beacon: 100 ppm fast, frame starting 13.7 ms before sample 0; per-sample envelope decay
    // for time constants of 0.85, 0.40, 0.50 ms (band-pass and low-pass together).
    let rate = 1.0 + 100e-6f32;
    let frame_samples = (seq.frame_us() / SAMPLE_US) as f32;
    let slot_samples = (SLOT_US / SAMPLE_US) as f32;
    let decay = [0.7452f32, 0.5353, 0.6065];
    let gains = [1.5f32, 0.4, 0.8];
    let mut env = [0.0f32; 3];
    let mut beacon_pos = 13_700.0 / SAMPLE_US as f32;
    let mut lcg: u32 = 0x1234_5678;
    let (mut total, mut worst, mut frame, mut worst_frame, mut frames) =
        (0u64, 0u32, 0u32, 0u32, 0u32);
    let mut locked_at = None;
    for k in 0..SAMPLES {
        let slot = (beacon_pos / slot_samples) as usize;
        let mut levels = [0.0f32; 3];
        let mut raw = [0u16; 9];
        for led in 0..3 {
            let target = if seq.is_on(slot, led) {
                gains[led]
            } else {
                0.0
            };
            env[led] = target + (env[led] - target) * decay[led];
            lcg = lcg.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            let noise = ((lcg >> 8) as f32 / (1u32 << 24) as f32 - 0.5) * 0.01;
            levels[led] = 0.02 + env[led] + noise;
            for p in 0..3 {
                raw[p * 3 + led] = (levels[led] / 3.0 / 3.3 * 4095.0) as u16;
            }
        }
        beacon_pos += rate;
        if beacon_pos >= frame_samples {
            beacon_pos -= frame_samples;
        }
        let t0 = systick::now();
        let info = lock.push(core::hint::black_box(&levels));
        let done = avg.push(&raw, &info, u64::from(k) * u64::from(SAMPLE_US));
        core::hint::black_box(done);
        let ticks = elapsed(t0, systick::now());
        total += u64::from(ticks);
        worst = worst.max(ticks);
        frame += ticks;
        if (k + 1) % MAX_POSITIONS as u32 == 0 {
            worst_frame = worst_frame.max(frame);
            frame = 0;
            frames += 1;
        }
        if info.state == LockState::Locked && locked_at.is_none() {
            locked_at = Some(k);
        }
    }
    let mut line = Line::new();
    let state = match lock.state() {
        LockState::Searching => "searching",
        LockState::Tracking => "tracking",
        LockState::Locked => "locked",
    };
    let _ = writeln!(
        line,
        "LOCK {state} samples {SAMPLES} locked_at {} mean_sample_insns {} max_sample_insns {} \
         mean_frame_insns {} max_frame_insns {}",
        locked_at.map_or(-1, |k| k as i64),
        total * u64::from(INSNS_PER_TICK) / u64::from(SAMPLES),
        worst * INSNS_PER_TICK,
        total * u64::from(INSNS_PER_TICK) / u64::from(frames.max(1)),
        worst_frame * INSNS_PER_TICK,
    );
    semihosting::write(out, line.bytes());
    semihosting::exit(if lock.state() == LockState::Locked {
        0
    } else {
        1
    })
}

#[panic_handler]
fn panic(_: &core::panic::PanicInfo<'_>) -> ! {
    semihosting::exit(3)
}
