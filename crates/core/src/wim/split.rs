//! Event splitting: trigger levels with hysteresis, a minimum idle time and margins, per lane.
//!
//! SiWIM cuts the continuous stream into events: an event starts when the lane's trigger signal
//! (the offset-free sum of its weighing channels) rises above the trigger level, and ends once it
//! has stayed below the lower release level for the minimum idle time; pre- and post-trigger
//! margins are kept. Samples live in a ring that spans block boundaries, addressed by a global
//! sample index, so an event can start in one block and end several blocks later.
//!
//! The release level is absolute: it holds only while the lane's zero level is right, and the
//! zero is tracked only while the bridge is empty. In dense traffic the gauges drift while the
//! levels are frozen, the empty bridge then reads above the release level and the event would
//! run to `max_len` (issue 14: 132 `too_long` rejects in 3 h of the hazard simulator, most of
//! them holding 0–3 trucks). So each lane also keeps short means of its trigger sum
//! ([`FlatWindow`]): when the last `min_idle` worth of them is flat (their range within the
//! release band) and below the trigger level, the bridge is empty again whatever the zero says —
//! a moving vehicle changes the sum by far more than the band within `min_idle`, a standing one
//! holds it above the trigger level — and the engine releases the event at the window's start
//! ([`LaneTrigger::release_at`]) and re-levels the lanes to the window's means.

/// Trigger parameters in samples.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TriggerParams {
    pub release_ratio: f64,
    pub min_idle: u64,
    pub pre: u64,
    pub post: u64,
    pub max_len: u64,
}

/// What a trigger step reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TriggerEvent {
    /// Nothing closed.
    None,
    /// An event closed: global sample range `[start, end)` including margins.
    Closed { start: u64, end: u64 },
    /// An event ran past `max_len` and was dropped.
    TooLong { start: u64, end: u64 },
}

/// One lane's trigger state machine.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LaneTrigger {
    /// `(first sample above the trigger level, last sample above the release level)`.
    active: Option<(u64, u64)>,
}

impl LaneTrigger {
    pub fn is_active(&self) -> bool {
        self.active.is_some()
    }

    /// Start of the running event (with pre-margin), if any.
    pub fn active_start(&self, p: &TriggerParams) -> Option<u64> {
        self.active.map(|(s, _)| s.saturating_sub(p.pre))
    }

    pub fn reset(&mut self) {
        self.active = None;
    }

    /// First sample above the trigger level of the running event, if any.
    pub fn triggered_at(&self) -> Option<u64> {
        self.active.map(|(s, _)| s)
    }

    /// Close the running event as if its sum had gone below the release level at
    /// `release` (> the trigger sample) and stayed there: `[start − pre, release + post)`,
    /// the end clamped to `now` (one past the latest sample walked). `None`, and nothing
    /// changed, when no event runs or it triggered at or after `release`.
    pub fn release_at(
        &mut self,
        release: u64,
        now: u64,
        p: &TriggerParams,
    ) -> Option<TriggerEvent> {
        let (start, _) = self.active?;
        if release <= start {
            return None;
        }
        self.active = None;
        Some(TriggerEvent::Closed {
            start: start.saturating_sub(p.pre),
            end: (release + p.post).min(now),
        })
    }

    /// Feed sample `idx` of value `x` with trigger level `on` (> 0).
    #[inline]
    pub fn step(&mut self, idx: u64, x: f64, on: f64, p: &TriggerParams) -> TriggerEvent {
        let off = on * p.release_ratio;
        match self.active {
            None => {
                if x > on {
                    self.active = Some((idx, idx));
                }
                TriggerEvent::None
            }
            Some((start, last)) => {
                let last = if x > off { idx } else { last };
                self.active = Some((start, last));
                if idx - start > p.max_len {
                    self.active = None;
                    return TriggerEvent::TooLong {
                        start: start.saturating_sub(p.pre),
                        end: idx,
                    };
                }
                if idx - last >= p.min_idle {
                    self.active = None;
                    return TriggerEvent::Closed {
                        start: start.saturating_sub(p.pre),
                        end: last + p.post + 1,
                    };
                }
                TriggerEvent::None
            }
        }
    }
}

