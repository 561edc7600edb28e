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
//! The hull is kept up to date as frames arrive instead of being rebuilt for every stamp: the
//! window, sorted by device time, is split in two monotone chains (Andrew's algorithm), the
//! newer part built left to right as frames arrive and the older part right to left, each push
//! logged so that it can be undone. A frame arriving in order is one push; one that arrives
//! behind a few later ones (message kinds interleave) undoes and redoes those few; evicting the
//! window's oldest frame undoes the older chain's last push, and when that chain is empty the
//! whole window becomes the older chain, once per window length. A stamp merges the two chains'
//! hulls (a few vertices each). Points are whole microseconds and nanoseconds and orientations
//! are exact integer products, so the hull is the same whatever the order it was built in:
//! tests compare it with the batch hull of the sorted window.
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
const MAX_STEP_US: i64 = (MAX_STEP_S * 1e6) as i64;

/// A frame: device time (µs) and arrival time (ns) since the fit's first frame.
type Point = (i64, i64);

/// `t − origin` (saturated; a device µs count or a host ns count never gets near it).
fn since(t: u64, origin: u64) -> i64 {
    (i128::from(t) - i128::from(origin)).clamp(i128::from(i64::MIN), i128::from(i64::MAX)) as i64
}

/// Twice the signed area of the triangle `o a p`: for `o.0 < a.0 < p.0` positive exactly when
/// `a` lies strictly below the segment `o p`. Exact: consecutive frames are at most
/// [`MAX_STEP_S`] apart, so device differences within a window stay below 2³¹ µs and the
/// products below 2⁹⁶.
fn cross(o: Point, a: Point, p: Point) -> i128 {
    let (ad, ah) = (i128::from(a.0 - o.0), i128::from(a.1) - i128::from(o.1));
    let (pd, ph) = (i128::from(p.0 - o.0), i128::from(p.1) - i128::from(o.1));
    ad * ph - ah * pd
}

/// One step of Andrew's monotone chain for the lower hull: adds `p` to `hull`, whose points
/// come in increasing device time (`reverse`: decreasing), after dropping the vertices it
/// shows not to be on the hull (each passed to `dropped`). Of points with the same device time
/// only the fastest stays. Returns whether `p` is on the hull.
fn push_lower(
    hull: &mut Vec<Point>,
    p: Point,
    reverse: bool,
    mut dropped: impl FnMut(Point),
) -> bool {
    if let Some(&last) = hull.last()
        && last.0 == p.0
    {
        if p.1 >= last.1 {
            return false;
        }
        hull.pop();
        dropped(last);
    }
    while let [.., o, a] = hull[..] {
        let c = cross(o, a, p);
        // Mirrored in device time, the turn's sign flips.
        if (c > 0 && !reverse) || (c < 0 && reverse) {
            break;
        }
        hull.pop();
        dropped(a);
    }
    hull.push(p);
    true
}

/// The lower hull of `sorted` (sorted by device then arrival time), built in one pass: the
/// reference the incremental hull is tested against.
#[doc(hidden)]
pub fn batch_lower_hull(sorted: &[Point], hull: &mut Vec<Point>) {
    hull.clear();
    for &p in sorted {
        push_lower(hull, p, false, |_| {});
    }
}

/// A lower monotone chain built one point at a time whose pushes are undone last in, first out.
#[derive(Debug, Clone, Default)]
struct Chain {
    /// Points are pushed in decreasing device time.
    reverse: bool,
    hull: Vec<Point>,
    /// The vertices each push dropped, to be restored when it is undone.
    dropped: Vec<Point>,
    /// Per push: how many vertices it dropped, and whether its point went on the hull.
    log: Vec<(u32, bool)>,
}

impl Chain {
    fn new(reverse: bool) -> Self {
        Chain {
            reverse,
            ..Chain::default()
        }
    }

    fn clear(&mut self) {
        self.hull.clear();
        self.dropped.clear();
        self.log.clear();
    }

