//! The receiver's slot lock on QEMU's `mps2-an386` (Cortex-M4, the Teensy's target and release
//! profile), split as the receiver runs it (firmware/teensy main.rs) and timed per part with
//! SysTick, on a three-LED beacon's nine channels synthesised on the chip (first-order
//! envelopes, 100 ppm clock error, a little deterministic noise):
//!
//! - **the sample interrupt** (PIT0, every 250 µs): the waiting correction taken, the
//!   free-running slot envelope (`app::SlotSampler`), the lock's fold and settled means
//!   (`lock_sampler::LockSampler::on_sample`) and, at a frame's end, the frame handed to the
//!   main loop (`export`, a copy of the folded frame). Its worst case must fit the sample tick
//!   (72 MHz / 4 kHz = 18,000 cycles) together with the ADC's nine back-to-back conversions,
//!   which the interrupt busy-waits for (`adc_timing::RUN`; not run here: QEMU has no ADC);
//! - **the main loop's frame-end step** (`lock_sampler::run_lock_step`: the search's or the
//!   tracked frame's correlation, once per 60 ms frame).
//!
//! Prints one line to the semihosting console:
//!
//! ```text
//! LOCK <state> samples <n> locked_at <sample> isr_mean_insns <a> isr_max_insns <b>
//!      isr_max_without_export_insns <b'> adc_cycles <c> tick_cycles 18000
//!      isr_margin_cycles <d> isr_fits_to_cpi <e> main_steps <k> main_mean_insns <f>
//!      main_max_insns <g>
//! ```
//!
//! **Replay.** When QEMU's working directory holds [`REPLAY_FILE`] (recorded samples, written
//! by `inlock-mcu-bench --lock-replay` from a recording's `/inlock/adc_samples`), the harness
//! runs the same split path on those samples instead and writes
//!
//! ```text
//! LOCK_REPLAY <state> samples <n> settled <k> digest <16 hex digits>
//! ```
//!
//! into `mcu-bench-output.txt` (as the estimator harness does): the fingerprint of every settled
//! slot (`inlock_fw_logic::settled_digest`), which the host computes from the same samples with
//! the same code (`lock_sampler::replay_sample`): equal digests are the lock's bit-identity.
//!
//! `isr_max_without_export_insns` is the worst sample that ends no frame (the fold alone, and a
//! slot's close). `isr_margin_cycles` is `tick_cycles − adc_cycles − isr_max_insns`: the margin if every
//! instruction took one cycle; `isr_fits_to_cpi` is the cycles per instruction up to which the
//! worst interrupt still fits (flash wait states and soft-float calls make the M4 take more
//! than one cycle for some instructions). Instructions are SysTick ticks × 40 under
//! `-icount shift=0` (src/systick.rs). Run by `cargo xtask mcu-bench --lock`; exits 1 if the
//! lock did not hold, 4 if the worst interrupt does not fit the tick even at one cycle per
//! instruction.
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
use inlock_fw_logic::adc_timing;
use inlock_fw_logic::app::{SAMPLE_RATE_HZ, SlotSampler};
use inlock_fw_logic::beacon::SLOT_US;
use inlock_fw_logic::handoff::Handoff;
use inlock_fw_logic::lock_sampler::{
    LockMail, LockSampler, replay_sample, run_lock_step, sequence, take_correction,
};
use inlock_fw_logic::pins::{ANALOG_THREE_LEDS, THREE_LED_CHANNELS};
use inlock_fw_logic::settled_digest::SettledDigest;
use inlock_fw_logic::slot_lock::{Correction, LockFrame, LockLoop, LockState, SAMPLE_US};
use line::Line;
use systick::elapsed;

/// Instructions per SysTick tick under `-icount shift=0` (1 ns per instruction, 25 MHz SysTick).
const INSNS_PER_TICK: u32 = 40;
/// Samples run: 10 s at 4 kHz.
const SAMPLES: u32 = 40_000;
/// Core clock of the Teensy 3.2, Hz.
const CORE_HZ: u32 = 72_000_000;
/// Core cycles per sample tick.
const TICK_CYCLES: u32 = CORE_HZ / SAMPLE_RATE_HZ;

/// Recorded samples to replay: `INLS`, sample count (u32), first sample's time (u64, µs),
/// period (u32, µs), the beacon's LEDs (u32), then per sample the nine channels' counts (u16)
/// in `pins::ANALOG_THREE_LEDS` order, all little-endian.
const REPLAY_FILE: &core::ffi::CStr = c"lock_samples.bin";
/// Magic of [`REPLAY_FILE`].
const REPLAY_MAGIC: [u8; 4] = *b"INLS";

