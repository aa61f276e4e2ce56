//! Several targets in a simulated scenario (`[[target]]`): a scenario without them simulates
//! bit for bit as before; an extra target follows its own trajectory shifted by its offset, is
//! in the scene only between its start and end, and the cameras detect it with the same model
//! as the main target, in the same observations.

use nalgebra::Vector3;
use protocol::geometry::{bearing_range, los_from_bearing};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use sim_net::scenario::Scenario;
use sim_net::simulate::{derive_seed, simulate, SimOutput};
use sim_net::targets::{fine_truth, target_seed, TRAJECTORY_STREAM};
use sim_net::trajectory;
use std::collections::HashMap;
use std::path::Path;

fn load(rel: &str) -> Scenario {
    Scenario::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join(rel)).unwrap()
}

fn crossing(duration_s: f64) -> Scenario {
    let mut sc = load("scenarios/multi/two-crossing.toml");
    sc.duration_s = duration_s;
    sc
}

/// FNV-1a over every number of the observations and the truth, so that any change of a value,
/// an order or a random stream changes it.
fn digest(sim: &SimOutput) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut eat = |x: u64| {
        for b in x.to_le_bytes() {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
    };
    for r in &sim.records {
        let o = &r.observation;
        eat(r.t_arrival_ns as u64);
        eat(o.seq.0);
        eat(o.t_capture.ns() as u64);
        for c in o.camera.as_str().bytes() {
            eat(u64::from(c));
        }
        for x in o.cam_position.iter().chain(o.world_from_cam.iter()) {
            eat(x.to_bits());
        }
        eat(o.detections.len() as u64);
        for d in &o.detections {
            for m in [
                Some(d.az),
                Some(d.el),
                d.range,
                d.roll,
                d.pitch,
                d.pitch_abs,
            ]
            .into_iter()
            .flatten()
            {
                eat(m.value.to_bits());
                eat(m.sigma.to_bits());
            }
            eat(d.confidence.to_bits());
        }
    }
    for s in sim.truth.samples() {
        eat(s.t_ns as u64);
        for x in s.p.iter().chain(s.v.iter()).chain(s.a.iter()) {
            eat(x.to_bits());
        }
    }
    h
}

/// The digest and observation count of `default.toml` cut to 20 s, recorded with the
/// simulator as it was before extra targets existed.
const DEFAULT_20S_DIGEST: u64 = 0xbba6_f2ab_2a47_9a22;
const DEFAULT_20S_RECORDS: usize = 1801;

#[test]
fn scenario_without_targets_simulates_bit_for_bit_as_before() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/default.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    let mut sc = Scenario::parse(&text).unwrap();
    assert!(sc.extra_targets.is_empty());
    sc.duration_s = 20.0;
    let sim = simulate(&sc, |_| {});
    assert_eq!(sim.records.len(), DEFAULT_20S_RECORDS);
    assert_eq!(digest(&sim), DEFAULT_20S_DIGEST, "random streams changed");
    assert!(sim.extra_truth.is_empty());
    // Every detection is of the main target or false, as `false_flags` says.
    for (key, labels) in &sim.detection_targets {
        let flags = &sim.false_flags[key];
        assert_eq!(labels.len(), flags.len());
        for (l, f) in labels.iter().zip(flags) {
            assert!(matches!(l, Some(0) | None));
            assert_eq!(l.is_none(), *f);
        }
    }
    // An explicitly empty target list is the same scenario and the same simulation.
    let mut empty = Scenario::parse(&format!("target = []\n{text}")).unwrap();
    empty.duration_s = 20.0;
    assert_eq!(empty, sc);
    assert_eq!(digest(&simulate(&empty, |_| {})), DEFAULT_20S_DIGEST);
}

