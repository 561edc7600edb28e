//! Time keeping for the schedule: a 64-bit microsecond clock extended from the 32-bit down-counting
//! PIT, periodic deadlines that count (and never accumulate) overruns, and loop-step statistics
//! for the status frames.

/// Extends a free-running 32-bit *down* counter (PIT channel loaded with `0xFFFF_FFFF`) to a
/// monotonic 64-bit tick count. Correct as long as it is sampled at least once per counter period
/// (2³² ticks: 119 s at the 36 MHz bus clock).
#[derive(Debug, Clone)]
pub struct TickExtender {
    last: u32,
    ticks: u64,
    ticks_per_us: u32,
}

impl TickExtender {
    /// `first` is the counter's value now; `ticks_per_us` its rate (36 for the 36 MHz bus).
    pub const fn new(first: u32, ticks_per_us: u32) -> Self {
        TickExtender {
            last: first,
            ticks: 0,
            ticks_per_us: if ticks_per_us == 0 { 1 } else { ticks_per_us },
        }
    }

    /// Feeds the counter's current value; returns microseconds since [`TickExtender::new`].
    pub fn update(&mut self, counter: u32) -> u64 {
        // Down counter: elapsed = last - now (mod 2^32).
        self.ticks += u64::from(self.last.wrapping_sub(counter));
        self.last = counter;
        self.now_us()
    }

    /// Microseconds at the last update.
    pub fn now_us(&self) -> u64 {
        self.ticks / u64::from(self.ticks_per_us)
    }
}

/// A periodic deadline: due every `period_us`, phase-locked to the first deadline so that jitter
/// does not accumulate. When the loop falls more than one period behind, the missed deadlines are
/// counted as overruns and skipped rather than replayed in a burst.
#[derive(Debug, Clone)]
pub struct Periodic {
    period_us: u64,
    next_us: u64,
    overruns: u32,
}

impl Periodic {
    /// First due at `start_us + period_us`.
    pub const fn new(start_us: u64, period_us: u64) -> Self {
        let period_us = if period_us == 0 { 1 } else { period_us };
        Periodic {
            period_us,
            next_us: start_us + period_us,
            overruns: 0,
        }
    }

    /// If the deadline has passed at `now_us`, returns the deadline's own time (the nominal tick,
    /// µs) and arms the next one.
    pub fn poll(&mut self, now_us: u64) -> Option<u64> {
        if now_us < self.next_us {
            return None;
        }
        let due = self.next_us;
        let behind = (now_us - due) / self.period_us;
        if behind > 0 {
            self.overruns = self
                .overruns
                .saturating_add(behind.min(u64::from(u32::MAX)) as u32);
        }
        self.next_us = due + (behind + 1) * self.period_us;
        Some(due)
    }

    /// As [`Periodic::poll`], but returns the newest deadline that has passed at `now_us` (the
    /// skipped ones are counted as overruns the same way): the time to stamp a reading taken
    /// late, which reflects now rather than the first deadline missed.
    pub fn poll_latest(&mut self, now_us: u64) -> Option<u64> {
        self.poll(now_us)?;
        Some(self.next_us - self.period_us)
    }

    /// Deadlines skipped because the loop was more than a period late.
    pub fn overruns(&self) -> u32 {
        self.overruns
    }

    /// The next deadline, µs.
    pub fn next_us(&self) -> u64 {
        self.next_us
    }

    /// The period, µs.
    pub fn period_us(&self) -> u64 {
        self.period_us
    }
}

/// Worst and mean duration of a repeated piece of work, reset at each report.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct StepStats {
    max_us: u32,
    sum_us: u64,
    count: u32,
}

impl StepStats {
    /// Records one step of `us` microseconds.
    pub fn record(&mut self, us: u32) {
        self.max_us = self.max_us.max(us);
        self.sum_us += u64::from(us);
        self.count = self.count.saturating_add(1);
    }

    /// Worst step since the last [`StepStats::take`], µs.
    pub fn max_us(&self) -> u32 {
        self.max_us
    }

    /// Mean step since the last take, µs (0 with no step).
    pub fn mean_us(&self) -> u32 {
        if self.count == 0 {
            0
        } else {
            (self.sum_us / u64::from(self.count)) as u32
        }
    }

    /// Steps recorded since the last take.
    pub fn count(&self) -> u32 {
        self.count
    }

    /// Returns the statistics and starts a new period.
    pub fn take(&mut self) -> StepStats {
        core::mem::take(self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn extender_handles_wrap_of_the_down_counter() {
        let mut t = TickExtender::new(100, 36);
        assert_eq!(t.update(64), 1); // 36 ticks = 1 µs
        // The counter wraps through 0: from 64 to 2^32 - 36 is 64 + 36 = 100 ticks, 136 in all.
        assert_eq!(t.update(u32::MAX - 35), 136 / 36);
        // Many wraps, each sampled within a period: the total is exact.
        let mut t = TickExtender::new(0, 36);
        let mut c = 0u32;
        for _ in 0..10 {
            c = c.wrapping_sub(3_600_000_000); // 100 s per step, < 119 s
            t.update(c);
        }
        assert_eq!(t.now_us(), 1_000_000_000);
    }

    #[test]
    fn periodic_is_phase_locked_and_counts_overruns() {
        let mut p = Periodic::new(0, 10_000);
        assert_eq!(p.poll(9_999), None);
        assert_eq!(p.poll(10_300), Some(10_000)); // late by 300 µs: next stays at 20 000
        assert_eq!(p.next_us(), 20_000);
        assert_eq!(p.overruns(), 0);
        // 3.5 periods late: 20k is returned, 30k, 40k and 50k are skipped and counted.
        assert_eq!(p.poll(55_000), Some(20_000));
        assert_eq!(p.overruns(), 3);
        assert_eq!(p.next_us(), 60_000);
        assert_eq!(p.poll(59_999), None);
    }

    #[test]
    fn poll_latest_returns_the_newest_passed_deadline() {
        let mut p = Periodic::new(0, 10_000);
        assert_eq!(p.poll_latest(9_999), None);
        assert_eq!(
            p.poll_latest(10_300),
            Some(10_000),
            "on time: the deadline itself"
        );
        // 179 ms late (after a long full-mode acquisition step): 20k..180k passed, 180k is the
        // newest; the 16 between are skipped and counted exactly as poll() counts them.
        assert_eq!(p.poll_latest(189_000), Some(180_000));
        assert_eq!(p.overruns(), 16);
        assert_eq!(p.next_us(), 190_000);
        let mut q = Periodic::new(0, 10_000);
        q.poll(10_300);
        assert_eq!(q.poll(189_000), Some(20_000));
        assert_eq!(q.overruns(), p.overruns());
    }

    #[test]
    fn step_stats_max_mean_and_reset() {
        let mut s = StepStats::default();
        for us in [100, 300, 200] {
            s.record(us);
        }
        assert_eq!((s.max_us(), s.mean_us(), s.count()), (300, 200, 3));
        let taken = s.take();
        assert_eq!(taken.max_us(), 300);
        assert_eq!((s.max_us(), s.mean_us(), s.count()), (0, 0, 0));
    }
}
