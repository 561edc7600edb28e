//! The full-mode estimator pipeline: the tilt filter's gyroscope step on every IMU sample, and on
//! every optical frame its accelerometer correction (the frame's mean sample), an EKF prediction
//! with the integrated yaw rate, per-channel validation (saturation, occlusion,
//! non-finite), sequential scalar updates on the log amplitudes through the physical model with
//! innovation gating, and loss / recovery handling with a multi-start re-initialisation.

use super::config::{FullConfig, ModelCalibration};
use super::ekf::{Ekf, GEntry, IC, IO, IPSI, IV, IX, IY, IZ, N, Update};
use super::model::{dot32, rotation32};
use super::solve::{Meas, Pre, compose, eval_all, multistart, wrap};
use super::tilt::{TiltFilter, TiltGains, tilt_quaternion};
use crate::ieee::{Sf32, f32v, finite, ge, gt, gt_finite, max0, sf, sf_mat, sf_vec_mut, sfv};
use crate::types::{
    Estimate, Health, ImuSample, Input, MAX_LEDS, OpticalFrame, PD_COUNT, RowStatus, UpdateReport,
    UpdateRow, UpdateRowKind,
};

/// Counters of what the estimator did (for evaluation and the health display).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct FullStats {
    /// Optical frames seen.
    pub frames: u32,
    /// Channel updates applied.
    pub channels_used: u32,
    /// Channels rejected by the innovation gate.
    pub channels_gated: u32,
    /// Channels dropped as saturated.
    pub channels_saturated: u32,
    /// Channels dropped as occluded / non-positive.
    pub channels_dark: u32,
    /// (Re-)initialisations from the multi-start solve.
    pub inits: u32,
}

/// The full-mode estimator.
#[derive(Debug, Clone)]
pub struct FullEstimator {
    cfg: FullConfig,
    pre: Pre,
    tilt: TiltFilter,
    ekf: Ekf,
    initialised: bool,
    last_imu_us: Option<u64>,
    last_opt_us: Option<u64>,
    yaw_accum_rad: f32,
    /// World yaw rate of the previous IMU sample, rad/s (the trapezoid's left end).
    prev_yaw_rate_rad_s: f32,
    imu_dt_accum_s: f32,
    imu_seen: bool,
    last_gyro_z: f32,
    fwd_accel_m_s2: f32,
    unseen_s: f32,
    bad_frames: u16,
    last_health: Health,
    last: Estimate,
    /// `(cos, sin)` of the EKF heading, kept in step with it without a sine per use.
    cs: [f32; 2],
    /// Yaw-rate bias (integral loop on the optical heading corrections), rad/s.
    yaw_bias_rad_s: f32,
    /// Time since the previous optical update, s.
    last_dt_s: f32,
    /// Gains of the tilt filter (from the configuration).
    tilt_gains: TiltGains,
    /// Roll and pitch variance of the tilt filter's error model (reported only), rad².
    tilt_var_rad2: f32,
    /// Time since the last (re-)initialisation, s.
    tracked_s: f32,
    /// The last update's prior (for [`FullEstimator::last_update`]).
    prior: Prior,
    /// Time the accelerometer-bias estimate has run, s.
    accel_bias_learnt_s: f32,
    /// Bias-corrected yaw rate over the last prediction interval, rad/s.
    frame_rate_rad_s: f32,
    /// Tilt of the current frame (quaternion and rotation), computed once per frame.
    frame_tilt_q: [f32; 4],
    frame_tilt_r: [[f32; 3]; 3],
    stats: FullStats,
    /// Keep each update's prior for [`FullEstimator::last_update`] (a 430-byte copy per frame).
    keep_prior: bool,
    /// Products of configuration constants the step uses (computed once, the same bits).
    k: StepConsts,
}

/// Products of configuration constants, computed once (the same bits as in the step).
#[derive(Debug, Clone, Copy)]
struct StepConsts {
    position_q: f32,
    height_q: f32,
    yaw_q: f32,
    gain_drift_q: f32,
    accel_q: f32,
    offset_q: f32,
    gain_drift_tau_s: f32,
    model_noise2: f32,
    noise_rel2: f32,
    noise_abs2: f32,
    noise_scale2: f32,
    tilt_shrink2: f32,
}

impl StepConsts {
    fn new(c: &FullConfig, cal: &ModelCalibration) -> Self {
        let scale = c.noise_scale.max(0.1);
        StepConsts {
            position_q: c.position_noise_m * c.position_noise_m,
            height_q: c.height_noise_m * c.height_noise_m,
            yaw_q: c.yaw_noise_rad * c.yaw_noise_rad,
            gain_drift_q: 2.0 * c.gain_drift_std * c.gain_drift_std,
            accel_q: c.accel_noise_m_s2 * c.accel_noise_m_s2,
            offset_q: c.offset_walk_v * c.offset_walk_v,
            gain_drift_tau_s: c.gain_drift_tau_s.max(0.1),
            model_noise2: c.model_noise_ln * c.model_noise_ln,
            noise_rel2: cal.noise_rel * cal.noise_rel,
            noise_abs2: cal.noise_abs_v * cal.noise_abs_v,
            noise_scale2: scale * scale,
            tilt_shrink2: c.tilt_shrink_rad * c.tilt_shrink_rad,
        }
    }
}

/// Microseconds to seconds.
#[inline(always)]
fn us_to_s(d: u64) -> f32 {
    (sf(d as f32) * sf(1e-6)).get()
}