/// Chunk means per flat window: the window is `FLAT_CHUNKS` chunks of `min_idle / FLAT_CHUNKS`
/// samples (16 samples, 31 ms, at 512 Hz and the default 0.25 s).
pub const FLAT_CHUNKS: usize = 8;

/// One lane's short means of its trigger sum, chunks aligned on the global sample index, and
/// the test of [`Self::flat`]: is the last window of `FLAT_CHUNKS` consecutive chunks flat?
///
/// A discontinuity of the index (the first sample, a gap, a restart) drops the chunk it falls
/// in and starts the run again, so its state never needs saving: a window always lies in
/// samples walked since the last discontinuity.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FlatWindow {
    /// Chunk length, samples (≥ 1).
    len: u64,
    /// The index expected next (a different one is a discontinuity).
    next: u64,
    /// Position in the chunk being summed, its sum, and whether it began before the last
    /// discontinuity (then it is dropped).
    pos: u64,
    acc: f64,
    top: f64,
    partial: bool,
    /// The latest chunks' means and highest samples, rings; `head` is the slot the next one
    /// goes in.
    means: [f64; FLAT_CHUNKS],
    tops: [f64; FLAT_CHUNKS],
    head: usize,
    /// Consecutive complete chunks in `means` (≤ `FLAT_CHUNKS`).
    run: usize,
}

impl FlatWindow {
    /// Chunks of `min_idle / FLAT_CHUNKS` samples (at least 1).
    pub fn new(min_idle: u64) -> Self {
        Self {
            len: (min_idle / FLAT_CHUNKS as u64).max(1),
            next: u64::MAX,
            pos: 0,
            acc: 0.0,
            top: f64::NEG_INFINITY,
            partial: true,
            means: [0.0; FLAT_CHUNKS],
            tops: [0.0; FLAT_CHUNKS],
            head: 0,
            run: 0,
        }
    }

    /// Samples in the window.
    pub fn window_len(&self) -> u64 {
        self.len * FLAT_CHUNKS as u64
    }

    /// Feed sample `idx` of the trigger sum; `true` when it completed a chunk.
    #[inline]
    pub fn push(&mut self, idx: u64, x: f64) -> bool {
        if idx != self.next {
            // One division per discontinuity, none per sample.
            self.pos = idx % self.len;
            self.acc = 0.0;
            self.top = f64::NEG_INFINITY;
            self.partial = self.pos != 0;
            self.run = 0;
        }
        self.next = idx.wrapping_add(1);
        self.acc += x;
        self.top = self.top.max(x);
        self.pos += 1;
        if self.pos < self.len {
            return false;
        }
        if self.partial {
            self.run = 0;
        } else {
            self.means[self.head] = self.acc / self.len as f64;
            self.tops[self.head] = self.top;
            self.head = (self.head + 1) % FLAT_CHUNKS;
            self.run = (self.run + 1).min(FLAT_CHUNKS);
        }
        self.pos = 0;
        self.acc = 0.0;
        self.top = f64::NEG_INFINITY;
        self.partial = false;
        true
    }

    /// The window of the last `FLAT_CHUNKS` chunks, `(first sample, mean of the sum)`, when it
    /// is complete, its chunk means lie within `band` of each other, no sample in it rises more
    /// than `band` above its mean (the release rule measured from the window's own level: a
    /// short excursion, a wheel at the span's end, is not averaged away), and its mean is below
    /// `below`. Call it when [`Self::push`] has just completed a chunk.
    pub fn flat(&self, band: f64, below: f64) -> Option<(u64, f64)> {
        if self.run < FLAT_CHUNKS {
            return None;
        }
        let (mut lo, mut hi, mut sum) = (f64::INFINITY, f64::NEG_INFINITY, 0.0);
        for m in self.means {
            lo = lo.min(m);
            hi = hi.max(m);
            sum += m;
        }
        let top = self.tops.iter().fold(f64::NEG_INFINITY, |a, b| a.max(*b));
        let mean = sum / FLAT_CHUNKS as f64;
        // A NaN mean fails the last test.
        (hi - lo <= band && top - mean <= band && mean < below)
            .then(|| (self.next - self.window_len(), mean))
    }
}

