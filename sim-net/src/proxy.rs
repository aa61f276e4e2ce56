//! `sim-net proxy`: the harness's network impairment applied to real traffic. Every sample on
//! `<from>/**` is re-published on `<to>/<same suffix>` through a seeded impairment per source
//! key (delay, jitter, loss, duplication, late messages, rate limit, outages); observation
//! payloads also get the link's camera clock offset and drift.

use crate::cameras::LinkReport;
use crate::impair::{DropReason, Fate, ImpairmentConfig, Link};
use crate::simulate::derive_seed;
use protocol::pacing::Pacer;
use protocol::transport::ZenohArgs;
use protocol::wire::{decode_observation, encode};
use std::cmp::Reverse;
use std::collections::{BTreeMap, BinaryHeap};
use std::time::{Duration, Instant};
use zenoh::Wait;

/// How to run the proxy.
#[derive(Debug, Clone)]
pub struct ProxyOptions {
    /// Key prefix to subscribe under (`<from>/**`).
    pub from: String,
    /// Key prefix to re-publish under.
    pub to: String,
    /// Impairment of every source key's link.
    pub impairment: ImpairmentConfig,
    /// Seed of the links.
    pub seed: u64,
    /// Zenoh settings.
    pub zenoh: ZenohArgs,
    /// Stop after this long (s).
    pub duration_s: Option<f64>,
}

/// A delivery waiting for its time: (due since start, arrival order, key, payload, the
/// sample's encoding as its string: the heap needs `Ord`).
type Pending = Reverse<(Duration, u64, String, Vec<u8>, String)>;

fn stable_hash(s: &str) -> u64 {
    s.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    })
}

/// What ended one wait of the proxy.
enum Woken {
    /// A sample arrived.
    Sample(zenoh::sample::Sample),
    /// The next delivery (or the end of the duration) is due.
    Due,
}

/// Runs until the pacer's stop or the duration; returns one report per source key. Between
/// events the proxy waits on the pacer's runtime for whichever comes first: a sample, the
/// next delayed delivery's due time, the end of the duration, or the stop.
pub fn run_proxy(opts: &ProxyOptions, pacer: &Pacer) -> anyhow::Result<Vec<LinkReport>> {
    anyhow::ensure!(
        opts.from != opts.to,
        "--from and --to must differ (the proxy would feed itself)"
    );
    let session = opts.zenoh.open()?;
    let sub = session
        .declare_subscriber(format!("{}/**", opts.from))
        .with(zenoh::handlers::FifoChannel::new(65_536))
        .wait()
        .map_err(|e| anyhow::anyhow!("subscribing to {}/**: {e}", opts.from))?;
    let start = Instant::now();
    let end = opts
        .duration_s
        .map(|d| start + Duration::from_secs_f64(d.max(0.0)));
    let mut links: BTreeMap<String, (Link, LinkReport)> = BTreeMap::new();
    let mut queue: BinaryHeap<Pending> = BinaryHeap::new();
    let mut order = 0u64;
    loop {
        if pacer.stopped() || end.is_some_and(|end| Instant::now() >= end) {
            break;
        }
        while let Some(Reverse((due, ..))) = queue.peek() {
            if *due > start.elapsed() {
                break;
            }
            if let Some(Reverse((_, _, key, payload, encoding))) = queue.pop() {
                // The sample's own encoding goes with it: the proxy is transparent.
                session
                    .put(&key, payload)
                    .encoding(zenoh::bytes::Encoding::from(encoding))
                    .wait()
                    .map_err(|e| anyhow::anyhow!("publishing on {key}: {e}"))?;
            }
        }
        let next_due = queue.peek().map(|Reverse((due, ..))| start + *due);
        let wake_at = match (next_due, end) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        };
        let woken = pacer.run_until_stopped(async {
            let due = async {
                match wake_at {
                    Some(t) => tokio::time::sleep_until(t.into()).await,
                    None => std::future::pending().await,
                }
            };
            tokio::select! {
                received = sub.recv_async() => received.map(Woken::Sample),
                _ = due => Ok(Woken::Due),
            }
        });
        let sample = match woken {
            None => break,
            Some(Ok(Woken::Due)) => continue,
            Some(Ok(Woken::Sample(sample))) => sample,
            Some(Err(e)) => anyhow::bail!("subscriber closed: {e}"),
        };
        let key = sample.key_expr().as_str().to_string();
        let Some(suffix) = key.strip_prefix(&opts.from) else {
            continue;
        };
        let t = start.elapsed().as_secs_f64();
        let (link, report) = match links.entry(suffix.to_string()) {
            std::collections::btree_map::Entry::Occupied(e) => e.into_mut(),
            std::collections::btree_map::Entry::Vacant(e) => {
                let link = Link::new(
                    &opts.impairment,
                    derive_seed(opts.seed, stable_hash(suffix)),
                )?;
                e.insert((
                    link,
                    LinkReport {
                        camera: suffix.trim_start_matches('/').to_string(),
                        ..Default::default()
                    },
                ))
            }
        };
        report.sent += 1;
        let mut payload = sample.payload().to_bytes().into_owned();
        if let Ok(mut obs) = decode_observation(&payload) {
            let skew = link.camera_clock(t) - t;
            if skew != 0.0 {
                obs.t_capture = obs.t_capture.plus_seconds(skew);
                payload = encode(&obs)?;
            }
        }
        match link.transmit(t) {
            Fate::Delivered(delays) => {
                if delays.len() > 1 {
                    report.duplicated += 1;
                }
                for d in delays {
                    report.delivered += 1;
                    order += 1;
                    let due = Duration::from_secs_f64((t + d).max(0.0));
                    queue.push(Reverse((
                        due,
                        order,
                        format!("{}{suffix}", opts.to),
                        payload.clone(),
                        sample.encoding().to_string(),
                    )));
                }
            }
            Fate::Dropped(why) => {
                let name = match why {
                    DropReason::Loss => "loss",
                    DropReason::Outage => "outage",
                    DropReason::RateLimit => "rate_limit",
                };
                *report.dropped.entry(name.to_string()).or_default() += 1;
            }
        }
    }
    Ok(links.into_values().map(|(_, r)| r).collect())
}
