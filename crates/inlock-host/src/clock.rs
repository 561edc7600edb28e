//! The device clock mapped to host time, fitted online from the frames' arrival times.
//!
//! Each frame's device time `d` (its `t_us`) and host arrival time `a` obey
//! `a = offset + (1 + drift) d + latency`, with a latency that is never below the link's
//! minimum and jitters above it (USB polling, scheduling, and bursts of frames that waited
//! while the reader was not scheduled). Like the minimum-delay filters of NTP-style clocks, the
//! model fits the fastest arrivals only: over a sliding window of recent frames it takes the
//! lower envelope of the points `(d, a)` (their lower convex hull) and, of the lines that pass
//! below every point, the one highest at the window's mean device time, which is the hull's edge
//! there (the least-sum-of-latencies line of Moon, Skelly and Towsley's linear-programming skew
//! estimate). Late arrivals lie above the envelope and move neither its slope (which absorbs
//! the crystals' drift, tens of ppm) nor its offset, so a mapped stamp is the measurement's host
//! time plus only the link's minimum latency, however many frames came late. The spread of the
//! arrivals above the line is the jitter reported in diagnostics.
//!
//! A device restart (device time going backwards) or a gap of device time longer than
//! [`MAX_STEP_S`] starts the fit afresh.

use std::cell::{Cell, RefCell};
use std::collections::VecDeque;

/// Frames the fit uses (at 100 Hz IMU plus 30 Hz optics: a few seconds).
pub const WINDOW: usize = 1024;
/// Shortest device-time span over which the slope is fitted, s; below it the model is an
/// offset only (a slope from a fraction of a second of jittery arrivals is noise).
pub const MIN_SLOPE_SPAN_S: f64 = 2.0;

/// A step of device time between consecutive frames beyond which the device restarted or the
/// link was away long enough that the old fit no longer holds, s.
pub const MAX_STEP_S: f64 = 1.0;

/// `t − origin` as f64, exact for any difference below 2⁵³ (the u64 counts themselves, ns since
/// 1970, are not exact as f64).
fn since(t: u64, origin: u64) -> f64 {
    (t as i128 - origin as i128) as f64
}

/// The online clock model.
#[derive(Debug, Clone, Default)]
pub struct ClockModel {
    /// `(device s, host s)` relative to `origin`, in arrival order.
    points: VecDeque<(f64, f64)>,
    /// The window sorted by device time, then its lower hull (kept to reuse their storage).
    scratch: RefCell<Scratch>,
    /// The first sample of the current fit: device µs, host ns.
    origin: Option<(u64, u64)>,
    /// The fit of the current window, made when first asked for: frames arrive several times
    /// as often as stamps are needed, and a fit costs a sort and a pass over the window.
    fit: Cell<Option<Fit>>,
    resets: u64,
}

#[derive(Debug, Clone, Default)]
struct Scratch {
    sorted: Vec<(f64, f64)>,
    hull: Vec<(f64, f64)>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Fit {
    /// host = intercept + slope · device (relative seconds), below every arrival in the window.
    intercept: f64,
    slope: f64,
    jitter_s: f64,
}

impl ClockModel {
    /// An empty model.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds a frame with device time `device_us` that arrived at host time `arrival_ns`.
    pub fn observe(&mut self, device_us: u64, arrival_ns: u64) {
        if let Some((d0, _)) = self.origin {
            let d = since(device_us, d0) * 1e-6;
            // Message kinds interleave slightly out of device-time order (an estimate carries
            // its optical frame's time, after later IMU samples): only a jump counts.
            let jump = self
                .points
                .back()
                .is_some_and(|&(last, _)| d < last - MAX_STEP_S || d > last + MAX_STEP_S);
            if jump {
                self.points.clear();
                self.origin = None;
                self.resets += 1;
            }
        }
        let (d0, h0) = *self.origin.get_or_insert((device_us, arrival_ns));
        let d = since(device_us, d0) * 1e-6;
        let h = since(arrival_ns, h0) * 1e-9;
        self.points.push_back((d, h));
        if self.points.len() > WINDOW {
            self.points.pop_front();
        }
        self.fit.set(None);
    }