/// The mailboxes between the two parts, as in firmware/teensy main.rs.
static LOCK_FRAME: Handoff<LockFrame> = Handoff::new(LockFrame::new());
static LOCK_CORRECTION: Handoff<Correction> = Handoff::new(Correction::None);

#[cortex_m_rt::entry]
fn main() -> ! {
    let Some(out) = semihosting::open(c":tt", 4) else {
        semihosting::exit(2)
    };
    let Some(mut cp) = cortex_m::Peripherals::take() else {
        semihosting::exit(2)
    };
    let (Some((mut frames_tx, mut frames_rx)), Some((mut corr_tx, mut corr_rx))) =
        (LOCK_FRAME.split(), LOCK_CORRECTION.split())
    else {
        semihosting::exit(2)
    };
    systick::start(&mut cp.SYST);
    if let Some(h) = semihosting::open(REPLAY_FILE, 1) {
        // Its line goes to the estimator harness's output file, which the host tool reads.
        let Some(file_out) = semihosting::open(c"mcu-bench-output.txt", 5) else {
            semihosting::exit(2)
        };
        replay(
            h,
            file_out,
            (&mut frames_tx, &mut frames_rx),
            (&mut corr_tx, &mut corr_rx),
        )
    }

    let seq = sequence(3);
    let mut free = SlotSampler::<THREE_LED_CHANNELS>::new();
    let mut sampler = LockSampler::with_pins(3, &ANALOG_THREE_LEDS);
    let mut ctl = LockLoop::new(seq, inlock_fw_logic::lock_sampler::MIN_CONTRAST_V);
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
    let (mut isr_total, mut isr_worst, mut isr_worst_plain) = (0u64, 0u32, 0u32);
    let (mut main_total, mut main_worst, mut main_steps) = (0u64, 0u32, 0u32);
    let mut locked_at = None;
    for k in 0..SAMPLES {
        let slot = (beacon_pos / slot_samples) as usize;
        let mut raw = [0u16; THREE_LED_CHANNELS];
        for led in 0..3 {
            let target = if seq.is_on(slot, led) {
                gains[led]
            } else {
                0.0
            };
            env[led] = target + (env[led] - target) * decay[led];
            for (ch, pin) in ANALOG_THREE_LEDS.iter().enumerate() {
                if pin.led == led {
                    lcg = lcg.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                    let noise = ((lcg >> 8) as f32 / (1u32 << 24) as f32 - 0.5) * 0.003;
                    let v = 0.02 + env[led] / 3.0 + noise;
                    raw[ch] = (v / 3.3 * 4095.0).clamp(0.0, 4095.0) as u16;
                }
            }
        }
        beacon_pos += rate;
        if beacon_pos >= frame_samples {
            beacon_pos -= frame_samples;
        }
        let raw = core::hint::black_box(raw);
        let now_us = u64::from(k) * u64::from(SAMPLE_US);

        // The sample interrupt.
        let t0 = systick::now();
        let slot_done = free.on_sample(raw, now_us);
        take_correction(&mut sampler, &mut corr_rx);
        let o = sampler.on_sample(&raw, now_us);
        if o.frame_due {
            sampler.export(&mut frames_tx);
        }
        let status = sampler.status();
        let ticks = elapsed(t0, systick::now());
        core::hint::black_box((slot_done, o.settled, status));
        isr_total += u64::from(ticks);
        isr_worst = isr_worst.max(ticks);
        if !o.frame_due {
            isr_worst_plain = isr_worst_plain.max(ticks);
        }

        // The main loop, when a frame waits.
        let t0 = systick::now();
        let stepped = run_lock_step(&mut ctl, &mut frames_rx, &mut corr_tx);
        let ticks = elapsed(t0, systick::now());
        if stepped {
            main_total += u64::from(ticks);
            main_worst = main_worst.max(ticks);
            main_steps += 1;
        }

        if status.state == LockState::Locked && locked_at.is_none() {
            locked_at = Some(k);
        }
    }
    let state = sampler.lock().state();
    let isr_max = isr_worst * INSNS_PER_TICK;
    // The conversions PIT0 busy-waits for, in core cycles.
    let adc_cycles = (u64::from(adc_timing::RUN.conversion_ns())
        * THREE_LED_CHANNELS as u64
        * u64::from(CORE_HZ))
    .div_ceil(1_000_000_000) as u32;
    let margin = i64::from(TICK_CYCLES) - i64::from(adc_cycles) - i64::from(isr_max);
    // (tick − ADC) / worst, in hundredths.
    let cpi_x100 =
        u64::from(TICK_CYCLES.saturating_sub(adc_cycles)) * 100 / u64::from(isr_max.max(1));
    let mut line = Line::new();
    let name = match state {
        LockState::Searching => "searching",
        LockState::Tracking => "tracking",
        LockState::Locked => "locked",
    };
    let _ = writeln!(
        line,
        "LOCK {name} samples {SAMPLES} locked_at {} isr_mean_insns {} isr_max_insns {isr_max} \
         isr_max_without_export_insns {} adc_cycles {adc_cycles} tick_cycles {TICK_CYCLES} isr_margin_cycles {margin} \
         isr_fits_to_cpi {}.{:02} main_steps {main_steps} main_mean_insns {} main_max_insns {}",
        locked_at.map_or(-1, |k| k as i64),
        isr_total * u64::from(INSNS_PER_TICK) / u64::from(SAMPLES),
        isr_worst_plain * INSNS_PER_TICK,
        cpi_x100 / 100,
        cpi_x100 % 100,
        main_total * u64::from(INSNS_PER_TICK) / u64::from(main_steps.max(1)),
        main_worst * INSNS_PER_TICK,
    );
    semihosting::write(out, line.bytes());
    semihosting::exit(if state != LockState::Locked {
        1
    } else if margin < 0 {
        4
    } else {
        0
    })
}

