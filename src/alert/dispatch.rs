//! The webhook dispatcher: one task per receiver drains that receiver's outbox queue oldest
//! first, with backoff, Retry-After, a circuit breaker and signed requests.
//!
//! Delivery is at-least-once and in order per receiver: the head of the queue is retried until
//! the receiver answers 2xx, and only then does the next row go out (head-of-line blocking is
//! what keeps the order). Nothing is ever dropped; a row that keeps failing stays at the head and
//! is visible in [`Store::outbox_stats`].

use std::collections::HashMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, SystemTime};

use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use serde::{Deserialize, Serialize};
use tokio::sync::watch;
use tokio::time::Instant;

use super::AlertError;
use super::sign;
use crate::config::alert::{AlertConfig, Receiver};
use crate::model::time::now_ns;
use crate::store::{OutboxRow, Store};

/// Circuit-breaker state of a receiver.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BreakerState {
    /// Requests flow.
    Closed,
    /// Too many consecutive failures: no request until the cool-down ends.
    Open,
    /// Cool-down over: one probe request decides between Closed and Open.
    HalfOpen,
}

/// Circuit breaker (Nygard's pattern): open after `threshold` consecutive failures, one half-open
/// probe after `cooldown`. Pure state machine, driven with explicit instants.
#[derive(Debug, Clone)]
pub struct CircuitBreaker {
    threshold: u32,
    cooldown: Duration,
    failures: u32,
    state: BreakerState,
    open_until: Option<Instant>,
    /// Number of times the breaker has opened.
    pub opened_total: u64,
}

impl CircuitBreaker {
    pub fn new(threshold: u32, cooldown: Duration) -> Self {
        Self {
            threshold: threshold.max(1),
            cooldown,
            failures: 0,
            state: BreakerState::Closed,
            open_until: None,
            opened_total: 0,
        }
    }

    pub fn state(&self) -> BreakerState {
        self.state
    }

    /// `Ok(())` when a request may go out at `now` (moving Open → HalfOpen once the cool-down
    /// is over), `Err(t)` with the instant the breaker allows the next probe.
    pub fn permit(&mut self, now: Instant) -> Result<(), Instant> {
        match (self.state, self.open_until) {
            (BreakerState::Open, Some(until)) if now < until => Err(until),
            (BreakerState::Open, _) => {
                self.state = BreakerState::HalfOpen;
                Ok(())
            }
            _ => Ok(()),
        }
    }

    pub fn on_success(&mut self) {
        self.failures = 0;
        self.state = BreakerState::Closed;
        self.open_until = None;
    }

    pub fn on_failure(&mut self, now: Instant) {
        self.failures = self.failures.saturating_add(1);
        if self.state == BreakerState::HalfOpen || self.failures >= self.threshold {
            if self.state != BreakerState::Open {
                self.opened_total += 1;
            }
            self.state = BreakerState::Open;
            self.open_until = Some(now + self.cooldown);
        }
    }
}

/// What one delivery attempt came to.
#[derive(Debug, Clone, PartialEq)]
pub enum Attempt {
    /// 2xx.
    Delivered { status: u16 },
    /// 429: the receiver is alive but throttling; does not count towards the breaker.
    Throttled { retry_after: Option<Duration> },
    /// Any other status, a timeout or a connection error.
    Failed {
        status: Option<u16>,
        retry_after: Option<Duration>,
        error: String,
    },
}

/// Parses a Retry-After value: delay-seconds or an HTTP date (relative to `now`).
pub fn parse_retry_after(value: &str, now: SystemTime) -> Option<Duration> {
    let v = value.trim();
    if let Ok(secs) = v.parse::<u64>() {
        return Some(Duration::from_secs(secs));
    }
    let at = httpdate::parse_http_date(v).ok()?;
    Some(at.duration_since(now).unwrap_or(Duration::ZERO))
}

/// Exponential backoff with full jitter (AWS architecture blog, "Exponential Backoff and
/// Jitter"): the `n`-th consecutive failure (from 1) waits uniform[0, min(cap, base·2^(n-1))].
pub fn full_jitter(rng: &mut StdRng, n: u32, base: Duration, cap: Duration) -> Duration {
    let ceiling = base
        .saturating_mul(1u32 << n.saturating_sub(1).min(30))
        .min(cap);
    let ms = ceiling.as_millis() as u64;
    if ms == 0 {
        return Duration::ZERO;
    }
    Duration::from_millis(rng.random_range(0..=ms))
}

