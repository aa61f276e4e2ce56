//! Faults across real hosts (issue 13). Two hosts are two network namespaces joined by a veth
//! link; each runs a Zenoh router, and the routers form a mesh:
//!
//! ```text
//!  tf-cam-<pid>                                    tf-fus-<pid>
//!  sim-net cameras ─ router A ── veth 10.213.0.1 ═ 10.213.0.2 ── router B ─ fusion-center
//!  (clients of 127.0.0.1:7447)   (connects to B)    (listens)     (client of 127.0.0.1:7447)
//! ```
//!
//! One test runs, in sequence: a clean run, where the demo's accounting identity must hold
//! exactly across the hosts (every camera's `on wire` count = what the fusion center
//! received = fused + gated + too late + duplicate + invalid); then a run with two faults:
//! the camera host's link taken down for 5 s (`ip link set … down`) and brought back, and
//! router B killed (SIGKILL) and restarted on the same address. The Zenoh sessions must
//! recover on their own, and every published sample is either received or lost in one of the
//! two fault windows (from the fault to the first arrival after it), nothing lost elsewhere.
//!
//! Loss is attributed per sample: a camera publishes its frames (seq 0, 1, …) paced by capture
//! time, so a lost seq's publish time follows from the received ones' capture and arrival
//! times; `sim-net cameras` only counts what it put on the wire (`on wire`).
//!
//! Needs root and `ip netns` (iproute2); where namespaces cannot be created it fails saying
//! so. The kernel has no `netem`: impairment beyond link down/up is `sim-net proxy`'s job.

use integration_tests::{binary, poll_every, poll_until, tmpdir, veth, Guarded, Netns};
use protocol::status::FusionStatus;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::{Duration, SystemTime};

/// Playback speed of the virtual cameras (3 cameras × 30 Hz × 4 = 360 samples/s).
const SPEED: f64 = 4.0;
/// Router port on every host (namespaces have their own ports).
const PORT: u16 = 7447;
/// Router B's address on the veth link.
const ROUTER_B: &str = "tcp/10.213.0.2:7447";
/// How long the camera host's link stays down.
const PARTITION: Duration = Duration::from_secs(5);
/// Tolerance on a lost sample's estimated publish time against its fault window.
const MARGIN_NS: i64 = 250_000_000;
/// A session that has not recovered within this long after a fault fails the test.
const RECOVERY_LIMIT_NS: i64 = 10_000_000_000;
/// Observation rows (all cameras) that must arrive between the phases: about 2 s of data.
const STEADY_ROWS: usize = 720;

/// The two hosts; deleted (with the veth link) on drop, after every process in them has been
/// killed (they are declared later, so dropped first).
struct Hosts {
    cam: Netns,
    fus: Netns,
    /// The camera host's end of the link.
    cam_if: String,
}

fn hosts() -> Hosts {
    let pid = std::process::id();
    let cam = Netns::create(&format!("tf-cam-{pid}"));
    let fus = Netns::create(&format!("tf-fus-{pid}"));
    let (cam_if, fus_if) = (format!("tfc{pid}"), format!("tff{pid}"));
    veth(
        &cam,
        &cam_if,
        "10.213.0.1/24",
        &fus,
        &fus_if,
        "10.213.0.2/24",
    );
    Hosts { cam, fus, cam_if }
}

fn now_ns() -> i64 {
    SystemTime::now()
        .duration_since(SystemTime::UNIX_EPOCH)
        .map(|d| d.as_nanos() as i64)
        .unwrap_or(0)
}

fn secs(ns: i64) -> f64 {
    ns as f64 * 1e-9
}

fn log_file(path: &Path) -> Stdio {
    std::fs::File::create(path)
        .unwrap_or_else(|e| panic!("creating {}: {e}", path.display()))
        .into()
}