/// A ring of the most recent samples of every channel, addressed by global sample index.
///
/// One flat channel-major buffer (`data[ci·cap + slot]`); an invalid sample is stored as NaN, so
/// there is no separate validity mask to copy or check. A whole block can be written ahead of
/// the read position ([`Self::write_ahead`]) channel by channel, then walked sample by sample
/// with [`Self::advance`].
#[derive(Debug, Clone, PartialEq)]
pub struct SampleRing {
    cap: usize,
    /// Next global index to be read (every sample before it has been walked).
    next: u64,
    /// Its slot, `next % cap` (kept so the per-sample step needs no division).
    slot: usize,
    /// One past the highest global index written (≥ `next`).
    written: u64,
    /// No sample before this index is held (the index of the last [`Self::reset`]): a stream
    /// that restarts after a gap never hands out the NaNs from before it as samples.
    floor: u64,
    data: Vec<f32>,
}

impl SampleRing {
    pub fn new(channels: usize, cap: usize) -> Self {
        Self {
            cap,
            next: 0,
            slot: 0,
            written: 0,
            floor: 0,
            data: vec![f32::NAN; cap * channels],
        }
    }

    /// Global index of the next sample.
    pub fn next_index(&self) -> u64 {
        self.next
    }

    /// Oldest global index still held.
    pub fn oldest(&self) -> u64 {
        self.written.saturating_sub(self.cap as u64).max(self.floor)
    }

    /// Set channel `ci`'s sample at the read position.
    #[inline]
    pub fn push(&mut self, ci: usize, x: f32, ok: bool) {
        self.data[ci * self.cap + self.slot] = if ok { x } else { f32::NAN };
        self.written = self.written.max(self.next + 1);
    }

    /// Write channel `ci`'s next `xs.len()` samples (≤ capacity; invalid ones already NaN) from
    /// the read position on, without advancing it.
    pub fn write_ahead(&mut self, ci: usize, xs: &[f32]) {
        let n = xs.len().min(self.cap);
        let row = &mut self.data[ci * self.cap..(ci + 1) * self.cap];
        let first = (self.cap - self.slot).min(n);
        row[self.slot..self.slot + first].copy_from_slice(&xs[..first]);
        row[..n - first].copy_from_slice(&xs[first..n]);
        self.written = self.written.max(self.next + n as u64);
    }

    /// Advance after every channel's sample was pushed.
    #[inline]
    pub fn advance(&mut self) {
        self.next += 1;
        self.slot += 1;
        if self.slot == self.cap {
            self.slot = 0;
        }
        self.written = self.written.max(self.next);
    }

    /// Samples `[start, end)` of channel `ci` (invalid ones as NaN), if still held.
    pub fn extract(&self, ci: usize, start: u64, end: u64) -> Option<Vec<f64>> {
        let mut out = Vec::new();
        self.extract_into(ci, start, end, &mut out).then_some(out)
    }

    /// [`Self::extract`] into `out` (cleared first); `false` when the samples are not held.
    pub fn extract_into(&self, ci: usize, start: u64, end: u64, out: &mut Vec<f64>) -> bool {
        out.clear();
        if start < self.oldest() || end > self.next || start >= end {
            return false;
        }
        // One division for the first slot, then the (at most two) contiguous runs of the ring.
        let n = (end - start) as usize;
        let k0 = (start % self.cap as u64) as usize;
        let row = &self.data[ci * self.cap..(ci + 1) * self.cap];
        let first = (k0 + n).min(self.cap);
        out.reserve(n);
        out.extend(row[k0..first].iter().map(|x| f64::from(*x)));
        out.extend(row[..n - (first - k0)].iter().map(|x| f64::from(*x)));
        true
    }