/// The wait before the next attempt after `attempt`, given `streak` consecutive failures
/// (including this one). Retry-After, when present on 429/503, replaces the jittered backoff,
/// clipped to `max_retry_after`.
pub fn retry_delay(attempt: &Attempt, streak: u32, r: &Receiver, rng: &mut StdRng) -> Duration {
    let cap = Duration::from_millis(r.max_retry_after_ms);
    match attempt {
        Attempt::Delivered { .. } => Duration::ZERO,
        Attempt::Throttled {
            retry_after: Some(d),
        }
        | Attempt::Failed {
            retry_after: Some(d),
            ..
        } => (*d).min(cap),
        _ => full_jitter(
            rng,
            streak.max(1),
            Duration::from_millis(r.backoff_initial_ms),
            Duration::from_millis(r.backoff_max_ms),
        ),
    }
}

/// Delivery counters of one receiver.
#[derive(Debug, Default)]
struct Counters {
    delivered: AtomicU64,
    failed: AtomicU64,
    throttled: AtomicU64,
    breaker_opened: AtomicU64,
    /// 0 closed, 1 open, 2 half-open.
    breaker_state: AtomicU64,
}

/// A snapshot of one receiver's counters (the API renders them for Prometheus).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReceiverMetrics {
    pub receiver: String,
    pub delivered: u64,
    pub failed: u64,
    pub throttled: u64,
    pub breaker_opened: u64,
    pub breaker_state: BreakerState,
}

/// A cheap, cloneable handle on a running dispatcher: wake it after enqueueing, read metrics.
#[derive(Debug, Clone)]
pub struct DispatcherHandle {
    wake: Arc<watch::Sender<u64>>,
    counters: Arc<HashMap<String, Counters>>,
}

impl DispatcherHandle {
    /// Tells every receiver task to look at the outbox now.
    pub fn wake(&self) {
        self.wake.send_modify(|v| *v = v.wrapping_add(1));
    }

    /// Counters per receiver, sorted by name.
    pub fn metrics(&self) -> Vec<ReceiverMetrics> {
        let mut out: Vec<ReceiverMetrics> = self
            .counters
            .iter()
            .map(|(name, c)| ReceiverMetrics {
                receiver: name.clone(),
                delivered: c.delivered.load(Ordering::Relaxed),
                failed: c.failed.load(Ordering::Relaxed),
                throttled: c.throttled.load(Ordering::Relaxed),
                breaker_opened: c.breaker_opened.load(Ordering::Relaxed),
                breaker_state: match c.breaker_state.load(Ordering::Relaxed) {
                    1 => BreakerState::Open,
                    2 => BreakerState::HalfOpen,
                    _ => BreakerState::Closed,
                },
            })
            .collect();
        out.sort_by(|a, b| a.receiver.cmp(&b.receiver));
        out
    }
}

/// Drains the webhook outbox to the configured receivers.
pub struct Dispatcher {
    store: Store,
    config: AlertConfig,
    handle: DispatcherHandle,
    seed: u64,
}

impl Dispatcher {
    /// Validates the receivers (unique names, http(s) URLs) and prepares the dispatcher.
    pub fn new(store: Store, config: AlertConfig) -> Result<Self, AlertError> {
        let mut counters = HashMap::new();
        for r in &config.receivers {
            if r.name.is_empty() {
                return Err(AlertError::Config("a receiver has an empty name".into()));
            }
            let url = reqwest::Url::parse(&r.url).map_err(|e| {
                AlertError::Config(format!("receiver {}: url {:?}: {e}", r.name, r.url))
            })?;
            if !matches!(url.scheme(), "http" | "https") {
                return Err(AlertError::Config(format!(
                    "receiver {}: url must be http or https, got {:?}",
                    r.name, r.url
                )));
            }
            if counters
                .insert(r.name.clone(), Counters::default())
                .is_some()
            {
                return Err(AlertError::Config(format!(
                    "duplicate receiver name {:?}",
                    r.name
                )));
            }
        }
        let (wake, _) = watch::channel(0u64);
        Ok(Self {
            store,
            config,
            handle: DispatcherHandle {
                wake: Arc::new(wake),
                counters: Arc::new(counters),
            },
            seed: 0x5eed_b71d_6e00_0001,
        })
    }