/// A router on `ns`, listening on its loopback (and `extra` flags); returns once it listens.
fn router(ns: &Netns, extra: &[&str], log: &Path) -> Guarded {
    let r = Guarded::spawn(
        ns.command(binary("zrouter"))
            .args(["--listen", &format!("tcp/127.0.0.1:{PORT}")])
            .args(extra)
            .arg("--no-multicast-scouting")
            .stdout(Stdio::null())
            .stderr(log_file(log)),
        "zrouter",
    );
    poll_until(
        &format!("the router in {} to listen", ns.name),
        Duration::from_secs(10),
        || ns.listens_on(PORT).then_some(()).ok_or_else(|| "no".into()),
    );
    r
}

fn start_router_b(hosts: &Hosts, dir: &Path, n: u32) -> Guarded {
    router(
        &hosts.fus,
        &["--listen", ROUTER_B],
        &dir.join(format!("router-b-{n}.log")),
    )
}

/// The fusion center on the fusion host, recording every sample it receives.
fn fusion(hosts: &Hosts, dir: &Path) -> Guarded {
    std::fs::create_dir_all(dir).unwrap();
    Guarded::spawn(
        hosts
            .fus
            .command(binary("fusion-center"))
            .args(["run", "--mode", "client"])
            .args(["--connect", &format!("tcp/127.0.0.1:{PORT}")])
            .arg("--no-multicast-scouting")
            .arg("--record")
            .arg(dir.join("fusion.mcap"))
            .arg("--summary-out")
            .arg(dir.join("summary.json"))
            .arg("--observations-out")
            .arg(dir.join("received.csv"))
            .env("RUST_LOG", "info")
            .stdout(Stdio::null())
            .stderr(log_file(&dir.join("fusion.log"))),
        "fusion-center",
    )
}

/// The default scenario cut to `duration_s` of scenario time.
fn scenario(dir: &Path, duration_s: f64) -> PathBuf {
    let default = Path::new(env!("CARGO_MANIFEST_DIR")).join("../sim-net/scenarios/default.toml");
    let text = std::fs::read_to_string(&default).unwrap();
    let mut replaced = false;
    let cut: Vec<String> = text
        .lines()
        .map(|l| {
            if !replaced && l.starts_with("duration_s") {
                replaced = true;
                format!("duration_s = {duration_s:.1}")
            } else {
                l.to_string()
            }
        })
        .collect();
    assert!(replaced, "no duration_s in {}", default.display());
    let path = dir.join(format!("scenario-{duration_s}.toml"));
    std::fs::write(&path, cut.join("\n")).unwrap();
    path
}

/// Every camera of `scenario` on the camera host, publishing once the fusion center's status
/// has come through both routers.
fn cameras(hosts: &Hosts, scenario: &Path, dir: &Path) -> Guarded {
    Guarded::spawn(
        hosts
            .cam
            .command(binary("sim-net"))
            .args(["cameras", "--scenario"])
            .arg(scenario)
            .args(["--speed", &SPEED.to_string(), "--wait-for", "fusion"])
            .args(["--mode", "client"])
            .args(["--connect", &format!("tcp/127.0.0.1:{PORT}")])
            .arg("--no-multicast-scouting")
            .stdout(log_file(&dir.join("cameras.out")))
            .stderr(log_file(&dir.join("cameras.err"))),
        "sim-net cameras",
    )
}

/// One sample the fusion center received.
#[derive(Debug, Clone, Copy)]
struct Arrival {
    /// Arrival time (the fusion center's clock; the hosts share the machine's clock).
    t_ns: i64,
    seq: u64,
    capture_ns: i64,
}

/// Per camera, the samples in the fusion center's recording so far (it closes a chunk at
/// least once a second, so it can be read while being written).
fn recorded(path: &Path) -> BTreeMap<String, Vec<Arrival>> {
    let Ok(rec) = fusion_center::record::read_recording(path) else {
        return BTreeMap::new(); // not created yet
    };
    let mut by_camera: BTreeMap<String, Vec<Arrival>> = BTreeMap::new();
    for (t, key, payload) in &rec.observations {
        let o = protocol::wire::decode_observation(payload)
            .unwrap_or_else(|e| panic!("a recorded sample on {key} does not decode: {e}"));
        by_camera
            .entry(o.camera.as_str().to_string())
            .or_default()
            .push(Arrival {
                t_ns: *t as i64,
                seq: o.seq.0,
                capture_ns: o.t_capture.ns(),
            });
    }
    by_camera
}