const DIAG0: [f32; N] = [1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1e-4, 1e-4, 1e-4];
const X0: [f32; N] = [0.0, 0.0, -2.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];

impl FullEstimator {
    /// A full-mode estimator from its tuning and the physical-model calibration.
    pub fn new(cfg: &FullConfig, cal: &ModelCalibration) -> Self {
        FullEstimator {
            cfg: *cfg,
            pre: Pre::new(&cal.params),
            tilt: TiltFilter::new(cfg.accel_gate_m_s2),
            ekf: Ekf::new(X0, DIAG0),
            initialised: false,
            last_imu_us: None,
            last_opt_us: None,
            yaw_accum_rad: 0.0,
            prev_yaw_rate_rad_s: 0.0,
            imu_dt_accum_s: 0.0,
            imu_seen: false,
            last_gyro_z: 0.0,
            fwd_accel_m_s2: 0.0,
            unseen_s: 0.0,
            bad_frames: 0,
            last_health: Health::default(),
            cs: [1.0, 0.0],
            yaw_bias_rad_s: 0.0,
            last_dt_s: 0.0,
            frame_rate_rad_s: 0.0,
            tilt_var_rad2: crate::error_model::tilt_var_rad2(cfg.tilt_kp),
            tilt_gains: TiltGains {
                kp: cfg.tilt_kp,
                ki: cfg.tilt_ki,
                accel_bias_gain_per_s: if cfg.accel_bias_tau_s > 0.0 {
                    1.0 / cfg.accel_bias_tau_s
                } else {
                    0.0
                },
            },
            tracked_s: 0.0,
            prior: Prior {
                t_us: 0,
                ekf: Ekf::new(X0, DIAG0),
                cs: [1.0, 0.0],
                tracked_s: 0.0,
                m: Meas {
                    v: [[0.0; MAX_LEDS]; PD_COUNT],
                    var: [[0.0; MAX_LEDS]; PD_COUNT],
                },
                valid: false,
            },
            accel_bias_learnt_s: 0.0,
            frame_tilt_q: [1.0, 0.0, 0.0, 0.0],
            frame_tilt_r: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            last: Estimate {
                t_us: 0,
                position_m: [0.0, 0.0, -2.0],
                velocity_body_m_s: [0.0; 2],
                q_wxyz: [1.0, 0.0, 0.0, 0.0],
                position_cov_m2: [0.0; 9],
                yaw_var_rad2: crate::error_model::UNOBSERVED_VAR,
                yaw_xy_cov_m_rad: [0.0; 2],
                tilt_var_rad2: crate::error_model::UNOBSERVED_VAR,
                health: Health::COASTING,
            },
            stats: FullStats::default(),
            keep_prior: true,
            k: StepConsts::new(cfg, cal),
        }
    }

    /// Whether [`FullEstimator::last_update`] can report (default on). The MCU, which never
    /// asks, turns it off and saves the copy of the prior in every frame.
    pub fn set_update_reports(&mut self, on: bool) {
        self.keep_prior = on;
        if !on {
            self.prior.valid = false;
        }
    }

    /// The attitude filter (tilt, gyroscope and accelerometer bias estimates).
    pub fn tilt_filter(&self) -> &TiltFilter {
        &self.tilt
    }

    /// What the estimator did so far.
    pub fn stats(&self) -> FullStats {
        self.stats
    }

    /// The EKF state `[x, y, z, yaw, c, v, o_A, o_B, o_C]` (see [`super::ekf`]).
    pub fn state(&self) -> [f32; N] {
        self.ekf.x
    }

    /// True once the EKF has been initialised (and not lost since).
    pub fn initialised(&self) -> bool {
        self.initialised
    }

    /// Feeds one input; returns an estimate after optical frames.
    pub fn push(&mut self, input: &Input) -> Option<Estimate> {
        match input {
            Input::Imu(s) => {
                self.push_imu(s);
                None
            }
            Input::Optical(f) => Some(self.push_optical(f)),
        }
    }

    /// One IMU sample: tilt filter step and yaw-rate integration.
    pub fn push_imu(&mut self, s: &ImuSample) -> Health {
        let mut h = Health::default();
        // Finite and |v| below the limit, by integer compares on the bit patterns (a NaN's or
        // an infinity's are above every finite limit's).
        let below = |v: &f32, lim: f32| v.to_bits() & 0x7fff_ffff < lim.to_bits();
        let ok = s.gyro_rad_s.iter().all(|v| below(v, 40.0))
            && s.accel_m_s2.iter().all(|v| below(v, 160.0));
        if !ok {
            h.insert(Health::IMU_REJECTED);
            return h;
        }
        let dt = match self.last_imu_us {
            None => 0.0,
            Some(t0) if s.t_us <= t0 => {
                h.insert(Health::TIME_BACKWARDS);
                return h;
            }
            Some(t0) => {
                let dt = us_to_s(s.t_us - t0);
                if gt(dt, 0.1) {
                    // A gap: do not integrate across it.
                    h.insert(Health::TIME_GAP);
                    0.0
                } else {
                    dt
                }
            }
        };
        self.last_imu_us = Some(s.t_us);
        self.imu_seen = true;
        self.last_gyro_z = s.gyro_rad_s[2];
        let rate = self.tilt.propagate(s.gyro_rad_s, s.accel_m_s2, dt);
        // The trapezoid between this sample's rate and the previous one's: the rate at the
        // interval's end alone would put the heading half a sample period ahead of the truth
        // (5 ms at 100 Hz: 7 mrad in a 1.5 rad/s turn). After a gap dt is 0, so the stale left
        // end adds nothing.
        let mean_rate = sf(0.5) * (sf(self.prev_yaw_rate_rad_s) + sf(rate));
        self.prev_yaw_rate_rad_s = rate;
        self.yaw_accum_rad = (sf(self.yaw_accum_rad) + mean_rate * sf(dt)).get();
        self.imu_dt_accum_s = (sf(self.imu_dt_accum_s) + sf(dt)).get();
        // The accelerometer corrects once per optical frame; without frames, every 0.1 s.
        if gt(self.tilt.pending_s(), 0.1) {
            self.correct_tilt();
        }
        h
    }

