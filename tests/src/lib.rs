//! Helpers of the cross-process tests: where the workspace's binaries are, unique temp folders,
//! free loopback ports.

use std::path::PathBuf;

/// The workspace's target folder of the running test profile.
pub fn target_dir() -> PathBuf {
    // Test executables are in target/<profile>/deps/.
    let exe = std::env::current_exe().unwrap_or_default();
    exe.parent()
        .and_then(|deps| deps.parent())
        .map(PathBuf::from)
        .unwrap_or_default()
}

/// Path of a workspace binary; panics with a clear message when it has not been built
/// (`cargo test --workspace` builds every binary before running tests).
pub fn binary(name: &str) -> PathBuf {
    let p = target_dir().join(name);
    assert!(
        p.is_file(),
        "{} is missing: run `cargo test --workspace` (or `cargo build --workspace`) first",
        p.display()
    );
    p
}

/// A path inside the repository, `rel` from its root.
pub fn repo(rel: &str) -> PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .join(rel)
}

/// Runs `cmd` to its end and returns its output; panics with its stdout and stderr unless it
/// succeeded.
pub fn run_ok(cmd: &mut std::process::Command) -> std::process::Output {
    let out = cmd
        .output()
        .unwrap_or_else(|e| panic!("starting {cmd:?}: {e}"));
    assert!(
        out.status.success(),
        "{cmd:?} failed:\n{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// `fusion-center run` writing what it received to `dir/received.csv` and its summary to
/// `dir/summary.json`, with its output silenced: the fusion center of most cross-process
/// tests. Callers add where it listens or connects and anything else.
pub fn fusion_center_run(dir: &std::path::Path) -> std::process::Command {
    let mut cmd = std::process::Command::new(binary("fusion-center"));
    cmd.arg("run")
        .arg("--observations-out")
        .arg(dir.join("received.csv"))
        .arg("--summary-out")
        .arg(dir.join("summary.json"))
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null());
    cmd
}

/// A fresh folder under the system temp folder.
pub fn tmpdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("tiltfuse-it-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap_or_else(|e| panic!("creating {}: {e}", d.display()));
    d
}

/// A free TCP port on 127.0.0.1 for a process the test starts to listen on
/// ([`protocol::transport::free_loopback_port`]: never an ephemeral port, never the same
/// twice in one test binary).
pub fn free_port() -> u16 {
    protocol::transport::free_loopback_port().unwrap_or_else(|e| panic!("{e}"))
}

// ---------------------------------------------------------------------------------------------
// Hosts: network namespaces joined by veth links (tests/hosts.rs, issue 13)
// ---------------------------------------------------------------------------------------------

/// Runs `ip ARGS` (iproute2); `Err` holds what went wrong (the command's stderr, or why it
/// could not be started).
pub fn ip(args: &[&str]) -> Result<(), String> {
    let out = std::process::Command::new("ip")
        .args(args)
        .output()
        .map_err(|e| format!("cannot run `ip` (iproute2): {e}"))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(format!(
            "`ip {}`: {}",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr).trim()
        ))
    }
}

/// A network namespace standing for one host (`ip netns add`), with its loopback up; deleted
/// on drop, panics included (processes still running in it must be ended first).
#[derive(Debug)]
pub struct Netns {
    /// The namespace's name (`ip netns list`).
    pub name: String,
}

impl Netns {
    /// Creates namespace `name` (one left over from a killed run of the same name is deleted
    /// first). Panics with a message saying that network namespaces are required when it
    /// cannot be created: a test that needs hosts fails there rather than passing silently.
    pub fn create(name: &str) -> Netns {
        let _ = ip(&["netns", "del", name]);
        if let Err(e) = ip(&["netns", "add", name]) {
            panic!(
                "these tests need network namespaces (root, iproute2's `ip netns`, a kernel \
                 with veth): creating namespace {name} failed: {e}"
            );
        }
        let ns = Netns {
            name: name.to_string(),
        };
        ns.ip(&["link", "set", "lo", "up"])
            .unwrap_or_else(|e| panic!("bringing up loopback in {name}: {e}"));
        ns
    }

    /// Runs `ip -n <name> ARGS`.
    pub fn ip(&self, args: &[&str]) -> Result<(), String> {
        let mut all = vec!["-n", self.name.as_str()];
        all.extend_from_slice(args);
        ip(&all)
    }

    /// A command that runs `program` inside the namespace (`ip netns exec <name> program`:
    /// `ip` execs the program, so the child's pid is the program's and signals reach it).
    pub fn command(&self, program: impl AsRef<std::ffi::OsStr>) -> std::process::Command {
        let mut c = std::process::Command::new("ip");
        c.args(["netns", "exec", &self.name]).arg(program);
        c
    }

    /// Whether something in the namespace listens on TCP port `port` (`ss -ltn`).
    pub fn listens_on(&self, port: u16) -> bool {
        self.command("ss")
            .args(["-Hltn", &format!("sport = :{port}")])
            .output()
            .is_ok_and(|o| o.status.success() && !o.stdout.trim_ascii().is_empty())
    }
}

