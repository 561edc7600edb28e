//! Paper mode (MODEL.md §4–7 exactly): calibrated curves, complementary filter with the InLock
//! heading correction, 4-state EKF, known constant height. This is the baseline every
//! improvement is measured against, so it stays as the paper describes it.
//!
//! Data flow per optical frame: measurements (§4) → optical heading correction of the
//! complementary filter (eqs. 43–48, applied at the frame's arrival to the filter propagated to
//! the latest IMU sample; the first frame sets the yaw outright) → EKF prediction to the frame
//! time with the filter's yaw (eq. 52) → six scalar updates. Before the EKF exists it is
//! initialised from the closed-form solvers (§5).

use crate::calibration::Calibration;
use crate::cf::{ComplementaryFilter, OpticalGeometry};
use crate::config::{Config, Jacobian};
use crate::ekf::{Ekf, Observation};
use crate::measurement::{self, Measurements};
use crate::quat;
use crate::solver::{self, HeadingSystem};
use crate::types::{Estimate, Health, ImuSample, OpticalFrame, PD_COUNT};

/// The paper-mode estimator.
#[derive(Debug, Clone)]
pub struct PaperEstimator {
    cfg: Config,
    cal: Calibration,
    /// `None` when the configured receiver is degenerate (collinear photodiodes): every frame
    /// is then flagged and only the IMU runs.
    heading_sys: Option<HeadingSystem>,
    optical_geom: OpticalGeometry,
    /// `1 / (z + z_j)` and its square per photodiode (height known and constant).
    inv_dz: [f32; PD_COUNT],
    inv_dz2: [f32; PD_COUNT],
    /// Paper Jacobian without gating: the six rows collapse exactly into two scalar updates.
    fused: bool,
    /// `gates.max_imu_dt_s` in whole microseconds (at most u32::MAX).
    max_imu_dt_us: u64,
    cf: ComplementaryFilter,
    yaw_initialised: bool,
    ekf: Option<Ekf>,
    last_imu_t_us: Option<u64>,
    last_optical_t_us: Option<u64>,
    /// IMU flags since the last estimate (reported with the next one).
    imu_health: Health,
    /// Last IMU and optical steps, µs, with their value in seconds: the periods repeat, and
    /// an integer → float conversion and a multiplication are ~100 instructions on the MCU.
    imu_dt: (u64, f32),
    optical_dt: (u64, f32),
    last: Estimate,
}

const US_TO_S: f32 = 1e-6;

/// `d_us` in seconds (`d_us as f32 * 1e-6`), from `cache` when the step repeats.
#[inline]
fn seconds(cache: &mut (u64, f32), d_us: u64) -> f32 {
    if cache.0 != d_us {
        *cache = (d_us, d_us as f32 * US_TO_S);
    }
    cache.1
}

impl PaperEstimator {
    /// A new estimator. The configuration is expected to be valid ([`Config::validate`]);
    /// invalid geometry does not panic but flags every frame `REJECT_DEGENERATE`.
    pub fn new(cfg: &Config, cal: &Calibration) -> Self {
        let z = -cfg.height_m;
        let pds = &cfg.receiver.pd_positions_m;
        let inv_dz: [f32; PD_COUNT] = core::array::from_fn(|j| 1.0 / (z + pds[j][2]));
        PaperEstimator {
            cfg: cfg.clone(),
            cal: cal.clone(),
            heading_sys: HeadingSystem::new(pds).ok(),
            optical_geom: OpticalGeometry::new(pds),
            inv_dz,
            inv_dz2: inv_dz.map(|v| v * v),
            fused: cfg.ekf.jacobian == Jacobian::Paper && !(cfg.ekf.gate_sigma > 0.0),
            // Saturating float → int cast; NaN (invalid config) gives 0: every step a gap.
            max_imu_dt_us: ((cfg.gates.max_imu_dt_s * 1e6) as u64).min(u32::MAX as u64),
            cf: ComplementaryFilter::new(cfg.cf),
            yaw_initialised: false,
            ekf: None,
            last_imu_t_us: None,
            last_optical_t_us: None,
            imu_health: Health::NO_IMU,
            imu_dt: (0, 0.0),
            optical_dt: (0, 0.0),
            last: Estimate {
                t_us: 0,
                position_m: [0.0, 0.0, z],
                velocity_body_m_s: [0.0; 2],
                q_wxyz: [1.0, 0.0, 0.0, 0.0],
                position_cov_m2: [0.0; 9],
                yaw_var_rad2: cfg.heading_var_rad2,
                health: Health::NO_IMU,
            },
        }
    }

