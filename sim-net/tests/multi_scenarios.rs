//! The multi-target scenario set (`scenarios/multi/`): every file loads, validates and
//! simulates; the crossings pass at the distances they claim; the formation keeps its shape and
//! range; targets enter and leave; birds are moving false detections classed mostly `bird`,
//! kept out of the targets' truth; the bearing-only variant measures no range.

use nalgebra::Vector3;
use protocol::ObjectClass;
use sim_net::scenario::Scenario;
use sim_net::simulate::{simulate, SimOutput};
use sim_net::targets::{TargetKind, BIRD_TILT_MAX_DEG};
use sim_net::truth::TruthSeries;
use std::collections::HashMap;
use std::path::{Path, PathBuf};

fn multi_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/multi")
}

fn load(name: &str, duration_s: f64) -> Scenario {
    let mut sc = Scenario::load(&multi_dir().join(name)).unwrap();
    sc.duration_s = duration_s;
    sc.validate().unwrap();
    sc
}

/// Every target's truth, by id (0 the main one).
fn series(sim: &SimOutput) -> HashMap<u32, &TruthSeries> {
    std::iter::once((0, &sim.truth))
        .chain(sim.extra_truth.iter().map(|(id, s)| (*id, s)))
        .collect()
}

/// Closest approach (m) of targets 0 and 1 over the samples both have.
fn closest_approach(sim: &SimOutput) -> f64 {
    let (_, extra) = &sim.extra_truth[0];
    sim.truth
        .samples()
        .iter()
        .filter_map(|a| {
            let b = extra.at(a.t_ns)?;
            Some((Vector3::from(a.p) - b.p).norm())
        })
        .fold(f64::INFINITY, f64::min)
}

/// Every detection with the target it is of.
fn labelled(sim: &SimOutput) -> Vec<(&protocol::Detection, Option<u32>)> {
    let mut out = Vec::new();
    for r in &sim.records {
        let o = &r.observation;
        let labels = &sim.detection_targets[&(o.camera.as_str().to_string(), o.t_capture.ns())];
        assert_eq!(labels.len(), o.detections.len());
        out.extend(o.detections.iter().zip(labels.iter().copied()));
    }
    out
}

#[test]
fn every_multi_scenario_loads_validates_and_simulates() {
    let mut names: Vec<String> = std::fs::read_dir(multi_dir())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".toml"))
        .collect();
    names.sort();
    for want in [
        "crossing-3m.toml",
        "crossing-10m.toml",
        "crossing-3m-bearing-only.toml",
        "formation-3.toml",
        "enter-leave-5.toml",
        "eight-with-birds.toml",
        "two-crossing.toml",
    ] {
        assert!(names.iter().any(|n| n == want), "{want} missing");
    }
    for name in &names {
        let full = load(name, 60.0);
        assert_eq!(full.cameras.len(), 3, "{name}: three cameras");
        assert_eq!(full.duration_s, 60.0);
        // Shortened to 15 s, or past the last entry where a target enters later.
        let last_entry = full
            .extra_targets
            .iter()
            .map(|t| t.start_s)
            .fold(0.0, f64::max);
        let sc = load(name, (last_entry + 5.0).max(15.0));
        let sim = simulate(&sc, |_| {});
        assert!(sim.records.len() > 1000, "{name}: {}", sim.records.len());
        assert_eq!(sim.extra_truth.len(), sc.extra_targets.len(), "{name}");
        let mut seen: HashMap<u32, usize> = HashMap::new();
        for (_, l) in labelled(&sim) {
            if let Some(id) = l {
                *seen.entry(id).or_default() += 1;
            }
        }
        assert!(
            seen.get(&0).copied().unwrap_or(0) > 1000,
            "{name}: main target"
        );
        for (t, id) in sc.extra_targets.iter().zip(1u32..) {
            if t.start_s + 2.0 < sc.duration_s {
                let n = seen.get(&id).copied().unwrap_or(0);
                assert!(n > 100, "{name}: target {id} detected {n} times");
            }
        }
    }
}

#[test]
fn crossings_pass_at_3_and_10_metres() {
    for (name, want) in [
        ("crossing-3m.toml", 3.0),
        ("crossing-3m-bearing-only.toml", 3.0),
        ("crossing-10m.toml", 10.0),
    ] {
        let sc = load(name, 60.0);
        assert_eq!(sc.extra_targets.len(), 1);
        let d = closest_approach(&simulate(&sc, |_| {}));
        assert!(
            (d - want).abs() <= 0.25 * want,
            "{name}: closest approach {d} m, want {want} m ± 25 %"
        );
    }
}

