//! `sim-net demo`: the whole system on this machine — two fusion-center processes (tilt and the
//! baseline) and the three virtual cameras of the default scenario over Zenoh on loopback with
//! the default impairment profile — then the paper's table, the loss accounting and latencies.

use crate::cameras::{run_cameras, CameraOptions, LinkReport};
use crate::impair::ImpairmentConfig;
use crate::scenario::Scenario;
use crate::score::{score, Score};
use crate::simulate::simulate;
use crate::targets::TargetKind;
use anyhow::Context;
use fusion_center::gospa::GospaParams;
use fusion_center::multi::replay::replay_multi;
use fusion_center::replay::{replay, ReplayOptions};
use fusion_center::score::targets::{score_targets, TargetsScore};
use protocol::files::{read_estimate_tracks, read_estimates, read_observations, CsvWriter};
use protocol::pacing::{Pacer, Stop};
use protocol::status::FusionStatus;
use protocol::transport::ZenohArgs;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};

/// Options of the demo.
#[derive(Debug, Clone)]
pub struct DemoOptions {
    /// Scenario (the default one unless given).
    pub scenario: Scenario,
    /// Playback speed.
    pub speed: f64,
    /// Network impairment of every camera link.
    pub impairment: ImpairmentConfig,
    /// Output folder.
    pub out: PathBuf,
    /// The `fusion-center` executable.
    pub fusion_center: PathBuf,
    /// Serve the tilt fusion center's live view for Foxglove on this address
    /// (`fusion-center run --foxglove`).
    pub foxglove: Option<std::net::SocketAddr>,
}

/// One fusion-center variant's results.
#[derive(Debug, Clone)]
pub struct DemoVariant {
    /// `baseline` or `tilt`.
    pub name: String,
    /// Score of the published track.
    pub live: Score,
    /// Score of the corrected track (estimates once no late arrival can change them).
    pub corrected: Score,
    /// Score of the in-process replay of the same received observations.
    pub replayed: Score,
    /// The fusion center's final status.
    pub status: FusionStatus,
    /// On a scenario with extra targets: the multi-target tracker's published lists and the
    /// in-process multi-target replay of the same received observations, scored against
    /// every UAV target.
    pub multi: Option<DemoMulti>,
}

/// The multi-target part of one variant's results.
#[derive(Debug, Clone)]
pub struct DemoMulti {
    /// The published track lists (`--tracks-out`).
    pub live: TargetsScore,
    /// The in-process replay of the received observations.
    pub replayed: TargetsScore,
}

/// The demo's results.
#[derive(Debug, Clone)]
pub struct DemoReport {
    /// Per variant.
    pub variants: Vec<DemoVariant>,
    /// Per camera link.
    pub links: Vec<LinkReport>,
}

/// A free TCP port on loopback ([`protocol::transport::free_loopback_port`]).
pub fn free_port() -> anyhow::Result<u16> {
    protocol::transport::free_loopback_port().context("finding a free port")
}

/// The `fusion-center` executable next to the running one.
pub fn sibling_fusion_center() -> anyhow::Result<PathBuf> {
    let exe = std::env::current_exe().context("locating the running executable")?;
    let dir = exe.parent().context("executable has no folder")?;
    // Test binaries live in target/<profile>/deps.
    for d in [dir.to_path_buf(), dir.join("..")] {
        let p = d.join("fusion-center");
        if p.is_file() {
            return Ok(p);
        }
    }
    anyhow::bail!(
        "no `fusion-center` executable next to {} (build the workspace first)",
        exe.display()
    )
}

/// The scenario has targets besides the main one: the fusion centers run the multi-target
/// tracker too.
fn is_multi(opts: &DemoOptions) -> bool {
    opts.scenario
        .extra_targets
        .iter()
        .any(|t| t.kind == TargetKind::Uav)
}