    fn push(&mut self, p: Point) {
        let mut n = 0u32;
        let dropped = &mut self.dropped;
        let kept = push_lower(&mut self.hull, p, self.reverse, |v| {
            dropped.push(v);
            n += 1;
        });
        self.log.push((n, kept));
    }

    fn undo(&mut self) {
        let Some((n, kept)) = self.log.pop() else {
            return;
        };
        if kept {
            self.hull.pop();
        }
        // Dropped last-on-the-hull first: restored in the reverse order.
        for _ in 0..n {
            if let Some(v) = self.dropped.pop() {
                self.hull.push(v);
            }
        }
    }

    /// The hull's vertices in increasing device time.
    fn vertices(&self) -> impl Iterator<Item = Point> + '_ {
        let forward = (!self.reverse).then(|| self.hull.iter().copied());
        let backward = self.reverse.then(|| self.hull.iter().rev().copied());
        forward
            .into_iter()
            .flatten()
            .chain(backward.into_iter().flatten())
    }
}

/// The online clock model.
#[derive(Debug, Clone)]
pub struct ClockModel {
    /// The window: the latest frames, sorted by device time, then arrival time.
    window: VecDeque<Point>,
    /// Frames the window holds at most ([`WINDOW`]).
    capacity: usize,
    /// Sum of the window's device times, µs (exact).
    sum_d: i128,
    /// The lower hull of `window[..older_len]`, pushed from the right.
    older: Chain,
    older_len: usize,
    /// The lower hull of `window[older_len..]`, pushed from the left as frames arrive.
    newer: Chain,
    /// Fit by sorting the window and rebuilding its hull for every fit, as before the hull was
    /// incremental (the benchmark's baseline and the tests' reference).
    batch: bool,
    /// Device time of the last frame observed, in arrival order.
    last_d: Option<i64>,
    /// The first sample of the current fit: device µs, host ns.
    origin: Option<(u64, u64)>,
    /// The fit of the current window, made when first asked for (frames arrive several times as
    /// often as stamps are needed).
    fit: Cell<Option<Fit>>,
    /// Storage reused by the fits: the merged hull (and the sorted window of a batch fit).
    scratch: RefCell<(Vec<Point>, Vec<Point>)>,
    resets: u64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Fit {
    /// host = intercept + slope · device (relative seconds), below every arrival in the window.
    intercept: f64,
    slope: f64,
    /// The batch fit's jitter, computed with it as before; the incremental fit computes it
    /// when asked.
    jitter_s: Option<f64>,
}

impl Default for ClockModel {
    fn default() -> Self {
        Self::with_capacity(WINDOW)
    }
}

impl ClockModel {
    /// An empty model.
    pub fn new() -> Self {
        Self::default()
    }

    /// An empty model whose window holds `capacity` frames (at least 2).
    fn with_capacity(capacity: usize) -> Self {
        ClockModel {
            window: VecDeque::with_capacity(capacity + 1),
            capacity: capacity.max(2),
            sum_d: 0,
            older: Chain::new(true),
            older_len: 0,
            newer: Chain::new(false),
            batch: false,
            last_d: None,
            origin: None,
            fit: Cell::new(None),
            scratch: RefCell::default(),
            resets: 0,
        }
    }

    /// The same model fitted by rebuilding the hull from the sorted window for every fit (what
    /// the model did before its hull was incremental): the same stamps, for benchmarks and
    /// tests.
    #[doc(hidden)]
    pub fn batch_reference() -> Self {
        ClockModel {
            batch: true,
            ..Self::default()
        }
    }

    /// Adds a frame with device time `device_us` that arrived at host time `arrival_ns`.
    pub fn observe(&mut self, device_us: u64, arrival_ns: u64) {
        if let (Some((d0, _)), Some(last)) = (self.origin, self.last_d) {
            let d = since(device_us, d0);
            // Message kinds interleave slightly out of device-time order (an estimate carries
            // its optical frame's time, after later IMU samples): only a jump counts.
            if d < last - MAX_STEP_US || d > last + MAX_STEP_US {
                self.clear();
                self.resets += 1;
            }
        }
        let (d0, h0) = *self.origin.get_or_insert((device_us, arrival_ns));
        let p = (since(device_us, d0), since(arrival_ns, h0));
        self.last_d = Some(p.0);
        self.insert(p);
        if self.window.len() > self.capacity {
            self.evict_oldest();
        }
        self.fit.set(None);
    }

