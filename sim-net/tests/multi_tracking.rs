//! The multi-target tracker on the multi-target scenario set (issue 15's goals, and the
//! README's table of them): no ID switch at crossings 3 m apart or more, no confirmed ghost or
//! bird track lasting more than 1 s, every target's tilt E_cum at least 45 % below the
//! baseline's, and camera attitude estimates with three targets at least as good as with one.

use sim_net::multirun::{run_multi, MultiResult};
use sim_net::run::{run_scenario, RunReport};
use sim_net::scenario::Scenario;
use sim_net::simulate::simulate;
use std::path::Path;

fn load(name: &str) -> Scenario {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("scenarios/multi")
        .join(name);
    let sc = Scenario::load(&path).unwrap();
    sc.validate().unwrap();
    sc
}

fn multi<'a>(report: &'a RunReport, variant: &str) -> &'a MultiResult {
    report
        .variants
        .iter()
        .find(|v| v.name == variant)
        .and_then(|v| v.multi.as_ref())
        .unwrap_or_else(|| panic!("{}: no multi-target result for {variant}", report.scenario))
}

/// One README row: scenario, tilt GOSPA (m), ID switches, confirmed tracks, longest false
/// stretch (s), smallest per-target tilt E_cum cut (%), attitude RMS (deg).
type Row = (&'static str, f64, usize, usize, f64, f64, f64);

const README: [Row; 7] = [
    ("two-crossing", 0.337, 0, 2, 0.0, 52.3, 0.034),
    ("crossing-3m", 0.332, 0, 2, 0.0, 52.3, 0.034),
    ("crossing-10m", 0.329, 0, 2, 0.0, 52.3, 0.034),
    ("crossing-3m-bearing-only", 0.368, 0, 2, 0.0, 48.1, 0.042),
    ("formation-3", 0.594, 0, 4, 0.0, 48.5, 0.081),
    ("enter-leave-5", 1.327, 0, 5, 0.99, 52.3, 0.035),
    ("eight-with-birds", 0.673, 0, 9, 0.10, 52.3, 0.023),
];

/// The goals on every scenario of the set, and the README's figures to the digits printed.
#[test]
fn the_multi_target_tracker_meets_the_goals_on_the_scenario_set() {
    let mut mismatches = Vec::new();
    for (name, gospa, id_sw, tracks, false_s, cut, att) in README {
        let report = run_scenario(&load(&format!("{name}.toml")), None, false).unwrap();
        let (base, tilt) = (multi(&report, "baseline"), multi(&report, "tilt"));
        let confirmed = tilt
            .replay
            .lives
            .iter()
            .filter(|l| l.confirmed_ns.is_some())
            .count();
        let min_cut = base
            .score
            .targets
            .iter()
            .zip(&tilt.score.targets)
            .map(|(b, t)| {
                assert_eq!(b.target, t.target);
                100.0 * (1.0 - t.score.e_cum / b.score.e_cum)
            })
            .fold(f64::INFINITY, f64::min);
        let got = (
            tilt.score.gospa.mean_d().unwrap(),
            tilt.score.id_switches,
            confirmed,
            tilt.longest_false_s(),
            min_cut,
            tilt.attitude_rms_deg,
        );
        println!("{name}: {got:?}");
        // Goals.
        let crossing = name.starts_with("crossing");
        if crossing {
            assert_eq!(got.1, 0, "{name}: ID switches at a crossing ≥ 3 m apart");
        }
        if name != "enter-leave-5" {
            // (There a departing target's track coasts up to `confirmed_timeout_s` = 1 s.)
            assert!(got.3 <= 1.0, "{name}: a false track lasted {} s", got.3);
        }
        assert!(
            got.4 >= 45.0,
            "{name}: a target's tilt E_cum cut is {min_cut:.1} %"
        );
        // README figures: every mismatch is listed before the test fails.
        let want = (gospa, id_sw, tracks, false_s, cut, att);
        let close = (got.0 - gospa).abs() < 0.0005
            && (got.1, got.2) == (id_sw, tracks)
            && (got.3 - false_s).abs() < 0.005
            && (got.4 - cut).abs() < 0.05
            && (got.5 - att).abs() < 0.0005;
        if !close {
            mismatches.push(format!("{name}: got {got:?}, README {want:?}"));
        }
    }
    assert!(mismatches.is_empty(), "{}", mismatches.join("\n"));
}

/// Camera attitude estimates with three targets are at least as good as with one: the
/// formation flight against its leader alone (the same flight and cameras; the extra targets'
/// streams are their own, so the leader's detections are unchanged), both through the
/// multi-target tracker with tilt.
#[test]
fn three_targets_estimate_the_cameras_at_least_as_well_as_one() {
    let sc = load("formation-3.toml");
    let tilt = sc
        .variants
        .iter()
        .find(|v| v.name == "tilt")
        .expect("a tilt variant")
        .filter(&sc.filter);
    let attitude = |sc: &Scenario| {
        let sim = simulate(sc, |_| {});
        let truths = sim_net::targets::target_truths(&sim);
        let from_ns = sim.truth.span().unwrap().0 + (sc.warmup_s * 1e9) as i64;
        let m = run_multi(&sim, &tilt, &sc.multi, &truths, from_ns, "tilt").unwrap();
        (m.attitude_rms_deg, m.score.targets.len())
    };
    let (three, n3) = attitude(&sc);
    let mut solo = sc.clone();
    solo.extra_targets.clear();
    let (one, n1) = attitude(&solo);
    assert_eq!((n3, n1), (3, 1));
    println!("attitude RMS: three targets {three:.4}°, one {one:.4}°");
    assert!(three <= one, "three targets {three}° vs one {one}°");
    // The README's figures.
    assert!((three - 0.081).abs() < 0.0005 && (one - 0.122).abs() < 0.0005);
}

/// GNN against nearest-neighbour JPDA on the crossings (issue 15 asks them measured against
/// each other), with one more crossing made from `two-crossing` by moving its second target so
/// that the two pass 0.29 m apart: no ID switch with either, and the same GOSPA to 0.1 %. (At
/// these accuracies the gates overlap only for a few frames at closest approach, and both
/// rules pair the same detections there.)
#[test]
fn gnn_and_jpda_agree_on_the_crossings() {
    use fusion_center::multi::Association;
    let mut close = load("two-crossing.toml");
    close.name = "crossing-close".into();
    close.extra_targets[0].offset_m = [9.49, -4.02, -1.30];
    let mut flights = vec![close];
    for name in [
        "two-crossing.toml",
        "crossing-3m.toml",
        "crossing-10m.toml",
        "crossing-3m-bearing-only.toml",
    ] {
        flights.push(load(name));
    }
    for sc in flights {
        let mut by = Vec::new();
        for association in [
            Association::Gnn,
            Association::JpdaNn,
            Association::Jpda,
            Association::JpdaStar,
        ] {
            let mut sc = sc.clone();
            sc.multi.association = association;
            let report = run_scenario(&sc, None, false).unwrap();
            let t = multi(&report, "tilt");
            // The rule asked for is the one that ran.
            let stages = t.replay.counters.jpda_stages;
            assert_eq!(stages > 0, association != Association::Gnn, "{}", sc.name);
            by.push((t.score.gospa.mean_d().unwrap(), t.score.id_switches));
        }
        println!(
            "{}: GNN {:?}, JPDA-NN {:?}, JPDA {:?}, JPDA* {:?}",
            sc.name, by[0], by[1], by[2], by[3]
        );
        assert!(
            by.iter().all(|b| b.1 == 0),
            "{}: ID switches {by:?}",
            sc.name
        );
        assert!(
            (by[0].0 - by[1].0).abs() <= 1e-3 * by[0].0,
            "{}: GOSPA {:?}",
            sc.name,
            by
        );
        // The full JPDA's mixture, and JPDA*'s: the same to 0.1 % where range keeps the gates
        // apart. With bearings alone the gates are long along the rays, the other target's
        // detection keeps weight and the plain JPDA pulls the tracks towards each other (the
        // README's 0.425 m against GNN's 0.368 m); JPDA* keeps the pull away (0.369 m).
        if sc.name.contains("bearing-only") {
            assert!((by[0].0 - 0.368).abs() < 0.0005, "{}: {by:?}", sc.name);
            assert!((by[2].0 - 0.425).abs() < 0.0005, "{}: {by:?}", sc.name);
            assert!((by[3].0 - 0.369).abs() < 0.0005, "{}: {by:?}", sc.name);
        } else {
            for b in &by[2..] {
                assert!(
                    (b.0 - by[0].0).abs() <= 1e-3 * by[0].0,
                    "{}: GOSPA {:?}",
                    sc.name,
                    by
                );
            }
        }
    }
}

/// The full JPDA in close formation (three targets 5 m apart at 200 m, `formation-3`): every
/// track's gate holds its neighbours' detections, the β-weighted mixture pulls the tracks
/// together (JPDA's coalescence, Blom & Bloem 2000) and the camera attitude estimates absorb
/// the pull. JPDA*'s pruning of the permuted joint events removes it. Measured on 2026-12-24:
/// GOSPA 2.35 m (JPDA), 0.590 m (JPDA*) against GNN's 0.594 m; camera attitude 0.52°, 0.084°
/// and 0.081°; no ID switch.
#[test]
fn full_jpda_coalesces_in_close_formation_and_jpda_star_does_not() {
    use fusion_center::multi::Association;
    let mut by = Vec::new();
    for association in [Association::Gnn, Association::Jpda, Association::JpdaStar] {
        let mut sc = load("formation-3.toml");
        sc.multi.association = association;
        let report = run_scenario(&sc, None, false).unwrap();
        let t = multi(&report, "tilt");
        by.push((t.score.gospa.mean_d().unwrap(), t.score.id_switches));
    }
    println!(
        "formation-3: GNN {:?}, JPDA {:?}, JPDA* {:?}",
        by[0], by[1], by[2]
    );
    assert!(by.iter().all(|b| b.1 == 0), "{by:?}");
    // The README's figures: 0.594, 2.35 and 0.590 m.
    assert!((by[0].0 - 0.594).abs() < 0.0005, "{by:?}");
    assert!((by[1].0 - 2.35).abs() < 0.005, "{by:?}");
    assert!((by[2].0 - 0.590).abs() < 0.0005, "{by:?}");
}

/// README (multi-target tracker): with `[multi] imm_per_track` every track runs the
/// shared-camera IMM bank; on `formation-3`, `crossing-3m` and `eight-with-birds` the tilt
/// GOSPA falls from 0.594 to 0.563 m, from 0.332 to 0.318 m and from 0.673 to 0.656 m, with
/// no ID switch and no false track lasting longer.
#[test]
// 0.318 m is a measured GOSPA, not 1/π.
#[allow(clippy::approx_constant)]
fn an_imm_bank_per_track_follows_the_formation_the_crossing_and_the_eight_closer() {
    for (name, single, banked) in [
        ("formation-3.toml", 0.594, 0.563),
        ("crossing-3m.toml", 0.332, 0.318),
        ("eight-with-birds.toml", 0.673, 0.656),
    ] {
        let mut by = Vec::new();
        for imm_per_track in [false, true] {
            let mut sc = load(name);
            sc.multi.imm_per_track = imm_per_track;
            let report = run_scenario(&sc, None, false).unwrap();
            let t = multi(&report, "tilt");
            by.push((
                t.score.gospa.mean_d().unwrap(),
                t.score.id_switches,
                t.longest_false_s(),
            ));
        }
        println!(
            "{name}: single filter {:?}, IMM per track {:?}",
            by[0], by[1]
        );
        assert!(by.iter().all(|b| b.1 == 0), "{name}: {by:?}");
        assert!(by[1].2 <= by[0].2 + 1e-9, "{name}: {by:?}");
        assert!((by[0].0 - single).abs() < 0.0005, "{name}: {by:?}");
        assert!((by[1].0 - banked).abs() < 0.0005, "{name}: {by:?}");
    }
}