    /// The fit of the current window; `None` before the first frame.
    fn fit(&self) -> Option<Fit> {
        if self.points.is_empty() {
            return None;
        }
        if let Some(f) = self.fit.get() {
            return Some(f);
        }
        let f = self.refit();
        self.fit.set(Some(f));
        Some(f)
    }

    fn refit(&self) -> Fit {
        let n = self.points.len() as f64;
        let mean_d = self.points.iter().map(|p| p.0).sum::<f64>() / n;
        let span =
            self.points.back().map_or(0.0, |p| p.0) - self.points.front().map_or(0.0, |p| p.0);
        let slope = if span >= MIN_SLOPE_SPAN_S {
            self.envelope_slope_at(mean_d)
        } else {
            1.0
        };
        // The highest line of this slope below every arrival: through the fastest one.
        let intercept = self
            .points
            .iter()
            .map(|&(d, h)| h - slope * d)
            .fold(f64::INFINITY, f64::min);
        let var = self
            .points
            .iter()
            .map(|&(d, h)| {
                let r = h - (intercept + slope * d);
                r * r
            })
            .sum::<f64>()
            / n;
        Fit {
            intercept,
            slope,
            jitter_s: var.sqrt(),
        }
    }

    /// Slope of the window's lower convex hull at device time `d` (inside the window).
    fn envelope_slope_at(&self, d: f64) -> f64 {
        let mut scratch = self.scratch.borrow_mut();
        let Scratch { sorted, hull } = &mut *scratch;
        // Nearly sorted already (only message kinds interleave), so the sort is about linear.
        sorted.clear();
        sorted.extend(self.points.iter().copied());
        sorted.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
        // Andrew's monotone chain, lower half: drop a vertex that is not below the segment
        // joining its neighbours.
        hull.clear();
        for &p in sorted.iter() {
            while let [.., o, a] = hull[..] {
                let cross = (a.0 - o.0) * (p.1 - o.1) - (a.1 - o.1) * (p.0 - o.0);
                if cross > 0.0 {
                    break;
                }
                hull.pop();
            }
            // Of frames with the same device time only the fastest is on the envelope.
            if hull.last().is_some_and(|l| l.0 == p.0) {
                continue;
            }
            hull.push(p);
        }
        hull.windows(2)
            .find(|e| e[1].0 >= d)
            .map_or(1.0, |e| (e[1].1 - e[0].1) / (e[1].0 - e[0].0))
    }

    /// Host time (ns, the arrivals' clock) of device time `device_us`; `None` before the first
    /// frame.
    pub fn to_host_ns(&self, device_us: u64) -> Option<u64> {
        let (d0, h0) = self.origin?;
        let f = self.fit()?;
        let d = since(device_us, d0) * 1e-6;
        let h_ns = ((f.intercept + f.slope * d) * 1e9).round() as i64;
        Some(h0.saturating_add_signed(h_ns))
    }

    /// The device clock's rate error against the host's, ppm (positive: the host clock runs
    /// faster, i.e. device seconds are longer).
    pub fn drift_ppm(&self) -> Option<f64> {
        self.fit().map(|f| (f.slope - 1.0) * 1e6)
    }

    /// RMS of the arrival latency above its minimum over the window, s.
    pub fn jitter_s(&self) -> Option<f64> {
        self.fit().map(|f| f.jitter_s)
    }

    /// Frames in the window.
    pub fn samples(&self) -> usize {
        self.points.len()
    }

