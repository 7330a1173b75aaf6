//! The async ends of the feed: a client that keeps a connection to a logger alive, and a server
//! that plays a logger for `bridgewatch simulate --tcp`.
//!
//! Resume (issue 15): after the logger's hello the client asks, with a resume frame, for the
//! blocks from the first one its owner has not committed; the server keeps a bounded ring of
//! recent items and sends again from there, so a daemon restart or a dropped connection loses
//! nothing the ring still holds. A logger that does not know the frame simply carries on; the
//! client then sees a seq jump, counted as a gap.

use std::collections::VecDeque;
use std::time::Duration;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::mpsc;
use tokio::task::JoinHandle;

use crate::ingest::IngestError;
use crate::ingest::validate::BlockValidator;
use crate::model::SourceItem;

use super::frame::{
    FrameDecoder, FrameKind, Gap, GapDetector, decode_item, decode_resume, encode_frame,
    encode_item, encode_resume,
};

/// How the client connects and reconnects.
#[derive(Debug, Clone)]
pub struct ClientOptions {
    /// First wait after a failed connection; doubled after each further failure.
    pub initial_backoff: Duration,
    /// Longest wait between attempts.
    pub max_backoff: Duration,
    /// A connection silent for this long (no frame, not even a heartbeat) is dropped.
    pub idle_timeout: Duration,
    /// Capacity of the event channel (back-pressure: the reader waits when it is full).
    pub channel_capacity: usize,
    /// Edge validation of blocks (`ingest::validate`): a refused block is not sent on; it is
    /// counted in the validator's shared counts and logged by it. `None`: every block passes.
    /// The previous-block time survives reconnections (a logger resending a block is refused).
    pub validator: Option<BlockValidator>,
    /// The first block `seq` the owner has not committed (a restart's resume point): the first
    /// connection asks the logger for the blocks from `resume_from_seq − resume_context_blocks`
    /// on, and a block after `resume_from_seq` is a gap from it. Later connections ask for the
    /// block after the last one received. `None`: no request on the first connection (the
    /// logger sends what it sends; later connections still ask).
    pub resume_from_seq: Option<u64>,
    /// Blocks before `resume_from_seq` to ask for as well (their items between blocks — truths,
    /// temperatures — are context the owner needs again; the owner skips the blocks). They are
    /// passed on without gap detection.
    pub resume_context_blocks: u64,
}

impl Default for ClientOptions {
    fn default() -> Self {
        Self {
            initial_backoff: Duration::from_millis(250),
            max_backoff: Duration::from_secs(30),
            idle_timeout: Duration::from_secs(30),
            channel_capacity: 64,
            validator: None,
            resume_from_seq: None,
            resume_context_blocks: 0,
        }
    }
}

/// What the client reports.
#[derive(Debug)]
pub enum FeedEvent {
    /// A connection to the logger was established.
    Connected,
    /// The connection ended (the reason says why); the client reconnects.
    Disconnected(String),
    /// Blocks were lost before the next block.
    Gap(Gap),
    /// An item from the logger.
    Item(SourceItem),
    /// A frame or payload was bad; only it was lost.
    Bad(String),
}

/// Connect to the logger at `addr` and keep reading until the receiver is dropped.
pub fn spawn_client(
    addr: String,
    options: ClientOptions,
) -> (mpsc::Receiver<FeedEvent>, JoinHandle<()>) {
    let (tx, rx) = mpsc::channel(options.channel_capacity.max(1));
    let handle = tokio::spawn(run_client(addr, options, tx));
    (rx, handle)
}