    /// The tilt filter's accelerometer correction with the mean of the IMU samples since the
    /// last one, the robot's own acceleration removed (from the EKF's velocity and the samples'
    /// mean yaw rate).
    fn correct_tilt(&mut self) {
        let wz = self.tilt.pending_gyro_z();
        let [vx, vy] = if self.initialised {
            self.body_velocity(wz)
        } else {
            [0.0, 0.0]
        };
        let (wz, vx, vy) = (sf(wz), sf(vx), sf(vy));
        let kin = f32v([sf(self.fwd_accel_m_s2) - wz * vy, wz * vx, sf(0.0)]);
        // The biases are learnt only while the robot's own acceleration is known (the track has
        // settled): before, a start from rest reads as an accelerometer bias of ~0.5 m/s² and a
        // gyroscope bias of ~4 mrad/s.
        let learn_bias = self.initialised && ge(self.tracked_s, self.cfg.offset_learn_after_s);
        let mut gains = self.tilt_gains;
        if learn_bias {
            self.accel_bias_learnt_s =
                (sf(self.accel_bias_learnt_s) + sf(self.tilt.pending_s())).get();
        } else {
            gains.accel_bias_gain_per_s = 0.0;
            gains.ki = 0.0;
        }
        self.tilt.correct(kin, &gains);
    }

    /// Velocity of PD A in the robot frame (forward, left) at yaw rate `rate`, m/s.
    fn body_velocity(&self, rate: f32) -> [f32; 2] {
        let o = self.cfg.mount_offset_m;
        let (o, rate) = (sfv(o), sf(rate));
        f32v([sf(self.ekf.x[IV]) - rate * o[1], rate * o[0]])
    }

    /// The tilt filter's attitude (its accelerometer bias already removed), as used by the
    /// measurement model.
    ///
    /// Until the bias estimate has learnt for `accel_bias_min_average_s` the
    /// receiver is taken as level: an unremoved bias (≈ 40 mrad) is worse than the floor's
    /// slopes (≈ 5 mrad). Tilts well below the filter's own error (vibration, imperfectly
    /// removed centripetal acceleration) are shrunk toward level, larger ones (ramps) pass.
    fn level_tilt(&self) -> [f32; 4] {
        let u = self.tilt.up_body();
        if !self.tilt.initialised() || !(self.cfg.accel_bias_tau_s > 0.0) {
            return self.tilt.tilt_quaternion();
        }
        if !ge(self.accel_bias_learnt_s, self.cfg.accel_bias_min_average_s) {
            return [1.0, 0.0, 0.0, 0.0];
        }
        let (mut cx, mut cy) = (sf(u[0]), sf(u[1]));
        // Scale t² / (t² + t0²).
        let t2 = cx * cx + cy * cy;
        if gt_finite(self.cfg.tilt_shrink_rad, 0.0) {
            let k = t2 / (t2 + sf(self.k.tilt_shrink2));
            cx *= k;
            cy *= k;
        }
        let c = [cx, cy, sf(u[2])];
        let n2 = sf(dot32(f32v(c), f32v(c)));
        if !(n2 > sf(0.25)) {
            return self.tilt.tilt_quaternion();
        }
        let k = sf(1.0) / n2.sqrt();
        tilt_quaternion(f32v([c[0] * k, c[1] * k, c[2] * k]))
    }

    fn tilt_rotation(&self) -> [[f32; 3]; 3] {
        self.frame_tilt_r
    }

    fn measurements(&mut self, f: &OpticalFrame, health: &mut Health) -> Meas {
        let mut m = Meas::default();
        let n = (f.led_count as usize).min(self.pre.n_leds);
        let (floor2, rel2, abs2) = (self.k.model_noise2, self.k.noise_rel2, self.k.noise_abs2);
        for j in 0..PD_COUNT {
            for i in 0..n {
                let v = f.amplitude_v[j][i];
                if !finite(v) {
                    health.insert(Health::REJECT_NON_FINITE);
                    continue;
                }
                if ge(v, self.cfg.saturation_v) {
                    health.insert(Health::REJECT_SATURATED);
                    self.stats.channels_saturated += 1;
                    continue;
                }
                let vc = (sf(v) - sf(self.pre.offset_v[j][i]) - sf(self.ekf.x[IO + j])).get();
                if !gt(vc, self.cfg.min_amplitude_v) {
                    health.insert(Health::REJECT_NON_POSITIVE);
                    self.stats.channels_dark += 1;
                    continue;
                }
                let vc2 = sf(vc) * sf(vc);
                let var = sf(rel2) + sf(abs2) / vc2 + sf(floor2);
                m.v[j][i] = vc;
                m.var[j][i] = (sf(self.k.noise_scale2) * var).get();
            }
        }
        m
    }