/// The fusion center's observations CSV, read as it grows (cheaply: only what was appended
/// since the last look; it is written in 8 KiB blocks, a few dozen rows each), for waiting on
/// progress. Rows are detections, not samples, so counts are approximate; the accounting
/// reads the recording.
struct Progress {
    path: PathBuf,
    read: usize,
    partial: String,
    /// Arrival time of every complete row so far.
    arrivals: Vec<i64>,
}

impl Progress {
    fn new(path: PathBuf) -> Progress {
        Progress {
            path,
            read: 0,
            partial: String::new(),
            arrivals: Vec::new(),
        }
    }

    fn update(&mut self) {
        use std::io::{Read, Seek, SeekFrom};
        let Ok(mut f) = std::fs::File::open(&self.path) else {
            return;
        };
        let mut new = String::new();
        if f.seek(SeekFrom::Start(self.read as u64)).is_err() || f.read_to_string(&mut new).is_err()
        {
            return; // a block cut mid-character: read it again next time
        }
        self.read += new.len();
        self.partial += &new;
        while let Some(end) = self.partial.find('\n') {
            let line: String = self.partial.drain(..=end).collect();
            if let Some(t) = line.split(',').nth(1).and_then(|t| t.parse().ok()) {
                self.arrivals.push(t); // not the header
            }
        }
    }

    /// Waits until `n` rows arrived after `after_ns`.
    fn wait(&mut self, after_ns: i64, n: usize, what: &str) {
        poll_until(what, Duration::from_secs(20), || {
            self.update();
            let k = self.arrivals.iter().filter(|t| **t > after_ns).count();
            if k >= n {
                Ok(())
            } else {
                Err(format!("{k} rows"))
            }
        });
    }
}

/// Stops the cameras (SIGINT: they stop publishing and print their report) and returns, per
/// camera, how many samples it put on the wire.
fn stop_cameras(cams: &mut Guarded, dir: &Path) -> BTreeMap<String, u64> {
    cams.signal("INT");
    wait_cameras(cams, dir)
}

/// Waits for the cameras to exit; their report: `cam1: sent N on wire M duplicated 0 dropped {}`.
fn wait_cameras(cams: &mut Guarded, dir: &Path) -> BTreeMap<String, u64> {
    let status = cams.wait_timeout(Duration::from_secs(60));
    let out = std::fs::read_to_string(dir.join("cameras.out")).unwrap_or_default();
    let err = std::fs::read_to_string(dir.join("cameras.err")).unwrap_or_default();
    assert!(
        status.is_some_and(|s| s.success()),
        "sim-net cameras: {status:?}\n{out}{err}"
    );
    let mut on_wire = BTreeMap::new();
    for line in out.lines() {
        let (camera, rest) = line.split_once(": sent ").expect(line);
        let words: Vec<&str> = rest.split_whitespace().collect();
        let wire = words.iter().position(|w| *w == "wire").expect(line) + 1;
        let n: u64 = words[wire].parse().expect(line);
        assert_eq!(
            words[0].parse::<u64>().ok(),
            Some(n),
            "no impairment: sent = on wire ({line})"
        );
        on_wire.insert(camera.to_string(), n);
    }
    assert_eq!(on_wire.len(), 3, "{out}");
    on_wire
}