async fn run_client(addr: String, options: ClientOptions, tx: mpsc::Sender<FeedEvent>) {
    let mut backoff = options.initial_backoff;
    let mut gaps = GapDetector::default();
    // Before the first block of this run: blocks below `needed` are the requested context.
    let mut context_below = None;
    if let Some(seq) = options.resume_from_seq {
        gaps.expect(seq);
        context_below = Some(seq);
    }
    let mut validator = options.validator.clone();
    loop {
        let stream = match TcpStream::connect(&addr).await {
            Ok(s) => s,
            Err(e) => {
                tracing::warn!(%addr, error = %e, wait_ms = backoff.as_millis() as u64, "cannot connect to the logger");
                if tx.is_closed() {
                    return;
                }
                tokio::time::sleep(backoff).await;
                backoff = (backoff * 2).min(options.max_backoff);
                continue;
            }
        };
        backoff = options.initial_backoff;
        tracing::info!(%addr, "connected to the logger");
        if tx.send(FeedEvent::Connected).await.is_err() {
            return;
        }
        let mut state = ConnState {
            gaps: &mut gaps,
            context_below: &mut context_below,
            validator: validator.as_mut(),
        };
        let reason = match read_connection(stream, &options, &tx, &mut state).await {
            Ok(reason) => reason,
            Err(()) => return, // the receiver is gone
        };
        tracing::warn!(%addr, %reason, "logger connection ended");
        if tx.send(FeedEvent::Disconnected(reason)).await.is_err() {
            return;
        }
    }
}

/// What one connection's reader shares with the next.
struct ConnState<'a> {
    gaps: &'a mut GapDetector,
    context_below: &'a mut Option<u64>,
    validator: Option<&'a mut BlockValidator>,
}

impl ConnState<'_> {
    /// The seq to ask the logger for after its hello, if any.
    fn resume_request(&self, context_blocks: u64) -> Option<u64> {
        let next = self.gaps.next()?;
        Some(match self.context_below {
            Some(_) => next.saturating_sub(context_blocks),
            None => next,
        })
    }
}

/// Read one connection until it ends; `Err` when the receiver is gone.
async fn read_connection(
    mut stream: TcpStream,
    options: &ClientOptions,
    tx: &mpsc::Sender<FeedEvent>,
    state: &mut ConnState<'_>,
) -> Result<String, ()> {
    let mut decoder = FrameDecoder::new();
    let mut buf = vec![0u8; 64 * 1024];
    loop {
        let n = match tokio::time::timeout(options.idle_timeout, stream.read(&mut buf)).await {
            Err(_) => return Ok(format!("no data for {:?}", options.idle_timeout)),
            Ok(Err(e)) => return Ok(format!("read error: {e}")),
            Ok(Ok(0)) => return Ok("the logger closed the connection".into()),
            Ok(Ok(n)) => n,
        };
        decoder.push(&buf[..n]);
        while let Some(frame) = decoder.next_frame() {
            let event = match frame {
                Err(e) if e.is_fatal() => return Ok(e.to_string()),
                Err(e) => FeedEvent::Bad(e.to_string()),
                Ok(f) if f.kind == FrameKind::Hello => {
                    // Always a request, so the logger need not wait for one: without a
                    // position, `CARRY_ON` ("send what you have not sent").
                    let seq = state.resume_request(options.resume_context_blocks);
                    if let Some(seq) = seq {
                        tracing::info!(from_seq = seq, "asking the logger to resume");
                    }
                    let frame = encode_resume(seq.unwrap_or(CARRY_ON));
                    if let Err(e) = stream.write_all(&frame).await {
                        return Ok(format!("cannot send the resume request: {e}"));
                    }
                    continue;
                }
                Ok(f) => match decode_item(&f) {
                    Ok(Some(item)) => {
                        let context = match (&item, *state.context_below) {
                            (SourceItem::Block(b), Some(below)) if b.seq < below => true,
                            (SourceItem::Block(_), Some(_)) => {
                                *state.context_below = None;
                                false
                            }
                            _ => false,
                        };
                        if let SourceItem::Block(b) = &item
                            && !context
                            && let Some(gap) = state.gaps.observe(b.seq)
                        {
                            tracing::warn!(
                                first_missing = gap.first_missing,
                                count = gap.count,
                                "blocks lost"
                            );
                            tx.send(FeedEvent::Gap(gap)).await.map_err(|_| ())?;
                        }
                        if let (SourceItem::Block(b), Some(v)) =
                            (&item, state.validator.as_deref_mut())
                            && v.check(b, crate::model::time::now_ns()).is_err()
                        {
                            continue; // counted and logged by the validator
                        }
                        FeedEvent::Item(item)
                    }
                    Ok(None) => continue,
                    Err(reason) => FeedEvent::Bad(format!("{:?} frame: {reason}", f.kind)),
                },
            };
            tx.send(event).await.map_err(|_| ())?;
        }
    }
}

/// The resume request of a client that has no position: carry on with what was not sent yet.
pub const CARRY_ON: u64 = u64::MAX;