    fn clear(&mut self) {
        self.window.clear();
        self.sum_d = 0;
        self.older.clear();
        self.older_len = 0;
        self.newer.clear();
        self.origin = None;
        self.last_d = None;
    }

    /// Inserts `p` at its place in the window and in the hulls.
    fn insert(&mut self, p: Point) {
        // Frames arrive nearly in order: the place is at or near the end.
        let mut i = self.window.len();
        while i > 0 && self.window[i - 1] > p {
            i -= 1;
        }
        self.sum_d += i128::from(p.0);
        if self.batch {
            self.window.insert(i, p);
        } else if i >= self.older_len {
            // Undo the newer chain's pushes of the frames after `p`, and redo them after it.
            for _ in i..self.window.len() {
                self.newer.undo();
            }
            self.window.insert(i, p);
            for k in i..self.window.len() {
                self.newer.push(self.window[k]);
            }
        } else {
            // Behind the newer part (rare: just after the older chain was rebuilt).
            self.window.insert(i, p);
            self.rebuild_older();
        }
    }

    /// Drops the window's oldest frame.
    fn evict_oldest(&mut self) {
        if !self.batch && self.older_len == 0 {
            self.rebuild_older();
        }
        if let Some(p) = self.window.pop_front() {
            self.sum_d -= i128::from(p.0);
            if !self.batch {
                self.older.undo();
                self.older_len -= 1;
            }
        }
    }

    /// Makes the whole window the older chain (pushed from its newest frame back).
    fn rebuild_older(&mut self) {
        self.newer.clear();
        self.older.clear();
        for &p in self.window.iter().rev() {
            self.older.push(p);
        }
        self.older_len = self.window.len();
    }

    /// The lower hull of the whole window, in increasing device time, into `hull`: the lower
    /// hull of the two chains' vertices.
    fn merged_hull(&self, hull: &mut Vec<Point>) {
        hull.clear();
        for p in self.older.vertices().chain(self.newer.vertices()) {
            push_lower(hull, p, false, |_| {});
        }
    }

    /// The lower hull of the window (tests).
    #[cfg(test)]
    fn hull(&self) -> Vec<Point> {
        let mut h = Vec::new();
        self.merged_hull(&mut h);
        h
    }