/// Waits until the last sample every camera put on the wire has been recorded (one TCP path
/// per hop: everything before it has arrived or is lost), stops the fusion center (SIGINT)
/// and returns its final status and the recorded samples.
fn stop_fusion(
    fc: &mut Guarded,
    dir: &Path,
    on_wire: &BTreeMap<String, u64>,
) -> (FusionStatus, BTreeMap<String, Vec<Arrival>>) {
    let rec = dir.join("fusion.mcap");
    let waited = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        poll_every(
            "the last sample of every camera at the fusion center",
            Duration::from_secs(10),
            Duration::from_millis(500),
            || {
                let r = recorded(&rec);
                let missing: Vec<&String> = on_wire
                    .iter()
                    .filter(|(c, n)| {
                        !r.get(*c)
                            .is_some_and(|v| v.iter().any(|a| a.seq + 1 == **n))
                    })
                    .map(|(c, _)| c)
                    .collect();
                missing
                    .is_empty()
                    .then_some(())
                    .ok_or(format!("{missing:?}"))
            },
        )
    }));
    if let Err(e) = waited {
        // Not fatal here: the accounting below says what is missing.
        eprintln!(
            "{}",
            e.downcast_ref::<String>().cloned().unwrap_or_default()
        );
    }
    fc.signal("INT");
    let status = fc.wait_timeout(Duration::from_secs(15));
    let log = std::fs::read_to_string(dir.join("fusion.log")).unwrap_or_default();
    assert!(
        status.is_some_and(|s| s.success()),
        "fusion-center: {status:?}\n{log}"
    );
    let summary: FusionStatus =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    (summary, recorded(&rec))
}

/// The demo's accounting identity at the fusion center, and the recording against the status.
fn status_identity(name: &str, status: &FusionStatus, rec: &BTreeMap<String, Vec<Arrival>>) {
    integration_tests::assert_accounting_identity(name, status, 3);
    for c in &status.cameras {
        let samples = rec.get(&c.camera).map_or(&[][..], |v| v.as_slice());
        assert_eq!(
            samples.len() as u64,
            c.received,
            "{name}/{}: the recording holds every received sample",
            c.camera
        );
        let mut seqs: Vec<u64> = samples.iter().map(|a| a.seq).collect();
        seqs.sort_unstable();
        seqs.dedup();
        assert_eq!(
            seqs.len(),
            samples.len(),
            "{name}/{}: no sample received twice",
            c.camera
        );
    }
}

/// Writes every received sample (and the faults' times) to `path`, for a look at a failure
/// (the test's folder is kept when it fails).
fn write_arrivals(path: &Path, rec: &BTreeMap<String, Vec<Arrival>>, faults: &[Fault]) {
    let mut text = String::from("camera,seq,capture_ns,arrival_ns\n");
    for f in faults {
        text += &format!("# {}: {} .. {}\n", f.name, f.start_ns, f.end_ns);
    }
    for (camera, samples) in rec {
        for a in samples {
            text += &format!("{camera},{},{},{}\n", a.seq, a.capture_ns, a.t_ns);
        }
    }
    std::fs::write(path, text).unwrap();
}

/// A fault: when it began, when the fault was removed, and its name.
struct Fault {
    name: &'static str,
    start_ns: i64,
    end_ns: i64,
}

/// One camera's samples of the fault run, accounted for.
#[derive(Debug, Default)]
struct Account {
    on_wire: u64,
    received: u64,
    /// Lost within each fault's window.
    lost: Vec<u64>,
    /// Received, published during a fault's window but before its end: held up, not lost.
    late: Vec<u64>,
    /// First arrival after each fault's removal, s after it.
    recovery_s: Vec<f64>,
    /// Lost outside every window: (seq, estimated publish time s after the run's first one).
    lost_elsewhere: Vec<(u64, f64)>,
    /// Arrivals while the link was down (after the margin).
    during_partition: usize,
    /// Largest delay from scheduled publish time to arrival outside the fault windows (ms).
    max_delay_outside_ms: f64,
}

