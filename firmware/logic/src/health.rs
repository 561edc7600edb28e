//! Device-side health: counters for the status frame and the `Health` bits the firmware adds to
//! the estimator's (saturated ADC, missing IMU, I2C errors, overruns, the slot lock). Nothing here can block:
//! a failing IMU is read again at the next period, and after [`IMU_MISSING_AFTER`] failures in a
//! row it is reported missing (and still retried, so a reconnected IMU comes back).

use inlock_core::Health;

/// Consecutive failed IMU reads after which the IMU counts as missing (0.1 s at 100 Hz).
pub const IMU_MISSING_AFTER: u32 = 10;

/// Counters since start, and the flags they imply.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DeviceHealth {
    /// I2C transfers that failed.
    pub i2c_errors: u32,
    /// Optical frames with a channel at full scale.
    pub adc_saturations: u32,
    /// Control-loop overruns (missed IMU periods, dropped slots).
    pub overruns: u32,
    imu_fail_streak: u32,
    imu_ever_ok: bool,
    saturated_now: bool,
    i2c_error_recent: bool,
    overrun_recent: bool,
    slot_locked: bool,
}

impl DeviceHealth {
    /// Fresh counters; the IMU counts as missing until its first good sample.
    pub const fn new() -> Self {
        DeviceHealth {
            i2c_errors: 0,
            adc_saturations: 0,
            overruns: 0,
            imu_fail_streak: IMU_MISSING_AFTER,
            imu_ever_ok: false,
            saturated_now: false,
            i2c_error_recent: false,
            overrun_recent: false,
            slot_locked: false,
        }
    }

    /// Whether the receiver is locked to the beacon's slots now (the optical frames are the
    /// settled means): [`Health::DEVICE_SLOT_LOCKED`] follows it.
    pub fn slot_lock(&mut self, locked: bool) {
        self.slot_locked = locked;
    }

    /// A good IMU sample.
    pub fn imu_ok(&mut self) {
        self.imu_fail_streak = 0;
        self.imu_ever_ok = true;
    }

    /// A failed IMU read; `bus_error` when the transfer itself failed (counted as an I2C error).
    pub fn imu_failed(&mut self, bus_error: bool) {
        self.imu_fail_streak = self.imu_fail_streak.saturating_add(1);
        if bus_error {
            self.i2c_errors = self.i2c_errors.saturating_add(1);
            self.i2c_error_recent = true;
        }
    }

    /// True while the IMU is considered missing.
    pub fn imu_missing(&self) -> bool {
        self.imu_fail_streak >= IMU_MISSING_AFTER
    }

    /// An optical frame was assembled; `saturated` if a channel hit full scale.
    pub fn optical_frame(&mut self, saturated: bool) {
        self.saturated_now = saturated;
        if saturated {
            self.adc_saturations = self.adc_saturations.saturating_add(1);
        }
    }

    /// `n` overruns happened.
    pub fn overran(&mut self, n: u32) {
        if n > 0 {
            self.overruns = self.overruns.saturating_add(n);
            self.overrun_recent = true;
        }
    }

    /// The device-side flags now. The "recent" ones (I2C error, overrun) cover the time since the
    /// previous [`DeviceHealth::report`].
    pub fn flags(&self) -> Health {
        let mut h = Health::default();
        if self.saturated_now {
            h.insert(Health::DEVICE_ADC_SATURATED);
        }
        if self.imu_missing() {
            h.insert(Health::DEVICE_IMU_MISSING);
        }
        if self.i2c_error_recent {
            h.insert(Health::DEVICE_I2C_ERROR);
        }
        if self.overrun_recent {
            h.insert(Health::DEVICE_OVERRUN);
        }
        if self.slot_locked {
            h.insert(Health::DEVICE_SLOT_LOCKED);
        }
        h
    }

    /// The flags for a status report; clears the "recent" ones.
    pub fn report(&mut self) -> Health {
        let h = self.flags();
        self.i2c_error_recent = false;
        self.overrun_recent = false;
        h
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn imu_missing_until_first_sample_then_after_a_streak() {
        let mut h = DeviceHealth::new();
        assert!(h.flags().contains(Health::DEVICE_IMU_MISSING));
        h.imu_ok();
        assert!(!h.flags().contains(Health::DEVICE_IMU_MISSING));
        for _ in 0..IMU_MISSING_AFTER - 1 {
            h.imu_failed(true);
        }
        assert!(!h.imu_missing(), "one short of the streak");
        h.imu_failed(false);
        assert!(h.imu_missing());
        assert_eq!(h.i2c_errors, IMU_MISSING_AFTER - 1);
        h.imu_ok();
        assert!(!h.imu_missing(), "a reconnected IMU comes back");
    }

    #[test]
    fn recent_flags_clear_on_report_counters_do_not() {
        let mut h = DeviceHealth::new();
        h.imu_ok();
        h.imu_failed(true);
        h.overran(2);
        h.optical_frame(true);
        let f = h.report();
        assert!(f.contains(
            Health::DEVICE_I2C_ERROR | Health::DEVICE_OVERRUN | Health::DEVICE_ADC_SATURATED
        ));
        let f = h.report();
        assert!(!f.contains(Health::DEVICE_I2C_ERROR));
        assert!(!f.contains(Health::DEVICE_OVERRUN));
        assert!(
            f.contains(Health::DEVICE_ADC_SATURATED),
            "saturation follows the last frame"
        );
        h.optical_frame(false);
        assert!(!h.flags().contains(Health::DEVICE_ADC_SATURATED));
        assert_eq!((h.i2c_errors, h.overruns, h.adc_saturations), (1, 2, 1));
    }

    #[test]
    fn the_slot_lock_bit_follows_the_lock_not_the_reports() {
        let mut h = DeviceHealth::new();
        assert!(
            !h.flags().contains(Health::DEVICE_SLOT_LOCKED),
            "free-running at start"
        );
        h.slot_lock(true);
        assert!(h.report().contains(Health::DEVICE_SLOT_LOCKED));
        assert!(
            h.flags().contains(Health::DEVICE_SLOT_LOCKED),
            "a report does not clear it"
        );
        h.slot_lock(false);
        assert!(!h.flags().contains(Health::DEVICE_SLOT_LOCKED));
    }
}