/// How [`serve`] keeps items for sending again.
#[derive(Debug, Clone)]
pub struct ServeOptions {
    /// Blocks kept for sending again besides the newest (0: only the item in hand, as a logger
    /// without a buffer). The items between blocks go with them.
    pub ring_blocks: usize,
    /// At most this much data time from the oldest kept block to the newest, ns (`None`: only
    /// `ring_blocks` bounds the ring).
    pub ring_span_ns: Option<i64>,
    /// Read the client's resume request after the hello (`false`: play an old logger that does
    /// not know the frame and carries on where it is).
    pub honour_resume: bool,
    /// How long to wait after the hello for a resume request before carrying on (a client
    /// that knows the frame sends one at once; an old one never does).
    pub resume_wait: Duration,
    /// Keep taking items from the iterator while no client is connected (a logger acquires
    /// whether anyone listens or not; right for a paced iterator). `false`: the iterator waits
    /// for a client (right for an unpaced one, which would otherwise run through the ring).
    pub advance_while_disconnected: bool,
    /// Once `items` has ended, keep serving the ring to clients that resume (until the future
    /// is dropped), instead of returning after the last item was sent.
    pub linger: bool,
}

impl Default for ServeOptions {
    fn default() -> Self {
        Self {
            ring_blocks: 3600,
            ring_span_ns: None,
            honour_resume: true,
            resume_wait: Duration::from_secs(5),
            advance_while_disconnected: false,
            linger: false,
        }
    }
}

/// One encoded item of the ring.
struct Entry {
    frame: Vec<u8>,
    /// `(seq, start_ns)` when the item is a block.
    block: Option<(u64, i64)>,
}

/// The logger's bounded ring of recent items, addressed by absolute item index.
struct Ring {
    entries: VecDeque<Entry>,
    /// Absolute index of `entries[0]`.
    base: u64,
    blocks: usize,
    newest_block_ns: Option<i64>,
    max_blocks: usize,
    span_ns: Option<i64>,
}

impl Ring {
    fn new(o: &ServeOptions) -> Self {
        Self {
            entries: VecDeque::new(),
            base: 0,
            blocks: 0,
            newest_block_ns: None,
            max_blocks: o.ring_blocks,
            span_ns: o.ring_span_ns,
        }
    }

    fn end(&self) -> u64 {
        self.base + self.entries.len() as u64
    }

    fn get(&self, abs: u64) -> Option<&Entry> {
        self.entries
            .get(usize::try_from(abs.checked_sub(self.base)?).ok()?)
    }

    fn push(&mut self, e: Entry) {
        if let Some((_, t)) = e.block {
            self.blocks += 1;
            self.newest_block_ns = Some(t);
        }
        self.entries.push_back(e);
        loop {
            let too_many = self.blocks > self.max_blocks.saturating_add(1);
            let oldest = self.entries.iter().find_map(|e| e.block.map(|(_, t)| t));
            let too_old = match (self.span_ns, oldest, self.newest_block_ns) {
                (Some(span), Some(old), Some(new)) => new.saturating_sub(old) > span,
                _ => false,
            };
            if !(too_many || too_old) {
                break;
            }
            let Some(front) = self.entries.pop_front() else {
                break;
            };
            self.base += 1;
            if front.block.is_some() {
                self.blocks -= 1;
            }
        }
    }

    /// Where a resume from block `seq` starts: after the last kept block before `seq` (so the
    /// items between that block and `seq` are sent again too); the ring's start when it holds
    /// no block before `seq` (the request is older than the ring: the client sees a gap).
    fn position_for(&self, seq: u64) -> u64 {
        let mut pos = self.base;
        for (i, e) in self.entries.iter().enumerate() {
            if let Some((s, _)) = e.block
                && s < seq
            {
                pos = self.base + i as u64 + 1;
            }
        }
        pos
    }

    /// The seq of the first kept block at or after absolute index `abs`.
    fn first_seq_from(&self, abs: u64) -> Option<u64> {
        let skip = usize::try_from(abs.saturating_sub(self.base)).ok()?;
        self.entries
            .iter()
            .skip(skip)
            .find_map(|e| e.block.map(|(s, _)| s))
    }
}

