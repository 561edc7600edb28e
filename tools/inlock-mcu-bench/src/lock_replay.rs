//! The slot lock replayed on a recording's raw samples (`/inlock/adc_samples`, written by the
//! twin with `receiver.record_samples`), on QEMU's Cortex-M4 and on this machine with the same
//! code (`inlock_fw_logic::lock_sampler::replay_sample`), compared by the fingerprint of every
//! settled slot (`inlock_fw_logic::settled_digest`).

use anyhow::{Context, Result, bail, ensure};
use inlock_fw_logic::handoff::Handoff;
use inlock_fw_logic::lock_sampler::{
    LockMail, LockSampler, MIN_CONTRAST_V, replay_sample, sequence,
};
use inlock_fw_logic::pins::{ANALOG_THREE_LEDS, THREE_LED_CHANNELS};
use inlock_fw_logic::settled_digest::SettledDigest;
use inlock_fw_logic::slot_lock::{Correction, LockFrame, LockLoop, LockState};
use inlock_host::recording::AdcSamples;

/// The file the harness reads in QEMU's working directory (`firmware/qemu-bench/src/lock.rs`).
pub const REPLAY_FILE: &str = "lock_samples.bin";
/// Its magic.
const MAGIC: [u8; 4] = *b"INLS";

/// What a replay ends with.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Replayed {
    /// The lock's state after the last sample.
    pub state: String,
    /// Samples replayed.
    pub samples: u32,
    /// Settled slots.
    pub settled: u32,
    /// Their fingerprint.
    pub digest: u64,
}

/// The recorded samples as one run, each sample's channels in the board's pin order
/// (`pins::ANALOG_THREE_LEDS`); refuses gaps, a changing period and blocks of another width.
fn samples(blocks: &[AdcSamples]) -> Result<(u64, u32, Vec<[u16; THREE_LED_CHANNELS]>)> {
    let Some(first) = blocks.first() else {
        bail!("the recording has no raw samples (record it with receiver.record_samples=true)");
    };
    let mut out = Vec::new();
    let mut next_us = first.t0_us;
    for b in blocks {
        ensure!(
            usize::from(b.channels) == THREE_LED_CHANNELS,
            "sample block at {} µs: {} channels, the lock samples {THREE_LED_CHANNELS}",
            b.t0_us,
            b.channels
        );
        ensure!(
            b.period_us == first.period_us && b.t0_us == next_us,
            "sample block at {} µs does not continue the run (expected {} µs, period {} µs)",
            b.t0_us,
            next_us,
            first.period_us
        );
        for k in 0..b.samples() {
            let c = b.sample(k);
            out.push(core::array::from_fn(|ch| {
                let pin = ANALOG_THREE_LEDS[ch];
                c[pin.pd * 3 + pin.led]
            }));
        }
        next_us = b.t_us(b.samples());
    }
    Ok((first.t0_us, first.period_us, out))
}

/// The harness's input file for `blocks` of a beacon with `leds` LEDs (layout in
/// `firmware/qemu-bench/src/lock.rs`).
pub fn replay_file(blocks: &[AdcSamples], leds: u8) -> Result<Vec<u8>> {
    let (t0_us, period_us, s) = samples(blocks)?;
    let n = u32::try_from(s.len()).context("too many samples")?;
    let mut b = Vec::with_capacity(24 + s.len() * 2 * THREE_LED_CHANNELS);
    b.extend_from_slice(&MAGIC);
    b.extend_from_slice(&n.to_le_bytes());
    b.extend_from_slice(&t0_us.to_le_bytes());
    b.extend_from_slice(&period_us.to_le_bytes());
    b.extend_from_slice(&u32::from(leds).to_le_bytes());
    for raw in &s {
        for c in raw {
            b.extend_from_slice(&c.to_le_bytes());
        }
    }
    Ok(b)
}

fn state_name(s: LockState) -> &'static str {
    match s {
        LockState::Searching => "searching",
        LockState::Tracking => "tracking",
        LockState::Locked => "locked",
    }
}