    fn try_init(&mut self, m: &Meas) -> bool {
        let tilt = self.tilt_rotation();
        // After a loss the gain drift is still what it was: solve with it removed.
        let c0 = if self.stats.inits > 0 {
            self.ekf.x[IC]
        } else {
            0.0
        };
        let mut mc = *m;
        if c0 != 0.0 {
            let k = libm::expf(-c0);
            for v in mc.v.iter_mut().flatten() {
                *v *= k;
            }
        }
        let Some((p, rms)) = multistart(&self.pre, &mc, &tilt, self.cfg.init_max_rms) else {
            return false;
        };
        if !(rms <= self.cfg.init_max_rms) {
            return false;
        }
        let vs = self.cfg.init_velocity_sigma_m_s;
        let (s, c) = libm::sincosf(p[3]);
        self.cs = [c, s];
        let ov = self.cfg.offset_uncertainty_v * self.cfg.offset_uncertainty_v + 1e-12;
        let old = self.ekf;
        self.ekf = Ekf::new(
            [p[0], p[1], p[2], p[3], c0, 0.0, 0.0, 0.0, 0.0],
            [
                0.05 * 0.05,
                0.05 * 0.05,
                // An unknown gain reads as a height error of about h · drift / 2.
                0.1 * 0.1,
                0.05 * 0.05,
                self.cfg.gain_drift_std * self.cfg.gain_drift_std + 1e-6,
                vs * vs,
                ov,
                ov,
                ov,
            ],
        );
        if self.stats.inits > 0 && old.finite() {
            // A re-initialisation keeps what was learnt of the offsets (they do not change with
            // the pose); the measurements above were already corrected by them.
            for a in IO..N {
                self.ekf.x[a] = old.x[a];
                for b in IO..N {
                    self.ekf.P[a][b] = old.P[a][b];
                }
            }
        }
        self.initialised = true;
        self.tracked_s = 0.0;
        self.unseen_s = 0.0;
        self.bad_frames = 0;
        self.stats.inits += 1;
        true
    }

    fn predict(&mut self, dt: f32) {
        let imu_seen = gt_finite(self.imu_dt_accum_s, 0.0);
        let dt = sf(dt);
        let dpsi = if imu_seen {
            sf(self.yaw_accum_rad) - sf(self.yaw_bias_rad_s) * sf(self.imu_dt_accum_s)
        } else {
            sf(0.0)
        };
        // No sine: (cos, sin) of the heading turned to the frame's midpoint and to its end.
        let ([c, s], end) = rotate_cs_twice(self.cs, (sf(0.5) * dpsi).get());
        self.cs = end;
        let (c, s) = (sf(c), sf(s));
        let t = *sf_mat(&self.frame_tilt_r);
        let rate = if imu_seen {
            dpsi / sf(self.imu_dt_accum_s)
        } else {
            sf(0.0)
        };
        self.frame_rate_rad_s = rate.get();
        let o = sfv(self.cfg.mount_offset_m);
        let x = sf_vec_mut(&mut self.ekf.x);
        let (vx, vy) = (x[IV] - rate * o[1], rate * o[0]);
        let w = [
            t[0][0] * vx + t[0][1] * vy,
            t[1][0] * vx + t[1][1] * vy,
            t[2][0] * vx + t[2][1] * vy,
        ];
        x[IX] += dt * (c * w[0] - s * w[1]);
        x[IY] += dt * (s * w[0] + c * w[1]);
        x[IZ] += dt * w[2];
        x[IPSI] = sf(wrap((x[IPSI] + dpsi).get()));
        let decay = dt / sf(self.k.gain_drift_tau_s);
        x[IC] -= decay * x[IC];
        let entry = |i: usize, k: usize, g: Sf32| GEntry {
            i: i as u8,
            k: k as u8,
            g: g.get(),
        };
        let g = [
            entry(IX, IPSI, dt * (-s * w[0] - c * w[1])),
            entry(IX, IV, dt * (c * t[0][0] - s * t[1][0])),
            entry(IY, IPSI, dt * (c * w[0] - s * w[1])),
            entry(IY, IV, dt * (s * t[0][0] + c * t[1][0])),
            entry(IZ, IV, dt * t[2][0]),
            entry(IC, IC, -decay),
        ];
        let k = &self.k;
        let yaw_q = if imu_seen { k.yaw_q } else { 0.3 };
        let (qp, qo) = (sf(k.position_q) * dt, sf(k.offset_q) * dt);
        let q = f32v([
            qp,
            qp,
            sf(k.height_q) * dt,
            sf(yaw_q) * dt,
            sf(k.gain_drift_q) * decay,
            sf(k.accel_q) * dt,
            qo,
            qo,
            qo,
        ]);
        self.ekf.propagate(&g, &q);
        self.yaw_accum_rad = 0.0;
        self.imu_dt_accum_s = 0.0;
    }