#[test]
fn extra_target_truth_follows_its_trajectory_and_offset() {
    let sc = crossing(20.0);
    assert_eq!(sc.extra_targets.len(), 1);
    let t = &sc.extra_targets[0];
    assert_ne!(t.offset_m, [0.0; 3], "the example exercises the offset");
    let sim = simulate(&sc, |_| {});
    assert_eq!(sim.extra_truth.len(), 1);
    let (id, truth) = &sim.extra_truth[0];
    assert_eq!(*id, 1);
    assert_eq!(truth.samples().len(), sim.truth.samples().len());
    let mut rng =
        ChaCha8Rng::seed_from_u64(derive_seed(target_seed(sc.seed, 1, t), TRAJECTORY_STREAM));
    let path = trajectory::generate(&t.trajectory, sc.start_time_ns, sc.duration_s, &mut rng);
    let mut apart = 0.0f64;
    for (s, m) in truth.samples().iter().zip(sim.truth.samples()) {
        assert_eq!(s.t_ns, m.t_ns);
        let k = path.at(s.t_ns).unwrap();
        let want = k.p + Vector3::from(t.offset_m);
        assert!((Vector3::from(s.p) - want).norm() < 1e-9, "t = {}", s.t_ns);
        assert!((Vector3::from(s.v) - k.v).norm() < 1e-9);
        apart = apart.max((Vector3::from(s.p) - Vector3::from(m.p)).norm());
    }
    assert!(apart > 20.0, "the two targets fly apart: {apart}");
    // Without its own seed, the seed derives from the scenario seed and the id, and differs
    // from the main target's stream.
    let mut derived = t.clone();
    derived.seed = None;
    assert_ne!(target_seed(sc.seed, 1, &derived), t.seed.unwrap());
    assert_ne!(
        target_seed(sc.seed, 1, &derived),
        target_seed(sc.seed, 2, &derived)
    );
    assert_ne!(target_seed(sc.seed, 1, &derived), derive_seed(sc.seed, 1));
}

#[test]
fn the_paths_cross_within_a_few_metres() {
    let sc = crossing(60.0);
    let sim = simulate(&sc, |_| {});
    let (_, extra) = &sim.extra_truth[0];
    let closest = sim
        .truth
        .samples()
        .iter()
        .zip(extra.samples())
        .map(|(a, b)| (Vector3::from(a.p) - Vector3::from(b.p)).norm())
        .fold(f64::INFINITY, f64::min);
    assert!(
        (0.5..5.0).contains(&closest),
        "closest approach {closest} m"
    );
}

#[test]
fn extra_target_enters_and_leaves() {
    let mut sc = crossing(20.0);
    sc.extra_targets[0].start_s = 5.0;
    sc.extra_targets[0].end_s = Some(12.0);
    sc.validate().unwrap();
    let sim = simulate(&sc, |_| {});
    let (t0, t1) = sim.extra_truth[0].1.span().unwrap();
    let (from, to) = (
        sc.start_time_ns + 5_000_000_000,
        sc.start_time_ns + 12_000_000_000,
    );
    assert!(t0 >= from && t0 < from + 10_000_000 && t1 <= to && t1 > to - 10_000_000);
    let mut seen = 0;
    for ((_, t_ns), labels) in &sim.detection_targets {
        if labels.contains(&Some(1)) {
            assert!((from..=to).contains(t_ns), "detected outside its window");
            seen += 1;
        }
    }
    assert!(seen > 300, "detected while in the scene: {seen}");
    // On the generator's 1 ms grid, the window is exact.
    assert_eq!(
        fine_truth(&sc, 1, &sc.extra_targets[0]).span(),
        Some((from, to))
    );
    let mut backwards = sc.extra_targets[0].clone();
    backwards.end_s = Some(4.0);
    assert!(backwards.validate(sc.duration_s).is_err());
}

/// For every observation of `sim`: the (true-pose) bearing and range of each target.
struct FrameView {
    labels: Vec<Option<u32>>,
    /// Per target id: (az, el, range) in the true camera frame and whether well inside the image.
    targets: HashMap<u32, (f64, f64, f64, bool)>,
}