impl Drop for Netns {
    fn drop(&mut self) {
        // Deleting a namespace also deletes the veth ends in it (and their peers).
        let _ = ip(&["netns", "del", &self.name]);
    }
}

/// Joins namespaces `a` and `b` with a veth pair: interface `a_if` in `a` with address
/// `a_addr` (CIDR, e.g. `10.213.0.1/24`), `b_if` in `b` with `b_addr`, both up. Interface
/// names are at most 15 characters.
pub fn veth(a: &Netns, a_if: &str, a_addr: &str, b: &Netns, b_if: &str, b_addr: &str) {
    let link = [
        "link", "add", a_if, "netns", &a.name, "type", "veth", "peer", "name", b_if, "netns",
        &b.name,
    ];
    ip(&link).unwrap_or_else(|e| panic!("creating the veth link {a_if}–{b_if}: {e}"));
    for (ns, dev, addr) in [(a, a_if, a_addr), (b, b_if, b_addr)] {
        ns.ip(&["addr", "add", addr, "dev", dev])
            .and_then(|()| ns.ip(&["link", "set", dev, "up"]))
            .unwrap_or_else(|e| panic!("configuring {dev} in {}: {e}", ns.name));
    }
}

/// A child process that is killed (SIGKILL) and reaped when dropped, so that a failing test
/// leaves nothing running.
#[derive(Debug)]
pub struct Guarded(pub std::process::Child);

impl Guarded {
    /// Starts `cmd`; panics naming `what` when it cannot be started.
    pub fn spawn(cmd: &mut std::process::Command, what: &str) -> Guarded {
        Guarded(
            cmd.spawn()
                .unwrap_or_else(|e| panic!("starting {what}: {e}")),
        )
    }

    /// Sends `signal` (a `kill` name such as `INT` or `KILL`) to the process.
    pub fn signal(&self, signal: &str) {
        let _ = std::process::Command::new("kill")
            .args([format!("-{signal}"), self.0.id().to_string()])
            .status();
    }

    /// Waits at most `timeout` for the process to exit; its status, or `None` if it is still
    /// running.
    pub fn wait_timeout(
        &mut self,
        timeout: std::time::Duration,
    ) -> Option<std::process::ExitStatus> {
        let deadline = std::time::Instant::now() + timeout;
        loop {
            match self.0.try_wait() {
                Ok(Some(s)) => return Some(s),
                Ok(None) if std::time::Instant::now() < deadline => {
                    std::thread::sleep(std::time::Duration::from_millis(20))
                }
                _ => return None,
            }
        }
    }