    fn update(
        &mut self,
        m: &Meas,
        health: &mut Health,
        mut report: Option<&mut UpdateReport>,
    ) -> (u32, u32) {
        let x0 = self.ekf.x;
        // The prior covariance is needed only for a report (host side): no 9×9 copy on the MCU.
        let p0 = report.as_ref().map(|_| self.ekf.P);
        let [c, s] = self.cs;
        let tilt = self.tilt_rotation();
        let r = compose(c, s, &tilt);
        // World velocity for the per-LED measurement-time offsets.
        let vb = self.body_velocity(self.last_gyro_z);
        let (rs, vb) = (sf_mat(&r), sfv(vb));
        let vw = [
            rs[0][0] * vb[0] + rs[0][1] * vb[1],
            rs[1][0] * vb[0] + rs[1][1] * vb[1],
            rs[2][0] * vb[0] + rs[2][1] * vb[1],
        ];
        // Each LED at its own measurement time: moved by the world velocity and turned by the
        // yaw rate over its offset (at 2 rad/s a 15 ms slot is 0.03 rad, 6 mm at PD C).
        let mut shift = [[0.0f32; 3]; MAX_LEDS];
        let mut rot = [r; MAX_LEDS];
        for i in 0..self.pre.n_leds {
            let dt = self.cfg.led_time_offset_s[i];
            if crate::ieee::bits(dt) << 1 != 0 {
                let dt = sf(dt);
                shift[i] = f32v([vw[0] * dt, vw[1] * dt, vw[2] * dt]);
                let [ci, si] = rotate_cs(self.cs, (sf(self.frame_rate_rad_s) * dt).get());
                rot[i] = compose(ci, si, &tilt);
            }
        }
        let mut ch = [[None; MAX_LEDS]; PD_COUNT];
        eval_all(&self.pre, [x0[IX], x0[IY], x0[IZ]], &rot, &shift, &mut ch);
        let (mut used, mut gated) = (0u32, 0u32);
        // The offsets are learnt only once the track has settled (half a second): fitted to the
        // initialisation's transient they would lock in wrong (they hardly change afterwards).
        let learn_offsets = ge(self.tracked_s, self.cfg.offset_learn_after_s);
        // The frame's updates in one block: the covariance converted to block floating point
        // once, not once per channel (written back in place at the end of the scope; a
        // `drop(blk)` would move, i.e. copy, it first).
        {
            let mut blk = self.ekf.block();
            for j in 0..PD_COUNT {
                for i in 0..self.pre.n_leds {
                    let var = m.var[j][i];
                    let kind = UpdateRowKind::LnAmplitude { led: i as u8 };
                    if !gt_finite(var, 0.0) {
                        // Zero: not measured. Not finite (only from non-finite noise settings,
                        // which validation refuses): as the update would judge it, degenerate.
                        let status = if !finite(var) {
                            health.insert(Health::REJECT_DEGENERATE);
                            RowStatus::Invalid
                        } else {
                            RowStatus::Unused
                        };
                        if let Some(r) = report.as_deref_mut() {
                            push_row(r, kind, j, f32::NAN, f32::NAN, f32::NAN, status);
                        }
                        continue;
                    }
                    let Some(cj) = ch[j][i] else {
                        if let Some(r) = report.as_deref_mut() {
                            push_row(r, kind, j, f32::NAN, f32::NAN, f32::NAN, RowStatus::Invalid);
                        }
                        continue;
                    };
                    let h = [cj.d_pos[0], cj.d_pos[1], cj.d_pos[2], cj.d_yaw];
                    // The common log gain enters with unit weight: its current value, not a change.
                    // ln(v - o) moves by -(o - o0) / V when the offset estimate moves from o0, with V
                    // the *predicted* amplitude v·e^-(r0 - c) ≈ v (1 - (r0 - c)): with the measured v
                    // the slope would correlate with the noise, and that correlation drags the
                    // three offsets together by millivolts over a minute (2 cm of height at 3 m).
                    let r0 = cj.residual(m.v[j][i]);
                    // The row's residual at the frame's prior; the block moves it to the current
                    // state (the earlier rows' changes) by an integer dot product.
                    let res = (sf(r0) - sf(x0[IC])).get();
                    let h_off = if learn_offsets {
                        (sf(1.0) + sf(r0) - sf(x0[IC])).get() / m.v[j][i]
                    } else {
                        0.0
                    };
                    // Only for the report (host side): the prior's and the sequential S.
                    let sv = p0.as_ref().map(|p0| {
                        (
                            innovation_var(p0, &h, IO + j, h_off, var),
                            innovation_var(&blk.covariance(), &h, IO + j, h_off, var),
                        )
                    });
                    let (outcome, nu) =
                        blk.update_ln_residual(res, &h, IO + j, h_off, var, self.cfg.gate_nis);
                    let status = match outcome {
                        Update::Used => {
                            used += 1;
                            RowStatus::Applied
                        }
                        Update::Gated => {
                            gated += 1;
                            health.insert(Health::REJECT_GATE);
                            RowStatus::Gated
                        }
                        Update::Degenerate => {
                            health.insert(Health::REJECT_DEGENERATE);
                            RowStatus::Invalid
                        }
                    };
                    if let (Some(r), Some((s_prior, s_seq))) = (report.as_deref_mut(), sv) {
                        let nis = if status == RowStatus::Invalid {
                            f32::NAN
                        } else {
                            nu * nu / s_seq
                        };
                        push_row(r, kind, j, res, s_prior, nis, status);
                    }
                }
            }
        }
        let dpsi = wrap((sf(self.ekf.x[IPSI]) - sf(x0[IPSI])).get());
        self.cs = rotate_cs(self.cs, dpsi);
        // Integral loop: a persistent heading correction is a yaw-rate bias (rad per frame over
        // the frame's duration, scaled by the loop gain).
        if gt_finite(self.last_dt_s, 0.0) && used > 0 {
            let b = sf(self.yaw_bias_rad_s) - sf(self.cfg.yaw_bias_gain_per_s) * sf(dpsi);
            self.yaw_bias_rad_s = b.clamp_sym(0.1).get();
        }
        self.ekf.x[IPSI] = wrap(self.ekf.x[IPSI]);
        // `min(-0.05)`: NaN (which `min` replaces) and anything above -0.05 become -0.05.
        let zb = crate::ieee::bits(self.ekf.x[IZ]);
        if zb < (-0.05f32).to_bits() || zb & 0x7fff_ffff > 0x7f80_0000 {
            self.ekf.x[IZ] = -0.05;
        }
        self.stats.channels_used += used;
        self.stats.channels_gated += gated;
        (used, gated)
    }