    /// Seeds the jitter RNG (receiver `i` uses `seed + i`), for reproducible tests.
    pub fn with_seed(mut self, seed: u64) -> Self {
        self.seed = seed;
        self
    }

    pub fn handle(&self) -> DispatcherHandle {
        self.handle.clone()
    }

    /// Runs one task per receiver until `shutdown` turns true (or its sender is dropped). An
    /// attempt in flight at shutdown is finished (bounded by the request timeout).
    pub async fn run(self, shutdown: watch::Receiver<bool>) {
        let mut tasks = tokio::task::JoinSet::new();
        for (i, r) in self.config.receivers.iter().enumerate() {
            let worker = Worker {
                store: self.store.clone(),
                receiver: r.clone(),
                external_poll: Duration::from_millis(self.config.poll_interval_ms.max(10)),
                rng: StdRng::seed_from_u64(self.seed.wrapping_add(i as u64)),
                breaker: CircuitBreaker::new(
                    r.breaker_failures,
                    Duration::from_millis(r.breaker_cooldown_ms),
                ),
                handle: self.handle.clone(),
                wake: self.handle.wake.subscribe(),
                shutdown: shutdown.clone(),
            };
            tasks.spawn(worker.run());
        }
        while let Some(res) = tasks.join_next().await {
            if let Err(e) = res {
                tracing::error!(error = %e, "webhook worker ended abnormally");
            }
        }
    }

    /// Spawns [`Dispatcher::run`] on the current runtime.
    pub fn spawn(self, shutdown: watch::Receiver<bool>) -> tokio::task::JoinHandle<()> {
        tokio::spawn(self.run(shutdown))
    }
}

struct Worker {
    store: Store,
    receiver: Receiver,
    external_poll: Duration,
    rng: StdRng,
    breaker: CircuitBreaker,
    handle: DispatcherHandle,
    wake: watch::Receiver<u64>,
    shutdown: watch::Receiver<bool>,
}

impl Worker {
    fn counters(&self) -> &Counters {
        &self.handle.counters[&self.receiver.name]
    }

    fn stopping(&self) -> bool {
        *self.shutdown.borrow()
    }

    /// Sleeps until `deadline`, a wake-up (when `wakeable`) or shutdown; false on shutdown.
    async fn wait_until(&mut self, deadline: Instant, wakeable: bool) -> bool {
        let sleep = tokio::time::sleep_until(deadline);
        tokio::pin!(sleep);
        loop {
            tokio::select! {
                _ = &mut sleep => return true,
                r = self.shutdown.changed() => {
                    if r.is_err() || *self.shutdown.borrow() {
                        return false;
                    }
                }
                r = self.wake.changed(), if wakeable => {
                    if r.is_ok() {
                        return true;
                    }
                }
            }
        }
    }

