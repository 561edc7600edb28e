//! The optional raw-sample channel: the receiver's ADC counts at its sample rate, so that the
//! slot lock can be replayed from a recording (on the host or on the Cortex-M4 under QEMU) and
//! checked against the frames the recording holds.
//!
//! One message is a block of consecutive samples of every channel, little-endian:
//!
//! | bytes | field |
//! |---|---|
//! | 8 | `t0_us`: device time of the block's first sample, µs |
//! | 4 | `period_us`: sample period, µs |
//! | 1 | `channels`: channels per sample, `1..=MAX_CHANNELS` |
//! | 2 | `samples`: samples in the block |
//! | 2 × channels × samples | the counts, sample-major |
//!
//! Channel `c` is photodiode `c / 3` and LED `c % 3` (the three-LED board's nine channels).

/// Most channels a sample carries (three photodiodes × three LEDs).
pub const MAX_CHANNELS: usize = 9;
/// Header bytes before the counts.
const HEADER: usize = 8 + 4 + 1 + 2;

/// A block of consecutive raw ADC samples.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct AdcSamples {
    /// Device time of the first sample, µs.
    pub t0_us: u64,
    /// Sample period, µs.
    pub period_us: u32,
    /// Channels per sample.
    pub channels: u8,
    /// Counts, sample-major (`channels` per sample).
    pub counts: Vec<u16>,
}

/// Why a block does not decode.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum AdcSamplesError {
    /// Shorter than its header.
    #[error("{0} bytes, shorter than the {HEADER}-byte header")]
    Short(usize),
    /// A channel count of 0 or beyond [`MAX_CHANNELS`].
    #[error("{0} channels (1 to {MAX_CHANNELS})")]
    Channels(u8),
    /// A zero sample period.
    #[error("sample period 0 µs")]
    Period,
    /// The counts do not match the header's size.
    #[error("{found} bytes of counts, the header says {expected}")]
    Length {
        /// Bytes after the header.
        found: usize,
        /// `2 × channels × samples`.
        expected: usize,
    },
}

impl AdcSamples {
    /// Samples in the block.
    pub fn samples(&self) -> usize {
        self.counts.len() / usize::from(self.channels.max(1))
    }

    /// Device time of sample `k` of the block, µs.
    pub fn t_us(&self, k: usize) -> u64 {
        self.t0_us + k as u64 * u64::from(self.period_us)
    }

    /// Sample `k`'s counts.
    pub fn sample(&self, k: usize) -> &[u16] {
        let c = usize::from(self.channels);
        &self.counts[k * c..(k + 1) * c]
    }

    /// The message bytes (see the module documentation).
    pub fn encode(&self) -> Vec<u8> {
        let mut b = Vec::with_capacity(HEADER + 2 * self.counts.len());
        b.extend_from_slice(&self.t0_us.to_le_bytes());
        b.extend_from_slice(&self.period_us.to_le_bytes());
        b.push(self.channels);
        b.extend_from_slice(&(self.samples() as u16).to_le_bytes());
        for c in &self.counts {
            b.extend_from_slice(&c.to_le_bytes());
        }
        b
    }

    /// Decodes a message, checking its header against its length.
    pub fn decode(b: &[u8]) -> Result<AdcSamples, AdcSamplesError> {
        if b.len() < HEADER {
            return Err(AdcSamplesError::Short(b.len()));
        }
        let t0_us = u64::from_le_bytes(b[0..8].try_into().expect("8 bytes"));
        let period_us = u32::from_le_bytes(b[8..12].try_into().expect("4 bytes"));
        let channels = b[12];
        let samples = usize::from(u16::from_le_bytes([b[13], b[14]]));
        if channels == 0 || usize::from(channels) > MAX_CHANNELS {
            return Err(AdcSamplesError::Channels(channels));
        }
        if period_us == 0 {
            return Err(AdcSamplesError::Period);
        }
        let expected = 2 * usize::from(channels) * samples;
        let body = &b[HEADER..];
        if body.len() != expected {
            return Err(AdcSamplesError::Length {
                found: body.len(),
                expected,
            });
        }
        Ok(AdcSamples {
            t0_us,
            period_us,
            channels,
            counts: body
                .chunks_exact(2)
                .map(|p| u16::from_le_bytes([p[0], p[1]]))
                .collect(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn block() -> AdcSamples {
        AdcSamples {
            t0_us: 1_000_250,
            period_us: 250,
            channels: 9,
            counts: (0..27).map(|i| 4095 - i * 100).collect(),
        }
    }

    #[test]
    fn round_trips_with_its_documented_layout() {
        let b = block();
        let bytes = b.encode();
        assert_eq!(bytes.len(), HEADER + 2 * 27);
        assert_eq!(&bytes[..8], &1_000_250u64.to_le_bytes());
        assert_eq!(&bytes[8..12], &250u32.to_le_bytes());
        assert_eq!(bytes[12], 9);
        assert_eq!(&bytes[13..15], &3u16.to_le_bytes());
        assert_eq!(&bytes[15..17], &4095u16.to_le_bytes());
        let back = AdcSamples::decode(&bytes).unwrap();
        assert_eq!(back, b);
        assert_eq!(back.samples(), 3);
        assert_eq!(back.t_us(2), 1_000_750);
        assert_eq!(back.sample(1)[0], 4095 - 900);
    }

    #[test]
    fn malformed_blocks_are_refused_with_the_cause() {
        let bytes = block().encode();
        assert_eq!(
            AdcSamples::decode(&bytes[..10]),
            Err(AdcSamplesError::Short(10))
        );
        assert_eq!(
            AdcSamples::decode(&bytes[..bytes.len() - 1]),
            Err(AdcSamplesError::Length {
                found: 53,
                expected: 54
            })
        );
        let mut c = bytes.clone();
        c[12] = 10;
        assert_eq!(AdcSamples::decode(&c), Err(AdcSamplesError::Channels(10)));
        let mut p = bytes;
        p[8..12].copy_from_slice(&0u32.to_le_bytes());
        assert_eq!(AdcSamples::decode(&p), Err(AdcSamplesError::Period));
    }
}