    /// How often the fit restarted (device restarts, long gaps).
    pub fn resets(&self) -> u64 {
        self.resets
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// Frames every 10 ms from a device clock `ppm` off, with a minimum latency of 1 ms and an
    /// exponential jitter of mean `jitter_s` above it.
    fn run(ppm: f64, jitter_s: f64, seconds: f64) -> (ClockModel, f64) {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let mut m = ClockModel::new();
        let host0 = 1_700_000_000.0;
        let mut worst: f64 = 0.0;
        let n = (seconds / 0.01) as usize;
        for k in 0..n {
            let true_host = host0 + k as f64 * 0.01;
            let device_us = (5.0 + k as f64 * 0.01 * (1.0 + ppm * 1e-6)) * 1e6;
            let u: f64 = rng.random::<f64>().max(1e-12);
            let arrival = true_host + 1e-3 + -u.ln() * jitter_s;
            m.observe(device_us as u64, (arrival * 1e9) as u64);
            if k as f64 * 0.01 > 2.0 * MIN_SLOPE_SPAN_S {
                let stamp = m.to_host_ns(device_us as u64).unwrap() as f64 * 1e-9;
                worst = worst.max((stamp - (true_host + 1e-3)).abs());
            }
        }
        (m, worst)
    }

    #[test]
    fn drift_is_fitted_and_stamps_sit_on_the_minimum_latency() {
        for ppm in [-100.0, 0.0, 100.0] {
            let (m, worst) = run(ppm, 0.5e-3, 30.0);
            // The host-measured slope is 1 / (1 + ppm): -ppm to first order. The envelope's
            // slope is off by at most ε over a quarter window (see the burst test below), ε the
            // fastest latency of a quarter above the minimum: 0.5 ms / 250 frames ≈ 2 µs over
            // 2.5 s, about 1 ppm; 20 ppm would still keep the stamps inside the bound below.
            let drift = m.drift_ppm().unwrap();
            assert!((drift + ppm).abs() < 20.0, "{ppm} ppm: fitted {drift}");
            // The fastest of ~1000 exponential latencies of mean 0.5 ms is within ~1 µs of the
            // minimum; 20 ppm of slope error across the 10 s window adds at most 200 µs.
            assert!(worst < 250e-6, "{ppm} ppm: worst stamp error {worst} s");
            let j = m.jitter_s().unwrap();
            assert!(j > 0.3e-3 && j < 1.2e-3, "jitter {j}");
        }
    }

    /// The fit under bursts of late arrivals, judged against a bound computed from the latencies
    /// actually injected. Frames every 10 ms from a device clock `ppm` off arrive after a
    /// minimum latency `L` plus an exponential jitter of mean 0.2 ms, and every 2 s the reader
    /// stalls for 0.3 s: the frames sent meanwhile arrive together when it wakes (up to 0.3 s
    /// late, a quarter of all frames).
    ///
    /// The bound: let `F` be the true floor line (host time of the measurement plus `L`), `A`
    /// the fastest arrival of the window's first quarter, `B` that of its last, and `ε` the
    /// larger of their latencies above `L`. The fitted line `M` passes below every arrival, so
    /// `M − F ≤ ε` at `A` and at `B`; it is the highest such line at the mean device time `d̄`,
    /// and `F` is one such line, so `M − F ≥ 0` at `d̄`. A linear function with those three
    /// properties has a slope within `ε / min(d̄ − d_A, d_B − d̄)` of zero and, at any `d` in the
    /// window, a value within `ε + that · |d − d̄|`. Least squares, in contrast, follows the
    /// bursts by their share of the window.
    #[test]
    fn bursts_of_late_arrivals_move_neither_offset_nor_drift() {
        const PERIOD_US: u64 = 10_000;
        const MIN_LATENCY_S: f64 = 1e-3;
        const JITTER_S: f64 = 0.2e-3;
        const STALL_EVERY: u64 = 200;
        const STALL_FRAMES: u64 = 30;
        // Arrival times are whole ns, stamps are rounded to ns: a few ns beside the bound.
        const ROUNDING_S: f64 = 5e-9;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        for ppm in [-100.0, 100.0] {
            let mut m = ClockModel::new();
            // Device µs are exact; host seconds per device second are 1 / (1 + ppm·1e-6).
            let host_per_device = 1.0 / (1.0 + ppm * 1e-6);
            let device0_us = 5_000_000u64;
            let host0_ns = 1_700_000_000_000_000_000u64;
            let true_host_ns = |device_us: u64| {
                host0_ns as f64 + (device_us - device0_us) as f64 * 1e3 * host_per_device
            };
            // (device s, latency above the minimum, s) of the frames in the model's window.
            let mut window = VecDeque::new();
            let (mut worst_stamp, mut worst_bound, mut worst_late) = (0.0f64, 0.0f64, 0.0f64);
            let mut judged = 0;
            for k in 0..6_000u64 {
                let device_us = device0_us + k * PERIOD_US;
                let measured_ns = true_host_ns(device_us);
                let u: f64 = rng.random::<f64>().max(1e-12);
                let mut latency_s = MIN_LATENCY_S - u.ln() * JITTER_S;
                let phase = k % STALL_EVERY;
                if phase < STALL_FRAMES {
                    // Read when the stall ends, one frame per 20 µs.
                    let wake_s = (STALL_FRAMES - phase) as f64 * PERIOD_US as f64 * 1e-6
                        + phase as f64 * 20e-6;
                    latency_s = latency_s.max(wake_s);
                }
                worst_late = worst_late.max(latency_s);
                let arrival_ns = (measured_ns + latency_s * 1e9).round() as u64;
                m.observe(device_us, arrival_ns);
                window.push_back((device_us as f64 * 1e-6, latency_s - MIN_LATENCY_S));
                if window.len() > WINDOW {
                    window.pop_front();
                }
                if window.len() < WINDOW {
                    continue;
                }
                assert_eq!(m.samples(), WINDOW);
                let (first, last) = (window[0].0, window[WINDOW - 1].0);
                let quarter = (last - first) / 4.0;
                let mean = window.iter().map(|w| w.0).sum::<f64>() / WINDOW as f64;
                let fastest = |range: &dyn Fn(f64) -> bool| {
                    window
                        .iter()
                        .copied()
                        .filter(|w| range(w.0))
                        .min_by(|a, b| a.1.total_cmp(&b.1))
                        .unwrap()
                };
                let a = fastest(&|d| d <= first + quarter);
                let b = fastest(&|d| d >= last - quarter);
                let eps = a.1.max(b.1) + ROUNDING_S;
                let slope_bound = eps / (mean - a.0).min(b.0 - mean);
                let slope = 1.0 + m.drift_ppm().unwrap() * 1e-6;
                assert!(
                    (slope - host_per_device).abs() <= slope_bound,
                    "{ppm} ppm, frame {k}: slope off by {:.3} ppm, bound {:.3} ppm",
                    (slope - host_per_device) * 1e6,
                    slope_bound * 1e6
                );
                // The newest measurement's stamp against its true host time plus the minimum.
                let stamp_ns = m.to_host_ns(device_us).unwrap();
                let err_s = (stamp_ns as f64 - measured_ns) * 1e-9 - MIN_LATENCY_S;
                let bound_s = eps + slope_bound * (last - mean).abs();
                assert!(
                    err_s.abs() <= bound_s,
                    "{ppm} ppm, frame {k}: stamp off by {:.1} µs, bound {:.1} µs",
                    err_s * 1e6,
                    bound_s * 1e6
                );
                worst_stamp = worst_stamp.max(err_s.abs());
                worst_bound = worst_bound.max(bound_s);
                judged += 1;
            }
            assert!(judged > 4_000, "{judged} frames judged");
            // The bursts were real (hundreds of ms late), and the bound is tight: the fastest of
            // the ~220 unstalled frames of a quarter window is 0.2 ms / 220 ≈ 1 µs above the
            // minimum on average, so the bound, about 3ε, stays far below 50 µs.
            assert!(worst_late > 0.25, "latest arrival {worst_late} s");
            assert!(
                worst_bound < 50e-6,
                "{ppm} ppm: the bound reached {:.1} µs",
                worst_bound * 1e6
            );
            eprintln!(
                "{ppm:+} ppm: worst stamp error {:.2} µs (bound up to {:.2} µs) with arrivals up \
                 to {:.0} ms late",
                worst_stamp * 1e6,
                worst_bound * 1e6,
                worst_late * 1e3
            );
        }
    }

    #[test]
    fn a_device_restart_starts_afresh() {
        let mut m = ClockModel::new();
        m.observe(10_000_000, 1_000_000_000);
        m.observe(10_010_000, 1_010_000_000);
        m.observe(5_000, 2_000_000_000);
        assert_eq!(m.resets(), 1);
        assert_eq!(m.samples(), 1);
        assert_eq!(m.to_host_ns(5_000), Some(2_000_000_000));
    }
}