#[test]
fn formation_keeps_5_m_spacing_about_200_m_out() {
    let sc = load("formation-3.toml", 60.0);
    assert_eq!(sc.extra_targets.len(), 2);
    let sim = simulate(&sc, |_| {});
    let all = series(&sim);
    let cam = sim.cameras[0].position;
    for (a, b) in [(0, 1), (0, 2), (1, 2)] {
        assert_eq!(all[&a].samples().len(), all[&b].samples().len());
        for (sa, sb) in all[&a].samples().iter().zip(all[&b].samples()) {
            assert_eq!(sa.t_ns, sb.t_ns);
            let d = (Vector3::from(sa.p) - Vector3::from(sb.p)).norm();
            assert!((d - 5.0).abs() < 0.01, "targets {a}, {b}: {d} m apart");
        }
    }
    for (id, s) in &all {
        for k in s.samples() {
            let r = (Vector3::from(k.p) - cam).norm();
            assert!((150.0..250.0).contains(&r), "target {id}: {r} m from cam1");
        }
    }
    // In view of every camera most of the time: all three detected in most frames.
    let mut frames: HashMap<String, (usize, usize)> = HashMap::new();
    for ((cam, _), labels) in &sim.detection_targets {
        let e = frames.entry(cam.clone()).or_default();
        e.0 += 1;
        e.1 += usize::from((0..3).all(|id| labels.contains(&Some(id))));
    }
    assert_eq!(frames.len(), 3);
    for (cam, (n, all3)) in frames {
        let f = all3 as f64 / n as f64;
        assert!(f > 0.8, "{cam}: all three detected in {f:.3} of the frames");
    }
}

#[test]
fn enter_leave_targets_have_different_spans() {
    let sc = load("enter-leave-5.toml", 60.0);
    assert_eq!(sc.extra_targets.len(), 4);
    let sim = simulate(&sc, |_| {});
    let spans: Vec<(i64, i64)> = std::iter::once(&sim.truth)
        .chain(sim.extra_truth.iter().map(|(_, s)| s))
        .map(|s| s.span().unwrap())
        .collect();
    assert_eq!(spans.len(), 5);
    for i in 0..spans.len() {
        for j in 0..i {
            assert_ne!(spans[i], spans[j], "targets {i} and {j} share a span");
        }
    }
    let (t0, t1) = spans[0];
    assert!(spans.iter().filter(|s| s.0 > t0 + 1_000_000_000).count() >= 4);
    assert!(spans.iter().filter(|s| s.1 < t1 - 1_000_000_000).count() >= 3);
}

#[test]
fn birds_are_mostly_classed_bird_and_kept_out_of_the_targets_truth() {
    let sc = load("eight-with-birds.toml", 20.0);
    let birds: Vec<u32> = (1u32..)
        .zip(&sc.extra_targets)
        .filter(|(_, t)| t.kind == TargetKind::Bird)
        .map(|(id, _)| id)
        .collect();
    assert_eq!(birds.len(), 4);
    assert!(sc.extra_targets.iter().all(|t| t.bird_confusion == 0.2));
    let sim = simulate(&sc, |_| {});
    assert_eq!(sim.birds, birds);
    let (mut n_bird, mut classed_bird, mut wide_roll) = (0usize, 0usize, 0usize);
    let limit = BIRD_TILT_MAX_DEG.to_radians() + 6.0 * 2f64.to_radians();
    for ((cam, t), labels) in &sim.detection_targets {
        let flags = &sim.false_flags[&(cam.clone(), *t)];
        for (l, f) in labels.iter().zip(flags) {
            let bird = l.is_some_and(|id| birds.contains(&id));
            assert_eq!(*f, l.is_none() || bird, "a bird's detection is false");
        }
    }
    for (d, l) in labelled(&sim) {
        match l {
            Some(id) if birds.contains(&id) => {
                n_bird += 1;
                classed_bird += usize::from(d.class == ObjectClass::Bird);
                assert!(matches!(d.class, ObjectClass::Bird | ObjectClass::Uav));
                let roll = d.roll.unwrap().value;
                assert!(roll.abs() < limit, "bird roll {roll}");
                wide_roll += usize::from(roll.abs() > 30f64.to_radians());
            }
            Some(_) => assert_eq!(d.class, ObjectClass::Uav),
            None => {}
        }
    }
    assert!(n_bird > 1000, "{n_bird} bird detections");
    let frac = classed_bird as f64 / n_bird as f64;
    assert!((0.6..0.95).contains(&frac), "{frac:.3} classed bird");
    // Roll uniform in ±45°: about a third beyond 30°.
    let wide = wide_roll as f64 / n_bird as f64;
    assert!(
        (0.2..0.5).contains(&wide),
        "{wide:.3} of bird rolls beyond 30°"
    );
    // Bird detections count as false ones.
    let false_labels = labelled(&sim)
        .iter()
        .filter(|(_, l)| l.is_none_or(|id| birds.contains(&id)))
        .count();
    assert_eq!(sim.stats.false_detections as usize, false_labels);
}