/// Accounts for one camera's published samples `0..on_wire` against what was received.
///
/// Publish times: the camera puts seq k on the wire at `start + capture(k) / SPEED` (its
/// schedule; later only if it lags). Capture times are linear in seq; `start` is estimated as
/// the smallest `arrival − capture / SPEED` over the received samples. That premise is checked:
/// every sample that arrived outside the fault windows arrived within [`MARGIN_NS`] of its
/// scheduled time (`max_delay_outside_ms`), so the camera kept its schedule. A fault's window
/// runs from its start to the camera's first arrival after its end (the session's recovery),
/// ± [`MARGIN_NS`].
fn account(samples: &[Arrival], on_wire: u64, faults: &[Fault]) -> Account {
    let mut s = samples.to_vec();
    s.sort_by_key(|a| a.seq);
    let (first, last) = (s[0], s[s.len() - 1]);
    assert!(
        last.seq < on_wire,
        "received a seq never published: {last:?}"
    );
    let frame_ns = (last.capture_ns - first.capture_ns) as f64 / (last.seq - first.seq) as f64;
    let sched = |seq: u64| ((seq as f64 - first.seq as f64) * frame_ns / SPEED) as i64;
    let start = s.iter().map(|a| a.t_ns - sched(a.seq)).min().unwrap();
    let published_at = |seq: u64| start + sched(seq);
    let windows: Vec<(i64, i64, i64)> = faults
        .iter()
        .map(|f| {
            let back = s
                .iter()
                .map(|a| a.t_ns)
                .filter(|t| *t > f.end_ns)
                .min()
                .unwrap_or_else(|| panic!("nothing arrived after the {}", f.name));
            (f.start_ns - MARGIN_NS, f.end_ns, back + MARGIN_NS)
        })
        .collect();
    let in_window = |t: i64| windows.iter().position(|(a, _, b)| (*a..=*b).contains(&t));
    let mut acc = Account {
        on_wire,
        received: s.len() as u64,
        lost: vec![0; faults.len()],
        late: vec![0; faults.len()],
        recovery_s: windows
            .iter()
            .zip(faults)
            .map(|((_, _, back), f)| secs(back - MARGIN_NS - f.end_ns))
            .collect(),
        ..Default::default()
    };
    let mut received = s.iter().map(|a| a.seq).peekable();
    for seq in 0..on_wire {
        if received.next_if_eq(&seq).is_some() {
            continue;
        }
        let t = published_at(seq);
        match in_window(t) {
            Some(w) => acc.lost[w] += 1,
            None => acc.lost_elsewhere.push((seq, secs(t - start))),
        }
    }
    for a in &s {
        let t = published_at(a.seq);
        for (w, (from, end, _)) in windows.iter().enumerate() {
            if (*from + MARGIN_NS..*end).contains(&t) && a.t_ns > *end {
                acc.late[w] += 1;
            }
        }
        if in_window(a.t_ns).is_none() {
            let delay_ms = (a.t_ns - t) as f64 * 1e-6;
            acc.max_delay_outside_ms = acc.max_delay_outside_ms.max(delay_ms);
        }
    }
    acc.during_partition = s
        .iter()
        .filter(|a| (faults[0].start_ns + MARGIN_NS..faults[0].end_ns).contains(&a.t_ns))
        .count();
    acc
}