    /// Samples `[start, end)` of channel `ci` less `offset`, invalid ones as 0, and how many
    /// were invalid; `None` when the samples are not held.
    pub fn extract_offset(
        &self,
        ci: usize,
        start: u64,
        end: u64,
        offset: f64,
    ) -> Option<(Vec<f64>, usize)> {
        if start < self.oldest() || end > self.next || start >= end {
            return None;
        }
        let n = (end - start) as usize;
        let k0 = (start % self.cap as u64) as usize;
        let row = &self.data[ci * self.cap..(ci + 1) * self.cap];
        let first = (k0 + n).min(self.cap);
        let mut bad = 0;
        let mut out = Vec::with_capacity(n);
        for x in row[k0..first].iter().chain(&row[..n - (first - k0)]) {
            out.push(if x.is_finite() {
                f64::from(*x) - offset
            } else {
                bad += 1;
                0.0
            });
        }
        Some((out, bad))
    }

    /// Forget everything and restart at global index `next`.
    pub fn reset(&mut self, next: u64) {
        self.next = next;
        self.written = next;
        self.floor = next;
        self.slot = (next % self.cap as u64) as usize;
        self.data.iter_mut().for_each(|x| *x = f32::NAN);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const P: TriggerParams = TriggerParams {
        release_ratio: 0.5,
        min_idle: 10,
        pre: 5,
        post: 7,
        max_len: 1000,
    };

    #[test]
    fn hysteresis_keeps_one_event_through_a_dip_and_margins_are_added() {
        // Signal: 0 until 100, 2.0 on 100..150, 0.7 (above release 0.5, below trigger 1) on
        // 150..160, 2.0 on 160..200, then 0. One event: [100 − 5, 199 + 7 + 1) = [95, 207).
        let mut t = LaneTrigger::default();
        let mut events = vec![];
        for i in 0..400u64 {
            let x = match i {
                100..150 | 160..200 => 2.0,
                150..160 => 0.7,
                _ => 0.0,
            };
            if let TriggerEvent::Closed { start, end } = t.step(i, x, 1.0, &P) {
                events.push((start, end));
            }
        }
        assert_eq!(events, vec![(95, 207)]);
    }

    #[test]
    fn a_gap_longer_than_min_idle_splits_two_events() {
        let mut t = LaneTrigger::default();
        let mut n = 0;
        for i in 0..400u64 {
            let x = if (50..80).contains(&i) || (95..120).contains(&i) {
                2.0
            } else {
                0.0
            };
            if matches!(t.step(i, x, 1.0, &P), TriggerEvent::Closed { .. }) {
                n += 1;
            }
        }
        assert_eq!(n, 2);
    }

    #[test]
    fn too_long_events_are_reported() {
        let mut t = LaneTrigger::default();
        let p = TriggerParams { max_len: 50, ..P };
        let r: Vec<_> = (0..100u64)
            .map(|i| t.step(i, 2.0, 1.0, &p))
            .filter(|e| *e != TriggerEvent::None)
            .collect();
        assert_eq!(r[0], TriggerEvent::TooLong { start: 0, end: 51 });
    }

    /// `P` with a 16-sample minimum idle: flat windows of 8 chunks of 2 samples.
    const P16: TriggerParams = TriggerParams { min_idle: 16, ..P };

    /// What a rule reported, with the sample index it reported at.
    type Reports = Vec<(u64, TriggerEvent)>;

    /// The old rule alone and with the flat window on `x(i)` (trigger level 1, release 0.5,
    /// band 0.5), for `n` samples.
    fn both_rules(n: u64, x: impl Fn(u64) -> f64) -> (Reports, Reports) {
        let p = TriggerParams {
            max_len: 200,
            ..P16
        };
        let (mut old, mut new) = (LaneTrigger::default(), LaneTrigger::default());
        let mut flat = FlatWindow::new(p.min_idle);
        let (mut a, mut b) = (vec![], vec![]);
        for i in 0..n {
            let v = x(i);
            let e = old.step(i, v, 1.0, &p);
            if e != TriggerEvent::None {
                a.push((i, e));
            }
            let mut e = new.step(i, v, 1.0, &p);
            if flat.push(i, v)
                && let Some((w, _)) = flat.flat(0.5, 1.0)
                && let Some(r) = new.release_at(w, i + 1, &p)
            {
                e = r;
            }
            if e != TriggerEvent::None {
                b.push((i, e));
            }
        }
        (a, b)
    }

    #[test]
    fn a_drifted_level_is_released_on_the_flat_window_where_the_release_level_is_stuck() {
        // 0 until 100, a vehicle (2.0) on 100..150, then the empty bridge at 0.7 — above the
        // release level 0.5, below the trigger level 1: the zero level drifted while frozen.
        // The release level never lets go: too long at max_len, [100 − 5, 301) at sample 301.
        // The flat window: chunks of 2 aligned on even indices, the first wholly at 0.7 is
        // [150, 152), the window [150, 166) completes at sample 165 → released at 150:
        // [100 − 5, 150 + 7) = [95, 157).
        let x = |i: u64| match i {
            100..150 => 2.0,
            150.. => 0.7,
            _ => 0.0,
        };
        let (old, new) = both_rules(400, x);
        assert_eq!(
            old,
            vec![(
                301,
                TriggerEvent::TooLong {
                    start: 95,
                    end: 301
                }
            )]
        );
        assert_eq!(
            new,
            vec![(
                165,
                TriggerEvent::Closed {
                    start: 95,
                    end: 157
                }
            )]
        );
        // With the level right (0 after the vehicle) both rules close the same event at the
        // same sample: the release level first ([95, 157) at 149 + 16 = 165 as well: the old
        // rule's idle count ends on the sample the window completes; the old one is reported).
        let x0 = |i: u64| if (100..150).contains(&i) { 2.0 } else { 0.0 };
        let (old, new) = both_rules(400, x0);
        assert_eq!(
            old,
            vec![(
                165,
                TriggerEvent::Closed {
                    start: 95,
                    end: 157
                }
            )]
        );
        assert_eq!(new, old);
    }

    #[test]
    fn a_standing_load_a_spike_or_a_moving_response_is_not_flat() {
        // Standing above the trigger level (a vehicle stopped on the bridge: 1.2 > 1): never
        // released by either rule; too long at max_len.
        let (_, new) = both_rules(400, |i| if i >= 100 { 1.2 } else { 0.0 });
        assert_eq!(
            new,
            vec![(
                301,
                TriggerEvent::TooLong {
                    start: 95,
                    end: 301
                }
            )]
        );
        // Spikes every 8 samples on a 0.3 level after the vehicle, below the trigger level and
        // above the release level (the old rule never lets go). 0.65 high: every window holds
        // two, its mean 0.3 + 2·0.65/16 = 0.381, top 0.95 − 0.381 = 0.569 above the band 0.5
        // (its chunk means, 0.3 and 0.625, within it) — not flat, too long. 0.4 high: top
        // 0.7 − 0.35 = 0.35 within the band — released on the first window, [95, 157) at 165.
        let spikes = |h: f64| {
            move |i: u64| match i {
                100..150 => 2.0,
                150.. if i.is_multiple_of(8) => 0.3 + h,
                150.. => 0.3,
                _ => 0.0,
            }
        };
        let (old, new) = both_rules(400, spikes(0.65));
        assert_eq!(
            old,
            vec![(
                301,
                TriggerEvent::TooLong {
                    start: 95,
                    end: 301
                }
            )]
        );
        assert_eq!(new, old);
        let (old, new) = both_rules(400, spikes(0.4));
        assert_eq!(
            old,
            vec![(
                301,
                TriggerEvent::TooLong {
                    start: 95,
                    end: 301
                }
            )]
        );
        assert_eq!(
            new,
            vec![(
                165,
                TriggerEvent::Closed {
                    start: 95,
                    end: 157
                }
            )]
        );
        // A response moving by 0.05 a sample (a vehicle entering or leaving): chunk means 0.7
        // apart across the window, never flat while it stays below the trigger level.
        let mut f = FlatWindow::new(16);
        for i in 0..16 {
            f.push(i, 0.05 * i as f64);
        }
        assert_eq!(f.flat(0.5, 1.0), None);
        // The same values constant: flat, window [0, 16), its mean.
        let mut f = FlatWindow::new(16);
        for i in 0..16 {
            f.push(i, 0.3);
        }
        assert_eq!(f.flat(0.5, 1.0), Some((0, 0.3)));
    }

    #[test]
    fn a_discontinuity_drops_its_chunk_and_starts_the_window_again() {
        // Chunks of 2: samples 0..9, then a jump to 21 (a gap): the chunk [20, 22) began before
        // it and is dropped, the window needs 8 whole chunks after it: [22, 38), complete at 37.
        let mut f = FlatWindow::new(16);
        assert_eq!(f.window_len(), 16);
        let mut first = None;
        for i in (0..10).chain(21..60) {
            if f.push(i, 0.1) && first.is_none() {
                first = f.flat(0.5, 1.0).map(|(w, _)| (i, w));
            }
        }
        assert_eq!(first, Some((37, 22)));
        // A NaN sum in a chunk: its mean is NaN, no window holding it is flat.
        let mut f = FlatWindow::new(16);
        for i in 0..16 {
            f.push(i, if i == 5 { f64::NAN } else { 0.1 });
        }
        assert_eq!(f.flat(0.5, 1.0), None);
    }

    #[test]
    fn release_at_needs_an_event_triggered_before_the_window() {
        let mut t = LaneTrigger::default();
        assert_eq!(t.release_at(10, 20, &P16), None);
        t.step(50, 2.0, 1.0, &P16);
        assert_eq!(t.triggered_at(), Some(50));
        assert_eq!(
            t.release_at(50, 70, &P16),
            None,
            "triggered inside the window"
        );
        assert!(t.is_active());
        // The end clamps to the samples walked: 51 + 7 = 58 > 56.
        assert_eq!(
            t.release_at(51, 56, &P16),
            Some(TriggerEvent::Closed { start: 45, end: 56 })
        );
        assert!(!t.is_active());
    }

    #[test]
    fn ring_spans_wraparound_and_refuses_lost_samples() {
        let mut r = SampleRing::new(1, 8);
        for i in 0..20 {
            r.push(0, i as f32, i != 15);
            r.advance();
        }
        let x = r.extract(0, 13, 18).unwrap();
        assert_eq!(x[0], 13.0);
        assert!(x[2].is_nan());
        assert_eq!(x[4], 17.0);
        assert!(r.extract(0, 11, 14).is_none());
    }

    #[test]
    fn writing_ahead_across_the_wrap_reads_back_as_pushing_one_by_one() {
        // Capacity 8, two channels: indices 0..5 pushed one by one, then 6 samples written ahead
        // (slots 5, 6, 7, 0, 1, 2) and walked. Reference: the values written, sample for sample.
        let mut r = SampleRing::new(2, 8);
        for i in 0..5 {
            r.push(0, i as f32, true);
            r.push(1, -(i as f32), true);
            r.advance();
        }
        let ahead: Vec<f32> = (5..11).map(|i| i as f32).collect();
        r.write_ahead(0, &ahead);
        r.write_ahead(1, &[f32::NAN; 6]);
        // Index 2 is now overwritten (slot 2 = index 10): the oldest held index is 3.
        assert_eq!(r.oldest(), 3);
        assert!(r.extract(0, 4, 6).is_none(), "not walked yet");
        for _ in 0..6 {
            r.advance();
        }
        let x = r.extract(0, 3, 11).unwrap();
        assert_eq!(x, (3..11).map(f64::from).collect::<Vec<_>>());
        let y = r.extract(1, 3, 6).unwrap();
        assert_eq!(y[..2], [-3.0, -4.0]);
        assert!(y[2].is_nan());
    }
}