#[test]
fn run_writes_eight_targets_and_four_birds() {
    let sc = load("eight-with-birds.toml", 3.0);
    let dir = std::env::temp_dir().join(format!("tiltfuse-birds-{}", std::process::id()));
    sim_net::run::run_scenario(&sc, Some(&dir), false).unwrap();
    let targets = protocol::files::read_truth_targets(&dir.join("truth-targets.csv")).unwrap();
    let birds = protocol::files::read_truth_targets(&dir.join("truth-birds.csv")).unwrap();
    std::fs::remove_dir_all(&dir).ok();
    assert_eq!(
        targets.keys().copied().collect::<Vec<_>>(),
        vec![0, 1, 3, 4, 6, 7, 9, 10]
    );
    assert_eq!(birds.keys().copied().collect::<Vec<_>>(), vec![2, 5, 8, 11]);
    let sim = simulate(&sc, |_| {});
    for (id, s) in &sim.extra_truth {
        let file = if sim.birds.contains(id) {
            &birds
        } else {
            &targets
        };
        assert_eq!(file[id].len(), s.samples().len(), "target {id}");
        let (a, b) = (&file[id][50], &s.samples()[50]);
        assert_eq!(a.t_ns, b.t_ns);
        assert!((Vector3::from(a.p) - Vector3::from(b.p)).norm() < 1e-6);
    }
}

#[test]
fn a_bird_leaves_the_other_targets_detections_unchanged() {
    let sc = load("crossing-3m.toml", 10.0);
    let mut with_bird = sc.clone();
    let mut bird = sc.extra_targets[0].clone();
    bird.kind = TargetKind::Bird;
    bird.seed = Some(99);
    with_bird.extra_targets.push(bird);
    with_bird.validate().unwrap();
    let (a, b) = (simulate(&sc, |_| {}), simulate(&with_bird, |_| {}));
    assert_eq!(a.truth.samples(), b.truth.samples());
    assert_eq!(a.extra_truth[0].1.samples(), b.extra_truth[0].1.samples());
    // Per frame, the detections of targets 0 and 1 (the shuffle aside) are the same.
    let key = |d: &protocol::Detection| (d.az.value.to_bits(), d.el.value.to_bits());
    let per_frame = |sim: &SimOutput| {
        let mut m: HashMap<(String, i64, u32), Vec<(u64, u64)>> = HashMap::new();
        for r in &sim.records {
            let o = &r.observation;
            let k = (o.camera.as_str().to_string(), o.t_capture.ns());
            for (d, l) in o.detections.iter().zip(&sim.detection_targets[&k]) {
                if let Some(id @ (0 | 1)) = l {
                    m.entry((k.0.clone(), k.1, *id)).or_default().push(key(d));
                }
            }
        }
        m
    };
    let (pa, pb) = (per_frame(&a), per_frame(&b));
    assert!(pa.len() > 1000);
    assert_eq!(pa, pb);
    assert!(labelled(&b).iter().any(|(_, l)| *l == Some(2)));
}

#[test]
fn bearing_only_variant_has_no_range() {
    let sc = load("crossing-3m-bearing-only.toml", 15.0);
    assert!(sc.cameras.iter().all(|c| !c.range));
    let sim = simulate(&sc, |_| {});
    let dets = labelled(&sim);
    assert!(dets.len() > 1000);
    assert!(dets.iter().all(|(d, _)| d.range.is_none()));
    // The same scene as crossing-3m, which does measure range.
    let with_range = simulate(&load("crossing-3m.toml", 15.0), |_| {});
    assert_eq!(sim.truth.samples(), with_range.truth.samples());
    assert!(labelled(&with_range).iter().all(|(d, _)| d.range.is_some()));
}