fn spawn_fusion(opts: &DemoOptions, name: &str, port: u16) -> anyhow::Result<Child> {
    let out = &opts.out;
    let mut cmd = Command::new(&opts.fusion_center);
    cmd.arg("run")
        .args([
            "--listen",
            &format!("tcp/127.0.0.1:{port}"),
            "--no-multicast-scouting",
        ])
        .args(["--node", name])
        .args(["--exit-when-idle", "3"])
        // JSON track and status beside the postcard ones, for clients that are not Rust.
        .arg("--json")
        .arg("--record")
        .arg(out.join(format!("fusion-{name}.mcap")))
        .arg("--estimates-out")
        .arg(out.join(format!("estimates-{name}.csv")))
        .arg("--corrected-out")
        .arg(out.join(format!("corrected-{name}.csv")))
        .arg("--observations-out")
        .arg(out.join(format!("received-{name}.csv")))
        .arg("--summary-out")
        .arg(out.join(format!("summary-{name}.json")))
        .stdout(Stdio::null())
        .stderr(Stdio::inherit());
    if is_multi(opts) {
        cmd.arg("--config")
            .arg(out.join(MULTI_CONFIG))
            .arg("--tracks-out")
            .arg(out.join(format!("tracks-{name}.csv")));
    }
    if name == "baseline" {
        cmd.arg("--no-tilt")
            .args(["--track-key", "tiltfuse/default/track/baseline"]);
    } else if let Some(addr) = opts.foxglove {
        cmd.args(["--foxglove", &addr.to_string()]);
    }
    cmd.spawn()
        .with_context(|| format!("starting {}", opts.fusion_center.display()))
}

