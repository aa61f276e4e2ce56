//! The cameras' start: every fusion-center node they feed is up and subscribed
//! ([`wait_for_nodes`]).

use protocol::keys::status_key;
use protocol::pacing::{Pacer, Ran};
use std::collections::BTreeMap;
use std::time::{Duration, Instant};
use zenoh::Wait;

/// Waits, for at most `limit`, until every named fusion-center node has published a status and
/// every camera's publisher knows a subscriber of its observations.
///
/// Why that is enough, with no settling sleep: a node declares its observation subscriber
/// before its status publisher (`fusion_center::service`), and a Zenoh session sends its
/// declarations and its data to a peer in order over the same link, declarations first (they
/// travel at the control priority, above any data). So once a node's status has reached this
/// session, that node's subscription has reached it too, and a put from here goes to it. The
/// matching check on each publisher then confirms that the session routes the observations at
/// all: it knows *some* subscriber (Zenoh does not say which), so a node that publishes a
/// status but never subscribes fails it, with the camera named, when it is the only one. The
/// ordering holds on a direct peer link, as in the demo and the tests; through routers it
/// rests on each router forwarding in the order it received.
pub(super) fn wait_for_nodes(
    session: &zenoh::Session,
    site: &str,
    nodes: &[String],
    publishers: &BTreeMap<String, zenoh::pubsub::Publisher<'static>>,
    pacer: &Pacer,
    limit: Duration,
) -> anyhow::Result<()> {
    if nodes.is_empty() {
        return Ok(());
    }
    let deadline = Instant::now() + limit;
    let sub = session
        .declare_subscriber(format!("tiltfuse/{site}/status/**"))
        .wait()
        .map_err(|e| anyhow::anyhow!("subscribing to status: {e}"))?;
    let mut seen: Vec<String> = Vec::new();
    let all_seen = async {
        while seen.len() < nodes.len() {
            let s = sub
                .recv_async()
                .await
                .map_err(|e| anyhow::anyhow!("receiving status: {e}"))?;
            let key = s.key_expr().as_str().to_string();
            for n in nodes {
                if key == status_key(site, n) && !seen.contains(n) {
                    seen.push(n.clone());
                }
            }
        }
        anyhow::Ok(())
    };
    match pacer.run_for(limit, all_seen) {
        Ran::Stopped => anyhow::bail!("stopped"),
        Ran::Done(seen) => seen?,
        Ran::TimedOut => anyhow::bail!(
            "no status from fusion nodes {nodes:?} within {} s (seen {seen:?})",
            limit.as_secs_f64()
        ),
    }
    for (camera, publisher) in publishers {
        loop {
            let matching = publisher
                .matching_status()
                .wait()
                .map_err(|e| anyhow::anyhow!("matching status of {camera}'s publisher: {e}"))?
                .matching();
            if matching {
                break;
            }
            anyhow::ensure!(
                Instant::now() < deadline,
                "fusion nodes {nodes:?} publish status, but no subscriber of {camera}'s \
                 observations is known within {} s",
                limit.as_secs_f64()
            );
            anyhow::ensure!(pacer.sleep(MATCH_POLL), "stopped");
        }
    }
    Ok(())
}

/// Longest wait for the fusion-center nodes' first status and their subscriptions.
pub(super) const NODE_WAIT: Duration = Duration::from_secs(20);

/// How often a publisher that knows no subscriber yet asks again.
const MATCH_POLL: Duration = Duration::from_millis(10);

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::keys::obs_key;
    use protocol::transport::ZenohArgs;

    /// Issue 13: the cameras start only once every node's status has arrived *and* their
    /// publishers know a subscriber; a node that publishes a status but does not subscribe
    /// to observations is named in the error instead of being published into the void.
    #[test]
    fn cameras_wait_for_the_nodes_subscriptions_not_just_their_status() {
        let session = ZenohArgs::loopback(&[], &[]).open().unwrap();
        let publisher = session
            .declare_publisher(obs_key("wait", "cam1"))
            .wait()
            .unwrap();
        let publishers = BTreeMap::from([("cam1".to_string(), publisher)]);
        let done = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let node = {
            let (session, done) = (session.clone(), done.clone());
            std::thread::spawn(move || {
                while !done.load(std::sync::atomic::Ordering::SeqCst) {
                    session
                        .put(status_key("wait", "n1"), vec![0u8])
                        .wait()
                        .unwrap();
                    std::thread::sleep(Duration::from_millis(20));
                }
            })
        };
        let pacer = Pacer::new(protocol::pacing::Stop::new()).unwrap();
        let nodes = ["n1".to_string()];
        let limit = Duration::from_millis(400);
        let err = wait_for_nodes(&session, "wait", &nodes, &publishers, &pacer, limit)
            .expect_err("no node subscribes to the observations");
        assert!(
            err.to_string()
                .contains("no subscriber of cam1's observations"),
            "{err}"
        );
        let _subscriber = session
            .declare_subscriber(protocol::keys::obs_subscription("wait"))
            .wait()
            .unwrap();
        wait_for_nodes(&session, "wait", &nodes, &publishers, &pacer, limit).unwrap();
        done.store(true, std::sync::atomic::Ordering::SeqCst);
        node.join().unwrap();
    }
}