/// Reads frames until a resume request; `None` if the stream ends or is not framed.
async fn read_resume(s: &mut TcpStream) -> Option<u64> {
    let mut dec = FrameDecoder::new();
    let mut buf = [0u8; 256];
    loop {
        while let Some(f) = dec.next_frame() {
            match f {
                Ok(f) if f.kind == FrameKind::Resume => return decode_resume(&f).ok(),
                Ok(_) => {}
                Err(_) => return None,
            }
        }
        let n = s.read(&mut buf).await.ok()?;
        if n == 0 {
            return None;
        }
        dec.push(&buf[..n]);
    }
}

/// Play a logger: accept connections on `listener` and send the items of `items`, in order, to
/// whichever client is connected. Every connection starts with a hello frame carrying `hello`;
/// then (with `options.honour_resume`) the client's resume request, if one comes within
/// `options.resume_wait`, moves the send position back into the ring of recent items
/// (`docs/tcp-feed.md`, "Resume"). Without a request the client gets what was not yet sent
/// (the item whose write failed first), or, when that fell out of the ring, its oldest item.
/// `items` is read on a thread of its own (it may sleep to pace). Returns the number of items
/// taken from `items` once all of them were sent.
pub async fn serve<I>(
    listener: &TcpListener,
    items: I,
    hello: serde_json::Value,
    options: &ServeOptions,
) -> Result<u64, IngestError>
where
    I: IntoIterator<Item = SourceItem>,
    I::IntoIter: Send + 'static,
{
    let hello = encode_frame(FrameKind::Hello, hello.to_string().as_bytes());
    let (tx, mut rx) = mpsc::channel::<Result<Entry, IngestError>>(16);
    let iter = items.into_iter();
    std::thread::Builder::new()
        .name("feed-items".into())
        .spawn(move || {
            for item in iter {
                let block = match &item {
                    SourceItem::Block(b) => Some((b.seq, b.start_ns)),
                    _ => None,
                };
                let e = encode_item(&item).map(|frame| Entry { frame, block });
                if tx.blocking_send(e).is_err() {
                    return;
                }
            }
        })
        .map_err(|source| IngestError::Io {
            context: "cannot start the feed's item thread".into(),
            source,
        })?;
    let mut ring = Ring::new(options);
    let mut next = 0u64;
    let mut produced = 0u64;
    let mut done = false;
    let mut conn: Option<TcpStream> = None;
    /// What woke the loop while it had nothing to send.
    enum Wake {
        Item(Option<Result<Entry, IngestError>>),
        Client(std::io::Result<(TcpStream, std::net::SocketAddr)>),
        Gone,
        Nothing,
    }
    loop {
        if next < ring.base {
            tracing::warn!(
                items = ring.base - next,
                "items left the ring before a client took them"
            );
            next = ring.base;
        }
        let wake = match conn.as_mut() {
            None => {
                if done && next >= ring.end() && !options.linger {
                    return Ok(produced);
                }
                // Without a client, the iterator runs on only when advancing (or by one item,
                // to learn whether it has ended).
                if !done && (options.advance_while_disconnected || next >= ring.end()) {
                    tokio::select! {
                        a = listener.accept() => Wake::Client(a),
                        e = rx.recv() => Wake::Item(e),
                    }
                } else {
                    Wake::Client(listener.accept().await)
                }
            }
            Some(s) => {
                if let Some(e) = ring.get(next) {
                    match s.write_all(&e.frame).await {
                        Ok(()) => next += 1,
                        Err(e) => {
                            tracing::warn!(error = %e, "feed client went away");
                            conn = None;
                        }
                    }
                    continue;
                }
                if done && !options.linger {
                    let _ = s.shutdown().await;
                    return Ok(produced);
                }
                // Nothing to send: wait for an item, and notice a client that went away (a
                // killed daemon) or a new one (which takes the feed over) meanwhile.
                // Biased, the client's state first: when its close and a new item are both
                // ready, the item must not be written into the closed socket (a write after
                // the peer's FIN still succeeds locally), where it would be lost to the next
                // client carrying on.
                let mut scratch = [0u8; 64];
                tokio::select! {
                    biased;
                    r = s.read(&mut scratch) => match r {
                        Ok(0) | Err(_) => Wake::Gone,
                        Ok(_) => Wake::Nothing,
                    },
                    a = listener.accept() => Wake::Client(a),
                    e = rx.recv(), if !done => Wake::Item(e),
                }
            }
        };
        match wake {
            Wake::Item(Some(Ok(e))) => {
                ring.push(e);
                produced += 1;
            }
            Wake::Item(Some(Err(err))) => return Err(err),
            Wake::Item(None) => done = true,
            Wake::Gone => {
                tracing::warn!("feed client went away");
                conn = None;
            }
            Wake::Nothing => {}
            Wake::Client(a) => {
                let (s, peer) = a.map_err(|source| IngestError::Io {
                    context: "cannot accept a feed client".into(),
                    source,
                })?;
                if conn.take().is_some() {
                    tracing::info!("a new feed client takes over from the connected one");
                }
                tracing::info!(%peer, "feed client connected");
                conn = greet(s, &hello, options, &ring, &mut next).await;
            }
        }
    }
}

