//! Paper mode (docs/model.md §4–7 exactly): calibrated curves, complementary filter with the InLock
//! heading correction, 4-state EKF, known constant height. This is the baseline every
//! improvement is measured against, so it stays as the paper describes it.
//!
//! Data flow per optical frame: measurements (§4) → optical heading correction of the
//! complementary filter (eqs. 43–48, applied at the frame's arrival to the filter propagated to
//! the latest IMU sample; the first frame sets the yaw outright; the heading's reported variance
//! follows it by `error_model::HeadingVariance`) → EKF prediction to the frame
//! time with the filter's yaw (eq. 52) → six scalar updates. Before the EKF exists it is
//! initialised from the closed-form solvers (§5).

use crate::calibration::Calibration;
use crate::cf::{ComplementaryFilter, OpticalGeometry};
use crate::config::{CfGain, Config, Jacobian};
use crate::ekf::{Ekf, Observation, ScalarUpdate};
use crate::error_model::{self, HeadingVariance};
use crate::ieee;
use crate::measurement::{self, Measurements};
use crate::quat;
use crate::solver::{self, HeadingSystem};
use crate::types::{
    Estimate, Health, ImuSample, OpticalFrame, PD_COUNT, RowStatus, UpdateReport, UpdateRow,
    UpdateRowKind,
};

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
    /// The heading's variance by the filter's error model (reported only): grown over each
    /// frame period, blended at each optical heading. Once it settles (a constant frame period
    /// and gain) a frame costs it a few integer compares.
    heading_var: HeadingVariance,
    ekf: Option<Ekf>,
    last_imu_t_us: Option<u64>,
    last_optical_t_us: Option<u64>,
    /// Frame time of the last applied heading correction (for a time-constant gain).
    last_heading_t_us: Option<u64>,
    /// IMU flags since the last estimate (reported with the next one).
    imu_health: Health,
    /// Last IMU and optical steps, µs, with their value in seconds: the periods repeat, and
    /// an integer → float conversion and a multiplication are soft-float calls on the MCU.
    imu_dt: (u64, f32),
    optical_dt: (u64, f32),
    /// The tilt variance reported once the IMU runs ([`Self::nominal_tilt_var_rad2`]).
    nominal_tilt_var_rad2: f32,
    last: Estimate,
    /// For [`PaperEstimator::last_update`], which evaluates the last frame's update on demand
    /// from what the step already had: the frame (its measurements are recomputed from it, bit
    /// for bit) and the prior after the prediction, `[x, y, P_xx, P_xy, P_yy]` (the rows' `H`
    /// are non-zero in x and y only, so the innovations, their variances and the sequential
    /// update depend on nothing else; NaN: the frame made no update). The heading comes from
    /// the emitted estimate. On the MCU this is a block copy and six stores per frame
    /// (`cargo xtask mcu-bench`: +41 mean / +40 max instructions per step).
    report_frame: OpticalFrame,
    report_prior: [f32; 5],
}

const US_TO_S: f32 = 1e-6;