    /// The fit of the current window; `None` before the first frame.
    fn fit(&self) -> Option<Fit> {
        if self.window.is_empty() {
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
        let mut scratch = self.scratch.borrow_mut();
        let (hull, sorted) = &mut *scratch;
        let n = self.window.len();
        let sum_d = if self.batch {
            sorted.clear();
            sorted.extend(self.window.iter().copied());
            sorted.sort_unstable();
            batch_lower_hull(sorted, hull);
            self.window.iter().map(|p| i128::from(p.0)).sum()
        } else {
            self.merged_hull(hull);
            self.sum_d
        };
        let span_us =
            self.window.back().map_or(0, |p| p.0) - self.window.front().map_or(0, |p| p.0);
        let slope = if span_us as f64 * 1e-6 >= MIN_SLOPE_SPAN_S {
            envelope_slope_at_mean(hull, sum_d, n)
        } else {
            1.0
        };
        // The highest line of this slope below every arrival: through the fastest one, a
        // vertex of the hull (the batch fit searches the whole window, as it did).
        let offset = |&(d, h): &Point| h as f64 * 1e-9 - slope * (d as f64 * 1e-6);
        let points: &[Point] = if self.batch { sorted } else { hull };
        let intercept = points.iter().map(offset).fold(f64::INFINITY, f64::min);
        let mut fit = Fit {
            intercept,
            slope,
            jitter_s: None,
        };
        if self.batch {
            fit.jitter_s = Some(self.jitter_of(&fit));
        }
        fit
    }

    /// RMS of the arrivals above the line of `fit`, s.
    fn jitter_of(&self, fit: &Fit) -> f64 {
        let var = self
            .window
            .iter()
            .map(|&(d, h)| {
                let r = h as f64 * 1e-9 - (fit.intercept + fit.slope * (d as f64 * 1e-6));
                r * r
            })
            .sum::<f64>()
            / self.window.len() as f64;
        var.sqrt()
    }

    /// Host time (ns, the arrivals' clock) of device time `device_us`; `None` before the first
    /// frame.
    pub fn to_host_ns(&self, device_us: u64) -> Option<u64> {
        let (d0, h0) = self.origin?;
        let f = self.fit()?;
        let d = since(device_us, d0) as f64 * 1e-6;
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
        self.fit()
            .map(|f| f.jitter_s.unwrap_or_else(|| self.jitter_of(&f)))
    }

    /// Frames in the window.
    pub fn samples(&self) -> usize {
        self.window.len()
    }

    /// How often the fit restarted (device restarts, long gaps).
    pub fn resets(&self) -> u64 {
        self.resets
    }
}

/// Slope (host s per device s) of the hull's edge at the window's mean device time
/// `sum_d / n` µs: the first edge ending at or after it (1 for a hull of one vertex).
fn envelope_slope_at_mean(hull: &[Point], sum_d: i128, n: usize) -> f64 {
    let n = n as i128;
    hull.windows(2)
        .find(|e| i128::from(e[1].0) * n >= sum_d)
        .map_or(1.0, |e| {
            (e[1].1 - e[0].1) as f64 / (e[1].0 - e[0].0) as f64 * 1e-3
        })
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

    /// Checks that `hull` is the lower convex hull of `points` by its definition, without the
    /// monotone chain: vertices from the window in increasing device time, every turn strictly
    /// convex, every point on or above the edge over its device time, and the ends the fastest
    /// points at the first and last device times.
    fn assert_is_lower_hull(hull: &[Point], points: &[Point], what: &str) {
        let mut sorted = points.to_vec();
        sorted.sort_unstable();
        let (Some(&first), Some(&last)) = (sorted.first(), sorted.last()) else {
            assert!(hull.is_empty(), "{what}: hull of nothing");
            return;
        };
        let fastest_at = |d: i64| sorted.iter().copied().find(|p| p.0 == d).unwrap();
        assert_eq!(
            hull.first(),
            Some(&fastest_at(first.0)),
            "{what}: first vertex"
        );
        assert_eq!(
            hull.last(),
            Some(&fastest_at(last.0)),
            "{what}: last vertex"
        );
        for v in hull {
            assert!(sorted.binary_search(v).is_ok(), "{what}: {v:?} not a frame");
        }
        for e in hull.windows(2) {
            assert!(e[0].0 < e[1].0, "{what}: vertices out of order");
        }
        for t in hull.windows(3) {
            assert!(
                cross(t[0], t[1], t[2]) > 0,
                "{what}: {t:?} not strictly convex"
            );
        }
        let mut k = 0;
        for &p in &sorted {
            while k + 2 < hull.len() && hull[k + 1].0 < p.0 {
                k += 1;
            }
            if hull.len() >= 2 {
                assert!(
                    cross(hull[k], hull[k + 1], p) >= 0,
                    "{what}: {p:?} below the edge {:?}",
                    &hull[k..k + 2]
                );
            }
        }
    }

    /// Arrival sequences like a device's and worse: mixed periods, frames of one device time
    /// (an optical frame and its estimate), estimates behind later IMU samples, exponential
    /// latencies, stalls whose frames arrive in a burst, stretches without jitter (collinear
    /// arrivals), arrivals out of host order, and device restarts.
    fn arrivals(seed: u64, frames: usize) -> Vec<(u64, u64)> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut out = Vec::with_capacity(frames);
        let (mut device_us, mut host_ns) = (5_000_000u64, 1_700_000_000_000_000_000u64);
        let mut stall_left = 0u32;
        let mut quiet_left = 0u32;
        while out.len() < frames {
            let step_us = match rng.random_range(0..10) {
                0 => 0,
                1..=6 => 10_000,
                _ => rng.random_range(1..15_000),
            };
            device_us += step_us;
            host_ns += step_us * 1_000 + rng.random_range(0..3);
            if rng.random_range(0..400) == 0 {
                stall_left = rng.random_range(5..60);
            }
            if rng.random_range(0..300) == 0 {
                quiet_left = rng.random_range(10..200);
            }
            let latency_ns = if quiet_left > 0 {
                quiet_left -= 1;
                1_000_000
            } else {
                let u: f64 = rng.random::<f64>().max(1e-12);
                1_000_000 + (-u.ln() * 300_000.0) as u64
            };
            let stalled_ns = if stall_left > 0 {
                stall_left -= 1;
                u64::from(stall_left) * 10_000_000
            } else {
                0
            };
            let arrival = host_ns + latency_ns.max(stalled_ns);
            out.push((device_us, arrival));
            match rng.random_range(0..40) {
                // An estimate of an earlier optical frame after this sample.
                0..=5 => {
                    let back = rng.random_range(0..25_000).min(device_us);
                    out.push((device_us - back, arrival + rng.random_range(0..50_000)));
                }
                // A frame that arrived before its predecessor.
                6 => out.push((device_us + 1, arrival - rng.random_range(0..2_000_000))),
                _ => {}
            }
            if out.len() % 2_500 > 2_497 {
                // The device restarts.
                device_us = rng.random_range(0..1_000_000);
            }
        }
        out.truncate(frames);
        out
    }