    /// Kills the process (SIGKILL) and reaps it.
    pub fn kill(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

impl Drop for Guarded {
    fn drop(&mut self) {
        self.kill();
    }
}

/// Polls `check` every 100 ms until it returns `Ok`, for at most `timeout`, and returns its
/// value; panics saying what was awaited (`what`) and, from `check`'s last `Err`, what was
/// seen instead.
pub fn poll_until<T>(
    what: &str,
    timeout: std::time::Duration,
    check: impl FnMut() -> Result<T, String>,
) -> T {
    poll_every(what, timeout, std::time::Duration::from_millis(100), check)
}

/// [`poll_until`] with another interval between checks (for a check that costs).
pub fn poll_every<T>(
    what: &str,
    timeout: std::time::Duration,
    every: std::time::Duration,
    mut check: impl FnMut() -> Result<T, String>,
) -> T {
    let deadline = std::time::Instant::now() + timeout;
    loop {
        match check() {
            Ok(v) => return v,
            Err(seen) if std::time::Instant::now() >= deadline => {
                panic!("waited {timeout:?} for {what}; last seen: {seen}")
            }
            Err(_) => std::thread::sleep(every),
        }
    }
}

/// The demo's accounting identity at a fusion center, checked on every camera of its status:
/// each received observation is fused, gated, too late, a duplicate or invalid — nothing
/// else. Also that the status lists `cameras` cameras.
pub fn assert_accounting_identity(
    name: &str,
    status: &protocol::status::FusionStatus,
    cameras: usize,
) {
    assert_eq!(status.cameras.len(), cameras, "{name}: {status:?}");
    for c in &status.cameras {
        assert_eq!(
            c.received,
            c.fused + c.gated + c.too_late + c.duplicate + c.invalid,
            "{name}/{}: accounting identity",
            c.camera
        );
    }
}

// ---------------------------------------------------------------------------------------------
// Serialising heavy tests
// ---------------------------------------------------------------------------------------------

/// Held by a heavy cross-process test (several binaries, seconds of CPU each) for its whole
/// run; see [`heavy_lock`].
#[derive(Debug)]
pub struct HeavyGuard {
    _in_process: std::sync::MutexGuard<'static, ()>,
}

/// Serialises the heavy cross-process tests of one test binary, so that a 2-core machine does
/// not run several sets of processes at once (which starves them and makes their
/// timing-dependent checks flaky); a mutex poisoned by a failed test is taken over. (Cargo runs
/// test binaries one after another, so this is only needed within one.)
pub fn heavy_lock() -> HeavyGuard {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    HeavyGuard {
        _in_process: LOCK
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner),
    }
}

/// Waits (at most `timeout`) until something accepts TCP connections on 127.0.0.1:`port`;
/// panics naming `what` otherwise.
pub fn wait_for_port(what: &str, port: u16, timeout: std::time::Duration) {
    poll_until(&format!("{what} to listen on port {port}"), timeout, || {
        std::net::TcpStream::connect_timeout(
            &std::net::SocketAddr::from(([127, 0, 0, 1], port)),
            std::time::Duration::from_millis(200),
        )
        .map(drop)
        .map_err(|e| e.to_string())
    });
}

/// Reads a file as text, empty when it cannot be read (for failure messages).
pub fn read_or_empty(path: &std::path::Path) -> String {
    std::fs::read_to_string(path).unwrap_or_default()
}

// ---------------------------------------------------------------------------------------------
// Following a running fusion center (readiness and progress waits instead of fixed sleeps)
// ---------------------------------------------------------------------------------------------

use protocol::status::FusionStatus;
use std::sync::{Arc, Mutex};
use zenoh::Wait as _;

/// Longest wait for one step of a test's progress (a loaded 2-core machine is slow).
pub const STEP: std::time::Duration = std::time::Duration::from_secs(60);

/// What a fusion center has published, seen from a test through its own Zenoh session:
/// the number of tracks, the capture time of the newest, and the newest status of `node`.
pub struct FusionWatch {
    seen: Arc<Mutex<Seen>>,
    _subscribers: Vec<zenoh::pubsub::Subscriber<()>>,
    _session: zenoh::Session,
}

/// What a [`FusionWatch`] has seen.
#[derive(Debug, Default)]
pub struct Seen {
    /// Tracks received.
    pub tracks: u64,
    /// Capture time of the newest track (ns).
    pub latest_track_ns: i64,
    /// The newest status of the followed node.
    pub status: Option<FusionStatus>,
}

impl FusionWatch {
    /// Connects to `endpoint` and follows the default site's track and `node`'s status.
    pub fn connect(endpoint: &str, node: &str) -> FusionWatch {
        let session = protocol::transport::ZenohArgs::loopback(&[], &[endpoint.to_string()])
            .open()
            .unwrap_or_else(|e| panic!("a test session to {endpoint}: {e}"));
        let seen = Arc::new(Mutex::new(Seen::default()));
        let on_track = seen.clone();
        let tracks = session
            .declare_subscriber(protocol::keys::track_key("default"))
            .callback(move |s| {
                if let Ok(t) = protocol::wire::decode_track(&s.payload().to_bytes()) {
                    let mut seen = on_track.lock().unwrap_or_else(|e| e.into_inner());
                    seen.tracks += 1;
                    seen.latest_track_ns = seen.latest_track_ns.max(t.t_ns);
                }
            })
            .wait()
            .unwrap_or_else(|e| panic!("subscribing to the track: {e}"));
        let on_status = seen.clone();
        let status = session
            .declare_subscriber(protocol::keys::status_key("default", node))
            .callback(move |s| {
                if let Ok(st) = protocol::wire::decode::<FusionStatus>(&s.payload().to_bytes()) {
                    on_status.lock().unwrap_or_else(|e| e.into_inner()).status = Some(st);
                }
            })
            .wait()
            .unwrap_or_else(|e| panic!("subscribing to the status: {e}"));
        FusionWatch {
            seen,
            _subscribers: vec![tracks, status],
            _session: session,
        }
    }

    /// Runs `f` on what has been seen so far.
    pub fn with<T>(&self, f: impl FnOnce(&Seen) -> T) -> T {
        f(&self.seen.lock().unwrap_or_else(|e| e.into_inner()))
    }

    /// Tracks seen so far.
    pub fn tracks(&self) -> u64 {
        self.with(|s| s.tracks)
    }

    /// Waits until `n` more tracks have been published than now.
    pub fn wait_tracks(&self, what: &str, n: u64) {
        let target = self.tracks() + n;
        poll_until(what, STEP, || {
            let seen = self.tracks();
            (seen >= target)
                .then_some(())
                .ok_or_else(|| format!("{seen} of {target} tracks"))
        });
    }

    /// `fused` of `camera` in the newest status (0 before any).
    pub fn fused(&self, camera: &str) -> u64 {
        self.with(|s| {
            s.status
                .as_ref()
                .and_then(|st| st.cameras.iter().find(|c| c.camera.as_str() == camera))
                .map_or(0, |c| c.fused)
        })
    }

    /// Waits until the status reports `camera` fused at least `n` times.
    pub fn wait_fused(&self, what: &str, camera: &str, n: u64) {
        poll_until(what, STEP, || {
            let fused = self.fused(camera);
            (fused >= n)
                .then_some(())
                .ok_or_else(|| format!("{camera}: {fused} of {n} fused"))
        });
    }
}