/// The unit heading `(cos, sin)` of `q` for the observation model (`(1, 0)` when undefined).
#[inline(always)]
fn heading_cs(q: [f32; 4]) -> (f32, f32) {
    let (c, s) = quat::yaw_cs_raw(q);
    let n2 = c * c + s * s;
    if ieee::gt(n2, 1e-12) {
        let k = 1.0 / libm::sqrtf(n2);
        (c * k, s * k)
    } else {
        (1.0, 0.0)
    }
}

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
            heading_var: HeadingVariance::default(),
            ekf: None,
            last_imu_t_us: None,
            last_optical_t_us: None,
            last_heading_t_us: None,
            imu_health: Health::NO_IMU,
            imu_dt: (0, 0.0),
            optical_dt: (0, 0.0),
            // What the error model gives for a zero period (an infinite gain): unobserved.
            nominal_tilt_var_rad2: Self::nominal_tilt_var_rad2(cfg),
            last: Estimate {
                t_us: 0,
                position_m: [0.0, 0.0, z],
                velocity_body_m_s: [0.0; 2],
                q_wxyz: [1.0, 0.0, 0.0, 0.0],
                position_cov_m2: [0.0; 9],
                yaw_var_rad2: error_model::UNOBSERVED_VAR,
                yaw_xy_cov_m_rad: [0.0; 2],
                tilt_var_rad2: error_model::UNOBSERVED_VAR,
                health: Health::NO_IMU,
            },
            report_frame: OpticalFrame {
                t_us: 0,
                amplitude_v: [[0.0; crate::types::MAX_LEDS]; PD_COUNT],
                led_count: 0,
            },
            report_prior: [f32::NAN; 5],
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
    fn correct_heading(&mut self, m: &Measurements, t_us: u64, health: &mut Health) {
        if !m.all_ratios() {
            return;
        }
        let gain = match (self.yaw_initialised, self.cfg.cf.gain_optical) {
            (false, _) => 1.0,
            (true, CfGain::PerUpdate(g)) => g,
            // A time constant: the share for the time since the last correction.
            (true, tc) => tc.for_interval(match self.last_heading_t_us {
                Some(t0) => t_us.saturating_sub(t0) as f32 * 1e-6,
                None => 0.0,
            }),
        };
        let z = self.z_m();
        match self
            .cf
            .apply_optical_heading(&m.r, &self.optical_geom, z, gain)
        {
            Ok(_) => {
                self.last_heading_t_us = Some(t_us);
                self.heading_var.correct(gain, self.cfg.heading_var_rad2);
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
        self.report_prior[0] = f32::NAN;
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
        if let Some(dt) = dt {
            self.heading_var.predict(dt);
        }

        let m = measurement::measure(f, &self.cal, &self.cfg.gates);
        health.insert(m.health);
        if self.heading_sys.is_none() {
            health.insert(Health::REJECT_DEGENERATE);
        }
        if self.heading_sys.is_some() {
            self.correct_heading(&m, f.t_us, &mut health);
        }

        let (c, s) = heading_cs(self.cf.quaternion());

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
                    self.report_prior = [ekf.x[0], ekf.x[2], ekf.P[0][0], ekf.P[0][2], ekf.P[2][2]];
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
        let e = self.emit(f.t_us, health);
        self.report_frame = *f;
        e
    }

    /// The innovations of the last optical frame's EKF update; `None` when that frame made
    /// none (no filter yet, the initialising frame, a time gap or a time going backwards).
    /// Evaluated here, not in the step, from the step's prior and its frame: the six rows are
    /// re-run in their sequential form on the prior's `(x, y)` block, which reproduces the
    /// step's sequential update (gate on, or the full Jacobian) bit for bit, so the rows it
    /// gated are the rows reported gated, and its fused form (paper Jacobian, no gate) to f32
    /// rounding. Valid until the next `push_optical` (IMU samples do not change it).
    pub fn last_update(&self) -> Option<UpdateReport> {
        let [x, y, pxx, pxy, pyy] = self.report_prior;
        if x.is_nan() {
            return None;
        }
        let cfg = &self.cfg.ekf;
        let (c, s) = heading_cs(self.last.q_wxyz);
        let m = &measurement::measure(&self.report_frame, &self.cal, &self.cfg.gates);
        let obs = Observation::with_inv_dz(&self.cfg.receiver.pd_positions_m, c, s, self.inv_dz);
        let mut rows = [UpdateRow {
            kind: UpdateRowKind::Ratio,
            pd: 0,
            innovation: f32::NAN,
            variance: f32::NAN,
            nis: f32::NAN,
            status: RowStatus::Unused,
        }; 2 * PD_COUNT];
        // Prior innovations and their variances H P⁻ Hᵀ + R, per row.
        let mut range_info = 0.0f32;
        for j in 0..PD_COUNT {
            let (ratio, range) = rows.split_at_mut(PD_COUNT);
            ratio[j].pd = j as u8;
            range[j].pd = j as u8;
            range[j].kind = UpdateRowKind::Tan2;
            if m.ratio_ok[j] {
                let hx = obs.inv_dz[j];
                ratio[j].innovation = m.r[j] - (x + obs.ox[j]) * hx;
                ratio[j].variance = hx * hx * pxx + cfg.ratio_var;
            }
            if m.tan2_ok[j] {
                let i2 = obs.inv_dz[j] * obs.inv_dz[j];
                let (dx, dy) = (x + obs.ox[j], y + obs.oy[j]);
                let hx = match cfg.jacobian {
                    Jacobian::Full => 2.0 * dx * i2,
                    Jacobian::Paper => 0.0,
                };
                let hy = 2.0 * dy * i2;
                range[j].innovation = m.g[j] - (dx * dx + dy * dy) * i2;
                range[j].variance =
                    hx * hx * pxx + 2.0 * hx * hy * pxy + hy * hy * pyy + cfg.tan2_var;
                range_info += hy * hy;
            }
        }
        // The sequential update from the prior block (velocities play no part in it).
        let mut prior = Ekf {
            x: [x, 0.0, y, 0.0],
            P: [
                [pxx, 0.0, pxy, 0.0],
                [0.0, 1.0, 0.0, 0.0],
                [pxy, 0.0, pyy, 0.0],
                [0.0, 0.0, 0.0, 1.0],
            ],
        };
        prior.update_rows(
            &obs,
            &m.r,
            &m.ratio_ok,
            &m.g,
            &m.tan2_ok,
            cfg,
            |i, nu, s, res| {
                rows[i].status = match res {
                    ScalarUpdate::Applied => RowStatus::Applied,
                    ScalarUpdate::Gated => RowStatus::Gated,
                    ScalarUpdate::Invalid => RowStatus::Invalid,
                };
                if res != ScalarUpdate::Invalid {
                    rows[i].nis = nu * nu / s;
                }
            },
        );
        if self.fused && !(range_info > 1e-12) {
            // The fused step skips the range triple when it carries no y information.
            for r in rows[PD_COUNT..].iter_mut() {
                if r.status == RowStatus::Applied {
                    r.status = RowStatus::Invalid;
                    r.nis = f32::NAN;
                }
            }
        }
        let mut report = UpdateReport {
            t_us: self.report_frame.t_us,
            rows: heapless::Vec::new(),
            nis: 0.0,
            dof: 0,
        };
        for r in rows {
            if r.status == RowStatus::Applied {
                report.nis += r.nis;
                report.dof += 1;
            }
            // Six rows fit the nine-row capacity.
            let _ = report.rows.push(r);
        }
        Some(report)
    }

    /// Roll and pitch variance of the complementary filter: its accelerometer gain over the
    /// BNO055's 10 ms output period (a per-update gain, or a time constant's share of it) is the
    /// continuous gain of [`error_model::tilt_var_rad2`]. Computed once: evaluated per frame at
    /// the measured period, the error model's soft-float divisions put paper mode's largest step
    /// over its 50,000-instruction budget (`cargo xtask mcu-bench`).
    fn nominal_tilt_var_rad2(cfg: &Config) -> f32 {
        const NOMINAL_IMU_PERIOD_S: f32 = 0.01;
        let kp_per_s = cfg.cf.gain_acc.for_interval(NOMINAL_IMU_PERIOD_S) / NOMINAL_IMU_PERIOD_S;
        error_model::tilt_var_rad2(kp_per_s)
    }

    fn emit(&mut self, t_us: u64, mut health: Health) -> Estimate {
        let z = self.z_m();
        let mut e = Estimate {
            t_us,
            position_m: [self.last.position_m[0], self.last.position_m[1], z],
            velocity_body_m_s: [0.0; 2],
            q_wxyz: self.cf.quaternion(),
            position_cov_m2: [0.0; 9],
            yaw_var_rad2: self.heading_var.get(),
            yaw_xy_cov_m_rad: [0.0; 2],
            tilt_var_rad2: if self.last_imu_t_us.is_some() {
                self.nominal_tilt_var_rad2
            } else {
                error_model::UNOBSERVED_VAR
            },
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