/// The same replay on this machine, for a beacon with `leds` LEDs.
pub fn host_replay(blocks: &[AdcSamples], leds: u8) -> Result<Replayed> {
    let (t0_us, period_us, s) = samples(blocks)?;
    // `Handoff::split` wants a 'static mailbox (on the device they are statics).
    let frames: &'static Handoff<LockFrame> = Box::leak(Box::new(Handoff::new(LockFrame::new())));
    let corr: &'static Handoff<Correction> = Box::leak(Box::new(Handoff::new(Correction::None)));
    let (Some((mut frames_tx, mut frames_rx)), Some((mut corr_tx, mut corr_rx))) =
        (frames.split(), corr.split())
    else {
        bail!("mailboxes already split");
    };
    let mut mail = LockMail {
        frames_tx: &mut frames_tx,
        frames_rx: &mut frames_rx,
        corrections_tx: &mut corr_tx,
        corrections_rx: &mut corr_rx,
    };
    let mut sampler = LockSampler::with_pins(leds, &ANALOG_THREE_LEDS);
    let mut ctl = LockLoop::new(sequence(leds), MIN_CONTRAST_V);
    let mut digest = SettledDigest::new();
    for (k, raw) in s.iter().enumerate() {
        let now_us = t0_us + k as u64 * u64::from(period_us);
        let (o, _) = replay_sample(&mut sampler, &mut ctl, &mut mail, raw, now_us);
        if let Some(slot) = &o.settled {
            digest.push(slot);
        }
    }
    Ok(Replayed {
        state: state_name(sampler.lock().state()).to_string(),
        samples: s.len() as u32,
        settled: digest.slots(),
        digest: digest.hash(),
    })
}

/// Reads the harness's `LOCK_REPLAY` line.
pub fn parse_line(out: &str) -> Result<Replayed> {
    let Some(line) = out.lines().find(|l| l.starts_with("LOCK_REPLAY ")) else {
        bail!("the harness printed no LOCK_REPLAY line:\n{out}");
    };
    let w: Vec<&str> = line.split_whitespace().collect();
    ensure!(
        w.len() == 8 && w[2] == "samples" && w[4] == "settled" && w[6] == "digest",
        "malformed line: {line}"
    );
    Ok(Replayed {
        state: w[1].to_string(),
        samples: w[3].parse().context("samples")?,
        settled: w[5].parse().context("settled")?,
        digest: u64::from_str_radix(w[7], 16).context("digest")?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn blocks() -> Vec<AdcSamples> {
        (0..4u64)
            .map(|b| AdcSamples {
                t0_us: 1_000 + b * 60 * 250,
                period_us: 250,
                channels: 9,
                counts: (0..60 * 9).map(|i| (i * 7 % 4096) as u16).collect(),
            })
            .collect()
    }

    #[test]
    fn the_file_carries_every_sample_in_pin_order() {
        let b = blocks();
        let f = replay_file(&b, 2).unwrap();
        assert_eq!(&f[..4], b"INLS");
        assert_eq!(u32::from_le_bytes(f[4..8].try_into().unwrap()), 240);
        assert_eq!(u64::from_le_bytes(f[8..16].try_into().unwrap()), 1_000);
        assert_eq!(u32::from_le_bytes(f[20..24].try_into().unwrap()), 2);
        assert_eq!(f.len(), 24 + 240 * 18);
        // Channel 0 of the file is pin 0's photodiode and LED.
        let pin = ANALOG_THREE_LEDS[0];
        let first = u16::from_le_bytes([f[24], f[25]]);
        assert_eq!(first, b[0].sample(0)[pin.pd * 3 + pin.led]);
    }

    #[test]
    fn gaps_and_missing_samples_are_refused() {
        let mut b = blocks();
        b[2].t0_us += 250;
        let e = replay_file(&b, 2).unwrap_err().to_string();
        assert!(e.contains("does not continue"), "{e}");
        let e = replay_file(&[], 2).unwrap_err().to_string();
        assert!(e.contains("record_samples"), "{e}");
    }

    #[test]
    fn the_harness_line_parses_and_a_bad_one_is_refused() {
        let r = parse_line(
            "CAL x\nLOCK_REPLAY locked samples 16000 settled 801 digest 00ff00ff00ff00ff\n",
        )
        .unwrap();
        assert_eq!(r.state, "locked");
        assert_eq!(
            (r.samples, r.settled, r.digest),
            (16_000, 801, 0x00ff_00ff_00ff_00ff)
        );
        assert!(parse_line("LOCK_REPLAY locked samples x").is_err());
        assert!(parse_line("nothing").is_err());
    }
}
