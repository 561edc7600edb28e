//! A fingerprint of a run of settled slots, so that the slot lock replayed on the Cortex-M4
//! (under QEMU) and on the host compare in one number: FNV-1a (64 bit) over each slot's sequence
//! slot, the bits of its mean counts, its sample count and its time, in order.

use crate::settled::SettledSlot;

const OFFSET: u64 = 0xcbf2_9ce4_8422_2325;
const PRIME: u64 = 0x0000_0100_0000_01b3;

/// The running fingerprint.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SettledDigest {
    hash: u64,
    slots: u32,
}

impl Default for SettledDigest {
    fn default() -> Self {
        Self::new()
    }
}

impl SettledDigest {
    /// No slot yet.
    pub const fn new() -> SettledDigest {
        SettledDigest {
            hash: OFFSET,
            slots: 0,
        }
    }

    fn bytes(&mut self, b: &[u8]) {
        for &x in b {
            self.hash = (self.hash ^ u64::from(x)).wrapping_mul(PRIME);
        }
    }

    /// Adds one settled slot.
    pub fn push<const N: usize>(&mut self, s: &SettledSlot<N>) {
        self.bytes(&(s.slot as u32).to_le_bytes());
        for m in &s.mean_counts {
            self.bytes(&m.to_bits().to_le_bytes());
        }
        self.bytes(&s.samples.to_le_bytes());
        self.bytes(&s.mid_us.to_le_bytes());
        self.slots += 1;
    }

    /// The fingerprint so far.
    pub fn hash(&self) -> u64 {
        self.hash
    }

    /// Slots added.
    pub fn slots(&self) -> u32 {
        self.slots
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn slot(mean: f32) -> SettledSlot<2> {
        SettledSlot {
            slot: 1,
            mean_counts: [mean, 12.5],
            samples: 44,
            mid_us: 1_234_567,
        }
    }

    #[test]
    fn equal_runs_agree_and_one_bit_of_one_mean_tells_them_apart() {
        let (mut a, mut b, mut c) = (
            SettledDigest::new(),
            SettledDigest::new(),
            SettledDigest::new(),
        );
        for d in [&mut a, &mut b] {
            d.push(&slot(1000.25));
            d.push(&slot(7.0));
        }
        c.push(&slot(f32::from_bits(1000.25f32.to_bits() + 1)));
        c.push(&slot(7.0));
        assert_eq!(a, b);
        assert_eq!(a.slots(), 2);
        assert_ne!(a.hash(), c.hash());
        assert_ne!(a.hash(), SettledDigest::new().hash());
    }
}