    async fn run(mut self) {
        let client = match reqwest::Client::builder()
            .timeout(self.receiver.timeout())
            .connect_timeout(self.receiver.timeout())
            .user_agent(concat!("bridgewatch/", env!("CARGO_PKG_VERSION")))
            .build()
        {
            Ok(c) => c,
            Err(e) => {
                tracing::error!(receiver = %self.receiver.name, error = %e, "cannot build HTTP client");
                return;
            }
        };
        let mut streak: u32 = 0;
        loop {
            if self.stopping() {
                return;
            }
            let head = match self.store.outbox_head(&self.receiver.name).await {
                Ok(h) => h,
                Err(e) => {
                    tracing::warn!(receiver = %self.receiver.name, error = %e, "outbox read failed");
                    if !self
                        .wait_until(Instant::now() + self.external_poll, false)
                        .await
                    {
                        return;
                    }
                    continue;
                }
            };
            let Some(row) = head else {
                streak = 0;
                // Mark the current wake value as seen before waiting, so a wake that arrived
                // while we were reading is not lost (watch keeps the latest value).
                let _ = self.wake.borrow_and_update();
                if !self
                    .wait_until(Instant::now() + self.external_poll, true)
                    .await
                {
                    return;
                }
                continue;
            };
            if let Err(until) = self.breaker.permit(Instant::now()) {
                self.publish_breaker();
                if !self.wait_until(until, false).await {
                    return;
                }
                continue;
            }
            self.publish_breaker();
            let attempt = send(&client, &self.receiver, &row).await;
            match &attempt {
                Attempt::Delivered { status } => {
                    streak = 0;
                    self.breaker.on_success();
                    self.counters().delivered.fetch_add(1, Ordering::Relaxed);
                    if let Err(e) = self.store.mark_delivered(row.id, *status, now_ns()).await {
                        // Not marked: it will be sent again (at-least-once), never lost.
                        tracing::warn!(id = row.id, error = %e, "could not mark delivery");
                    }
                    tracing::debug!(receiver = %self.receiver.name, id = row.id, "webhook delivered");
                    self.publish_breaker();
                }
                Attempt::Throttled { .. } | Attempt::Failed { .. } => {
                    streak = streak.saturating_add(1);
                    let (status, error) = match &attempt {
                        Attempt::Throttled { .. } => {
                            self.counters().throttled.fetch_add(1, Ordering::Relaxed);
                            (Some(429), "429 Too Many Requests".to_string())
                        }
                        Attempt::Failed { status, error, .. } => {
                            let was_open = self.breaker.state() == BreakerState::Open;
                            self.breaker.on_failure(Instant::now());
                            if !was_open && self.breaker.state() == BreakerState::Open {
                                tracing::warn!(
                                    receiver = %self.receiver.name,
                                    cooldown_ms = self.receiver.breaker_cooldown_ms,
                                    "webhook circuit breaker open: no request to this receiver until the cool-down ends"
                                );
                            }
                            (*status, error.clone())
                        }
                        Attempt::Delivered { .. } => unreachable!(),
                    };
                    self.counters().failed.fetch_add(1, Ordering::Relaxed);
                    let delay = retry_delay(&attempt, streak, &self.receiver, &mut self.rng);
                    tracing::warn!(
                        receiver = %self.receiver.name, id = row.id, ?status, %error,
                        delay_ms = delay.as_millis() as u64, "webhook attempt failed, will retry"
                    );
                    let next = now_ns().saturating_add(delay.as_nanos() as i64);
                    if let Err(e) = self.store.mark_failed(row.id, status, &error, next).await {
                        tracing::warn!(id = row.id, error = %e, "could not record failure");
                    }
                    self.publish_breaker();
                    if !self.wait_until(Instant::now() + delay, false).await {
                        return;
                    }
                }
            }
        }
    }

    fn publish_breaker(&self) {
        let c = self.counters();
        c.breaker_opened
            .store(self.breaker.opened_total, Ordering::Relaxed);
        c.breaker_state.store(
            match self.breaker.state() {
                BreakerState::Closed => 0,
                BreakerState::Open => 1,
                BreakerState::HalfOpen => 2,
            },
            Ordering::Relaxed,
        );
    }
}