/// Runs the demo.
pub fn run_demo(opts: &DemoOptions) -> anyhow::Result<DemoReport> {
    std::fs::create_dir_all(&opts.out)
        .with_context(|| format!("creating {}", opts.out.display()))?;
    if let Some(addr) = opts.foxglove {
        // A clear error now rather than a fusion center that exits at start.
        std::net::TcpListener::bind(addr)
            .with_context(|| format!("--foxglove {addr}: cannot listen there"))?;
    }
    if is_multi(opts) {
        let config = fusion_center::config::FusionConfig {
            multi: fusion_center::multi::MultiConfig {
                enabled: true,
                ..opts.scenario.multi.clone()
            },
            ..Default::default()
        };
        let path = opts.out.join(MULTI_CONFIG);
        std::fs::write(&path, toml::to_string_pretty(&config)?)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    let names = ["baseline", "tilt"];
    let ports = [free_port()?, free_port()?];
    let mut children = Vec::new();
    for (name, port) in names.iter().zip(ports) {
        children.push(spawn_fusion(opts, name, port)?);
    }
    let connect: Vec<String> = ports.iter().map(|p| format!("tcp/127.0.0.1:{p}")).collect();
    let cam_opts = CameraOptions {
        site: "default".into(),
        speed: opts.speed,
        only_camera: None,
        impairment: opts.impairment.clone(),
        zenoh: ZenohArgs::loopback(&[], &connect),
        wait_for: names.iter().map(|s| s.to_string()).collect(),
        record: Some(opts.out.join("harness.mcap")),
        skip_s: 0.0,
        resume_with_track: false,
        signing_keys: None,
        // The demo's claim is exact accounting (on the wire = received, per camera). Its
        // cameras share this machine's cores with two fusion centers, and a publisher that
        // drops when its queue congests (the deployed behaviour) lost 2 of 1176 of cam1's
        // observations to a busy tilt fusion center in one of five full test runs, a loss no
        // one counts; like the soak's, they block, so every loss is the harness's, counted.
        // Dropping when congested is measured by `sim-net soak --drop-when-congested`.
        block_when_congested: true,
    };
    let links = Pacer::new(Stop::new())
        .map_err(anyhow::Error::from)
        .and_then(|pacer| run_cameras(&opts.scenario, &cam_opts, &pacer));
    for c in &mut children {
        if links.is_err() {
            let _ = c.kill();
        }
        let _ = c.wait();
    }
    let links = links?.links;
    let sim = simulate(&opts.scenario, |_| {});
    let mut w = CsvWriter::truth(&opts.out.join("truth.csv"))?;
    for s in sim.truth.samples() {
        w.write_truth(s)?;
    }
    w.finish()?;
    let from_ns = sim.truth.span().map_or(0, |s| s.0) + (opts.scenario.warmup_s * 1e9) as i64;
    let mut variants = Vec::new();
    for name in names {
        let live_rows = read_estimates(&opts.out.join(format!("estimates-{name}.csv")))?;
        let corrected_rows = read_estimates(&opts.out.join(format!("corrected-{name}.csv")))?;
        let received = read_observations(&opts.out.join(format!("received-{name}.csv")))?;
        let mut cfg = opts.scenario.filter.clone();
        cfg.use_tilt = name == "tilt";
        let re = replay(
            received.iter().map(|r| &r.observation),
            &cfg,
            ReplayOptions::default(),
        )?;
        let rows: Vec<_> = re.steps.iter().map(|s| s.row).collect();
        let summary = std::fs::read_to_string(opts.out.join(format!("summary-{name}.json")))
            .with_context(|| format!("reading the {name} fusion center's summary"))?;
        let multi = match is_multi(opts) {
            true => {
                let truths = crate::targets::target_truths(&sim);
                let params = GospaParams::default();
                let live = read_estimate_tracks(&opts.out.join(format!("tracks-{name}.csv")))?;
                let re = replay_multi(
                    received.iter().map(|r| &r.observation),
                    &cfg,
                    &opts.scenario.multi,
                    ReplayOptions::default(),
                )?;
                Some(DemoMulti {
                    live: score_targets(&truths, &live, from_ns, &params)?,
                    replayed: score_targets(&truths, &re.rows, from_ns, &params)?,
                })
            }
            false => None,
        };
        variants.push(DemoVariant {
            multi,
            name: name.to_string(),
            live: score(&sim.truth, &live_rows, from_ns),
            corrected: score(&sim.truth, &corrected_rows, from_ns),
            replayed: score(&sim.truth, &rows, from_ns),
            status: serde_json::from_str(&summary).context("parsing the summary")?,
        });
    }
    let links_json: Vec<serde_json::Value> = links
        .iter()
        .map(|l| serde_json::json!({"camera": l.camera, "sent": l.sent, "delivered": l.delivered, "duplicated": l.duplicated, "dropped": l.dropped}))
        .collect();
    std::fs::write(
        opts.out.join("links.json"),
        serde_json::to_string_pretty(&links_json)?,
    )
    .context("writing links.json")?;
    let report = DemoReport { variants, links };
    std::fs::write(opts.out.join("results.txt"), format_demo(&report))
        .context("writing results.txt")?;
    Ok(report)
}

fn pct(base: f64, x: f64) -> String {
    if base > 0.0 {
        format!("{:+.2}%", -100.0 * (base - x) / base)
    } else {
        "n/a".into()
    }
}

/// The demo's table, accounting and latencies.
pub fn format_demo(r: &DemoReport) -> String {
    let mut s = String::new();
    let (b, t) = (&r.variants[0], &r.variants[1]);
    let _ = writeln!(s, "Fused over Zenoh, tau = 0.5 s (corrected track: each estimate once late arrivals are in):\n");
    let _ = writeln!(
        s,
        "{:<34} {:>12} {:>12} {:>10}",
        "Metric", b.name, t.name, "change"
    );

    for (label, f) in crate::run::METRIC_ROWS {
        let _ = writeln!(
            s,
            "{label:<34} {:>12.3} {:>12.3} {:>10}",
            f(&b.corrected),
            f(&t.corrected),
            pct(f(&b.corrected), f(&t.corrected))
        );
    }
    let _ = writeln!(s, "\nE_cum: corrected track vs in-process replay of the same received observations, and the live track as published:");
    for v in &r.variants {
        let _ = writeln!(
            s,
            "  {:<10} corrected {:>9.3}  replay {:>9.3}  difference {}   live {:>9.3} ({} vs replay)",
            v.name,
            v.corrected.e_cum,
            v.replayed.e_cum,
            pct(v.replayed.e_cum, v.corrected.e_cum),
            v.live.e_cum,
            pct(v.replayed.e_cum, v.live.e_cum)
        );
    }
    let _ = writeln!(
        s,
        "\nLoss accounting per camera (harness → {} fusion center):",
        t.name
    );
    let _ = writeln!(
        s,
        "  {:<6} {:>7} {:>8} {:>6} {:>8} | {:>8} {:>7} {:>6} {:>8} {:>9} {:>7}",
        "camera",
        "sent",
        "dropped",
        "dup",
        "on wire",
        "received",
        "fused",
        "gated",
        "too-late",
        "duplicate",
        "invalid"
    );
    for l in &r.links {
        let c = t
            .status
            .cameras
            .iter()
            .find(|c| c.camera == l.camera)
            .cloned()
            .unwrap_or_default();
        let identity = c.received == c.fused + c.gated + c.too_late + c.duplicate + c.invalid;
        let _ = writeln!(
            s,
            "  {:<6} {:>7} {:>8} {:>6} {:>8} | {:>8} {:>7} {:>6} {:>8} {:>9} {:>7} {}",
            l.camera,
            l.sent,
            l.dropped_total(),
            l.duplicated,
            l.delivered,
            c.received,
            c.fused,
            c.gated,
            c.too_late,
            c.duplicate,
            c.invalid,
            if identity {
                "(identity holds)"
            } else {
                "(IDENTITY BROKEN)"
            }
        );
    }
    if t.status.shed > 0 {
        let _ = writeln!(
            s,
            "  {} samples shed unprocessed: the {} fusion center fell behind (status `shed`)",
            t.status.shed, t.name
        );
    }
    let _ = writeln!(
        s,
        "\nLatency at the {} fusion center: arrival → track published p50 {:.0} µs, p99 {:.0} µs; roll-backs {} ({} observations replayed)",
        t.name, t.status.latency_p50_us, t.status.latency_p99_us, t.status.rollbacks, t.status.replayed
    );
    if let Some(m) = &t.status.multi {
        let _ = writeln!(
            s,
            "  arrival → track list published p50 {:.0} µs, p99 {:.0} µs ({} lists; {} births, {} confirmed, {} deaths)",
            m.latency_p50_us,
            m.latency_p99_us,
            m.lists,
            m.counters.births,
            m.counters.confirmations,
            m.counters.tentative_deaths + m.counters.confirmed_deaths
        );
    }
    if r.variants.iter().any(|v| v.multi.is_some()) {
        let _ = writeln!(
            s,
            "\nMulti-target tracker (tiltfuse/<site>/tracks as published, and the in-process replay of the same received observations; GOSPA c = 10 m, p = 2):"
        );
        let _ = writeln!(
            s,
            "  {:<10} {:>11} {:>8} {:>11} {:>8} {:>13}",
            "variant", "GOSPA live", "ID sw.", "GOSPA rep.", "ID sw.", "targets"
        );
        for v in &r.variants {
            let Some(m) = &v.multi else { continue };
            let _ = writeln!(
                s,
                "  {:<10} {:>11.3} {:>8} {:>11.3} {:>8} {:>13}",
                v.name,
                m.live.gospa.mean_d().unwrap_or(f64::NAN),
                m.live.id_switches,
                m.replayed.gospa.mean_d().unwrap_or(f64::NAN),
                m.replayed.id_switches,
                m.live.targets.len()
            );
        }
    }
    s
}

/// The fusion centers' configuration on a multi-target scenario (in the output folder).
const MULTI_CONFIG: &str = "fusion-multi.toml";

/// Reads a scenario from a path or the committed default.
pub fn default_scenario() -> anyhow::Result<Scenario> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/default.toml");
    Ok(Scenario::parse(include_str!("../scenarios/default.toml"))
        .or_else(|_| Scenario::load(&path))?)
}