    /// The configuration in use.
    pub fn config(&self) -> &Config {
        &self.cfg
    }

    /// The complementary filter (for inspection and tests).
    pub fn complementary_filter(&self) -> &ComplementaryFilter {
        &self.cf
    }

    /// The EKF, once initialised.
    pub fn ekf(&self) -> Option<&Ekf> {
        self.ekf.as_ref()
    }

    /// The last estimate produced.
    pub fn last_estimate(&self) -> &Estimate {
        &self.last
    }

    /// Finite and within range on every axis. `|v| <= max` as an integer compare of the
    /// bit patterns with the sign cleared: exact for a finite positive `max`, and NaN and
    /// infinity (all-ones exponent) compare above any finite `max`.
    fn imu_ok(&self, s: &ImuSample) -> bool {
        let g = &self.cfg.gates;
        let (gmax, amax) = (g.gyro_max_rad_s.to_bits(), g.accel_max_m_s2.to_bits());
        s.gyro_rad_s
            .iter()
            .all(|w| w.to_bits() & 0x7fff_ffff <= gmax)
            && s.accel_m_s2
                .iter()
                .all(|a| a.to_bits() & 0x7fff_ffff <= amax)
    }

    /// One IMU sample: complementary-filter prediction and accelerometer correction. Returns the
    /// flags of this sample (also carried into the next estimate).
    pub fn push_imu(&mut self, s: &ImuSample) -> Health {
        let mut h = Health::default();
        if !self.imu_ok(s) {
            h.insert(Health::IMU_REJECTED);
            self.imu_health.insert(h);
            return h;
        }
        match self.last_imu_t_us {
            None => {
                if self.cf.init_from_accel(s.accel_m_s2).is_err() {
                    h.insert(Health::IMU_REJECTED);
                } else {
                    self.last_imu_t_us = Some(s.t_us);
                    self.imu_health.remove(Health::NO_IMU);
                }
            }
            Some(t0) if s.t_us < t0 => h.insert(Health::TIME_BACKWARDS),
            Some(t0) => {
                // Gap test in integer microseconds (no soft-float compare); the step fits a u32.
                let d_us = s.t_us - t0;
                if d_us > self.max_imu_dt_us {
                    // Too long to integrate: restart the tilt from this sample, keep the yaw
                    // (the next optical frame corrects it).
                    h.insert(Health::TIME_GAP);
                    if self.cf.init_from_accel(s.accel_m_s2).is_err() {
                        h.insert(Health::IMU_REJECTED);
                    }
                } else if self
                    .cf
                    .update_imu(s.gyro_rad_s, s.accel_m_s2, seconds(&mut self.imu_dt, d_us))
                    .is_err()
                {
                    h.insert(Health::IMU_REJECTED);
                }
                self.last_imu_t_us = Some(s.t_us);
            }
        }
        self.imu_health.insert(h);
        h
    }

    fn z_m(&self) -> f32 {
        -self.cfg.height_m
    }

    /// Heading correction (eqs. 43–48); the first successful one sets the yaw outright.
    fn correct_heading(&mut self, m: &Measurements, health: &mut Health) {
        if !m.all_ratios() {
            return;
        }
        let gain = if self.yaw_initialised {
            self.cfg.cf.gain_optical
        } else {
            1.0
        };
        let z = self.z_m();
        match self
            .cf
            .apply_optical_heading(&m.r, &self.optical_geom, z, gain)
        {
            Ok(_) => {
                if !self.cf.is_initialised() {
                    // No IMU yet: the filter holds the optical yaw of a level receiver.
                    self.cf.set_quaternion(self.cf.quaternion());
                }
                self.yaw_initialised = true;
            }
            Err(_) => health.insert(Health::REJECT_DEGENERATE),
        }
    }

    /// Closed-form initialisation of the EKF (§5) with the filter's heading and known height.
    fn init_ekf(&mut self, m: &Measurements, c: f32, s: f32, health: &mut Health) -> bool {
        let z = self.z_m();
        let pds = &self.cfg.receiver.pd_positions_m;
        let x = match solver::solve_x(&m.r, &m.ratio_ok, pds, c, s, z) {
            Ok(x) => x,
            Err(_) => return false,
        };
        let y = match solver::solve_y(
            &m.g,
            &m.tan2_ok,
            pds,
            x,
            c,
            s,
            z,
            self.cfg.y_sign_prior as f32,
        ) {
            Ok(y) => y,
            Err(solver::SolveError::NegativeDiscriminant) => {
                health.insert(Health::REJECT_DEGENERATE);
                return false;
            }
            Err(_) => return false,
        };
        self.ekf = Some(Ekf::new(x, y, &self.cfg.ekf));
        true
    }