#[test]
fn faults_across_hosts_are_recovered_and_accounted_for() {
    let began = std::time::Instant::now();
    let hosts = hosts();
    let dir = tmpdir("hosts");
    let _router_a = router(
        &hosts.cam,
        &["--connect", ROUTER_B],
        &dir.join("router-a.log"),
    );
    let mut router_b = start_router_b(&hosts, &dir, 1);

    // 1. A clean run across the hosts: the demo's identity, exactly.
    let clean = dir.join("clean");
    let mut fc = fusion(&hosts, &clean);
    let mut cams = cameras(&hosts, &scenario(&dir, 16.0), &clean);
    let on_wire = wait_cameras(&mut cams, &clean);
    let (status, rec) = stop_fusion(&mut fc, &clean, &on_wire);
    status_identity("clean", &status, &rec);
    for c in &status.cameras {
        assert_eq!(
            c.received, on_wire[&c.camera],
            "clean/{}: received = on wire",
            c.camera
        );
    }
    eprintln!(
        "clean run: on wire {on_wire:?}, received {:?} ({:.1} s so far)",
        status
            .cameras
            .iter()
            .map(|c| c.received)
            .collect::<Vec<_>>(),
        began.elapsed().as_secs_f64()
    );

    // 2. The faults, one after the other in one run.
    let run = dir.join("faults");
    let mut fc = fusion(&hosts, &run);
    let mut cams = cameras(&hosts, &scenario(&dir, 240.0), &run);
    let mut progress = Progress::new(run.join("received.csv"));
    progress.wait(0, STEADY_ROWS, "samples before the partition");
    // The camera host's link down for 5 s, then up.
    let down = now_ns();
    let link = |state: &str| {
        hosts
            .cam
            .ip(&["link", "set", &hosts.cam_if, state])
            .unwrap_or_else(|e| panic!("setting the camera host's link {state}: {e}"))
    };
    link("down");
    std::thread::sleep(PARTITION);
    link("up");
    let up = now_ns();
    progress.wait(up, 1, "the session to recover after the partition");
    progress.wait(now_ns(), STEADY_ROWS, "samples after the partition");
    // Router B killed and restarted on the same addresses.
    let killed = now_ns();
    router_b.kill();
    let mut router_b = start_router_b(&hosts, &dir, 2);
    let restarted = now_ns();
    progress.wait(
        restarted,
        1,
        "the sessions to recover after the router restart",
    );
    progress.wait(now_ns(), STEADY_ROWS, "samples after the router restart");
    let on_wire = stop_cameras(&mut cams, &run);
    let (status, rec) = stop_fusion(&mut fc, &run, &on_wire);
    router_b.kill();
    status_identity("faults", &status, &rec);
    let faults = [
        Fault {
            name: "partition",
            start_ns: down,
            end_ns: up,
        },
        Fault {
            name: "router restart",
            start_ns: killed,
            end_ns: restarted,
        },
    ];
    write_arrivals(&run.join("arrivals.csv"), &rec, &faults);
    for c in &status.cameras {
        let acc = account(&rec[&c.camera], on_wire[&c.camera], &faults);
        eprintln!("{}: {acc:?}", c.camera);
        assert!(
            acc.lost_elsewhere.is_empty(),
            "{}: lost outside the fault windows: {} samples, first {:?}",
            c.camera,
            acc.lost_elsewhere.len(),
            &acc.lost_elsewhere[..acc.lost_elsewhere.len().min(10)]
        );
        assert_eq!(
            acc.on_wire,
            acc.received + acc.lost.iter().sum::<u64>(),
            "{}: on wire = received + lost in the fault windows",
            c.camera
        );
        assert!(
            acc.max_delay_outside_ms < MARGIN_NS as f64 * 1e-6,
            "{}: the camera kept its schedule outside the faults (publish times are estimated \
             from it): {acc:?}",
            c.camera
        );
        assert_eq!(
            acc.during_partition, 0,
            "{}: nothing arrives while the link is down",
            c.camera
        );
        for (k, f) in faults.iter().enumerate() {
            assert!(
                acc.lost[k] > 0,
                "{}: the {} lost nothing: was there a fault? {acc:?}",
                c.camera,
                f.name
            );
            assert!(
                acc.recovery_s[k] < secs(RECOVERY_LIMIT_NS),
                "{}: recovery after the {} took {:.2} s",
                c.camera,
                f.name,
                acc.recovery_s[k]
            );
        }
    }
    eprintln!(
        "partition {:.2} s, router down {:.3} s; test took {:.1} s",
        secs(up - down),
        secs(restarted - killed),
        began.elapsed().as_secs_f64()
    );
    drop(router_b);
    drop(_router_a);
    drop(hosts);
    let _ = std::fs::remove_dir_all(&dir);
}
