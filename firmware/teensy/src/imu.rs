//! The BNO055 through the `bno055` crate: raw accelerometer and gyroscope (ACC_GYRO mode, no
//! on-chip fusion), read every 10 ms by the application. The chip's axes are taken as the body
//! axes (x forward, y left, z up: mount the breakout accordingly, or remap here).

use bno055::{BNO055OperationMode, Bno055};
use inlock_core::ImuSample;
use inlock_fw_logic::hw::ImuError;

use crate::i2c::I2c;
use crate::pit::Delay;

/// The IMU, or the bus it should be on while it is missing.
pub struct Imu {
    dev: Bno055<I2c>,
    delay: Delay,
    ready: bool,
    /// Polls since the IMU was last found missing (re-probing is rate-limited).
    since_probe: u32,
}

/// Missing-IMU reads between two probes (1 s at 100 Hz): a probe costs a 19 ms mode switch.
const REPROBE_EVERY: u32 = 100;

impl Imu {
    /// Resets and configures the BNO055 (650 ms, watchdog fed); a missing chip is not an error
    /// here, reads report it.
    pub fn new(i2c: I2c, delay: Delay) -> Self {
        let mut imu = Imu {
            dev: Bno055::new(i2c),
            delay,
            ready: false,
            since_probe: 0,
        };
        imu.ready = imu.dev.init(&mut imu.delay).is_ok() && imu.configure();
        imu
    }

    fn configure(&mut self) -> bool {
        self.dev
            .set_mode(BNO055OperationMode::ACC_GYRO, &mut self.delay)
            .is_ok()
    }

    /// True once the chip answered and is in ACC_GYRO mode.
    pub fn ready(&self) -> bool {
        self.ready
    }

    /// One sample stamped `t_us`: accelerometer in m/s², gyroscope converted from °/s to rad/s.
    pub fn read(&mut self, t_us: u64) -> Result<ImuSample, ImuError> {
        if !self.ready {
            self.since_probe += 1;
            if self.since_probe < REPROBE_EVERY {
                return Err(ImuError::Missing);
            }
            self.since_probe = 0;
            // Probe: the chip ID answers, then the mode is set again (the driver's mode cache is
            // reset first so the write really happens).
            self.dev.mode = BNO055OperationMode::CONFIG_MODE;
            match self.dev.id() {
                Ok(bno055::BNO055_ID) if self.configure() => self.ready = true,
                _ => return Err(ImuError::Missing),
            }
        }
        let accel = self.dev.accel_data();
        let gyro = self.dev.gyro_data();
        match (accel, gyro) {
            (Ok(a), Ok(g)) => {
                const DEG: f32 = core::f32::consts::PI / 180.0;
                Ok(ImuSample {
                    t_us,
                    gyro_rad_s: [g.x * DEG, g.y * DEG, g.z * DEG],
                    accel_m_s2: [a.x, a.y, a.z],
                })
            }
            (Err(bno055::Error::I2c(_)), _) | (_, Err(bno055::Error::I2c(_))) => Err(ImuError::Bus),
            _ => {
                // Wrong mode (the chip reset itself): configure again at the next probe.
                self.ready = false;
                Err(ImuError::Missing)
            }
        }
    }
}