    #[test]
    fn the_incremental_hull_is_the_batch_hull() {
        for (seed, capacity, frames) in [
            (1, 3, 3_000),
            (2, 8, 6_000),
            (3, 17, 6_000),
            (4, 64, 6_000),
            (5, 256, 4_000),
            (6, WINDOW, 4_000),
        ] {
            let mut m = ClockModel::with_capacity(capacity);
            let mut reference = ClockModel {
                batch: true,
                ..ClockModel::with_capacity(capacity)
            };
            let (mut batch_hull, mut rebuilt, mut longest) = (Vec::new(), 0, 0);
            for (k, &(device_us, arrival_ns)) in arrivals(seed, frames).iter().enumerate() {
                let older_len = m.older_len;
                m.observe(device_us, arrival_ns);
                reference.observe(device_us, arrival_ns);
                rebuilt += usize::from(m.older_len > older_len);
                let what = format!("seed {seed}, capacity {capacity}, frame {k}");
                let window: Vec<Point> = m.window.iter().copied().collect();
                assert!(window.is_sorted(), "{what}: window out of order");
                assert_eq!(window, reference.window.iter().copied().collect::<Vec<_>>());
                batch_lower_hull(&window, &mut batch_hull);
                let hull = m.hull();
                assert_eq!(hull, batch_hull, "{what}");
                longest = longest.max(hull.len());
                if k % 7 == 0 || capacity < 100 {
                    assert_is_lower_hull(&hull, &window, &what);
                }
                // The fits agree: the same edge, so the same slope; the intercept of the batch
                // fit is the minimum over the whole window, the same vertex's to rounding.
                assert_eq!(m.drift_ppm(), reference.drift_ppm(), "{what}");
                let (a, b) = (m.to_host_ns(device_us), reference.to_host_ns(device_us));
                assert!(
                    a.unwrap().abs_diff(b.unwrap()) <= 1,
                    "{what}: {a:?} vs {b:?}"
                );
                let (ja, jb) = (m.jitter_s().unwrap(), reference.jitter_s().unwrap());
                assert!((ja - jb).abs() <= 1e-12 + 1e-9 * jb, "{what}: {ja} vs {jb}");
            }
            // The sequences exercise what the incremental hull must get right.
            assert!(m.resets() > 0 || frames < 5_000, "seed {seed}: no restart");
            assert!(
                rebuilt > 0,
                "seed {seed}: the older chain was never rebuilt"
            );
            assert!(
                longest >= 3,
                "seed {seed}: hulls of {longest} vertices at most"
            );
        }
    }
}