fn views(sc: &Scenario, sim: &SimOutput) -> Vec<(protocol::Observation, FrameView)> {
    let mut out = Vec::new();
    for r in &sim.records {
        let o = &r.observation;
        let cam = sc
            .cameras
            .iter()
            .find(|c| c.id == o.camera.as_str())
            .unwrap();
        let err = sim
            .cameras
            .iter()
            .find(|c| c.id == o.camera.as_str())
            .unwrap()
            .attitude_error;
        let pose = o.nominal_pose().with_attitude_error(&err);
        let t_ns = o.t_capture.ns();
        let mut targets = HashMap::new();
        let series = std::iter::once((0u32, &sim.truth))
            .chain(sim.extra_truth.iter().map(|(id, s)| (*id, s)));
        for (id, s) in series {
            let Some(k) = s.at(t_ns) else { continue };
            let p_cam = pose.cam_from_world(&k.p);
            let b = bearing_range(&p_cam);
            let inside = p_cam.x > 1.0
                && b.az.abs() < 0.8 * cam.fov_x_deg.to_radians() / 2.0
                && b.el.abs() < 0.8 * cam.fov_y_deg.to_radians() / 2.0;
            targets.insert(id, (b.az, b.el, b.range, inside));
        }
        let labels = sim.detection_targets[&(o.camera.as_str().to_string(), t_ns)].clone();
        assert_eq!(labels.len(), o.detections.len());
        out.push((o.clone(), FrameView { labels, targets }));
    }
    out
}

#[test]
fn frames_carry_both_targets_when_both_are_in_view() {
    let sc = crossing(20.0);
    let sim = simulate(&sc, |_| {});
    let (mut both_in_view, mut both_detected, mut one_obs_two_true) = (0, 0, 0);
    let mut first_is_extra = 0;
    for (_, v) in views(&sc, &sim) {
        let in_view = |id| v.targets.get(&id).is_some_and(|t| t.3);
        let has = |id| v.labels.contains(&Some(id));
        if in_view(0) && in_view(1) {
            both_in_view += 1;
            both_detected += usize::from(has(0) && has(1));
        }
        one_obs_two_true += usize::from(v.labels.iter().filter(|l| l.is_some()).count() >= 2);
        first_is_extra += usize::from(v.labels.first() == Some(&Some(1)));
    }
    assert!(both_in_view > 1000, "both in view in {both_in_view} frames");
    let frac = both_detected as f64 / both_in_view as f64;
    assert!(frac > 0.85, "both detected in {frac:.3} of the frames");
    assert!(one_obs_two_true > 1000, "{one_obs_two_true}");
    // The order of a frame's detections says nothing about the target.
    assert!(
        first_is_extra > 200,
        "extra target first in {first_is_extra} frames"
    );
}

#[test]
fn detections_of_the_extra_target_point_at_it() {
    let sc = crossing(20.0);
    let sim = simulate(&sc, |_| {});
    let (mut n, mut nearer_main) = (0, 0);
    for (o, v) in views(&sc, &sim) {
        for (d, l) in o.detections.iter().zip(&v.labels) {
            let Some(id) = l else { continue };
            let (az, el, range, _) = v.targets[id];
            let sigma = d.az.sigma.max(d.el.sigma);
            let miss = los_from_bearing(d.az.value, d.el.value).angle(&los_from_bearing(az, el));
            assert!(miss < 6.0 * sigma, "target {id}: {miss} rad vs σ {sigma}");
            if let Some(r) = d.range {
                assert!((r.value - range).abs() < 6.0 * r.sigma, "target {id} range");
            }
            if *id == 1 {
                n += 1;
                let (maz, mel, _, _) = v.targets[&0];
                let to_main =
                    los_from_bearing(d.az.value, d.el.value).angle(&los_from_bearing(maz, mel));
                nearer_main += usize::from(to_main < miss);
            }
        }
    }
    assert!(n > 1000, "{n} detections of the extra target");
    assert!(
        nearer_main < n / 100,
        "{nearer_main} of {n} point nearer the main target"
    );
}

#[test]
fn truth_targets_file_holds_every_target() {
    let sc = crossing(5.0);
    let sim = simulate(&sc, |_| {});
    let path = std::env::temp_dir().join(format!("tiltfuse-mt-{}.csv", std::process::id()));
    sim_net::targets::write_truth_targets(&path, &sim).unwrap();
    let read = protocol::files::read_truth_targets(&path).unwrap();
    std::fs::remove_file(&path).ok();
    assert_eq!(read.keys().copied().collect::<Vec<_>>(), vec![0, 1]);
    assert_eq!(read[&0].len(), sim.truth.samples().len());
    assert_eq!(read[&1].len(), sim.extra_truth[0].1.samples().len());
    let (a, b) = (&read[&1][100], &sim.extra_truth[0].1.samples()[100]);
    assert_eq!(a.t_ns, b.t_ns);
    assert!((Vector3::from(a.p) - Vector3::from(b.p)).norm() < 1e-6);
}