    /// One optical frame: heading correction, EKF prediction and update. Never panics; every
    /// problem is a flag in the returned estimate.
    pub fn push_optical(&mut self, f: &OpticalFrame) -> Estimate {
        let mut health = Health::default();
        health.insert(core::mem::take(&mut self.imu_health));
        if self.last_imu_t_us.is_none() {
            health.insert(Health::NO_IMU);
            self.imu_health.insert(Health::NO_IMU);
        }
        // Time order.
        let dt = match self.last_optical_t_us {
            Some(t0) if f.t_us < t0 => {
                health.insert(Health::TIME_BACKWARDS);
                return self.emit(self.last.t_us, health | Health::COASTING);
            }
            Some(t0) => Some(seconds(&mut self.optical_dt, f.t_us - t0)),
            None => None,
        };
        self.last_optical_t_us = Some(f.t_us);

        let m = measurement::measure(f, &self.cal, &self.cfg.gates);
        health.insert(m.health);
        if self.heading_sys.is_none() {
            health.insert(Health::REJECT_DEGENERATE);
        }
        if self.heading_sys.is_some() {
            self.correct_heading(&m, &mut health);
        }

        let (c, s) = {
            let (c, s) = quat::yaw_cs_raw(self.cf.quaternion());
            let n2 = c * c + s * s;
            if quat::gt(n2, 1e-12) {
                let k = 1.0 / libm::sqrtf(n2);
                (c * k, s * k)
            } else {
                (1.0, 0.0)
            }
        };

        if let (Some(dt), Some(_)) = (dt, self.ekf.as_ref())
            && dt > self.cfg.gates.max_optical_gap_s
        {
            health.insert(Health::TIME_GAP);
            self.ekf = None;
        }

        let mut used = false;
        if self.yaw_initialised {
            let obs =
                Observation::with_inv_dz(&self.cfg.receiver.pd_positions_m, c, s, self.inv_dz);
            match self.ekf.as_mut() {
                Some(ekf) => {
                    ekf.predict(dt.unwrap_or(0.0), c, s, self.cfg.ekf.velocity_noise_m2_s3);
                    let (applied, gated) = if self.fused {
                        let applied = ekf.update_paper_fused(
                            &obs,
                            &m.r,
                            &m.ratio_ok,
                            &m.g,
                            &m.tan2_ok,
                            &self.inv_dz2,
                            &self.cfg.ekf,
                        );
                        (applied, 0)
                    } else {
                        ekf.update(&obs, &m.r, &m.ratio_ok, &m.g, &m.tan2_ok, &self.cfg.ekf)
                    };
                    if gated > 0 {
                        health.insert(Health::REJECT_GATE);
                    }
                    used = applied > 0;
                    if !ekf.is_healthy() {
                        // Cannot happen with finite inputs and positive noise; if it ever does,
                        // restart from the solvers rather than emit a poisoned state.
                        health.insert(Health::REJECT_NON_FINITE);
                        self.ekf = None;
                        used = false;
                    }
                }
                None => {
                    used = self.init_ekf(&m, c, s, &mut health);
                }
            }
        }
        if !used {
            health.insert(Health::COASTING);
        }
        self.emit(f.t_us, health)
    }

    fn emit(&mut self, t_us: u64, mut health: Health) -> Estimate {
        let z = self.z_m();
        let mut e = Estimate {
            t_us,
            position_m: [self.last.position_m[0], self.last.position_m[1], z],
            velocity_body_m_s: [0.0; 2],
            q_wxyz: self.cf.quaternion(),
            position_cov_m2: [0.0; 9],
            yaw_var_rad2: self.cfg.heading_var_rad2,
            health,
        };
        if let Some(ekf) = &self.ekf {
            health.insert(Health::INITIALISED);
            e.health = health;
            e.position_m = [ekf.x[0], ekf.x[2], z];
            e.velocity_body_m_s = [ekf.x[1], ekf.x[3]];
            e.position_cov_m2 = [
                ekf.P[0][0],
                ekf.P[0][2],
                0.0, //
                ekf.P[2][0],
                ekf.P[2][2],
                0.0, //
                0.0,
                0.0,
                0.0,
            ];
        }
        self.last = e;
        e
    }
}

/// Number of photodiodes (re-exported for users of this module).
pub const PHOTODIODES: usize = PD_COUNT;