/// Runs the lock's split path on the recorded samples of `file` and prints their fingerprint.
fn replay(
    file: u32,
    out: u32,
    frames: (
        &mut inlock_fw_logic::handoff::Sender<LockFrame>,
        &mut inlock_fw_logic::handoff::Receiver<LockFrame>,
    ),
    corr: (
        &mut inlock_fw_logic::handoff::Sender<Correction>,
        &mut inlock_fw_logic::handoff::Receiver<Correction>,
    ),
) -> ! {
    let mut head = [0u8; 24];
    if semihosting::read(file, &mut head) != head.len() || head[..4] != REPLAY_MAGIC {
        semihosting::exit(5)
    }
    let samples = u32::from_le_bytes([head[4], head[5], head[6], head[7]]);
    let t0_us = u64::from_le_bytes(core::array::from_fn(|i| head[8 + i]));
    let period_us = u32::from_le_bytes([head[16], head[17], head[18], head[19]]);
    let leds = head[20];
    if !(1..=3).contains(&leds) {
        semihosting::exit(5)
    }
    let mut sampler = LockSampler::with_pins(leds, &ANALOG_THREE_LEDS);
    let mut ctl = LockLoop::new(
        sequence(leds),
        inlock_fw_logic::lock_sampler::MIN_CONTRAST_V,
    );
    let mut digest = SettledDigest::new();
    const BYTES: usize = 2 * THREE_LED_CHANNELS;
    let mut buf = [0u8; 60 * BYTES];
    let mut k = 0u32;
    while k < samples {
        let want = ((samples - k) as usize).min(60) * BYTES;
        if semihosting::read(file, &mut buf[..want]) != want {
            semihosting::exit(5)
        }
        for chunk in buf[..want].chunks_exact(BYTES) {
            let raw: [u16; THREE_LED_CHANNELS] =
                core::array::from_fn(|c| u16::from_le_bytes([chunk[2 * c], chunk[2 * c + 1]]));
            let now_us = t0_us + u64::from(k) * u64::from(period_us);
            let mut mail = LockMail {
                frames_tx: &mut *frames.0,
                frames_rx: &mut *frames.1,
                corrections_tx: &mut *corr.0,
                corrections_rx: &mut *corr.1,
            };
            let (o, _) = replay_sample(&mut sampler, &mut ctl, &mut mail, &raw, now_us);
            if let Some(s) = &o.settled {
                digest.push(s);
            }
            k += 1;
        }
    }
    let state = match sampler.lock().state() {
        LockState::Searching => "searching",
        LockState::Tracking => "tracking",
        LockState::Locked => "locked",
    };
    let mut line = Line::new();
    let _ = writeln!(
        line,
        "LOCK_REPLAY {state} samples {samples} settled {} digest {:016x}",
        digest.slots(),
        digest.hash()
    );
    semihosting::write(out, line.bytes());
    semihosting::exit(0)
}

#[panic_handler]
fn panic(_: &core::panic::PanicInfo<'_>) -> ! {
    semihosting::exit(3)
}