    /// One optical frame whose LEDs were measured at `led_time_offset_s` relative to its
    /// timestamp (a locked receiver stamps each LED per frame; see
    /// [`crate::full::config::led_time_offsets`]) instead of the configuration's fixed
    /// [`FullConfig::led_time_offset_s`], which stays the fallback of [`Self::push_optical`].
    /// With the configured offsets it is [`Self::push_optical`], bit for bit.
    pub fn push_optical_timed(
        &mut self,
        f: &OpticalFrame,
        led_time_offset_s: &[f32; MAX_LEDS],
    ) -> Estimate {
        let fixed = self.cfg.led_time_offset_s;
        self.cfg.led_time_offset_s = *led_time_offset_s;
        let e = self.push_optical(f);
        self.cfg.led_time_offset_s = fixed;
        e
    }

    /// One optical frame: predict, update channel by channel, handle loss and recovery.
    pub fn push_optical(&mut self, f: &OpticalFrame) -> Estimate {
        self.stats.frames += 1;
        let mut health = Health::default();
        if !self.imu_seen {
            health.insert(Health::NO_IMU);
        }
        let dt = match self.last_opt_us {
            None => 0.0,
            Some(t0) if f.t_us <= t0 => {
                health.insert(Health::TIME_BACKWARDS);
                return self.estimate(f.t_us, health | self.last_health);
            }
            Some(t0) => us_to_s(f.t_us - t0),
        };
        self.last_opt_us = Some(f.t_us);
        if gt(dt, self.cfg.max_dt_s) {
            health.insert(Health::TIME_GAP);
            self.initialised = false;
        }
        self.correct_tilt();
        self.frame_tilt_q = if self.cfg.use_imu_tilt {
            self.level_tilt()
        } else {
            [1.0, 0.0, 0.0, 0.0]
        };
        self.frame_tilt_r = rotation32(self.frame_tilt_q);
        let m = self.measurements(f, &mut health);
        let valid = m
            .var
            .iter()
            .flatten()
            .filter(|v| gt_finite(**v, 0.0))
            .count();
        if !self.initialised {
            self.yaw_accum_rad = 0.0;
            self.imu_dt_accum_s = 0.0;
            if valid >= 5 && self.try_init(&m) {
                self.fwd_accel_m_s2 = 0.0;
            } else {
                health.insert(Health::COASTING);
            }
        } else {
            let vx_before = self.ekf.x[IV];
            self.last_dt_s = dt;
            self.predict(dt);
            if self.keep_prior {
                self.prior = Prior {
                    t_us: f.t_us,
                    ekf: self.ekf,
                    cs: self.cs,
                    tracked_s: self.tracked_s,
                    m,
                    valid: true,
                };
            }
            let (used, gated) = self.update(&m, &mut health, None);
            self.tracked_s = (sf(self.tracked_s) + sf(dt)).get();
            if used == 0 {
                health.insert(Health::COASTING);
                self.unseen_s += dt;
            } else {
                self.unseen_s = 0.0;
            }
            if gated > 0 && 2 * gated as usize > valid {
                self.bad_frames = self.bad_frames.saturating_add(1);
            } else {
                self.bad_frames = 0;
            }
            if gt_finite(dt, 0.0) {
                let a = (sf(self.ekf.x[IV]) - sf(vx_before)) / sf(dt);
                self.fwd_accel_m_s2 =
                    (sf(0.8) * sf(self.fwd_accel_m_s2) + sf(0.2) * a.clamp_sym(3.0)).get();
            }
            if !self.ekf.finite()
                || self.unseen_s > self.cfg.lost_timeout_s
                || self.bad_frames >= self.cfg.reinit_gated_frames
            {
                // Lost: the next frame with enough channels re-initialises from a multi-start solve.
                self.initialised = false;
                self.bad_frames = 0;
                self.unseen_s = 0.0;
                if !self.ekf.finite() {
                    self.ekf = Ekf::new(X0, DIAG0);
                }
            }
        }
        if self.initialised {
            health.insert(Health::INITIALISED);
        }
        self.last_health = health;
        self.last = self.estimate(f.t_us, health);
        self.last
    }

    /// The innovations of the last optical frame's update (`None` when it made none): the
    /// update is replayed from the prior kept by the step, so the step itself only copies it.
    pub fn last_update(&self) -> Option<UpdateReport> {
        if !self.prior.valid || self.last_opt_us != Some(self.prior.t_us) {
            return None;
        }
        let mut replay = self.clone();
        replay.ekf = self.prior.ekf;
        replay.cs = self.prior.cs;
        replay.tracked_s = self.prior.tracked_s;
        let mut report = UpdateReport {
            t_us: self.prior.t_us,
            rows: heapless::Vec::new(),
            nis: 0.0,
            dof: 0,
        };
        let mut h = Health::default();
        replay.update(&self.prior.m, &mut h, Some(&mut report));
        for r in report
            .rows
            .iter()
            .filter(|r| r.status == RowStatus::Applied)
        {
            report.nis += r.nis;
            report.dof += 1;
        }
        Some(report)
    }

