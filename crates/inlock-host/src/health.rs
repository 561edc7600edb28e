//! Names of the `inlock_core::Health` bits, for what the host prints (`inlock info`).

use inlock_core::Health;

/// Every defined bit with its name, in bit order.
pub const NAMES: [(Health, &str); 17] = [
    (Health::INITIALISED, "initialised"),
    (Health::COASTING, "coasting"),
    (Health::REJECT_NON_FINITE, "non-finite"),
    (Health::REJECT_NON_POSITIVE, "occluded"),
    (Health::REJECT_SATURATED, "saturated"),
    (Health::REJECT_GATE, "gated"),
    (Health::REJECT_DEGENERATE, "degenerate"),
    (Health::TIME_BACKWARDS, "time backwards"),
    (Health::TIME_GAP, "time gap"),
    (Health::IMU_REJECTED, "IMU rejected"),
    (Health::NO_IMU, "no IMU"),
    (Health::MODEL_INADEQUATE, "model inadequate"),
    (Health::DEVICE_ADC_SATURATED, "device ADC saturated"),
    (Health::DEVICE_IMU_MISSING, "device IMU missing"),
    (Health::DEVICE_I2C_ERROR, "device I2C error"),
    (Health::DEVICE_OVERRUN, "device overrun"),
    (Health::DEVICE_SLOT_LOCKED, "slot locked"),
];

/// The bits the firmware adds to the estimator's (`DEVICE_*`): a host re-running the estimator
/// on the recorded inputs cannot reproduce them.
pub const DEVICE_SIDE: u32 = Health::DEVICE_ADC_SATURATED.0
    | Health::DEVICE_IMU_MISSING.0
    | Health::DEVICE_I2C_ERROR.0
    | Health::DEVICE_OVERRUN.0
    | Health::DEVICE_SLOT_LOCKED.0;

/// The name of bit `k` (0..32): its [`NAMES`] entry, or `bit k` for a bit this build does not
/// know (a newer device's).
pub fn bit_name(k: u32) -> String {
    NAMES
        .iter()
        .find(|(h, _)| h.0 == 1 << k)
        .map_or_else(|| format!("bit {k}"), |(_, n)| (*n).to_string())
}

/// The names of the bits set in `bits`, lowest bit first.
pub fn names(bits: u32) -> Vec<String> {
    (0..32)
        .filter(|k| bits & (1 << k) != 0)
        .map(bit_name)
        .collect()
}

/// How many of `all` have each bit set: `(name, count)` for the bits seen, lowest bit first.
pub fn counts(all: impl IntoIterator<Item = u32>) -> Vec<(String, usize)> {
    let mut n = [0usize; 32];
    for bits in all {
        for (k, c) in n.iter_mut().enumerate() {
            *c += usize::from(bits & (1 << k) != 0);
        }
    }
    (0..32u32)
        .zip(n)
        .filter(|(_, c)| *c > 0)
        .map(|(k, c)| (bit_name(k), c))
        .collect()
}

/// `name count, name count, ...` of [`counts`], or `none` when no bit was set.
pub fn format_counts(counts: &[(String, usize)]) -> String {
    if counts.is_empty() {
        return "none".to_string();
    }
    counts
        .iter()
        .map(|(name, c)| format!("{name} {c}"))
        .collect::<Vec<_>>()
        .join(", ")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_name_is_one_distinct_bit_in_bit_order() {
        for w in NAMES.windows(2) {
            assert!(w[0].0.0 < w[1].0.0, "{} before {}", w[0].1, w[1].1);
        }
        for (h, name) in NAMES {
            assert_eq!(h.0.count_ones(), 1, "{name}");
            assert_eq!(bit_name(h.0.trailing_zeros()), name);
        }
        let mut names: Vec<&str> = NAMES.iter().map(|(_, n)| *n).collect();
        names.sort_unstable();
        names.dedup();
        assert_eq!(names.len(), NAMES.len(), "names are distinct");
    }

    #[test]
    fn device_side_bits_are_the_device_names() {
        for (h, name) in NAMES {
            let device = h.0 & DEVICE_SIDE != 0;
            assert_eq!(
                device,
                name.starts_with("device ") || h == Health::DEVICE_SLOT_LOCKED,
                "{name}"
            );
        }
    }

    #[test]
    fn the_slot_lock_and_unknown_bits_are_named() {
        let bits = (Health::INITIALISED | Health::DEVICE_SLOT_LOCKED).0 | 1 << 27;
        assert_eq!(names(bits), ["initialised", "slot locked", "bit 27"]);
        assert!(names(0).is_empty());
    }

    #[test]
    fn counts_follow_the_bits_over_many_words() {
        let locked = Health::DEVICE_SLOT_LOCKED.0;
        let c = counts([locked | 1, locked, 0, Health::COASTING.0]);
        assert_eq!(
            c,
            [
                ("initialised".to_string(), 1),
                ("coasting".to_string(), 1),
                ("slot locked".to_string(), 2)
            ]
        );
        assert_eq!(
            format_counts(&c),
            "initialised 1, coasting 1, slot locked 2"
        );
        assert_eq!(format_counts(&counts([0, 0])), "none");
    }
}