/// One signed POST of an outbox row.
async fn send(client: &reqwest::Client, r: &Receiver, row: &OutboxRow) -> Attempt {
    let ts = SystemTime::now()
        .duration_since(SystemTime::UNIX_EPOCH)
        .map(|d| d.as_secs() as i64)
        .unwrap_or(0);
    let mut req = client
        .post(&r.url)
        .header(reqwest::header::CONTENT_TYPE, "application/json")
        .header(sign::TIMESTAMP_HEADER, ts.to_string())
        .header(sign::DELIVERY_HEADER, row.id.to_string());
    if let Some(secret) = &r.secret {
        req = req.header(
            sign::SIGNATURE_HEADER,
            sign::signature(secret.as_bytes(), ts, row.payload.as_bytes()),
        );
    }
    match req.body(row.payload.clone()).send().await {
        Ok(resp) => {
            let status = resp.status().as_u16();
            let retry_after = resp
                .headers()
                .get(reqwest::header::RETRY_AFTER)
                .and_then(|v| v.to_str().ok())
                .and_then(|v| parse_retry_after(v, SystemTime::now()));
            if resp.status().is_success() {
                Attempt::Delivered { status }
            } else if status == 429 {
                Attempt::Throttled { retry_after }
            } else {
                Attempt::Failed {
                    status: Some(status),
                    // Retry-After is honoured on 503 (and 429 above) only, as RFC 9110 intends.
                    retry_after: if status == 503 { retry_after } else { None },
                    error: format!("HTTP {status}"),
                }
            }
        }
        Err(e) => Attempt::Failed {
            status: None,
            retry_after: None,
            error: if e.is_timeout() {
                "timeout".to_string()
            } else if e.is_connect() {
                format!("connect: {e}")
            } else {
                e.to_string()
            },
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn retry_after_seconds_and_http_date() {
        let now = SystemTime::UNIX_EPOCH + Duration::from_secs(784_111_777);
        assert_eq!(
            parse_retry_after("120", now),
            Some(Duration::from_secs(120))
        );
        // RFC 9110's example date Sun, 06 Nov 1994 08:49:37 GMT = 784111777 s; +30 s.
        assert_eq!(
            parse_retry_after("Sun, 06 Nov 1994 08:50:07 GMT", now),
            Some(Duration::from_secs(30))
        );
        // A date in the past means "now".
        assert_eq!(
            parse_retry_after("Sun, 06 Nov 1994 08:49:00 GMT", now),
            Some(Duration::ZERO)
        );
        assert_eq!(parse_retry_after("soon", now), None);
    }

    #[test]
    fn full_jitter_stays_under_the_capped_exponential_ceiling() {
        let mut rng = StdRng::seed_from_u64(7);
        let base = Duration::from_millis(100);
        let cap = Duration::from_millis(1_000);
        for n in 1..12u32 {
            // Ceiling = min(cap, base·2^(n-1)): 100, 200, 400, 800, 1000, 1000, … ms.
            let ceiling = (100u64 << (n - 1)).min(1_000);
            let mut max_seen = 0;
            for _ in 0..400 {
                let d = full_jitter(&mut rng, n, base, cap).as_millis() as u64;
                assert!(d <= ceiling, "n={n}: {d} > {ceiling}");
                max_seen = max_seen.max(d);
            }
            // 400 uniform draws: the largest is above 95 % of the ceiling with probability
            // 1 − 0.95^400 ≈ 1 − 1e-9.
            assert!(
                max_seen as f64 >= 0.95 * ceiling as f64,
                "n={n}: max {max_seen}"
            );
        }
    }

    #[test]
    fn breaker_opens_after_threshold_and_recovers_through_half_open() {
        let t0 = Instant::now();
        let mut b = CircuitBreaker::new(3, Duration::from_secs(10));
        for _ in 0..2 {
            b.on_failure(t0);
            assert_eq!(b.state(), BreakerState::Closed);
        }
        b.on_failure(t0);
        assert_eq!(b.state(), BreakerState::Open);
        assert_eq!(
            b.permit(t0 + Duration::from_secs(9)),
            Err(t0 + Duration::from_secs(10))
        );
        assert_eq!(b.permit(t0 + Duration::from_secs(10)), Ok(()));
        assert_eq!(b.state(), BreakerState::HalfOpen);
        // A failed probe re-opens immediately, a second cool-down.
        b.on_failure(t0 + Duration::from_secs(10));
        assert_eq!(b.state(), BreakerState::Open);
        assert_eq!(b.opened_total, 2);
        assert!(b.permit(t0 + Duration::from_secs(19)).is_err());
        assert!(b.permit(t0 + Duration::from_secs(20)).is_ok());
        b.on_success();
        assert_eq!(b.state(), BreakerState::Closed);
        b.on_failure(t0 + Duration::from_secs(21));
        assert_eq!(
            b.state(),
            BreakerState::Closed,
            "failure count restarts after success"
        );
    }

    #[test]
    fn retry_after_replaces_backoff_and_is_clipped() {
        let mut r = Receiver::new("x", "http://127.0.0.1:1/");
        r.max_retry_after_ms = 60_000;
        let mut rng = StdRng::seed_from_u64(1);
        let a = Attempt::Throttled {
            retry_after: Some(Duration::from_secs(7)),
        };
        assert_eq!(retry_delay(&a, 1, &r, &mut rng), Duration::from_secs(7));
        let a = Attempt::Failed {
            status: Some(503),
            retry_after: Some(Duration::from_secs(3_600)),
            error: String::new(),
        };
        assert_eq!(retry_delay(&a, 1, &r, &mut rng), Duration::from_secs(60));
        let a = Attempt::Failed {
            status: None,
            retry_after: None,
            error: String::new(),
        };
        assert!(retry_delay(&a, 1, &r, &mut rng) <= Duration::from_millis(r.backoff_initial_ms));
    }
}