#[test]
fn kind_and_bird_confusion_are_parsed_and_checked() {
    let text = std::fs::read_to_string(multi_dir().join("crossing-3m.toml")).unwrap();
    let sc = Scenario::parse(&text).unwrap();
    assert_eq!(sc.extra_targets[0].kind, TargetKind::Uav);
    let with = |line: &str| text.replace("[[target]]\n", &format!("[[target]]\n{line}\n"));
    let bird = Scenario::parse(&with("kind = \"bird\"\nbird_confusion = 0.5")).unwrap();
    assert_eq!(bird.extra_targets[0].kind, TargetKind::Bird);
    assert_eq!(bird.extra_targets[0].bird_confusion, 0.5);
    assert!(Scenario::parse(&with("kind = \"plane\"")).is_err());
    assert!(Scenario::parse(&with("kind = \"bird\"\nbird_confusion = 1.5")).is_err());
    assert!(Scenario::parse(&with("bird_confusion = -0.1")).is_err());
}

/// `sim-net run`'s report scores every variant against every UAV target when the scenario has
/// extra targets (the single-target tracker follows one: the other is missed at every step),
/// and leaves the single-target report as it was.
#[test]
fn run_prints_the_multi_target_table_only_with_extra_targets() {
    let sc = load("crossing-3m.toml", 20.0);
    let report = sim_net::run::run_scenario(&sc, None, false).unwrap();
    for v in &report.variants {
        let t = v.targets.as_ref().expect("a multi-target score");
        assert_eq!(t.targets.len(), 2);
        let steps = t.gospa.steps();
        assert!(steps > 500, "{steps}");
        // One target followed within a metre, the other missed: GOSPA near c/√2 = 7.07 m.
        assert!(
            t.gospa.total_missed() >= steps - 5,
            "{}",
            t.gospa.total_missed()
        );
        let mean = t.gospa.mean_d().unwrap();
        assert!((7.07..7.3).contains(&mean), "{}: {mean}", v.name);
        // Target 0's error through the unnamed track equals the single-target score.
        assert_eq!(t.targets[0].score, v.score);
    }
    let table = sim_net::run::format_table(&report);
    assert!(table.contains("Multi-target (2 UAV targets"), "{table}");

    let default = multi_dir().join("../default.toml");
    let mut single = Scenario::load(&default).unwrap();
    single.duration_s = 15.0;
    let report = sim_net::run::run_scenario(&single, None, false).unwrap();
    assert!(report.variants.iter().all(|v| v.targets.is_none()));
    assert!(!sim_net::run::format_table(&report).contains("Multi-target"));
}

/// README (multi-target set): the single-target fusion center over the whole 60 s flights —
/// GOSPA 10.2 m and tilt E_cum 187 m·s on `formation-3` (it mixes up targets 5 m apart), GOSPA
/// 18.7 m on `eight-with-birds`, whose birds leave the main target's E_cum at 12.5 m·s (as on
/// `crossing-3m`, the same main flight without them).
#[test]
fn the_single_target_tracker_on_the_multi_target_flights_reads_as_the_readme_says() {
    let run = |name: &str| {
        let sc = load(name, 60.0);
        let report = sim_net::run::run_scenario(&sc, None, false).unwrap();
        let tilt = report
            .variants
            .iter()
            .find(|v| v.name == "tilt")
            .expect("a tilt variant")
            .clone();
        let t = tilt.targets.expect("a multi-target score");
        (t.gospa.mean_d().unwrap(), tilt.score.e_cum)
    };
    let (gospa, e_cum) = run("formation-3.toml");
    assert!((gospa - 10.2).abs() < 0.05, "formation GOSPA {gospa}");
    assert!((e_cum - 186.8).abs() < 0.5, "formation E_cum {e_cum}");
    let (gospa, e_cum) = run("eight-with-birds.toml");
    assert!((gospa - 18.71).abs() < 0.01, "eight GOSPA {gospa}");
    let (_, without_birds) = run("crossing-3m.toml");
    assert!(
        (e_cum - 12.454).abs() < 0.001 && (without_birds - 12.454).abs() < 0.001,
        "{e_cum} {without_birds}"
    );
}

/// The main target's and an extra target's trajectories are checked alike, each error naming
/// its own table.
#[test]
fn a_bad_trajectory_is_an_error_naming_its_table() {
    let mut sc = load("crossing-3m.toml", 20.0);
    sc.extra_targets[0].trajectory.attitude_time_constant_s = 0.0;
    let e = sc.validate().unwrap_err().to_string();
    assert!(
        e.contains("target.trajectory.attitude_time_constant_s"),
        "{e}"
    );
    let mut sc = load("crossing-3m.toml", 20.0);
    sc.trajectory.geofence_half_extent[2] = 0.0;
    let e = sc.validate().unwrap_err().to_string();
    assert!(
        e.contains("trajectory.geofence_half_extent") && !e.contains("target."),
        "{e}"
    );
}