    /// The last estimate produced (an uninitialised one before the first frame).
    pub fn last_estimate(&self) -> &Estimate {
        &self.last
    }

    fn estimate(&self, t_us: u64, health: Health) -> Estimate {
        let x = &self.ekf.x;
        let p = &self.ekf.P;
        let qt = self.frame_tilt_q;
        // Half-angle of the yaw without a second sine: q = qz(yaw) ⊗ q_tilt.
        // Half angle of the heading from the cached (cos, sin): no sine here.
        let [cy, sy] = self.cs;
        let (one, half, cy) = (sf(1.0), sf(0.5), sf(cy));
        let c = sf(libm::sqrtf(max0((half * (one + cy)).get())));
        let s = sf(libm::sqrtf(max0((half * (one - cy)).get())));
        let s = if gt(0.0, sy) { -s } else { s };
        let qt = sfv(qt);
        let q = f32v([
            c * qt[0] - s * qt[3],
            c * qt[1] - s * qt[2],
            c * qt[2] + s * qt[1],
            c * qt[3] + s * qt[0],
        ]);
        let mut cov = [0.0f32; 9];
        for a in 0..3 {
            for b in 0..3 {
                cov[3 * a + b] = p[a][b];
            }
        }
        Estimate {
            t_us,
            position_m: [x[IX], x[IY], x[IZ]],
            velocity_body_m_s: self.body_velocity(self.last_gyro_z),
            q_wxyz: q,
            position_cov_m2: cov,
            yaw_var_rad2: p[IPSI][IPSI],
            yaw_xy_cov_m_rad: [p[IX][IPSI], p[IY][IPSI]],
            tilt_var_rad2: if self.imu_seen {
                self.tilt_var_rad2
            } else {
                crate::error_model::UNOBSERVED_VAR
            },
            health,
        }
    }
}

/// The EKF's prior of the last optical update, kept so that [`FullEstimator::last_update`] can
/// replay it.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Prior {
    t_us: u64,
    ekf: Ekf,
    cs: [f32; 2],
    tracked_s: f32,
    m: Meas,
    valid: bool,
}

/// `H P Hᵀ + r` of a log-amplitude row (the Jacobian `h` over x, y, z, yaw, 1 for the common
/// gain, `h_off` for the offset state `i_off`).
fn innovation_var(p: &[[f32; N]; N], h: &[f32; 4], i_off: usize, h_off: f32, r: f32) -> f32 {
    let mut row = [0.0f32; N];
    row[IX] = h[0];
    row[IY] = h[1];
    row[IZ] = h[2];
    row[IPSI] = h[3];
    row[IC] = 1.0;
    row[i_off.min(N - 1)] += h_off;
    let mut s = r;
    for (a, pa) in p.iter().enumerate() {
        for (b, pab) in pa.iter().enumerate() {
            s += row[a] * pab * row[b];
        }
    }
    s
}

fn push_row(
    r: &mut UpdateReport,
    kind: UpdateRowKind,
    pd: usize,
    innovation: f32,
    variance: f32,
    nis: f32,
    status: RowStatus,
) {
    // At most PD_COUNT × MAX_LEDS rows: the vector never fills.
    let _ = r.rows.push(UpdateRow {
        kind,
        pd: pd as u8,
        innovation,
        variance,
        nis,
        status,
    });
}

/// `(cos, sin)` of `psi + d` from `(cos, sin)` of `psi`: a short series for small `d` (the
/// per-frame heading changes), `sincosf` otherwise, then one Newton step back to unit norm.
///
/// Products and sums by the inlined IEEE operations (the same bits as the plain expressions).
fn rotate_cs(cs: [f32; 2], d: f32) -> [f32; 2] {
    let (sd, cd) = sin_cos_small(d);
    let [c, s] = turn(cs, sd, cd);
    renormalise_cs(c, s)
}

/// `(cos, sin)` of `psi + d` and of `psi + 2d` ([`rotate_cs`] twice, with one series and one
/// renormalisation: the midpoint is used once, for the frame's position step, and is within
/// ~1e-7 of unit norm).
///
/// Kept this way over hours the heading's `(cos, sin)` never meets a sine: each rotation adds a
/// rounding of ~1e-7 rad, a random walk of ~1e-4 rad over ten hours at 33 Hz (checked over a
/// million steps in the unit test), against the heading's 6e-3 rad noise.
fn rotate_cs_twice(cs: [f32; 2], d: f32) -> ([f32; 2], [f32; 2]) {
    let (sd, cd) = sin_cos_small(d);
    let mid = turn(cs, sd, cd);
    let [c2, s2] = turn(mid, sd, cd);
    (mid, renormalise_cs(c2, s2))
}

/// `(cos, sin)` turned by the angle whose sine and cosine are `(sd, cd)`.
#[inline(always)]
fn turn(cs: [f32; 2], sd: f32, cd: f32) -> [f32; 2] {
    let ([c, s], sd, cd) = (sfv(cs), sf(sd), sf(cd));
    f32v([c * cd - s * sd, s * cd + c * sd])
}

