//! The async ends of the feed: a client that keeps a connection to a logger alive, and a server
//! that plays a logger for `bridgewatch simulate --tcp`.

use std::time::Duration;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::mpsc;
use tokio::task::JoinHandle;

use crate::ingest::IngestError;
use crate::ingest::validate::BlockValidator;
use crate::model::SourceItem;

use super::frame::{
    FrameDecoder, FrameKind, Gap, GapDetector, decode_item, encode_frame, encode_item,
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
}

impl Default for ClientOptions {
    fn default() -> Self {
        Self {
            initial_backoff: Duration::from_millis(250),
            max_backoff: Duration::from_secs(30),
            idle_timeout: Duration::from_secs(30),
            channel_capacity: 64,
            validator: None,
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
        let reason =
            match read_connection(stream, &options, &tx, &mut gaps, validator.as_mut()).await {
                Ok(reason) => reason,
                Err(()) => return, // the receiver is gone
            };
        tracing::warn!(%addr, %reason, "logger connection ended");
        if tx.send(FeedEvent::Disconnected(reason)).await.is_err() {
            return;
        }
    }
}

/// Read one connection until it ends; `Err` when the receiver is gone.
async fn read_connection(
    mut stream: TcpStream,
    options: &ClientOptions,
    tx: &mpsc::Sender<FeedEvent>,
    gaps: &mut GapDetector,
    mut validator: Option<&mut BlockValidator>,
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
                Ok(f) => match decode_item(&f) {
                    Ok(Some(item)) => {
                        if let SourceItem::Block(b) = &item
                            && let Some(gap) = gaps.observe(b.seq)
                        {
                            tracing::warn!(
                                first_missing = gap.first_missing,
                                count = gap.count,
                                "blocks lost"
                            );
                            tx.send(FeedEvent::Gap(gap)).await.map_err(|_| ())?;
                        }
                        if let (SourceItem::Block(b), Some(v)) = (&item, validator.as_deref_mut())
                            && v.check(b, BlockValidator::wall_clock_ns()).is_err()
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

/// Play a logger: accept connections on `listener` and send each item of `items` once, in order,
/// to whichever client is connected (a client that disconnects misses what is sent while it is
/// away, as with real hardware; the item being sent when a connection fails is resent on the
/// next). Every connection starts with a hello frame carrying `hello`. Returns the number of
/// items sent when `items` is exhausted.
pub async fn serve<I>(
    listener: &TcpListener,
    items: I,
    hello: serde_json::Value,
) -> Result<u64, IngestError>
where
    I: IntoIterator<Item = SourceItem>,
{
    let hello = encode_frame(FrameKind::Hello, hello.to_string().as_bytes());
    let mut sent = 0u64;
    let mut conn: Option<TcpStream> = None;
    for item in items {
        let frame = encode_item(&item)?;
        loop {
            if conn.is_none() {
                let (mut s, peer) = listener.accept().await.map_err(|source| IngestError::Io {
                    context: "cannot accept a feed client".into(),
                    source,
                })?;
                tracing::info!(%peer, "feed client connected");
                if s.write_all(&hello).await.is_err() {
                    continue;
                }
                conn = Some(s);
            }
            let s = conn.as_mut().expect("connected above");
            match s.write_all(&frame).await {
                Ok(()) => break,
                Err(e) => {
                    tracing::warn!(error = %e, "feed client went away");
                    conn = None;
                }
            }
        }
        sent += 1;
    }
    if let Some(mut s) = conn {
        let _ = s.shutdown().await;
    }
    Ok(sent)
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
            validator: None,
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
        let server =
            tokio::spawn(async move { serve(&listener, items, serde_json::json!({})).await });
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
            let n = serve(&listener, first, serde_json::json!({"logger": "test"}))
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
        let server =
            tokio::spawn(
                async move { serve(&listener, vec![block(5)], serde_json::json!({})).await },
            );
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
}