/// Hello, then the client's resume request (if `options.honour_resume`): moves `next`.
async fn greet(
    mut s: TcpStream,
    hello: &[u8],
    options: &ServeOptions,
    ring: &Ring,
    next: &mut u64,
) -> Option<TcpStream> {
    s.write_all(hello).await.ok()?;
    if !options.honour_resume {
        return Some(s);
    }
    match tokio::time::timeout(options.resume_wait, read_resume(&mut s)).await {
        Ok(Some(CARRY_ON)) => {}
        Ok(Some(seq)) => {
            *next = ring.position_for(seq);
            let first = ring.first_seq_from(*next);
            if first.is_some_and(|f| f > seq) {
                tracing::warn!(
                    from_seq = seq,
                    oldest_kept = first,
                    "resume requested from before the ring: sending what it holds"
                );
            } else {
                tracing::info!(
                    from_seq = seq,
                    items = ring.end().saturating_sub(*next),
                    "resuming the feed"
                );
            }
        }
        Ok(None) | Err(_) => tracing::info!("no resume request: carrying on"),
    }
    Some(s)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{Block, ChannelSamples, TemperatureReading};

    fn block(seq: u64) -> SourceItem {
        SourceItem::Block(Block {
            seq,
            start_ns: seq as i64 * 1_000_000_000,
            sample_rate_hz: 512,
            channels: vec![ChannelSamples::all_valid(1, vec![seq as f32; 8])],
            temperature_c: None,
            temperature_age_s: None,
        })
    }

    fn fast() -> ClientOptions {
        ClientOptions {
            initial_backoff: Duration::from_millis(20),
            max_backoff: Duration::from_millis(100),
            idle_timeout: Duration::from_secs(5),
            channel_capacity: 4,
            ..ClientOptions::default()
        }
    }

    /// With a validator, implausible blocks never reach the receiver and are counted by reason.
    #[tokio::test]
    async fn the_client_refuses_implausible_blocks() {
        use crate::config::Site;
        use crate::ingest::validate::{BlockLimits, RefusalReason};
        let site = Site::default_site();
        let t0 = 1_797_192_000 * crate::model::NS_PER_S;
        let good = |seq: u64| {
            SourceItem::Block(Block {
                seq,
                start_ns: t0 + seq as i64 * crate::model::NS_PER_S,
                sample_rate_hz: site.sample_rate_hz,
                channels: site
                    .channels
                    .iter()
                    .map(|c| ChannelSamples::all_valid(c.id, vec![0.0; site.block_samples]))
                    .collect(),
                temperature_c: None,
                temperature_age_s: None,
            })
        };
        let mut nan = good(1);
        if let SourceItem::Block(b) = &mut nan {
            b.channels[0].samples[0] = f32::NAN;
        }
        let mut short = good(2);
        if let SourceItem::Block(b) = &mut short {
            for c in &mut b.channels {
                c.samples.truncate(7);
                c.valid.truncate(7);
            }
        }
        let items = vec![good(0), nan, short, good(0), good(3)];
        let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        let validator = BlockValidator::new(&site, &BlockLimits::default(), "test feed");
        let counts = validator.counts();
        let options = ClientOptions {
            validator: Some(validator),
            ..fast()
        };
        let (mut rx, client) = spawn_client(addr.to_string(), options);
        let server = tokio::spawn(async move {
            serve(
                &listener,
                items,
                serde_json::json!({}),
                &ServeOptions::default(),
            )
            .await
        });
        let mut seqs = Vec::new();
        while seqs.len() < 2 {
            let e = tokio::time::timeout(Duration::from_secs(10), rx.recv())
                .await
                .unwrap()
                .unwrap();
            if let FeedEvent::Item(SourceItem::Block(b)) = e {
                seqs.push(b.seq);
            }
        }
        assert_eq!(seqs, [0, 3]);
        assert_eq!(counts.get(RefusalReason::NonFinite), 1);
        assert_eq!(counts.get(RefusalReason::SampleCount), 1);
        assert_eq!(counts.get(RefusalReason::TimeBackwards), 1);
        server.await.unwrap().unwrap();
        drop(rx);
        client.abort();
    }

    #[tokio::test]
    async fn items_gaps_and_reconnection() {
        // Reserve a port, then free it: the client starts while nothing listens (it must back
        // off and retry), then the "logger" comes up on that port.
        let addr = {
            let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
            l.local_addr().unwrap()
        };
        let (mut rx, client) = spawn_client(addr.to_string(), fast());
        tokio::time::sleep(Duration::from_millis(60)).await;
        let listener = TcpListener::bind(addr).await.unwrap();
        // First connection: blocks 0, 1, 2, (3 lost), 4, a reading, then the logger hangs up.
        let temp = SourceItem::Temperature(TemperatureReading {
            time_ns: 7,
            sensor: 100,
            celsius: 0.1 + 0.2,
        });
        let first = vec![block(0), block(1), block(2), block(4), temp.clone()];
        let server = tokio::spawn(async move {
            let n = serve(
                &listener,
                first,
                serde_json::json!({"logger": "test"}),
                &ServeOptions::default(),
            )
            .await
            .unwrap();
            (n, listener)
        });
        let mut got = Vec::new();
        while got.len() < 8 {
            got.push(
                tokio::time::timeout(Duration::from_secs(10), rx.recv())
                    .await
                    .unwrap()
                    .unwrap(),
            );
        }
        let (n, listener) = server.await.unwrap();
        assert_eq!(n, 5);
        let kinds: Vec<String> = got
            .iter()
            .map(|e| match e {
                FeedEvent::Connected => "connected".into(),
                FeedEvent::Disconnected(_) => "disconnected".into(),
                FeedEvent::Gap(g) => format!("gap {} {}", g.first_missing, g.count),
                FeedEvent::Item(SourceItem::Block(b)) => format!("block {}", b.seq),
                FeedEvent::Item(_) => "other".into(),
                FeedEvent::Bad(r) => format!("bad {r}"),
            })
            .collect();
        assert_eq!(
            kinds,
            [
                "connected",
                "block 0",
                "block 1",
                "block 2",
                "gap 3 1",
                "block 4",
                "other",
                "disconnected"
            ]
        );
        assert!(matches!(&got[6], FeedEvent::Item(t) if *t == temp));
        // The client reconnects by itself and carries on.
        let server = tokio::spawn(async move {
            serve(
                &listener,
                vec![block(5)],
                serde_json::json!({}),
                &ServeOptions::default(),
            )
            .await
        });
        let e = tokio::time::timeout(Duration::from_secs(10), rx.recv())
            .await
            .unwrap()
            .unwrap();
        assert!(matches!(e, FeedEvent::Connected));
        let e = tokio::time::timeout(Duration::from_secs(10), rx.recv())
            .await
            .unwrap()
            .unwrap();
        assert!(
            matches!(e, FeedEvent::Item(SourceItem::Block(ref b)) if b.seq == 5),
            "{e:?}"
        );
        server.await.unwrap().unwrap();
        drop(rx);
        client.abort();
    }

    fn truth(id: u64) -> SourceItem {
        SourceItem::Truth(crate::model::VehicleTruth {
            id,
            arrival_ns: id as i64,
            lane: 1,
            speed_mps: 20.0,
            kind: crate::model::VehicleKind::HalfCar,
            class: "11".into(),
            axle_loads_n: vec![5e3, 5e3],
            spacings_m: vec![2.5],
            gvw_n: 1e4,
            temperature_c: 20.0,
            stiffness_factor: 1.0,
        })
    }

    /// A raw client: hello, the given resume request, then `n` item frames decoded.
    async fn raw_client(
        addr: std::net::SocketAddr,
        resume: Option<u64>,
        n: usize,
    ) -> Vec<SourceItem> {
        let mut s = TcpStream::connect(addr).await.unwrap();
        let mut dec = FrameDecoder::new();
        let mut buf = vec![0u8; 65536];
        let mut hello = false;
        let mut items = Vec::new();
        while items.len() < n {
            let k = tokio::time::timeout(Duration::from_secs(10), s.read(&mut buf))
                .await
                .unwrap_or_else(|_| {
                    panic!("no item within 10 s after {items:?} (resume {resume:?})")
                })
                .unwrap();
            assert!(k > 0, "the logger hung up after {} items", items.len());
            dec.push(&buf[..k]);
            while let Some(f) = dec.next_frame() {
                let f = f.unwrap();
                if f.kind == FrameKind::Hello {
                    assert!(!hello);
                    hello = true;
                    if let Some(seq) = resume {
                        s.write_all(&encode_resume(seq)).await.unwrap();
                    }
                } else if let Some(it) = decode_item(&f).unwrap() {
                    items.push(it);
                }
            }
        }
        items
    }

    fn label(items: &[SourceItem]) -> Vec<String> {
        items
            .iter()
            .map(|i| match i {
                SourceItem::Block(b) => format!("b{}", b.seq),
                SourceItem::Truth(t) => format!("t{}", t.id),
                SourceItem::Temperature(_) => "temp".into(),
            })
            .collect()
    }

    /// The logger's ring: each connection's resume request moves the send position; the items
    /// between blocks are resent with the block after them; a request beyond the newest block
    /// waits for new items; `CARRY_ON` continues where the last connection stopped.
    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn the_logger_resends_from_the_requested_seq() {
        let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        let (feed, items) = std::sync::mpsc::channel::<SourceItem>();
        let temp = SourceItem::Temperature(TemperatureReading {
            time_ns: 7,
            sensor: 100,
            celsius: 1.5,
        });
        for it in [block(0), truth(1), block(1), temp, block(2), block(3)] {
            feed.send(it).unwrap();
        }
        let opts = ServeOptions {
            resume_wait: Duration::from_secs(1),
            ..ServeOptions::default()
        };
        let server =
            tokio::spawn(
                async move { serve(&listener, items, serde_json::json!({}), &opts).await },
            );
        let got = raw_client(addr, Some(CARRY_ON), 6).await;
        assert_eq!(label(&got), ["b0", "t1", "b1", "temp", "b2", "b3"]);
        let got = raw_client(addr, Some(2), 3).await;
        assert_eq!(label(&got), ["temp", "b2", "b3"]);
        let got = raw_client(addr, Some(0), 6).await;
        assert_eq!(label(&got), ["b0", "t1", "b1", "temp", "b2", "b3"]);
        let got = raw_client(addr, Some(1), 5).await;
        assert_eq!(label(&got), ["t1", "b1", "temp", "b2", "b3"]);
        // Carry on: what was not sent yet. The last client has hung up; the logger notices
        // that before the next item comes (on a real feed the daemon asks for a seq, and an
        // item written into a dead connection is resent from the ring).
        tokio::time::sleep(Duration::from_millis(300)).await;
        feed.send(block(4)).unwrap();
        let got = raw_client(addr, Some(CARRY_ON), 1).await;
        assert_eq!(label(&got), ["b4"]);
        // Beyond the newest block: nothing old, the next new item.
        let client = tokio::spawn(raw_client(addr, Some(9), 1));
        tokio::time::sleep(Duration::from_millis(200)).await;
        feed.send(truth(2)).unwrap();
        assert_eq!(label(&client.await.unwrap()), ["t2"]);
        // An old client sends no request: after `resume_wait` the logger carries on.
        let t0 = std::time::Instant::now();
        let client = tokio::spawn(raw_client(addr, None, 1));
        tokio::time::sleep(Duration::from_millis(200)).await;
        feed.send(block(5)).unwrap();
        assert_eq!(label(&client.await.unwrap()), ["b5"]);
        assert!(
            t0.elapsed() >= Duration::from_millis(900),
            "{:?}",
            t0.elapsed()
        );
        drop(feed);
        assert_eq!(server.await.unwrap().unwrap(), 9);
    }

    #[test]
    fn the_ring_is_bounded_by_blocks_and_by_data_time() {
        let entry = |it: &SourceItem| Entry {
            frame: encode_item(it).unwrap(),
            block: match it {
                SourceItem::Block(b) => Some((b.seq, b.start_ns)),
                _ => None,
            },
        };
        let mut ring = Ring::new(&ServeOptions {
            ring_blocks: 2,
            ..ServeOptions::default()
        });
        for it in [block(0), truth(1), block(1), block(2), truth(2), block(3)] {
            ring.push(entry(&it));
        }
        // Two blocks besides the newest: t1, b1, b2, t2, b3 (truth 1 stays: it comes with b1).
        assert_eq!(ring.entries.len(), 5);
        assert_eq!(ring.base, 1);
        assert_eq!(ring.position_for(0), 1);
        assert_eq!(ring.first_seq_from(ring.position_for(0)), Some(1));
        assert_eq!(ring.position_for(3), 4, "after b2: t2, then b3");
        assert_eq!(ring.position_for(99), 6);
        // 1 s blocks, at most 1.5 s from the oldest to the newest: two blocks kept.
        let mut ring = Ring::new(&ServeOptions {
            ring_span_ns: Some(1_500_000_000),
            ..ServeOptions::default()
        });
        for seq in 0..10 {
            ring.push(entry(&block(seq)));
        }
        assert_eq!(ring.blocks, 2);
        assert_eq!(ring.first_seq_from(ring.base), Some(8));
    }

    async fn next_events(rx: &mut mpsc::Receiver<FeedEvent>, n: usize) -> Vec<String> {
        let mut out = Vec::new();
        while out.len() < n {
            let e = tokio::time::timeout(Duration::from_secs(10), rx.recv())
                .await
                .unwrap()
                .unwrap();
            out.push(match e {
                FeedEvent::Connected => "connected".into(),
                FeedEvent::Disconnected(_) => "disconnected".into(),
                FeedEvent::Gap(g) => format!("gap {} {}", g.first_missing, g.count),
                FeedEvent::Item(SourceItem::Block(b)) => format!("b{}", b.seq),
                FeedEvent::Item(i) => label(&[i]).remove(0),
                FeedEvent::Bad(r) => format!("bad {r}"),
            });
        }
        out
    }

    /// The client asks for its resume point with context before it (passed on, no gap); a
    /// logger that ignores the request makes the jump a gap from the resume point.
    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn the_client_resumes_with_context_and_counts_what_an_old_logger_lost() {
        for (honour, want) in [
            (
                true,
                vec!["connected", "b3", "b4", "b5", "b6", "b7", "disconnected"],
            ),
            (
                false,
                vec!["connected", "gap 5 3", "b8", "b9", "disconnected"],
            ),
        ] {
            let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
            let addr = listener.local_addr().unwrap();
            let (feed, items) = std::sync::mpsc::channel::<SourceItem>();
            for seq in 0..8 {
                feed.send(block(seq)).unwrap();
            }
            let opts = ServeOptions {
                honour_resume: honour,
                resume_wait: Duration::from_millis(100),
                ..ServeOptions::default()
            };
            let server =
                tokio::spawn(
                    async move { serve(&listener, items, serde_json::json!({}), &opts).await },
                );
            // A first client takes blocks 0–7 (and goes away, as a daemon that was killed).
            assert_eq!(raw_client(addr, Some(CARRY_ON), 8).await.len(), 8);
            let options = ClientOptions {
                resume_from_seq: Some(5),
                resume_context_blocks: 2,
                ..fast()
            };
            let (mut rx, client) = spawn_client(addr.to_string(), options);
            let mut got = next_events(&mut rx, 1).await;
            // The old logger carries on: blocks 8 and 9 come after the client connected.
            if !honour {
                feed.send(block(8)).unwrap();
                feed.send(block(9)).unwrap();
            }
            got.extend(next_events(&mut rx, want.len() - 2).await);
            drop(feed);
            got.extend(next_events(&mut rx, 1).await);
            assert_eq!(got, want, "honour_resume {honour}");
            assert_eq!(server.await.unwrap().unwrap(), if honour { 8 } else { 10 });
            drop(rx);
            client.abort();
        }
    }
}