/// `(c, s) (3 - c² - s²) / 2`: one Newton step toward unit norm.
fn renormalise_cs(c: f32, s: f32) -> [f32; 2] {
    let (c, s) = (sf(c), sf(s));
    let k = sf(1.5) - sf(0.5) * (c * c + s * s);
    f32v([c * k, s * k])
}

/// `(sin d, cos d)`: a short series for `|d| < 0.1`, `sincosf` beyond.
fn sin_cos_small(d: f32) -> (f32, f32) {
    // |d| < 0.1 by an integer compare (NaN is not below).
    if d.to_bits() & 0x7fff_ffff < 0.1f32.to_bits() {
        let d = sf(d);
        let d2 = d * d;
        let one = sf(1.0);
        // Error below d⁷/5040 and d⁶/720: < 2e-9 for |d| < 0.1.
        let sin = d * (one - d2 * sf(1.0 / 6.0) * (one - d2 * sf(1.0 / 20.0)));
        let cos = one - d2 * sf(0.5) * (one - d2 * sf(1.0 / 12.0));
        (sin.get(), cos.get())
    } else {
        libm::sincosf(d)
    }
}

#[cfg(test)]
mod tests {
    use super::{rotate_cs, rotate_cs_twice};

    /// The heading a frame's prediction turns by is the integral of the yaw rate between the
    /// IMU samples: in a turn whose rate ramps by 4 rad/s² (100 Hz samples of the exact rate,
    /// level and at rest otherwise), exact to f32 rounding over 30 ms. The rate at each
    /// interval's end alone would be 4 × 0.005 × 0.03 = 0.6 mrad ahead.
    #[test]
    fn heading_between_frames_is_the_rate_integral() {
        use super::FullEstimator;
        use crate::full::{FullConfig, ModelCalibration, ModelParams};
        let cal = ModelCalibration::nominal(ModelParams::paper_default(2));
        let mut est = FullEstimator::new(&FullConfig::default(), &cal);
        let accel = 4.0f64;
        let (t0, t1) = (0.5f64, 0.53f64);
        let mut k = 0u64;
        loop {
            let t = k as f64 * 0.01;
            if t > t1 + 1e-9 {
                break;
            }
            let s = crate::ImuSample {
                t_us: k * 10_000,
                gyro_rad_s: [0.0, 0.0, (accel * t) as f32],
                accel_m_s2: [0.0, 0.0, 9.81],
            };
            est.push_imu(&s);
            if (t - t0).abs() < 1e-9 {
                // What a frame at t0 would have taken.
                est.yaw_accum_rad = 0.0;
            }
            k += 1;
        }
        let exact = 0.5 * accel * (t1 * t1 - t0 * t0);
        let got = f64::from(est.yaw_accum_rad);
        // Three additions of f32 rates near 2 rad/s times 0.01 s: ~1e-8 rad of rounding; the
        // tilt filter turns the body rate into the world's by its (level) attitude.
        assert!((got - exact).abs() < 1e-6, "{got} against {exact}");
    }

    /// A million frames of heading kept by rotations alone (two per frame, the prediction's and
    /// the update's) and, as the EKF keeps it, as a wrapped f32 angle: both against the angle
    /// summed in f64, and against each other (the reported attitude comes from the rotation,
    /// the state's heading from the angle).
    #[test]
    fn heading_kept_by_rotations_does_not_drift() {
        use super::wrap;
        let mut rng = crate::testing::XorShift(0x9e37_79b9_7f4a_7c15u64);
        let (mut cs, mut x, mut psi) = ([1.0f32, 0.0], 0.0f32, 0.0f64);
        let (mut worst_cs, mut worst_x, mut worst_apart) = (0.0f64, 0.0f64, 0.0f64);
        let err = |e: f64| libm::remainder(e, 2.0 * core::f64::consts::PI).abs();
        for k in 0..1_000_000 {
            let st = rng.next_u64();
            // Turning at up to ±2 rad/s over 30 ms frames (half steps ±0.03 rad), a small
            // correction after each; a steady 1 rad/s turn on top, so the angle wraps often.
            let half = ((st & 0xffff) as f32 / 32768.0 - 1.0) * 0.03 + 0.015;
            let corr = (((st >> 16) & 0xffff) as f32 / 32768.0 - 1.0) * 0.002;
            let (_, end) = rotate_cs_twice(cs, half);
            cs = rotate_cs(end, corr);
            x = wrap(x + 2.0 * half);
            x = wrap(x + corr);
            psi += 2.0 * f64::from(half) + f64::from(corr);
            if k % 1000 == 0 {
                let a = libm::atan2(f64::from(cs[1]), f64::from(cs[0]));
                worst_cs = worst_cs.max(err(a - psi));
                worst_x = worst_x.max(err(f64::from(x) - psi));
                worst_apart = worst_apart.max(err(a - f64::from(x)));
            }
        }
        std::println!(
            "worst drift over 1e6 frames: rotation {worst_cs:.2e}, angle {worst_x:.2e}, \
             apart {worst_apart:.2e} rad"
        );
        // Random-walk rounding, ~1e-7 per step over 2e6 steps: ~1.4e-4 rad.
        assert!(worst_cs < 2e-4, "{worst_cs}");
        assert!(worst_x < 2e-4, "{worst_x}");
        assert!(worst_apart < 2e-4, "{worst_apart}");
    }
}
