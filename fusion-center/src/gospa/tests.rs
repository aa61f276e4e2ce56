use super::*;
use proptest::prelude::*;

fn x(v: f64) -> Vector3<f64> {
    Vector3::new(v, 0.0, 0.0)
}

fn params(c: f64, p: f64) -> GospaParams {
    GospaParams { c, p, alpha: 2.0 }
}

/// GOSPA straight from the definition: the minimum over every partial assignment γ (each
/// truth paired with an unused estimate or with nothing) of `Σ_γ d^p + c^p/2 · (|X| + |Y| −
/// 2|γ|)`, by enumeration. It uses neither the cut-off cost `min(d, c)^p` nor the solver.
fn brute_force(truths: &[Vector3<f64>], estimates: &[Vector3<f64>], c: f64, p: f64) -> f64 {
    fn go(
        t: &[Vector3<f64>],
        e: &[Vector3<f64>],
        i: usize,
        used: &mut Vec<bool>,
        acc: (f64, usize),
        (c, p): (f64, f64),
        best: &mut f64,
    ) {
        if i == t.len() {
            let unassigned = t.len() + e.len() - 2 * acc.1;
            *best = best.min(acc.0 + c.powf(p) / 2.0 * unassigned as f64);
            return;
        }
        go(t, e, i + 1, used, acc, (c, p), best);
        for j in 0..e.len() {
            if !used[j] {
                used[j] = true;
                let cost = acc.0 + (t[i] - e[j]).norm().powf(p);
                go(t, e, i + 1, used, (cost, acc.1 + 1), (c, p), best);
                used[j] = false;
            }
        }
    }
    let mut best = f64::INFINITY;
    let mut used = vec![false; estimates.len()];
    go(truths, estimates, 0, &mut used, (0.0, 0), (c, p), &mut best);
    best.powf(1.0 / p)
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-9 * (1.0 + a.abs().max(b.abs()))
}

#[test]
fn default_is_the_issue_values_and_valid() {
    let d = GospaParams::default();
    assert_eq!((d.c, d.p, d.alpha), (10.0, 2.0, 2.0));
    assert_eq!(d.validate(), Ok(()));
}

#[test]
fn empty_against_empty_is_zero() {
    let g = gospa(&[], &[], &GospaParams::default()).unwrap();
    assert_eq!(g.d, 0.0);
    assert_eq!((g.localisation, g.missed, g.false_tracks), (0.0, 0, 0));
    assert!(g.pairs.is_empty());
}

#[test]
fn truths_against_no_estimates_are_all_missed_and_the_reverse_all_false() {
    let pts = [x(0.0), x(1.0), x(-7.0)];
    for p in [1.0, 2.0, 3.0] {
        let prm = params(10.0, p);
        let want = (10f64.powf(p) / 2.0 * 3.0).powf(1.0 / p);
        let g = gospa(&pts, &[], &prm).unwrap();
        assert!(close(g.d, want), "p = {p}: {} vs {want}", g.d);
        assert_eq!((g.missed, g.false_tracks), (3, 0));
        let g = gospa(&[], &pts, &prm).unwrap();
        assert!(close(g.d, want));
        assert_eq!((g.missed, g.false_tracks), (0, 3));
    }
    // With the defaults: sqrt(50 · 3).
    let g = gospa(&pts, &[], &GospaParams::default()).unwrap();
    assert!(close(g.d, 150f64.sqrt()));
}

#[test]
fn one_pair_at_three_metres_gives_three() {
    let t = [Vector3::new(1.0, 2.0, 3.0)];
    let e = [Vector3::new(1.0, 2.0 + 3.0, 3.0)];
    let g = gospa(&t, &e, &GospaParams::default()).unwrap();
    assert_eq!(g.d, 3.0);
    assert_eq!(g.localisation, 9.0);
    assert_eq!((g.missed, g.false_tracks), (0, 0));
    assert_eq!(g.pairs, vec![(0, 0)]);
}

#[test]
fn a_pair_at_or_beyond_the_cut_off_is_one_missed_and_one_false() {
    for dist in [10.0, 12.0, 1e6] {
        let g = gospa(&[x(0.0)], &[x(dist)], &GospaParams::default()).unwrap();
        assert_eq!((g.missed, g.false_tracks), (1, 1), "at {dist} m");
        assert_eq!(g.localisation, 0.0);
        assert!(g.pairs.is_empty());
        // c^p/2 · 2 = c^p: d = c.
        assert!(close(g.d, 10.0));
    }
}

#[test]
fn the_optimal_assignment_is_not_the_nearest_pair_first() {
    // Truths at 0 and 4, estimates at 3 and 7: nearest-first pairs 4–3 (1 m) and then 0–7
    // (49 m²) = 50; the optimum is 0–3 and 4–7, 9 + 9 = 18.
    let g = gospa(
        &[x(0.0), x(4.0)],
        &[x(3.0), x(7.0)],
        &GospaParams::default(),
    )
    .unwrap();
    assert!(close(g.d, 18f64.sqrt()));
    assert_eq!(g.localisation, 18.0);
    assert_eq!(g.pairs, vec![(0, 0), (1, 1)]);
}

#[test]
fn a_false_track_adds_half_the_cut_off_power() {
    let g = gospa(&[x(0.0)], &[x(50.0), x(3.0)], &GospaParams::default()).unwrap();
    assert_eq!((g.missed, g.false_tracks), (0, 1));
    assert_eq!(g.pairs, vec![(0, 1)]);
    assert!(close(g.d, (9.0 + 50.0_f64).sqrt()));
}

#[test]
fn invalid_parameters_are_rejected() {
    for c in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        let prm = params(c, 2.0);
        assert!(
            matches!(prm.validate(), Err(GospaError::Cutoff(_))),
            "c = {c}"
        );
        assert!(matches!(gospa(&[], &[], &prm), Err(GospaError::Cutoff(_))));
    }
    for p in [0.0, 0.5, 0.999, f64::NAN, f64::INFINITY, -2.0] {
        assert!(
            matches!(params(10.0, p).validate(), Err(GospaError::Order(_))),
            "p = {p}"
        );
    }
    for alpha in [1.0, 0.0, 2.5, f64::NAN] {
        let prm = GospaParams {
            alpha,
            ..GospaParams::default()
        };
        assert!(
            matches!(prm.validate(), Err(GospaError::Alpha(_))),
            "alpha = {alpha}"
        );
    }
    // 10^400 overflows, 1e-200^2 underflows to 0.
    assert!(matches!(
        params(10.0, 400.0).validate(),
        Err(GospaError::CutoffPower { .. })
    ));
    assert!(matches!(
        params(1e-200, 2.0).validate(),
        Err(GospaError::CutoffPower { .. })
    ));
    assert_eq!(params(0.5, 1.0).validate(), Ok(()));
}

#[test]
fn non_finite_positions_are_rejected_with_their_place() {
    let prm = GospaParams::default();
    let bad = Vector3::new(0.0, f64::NAN, 0.0);
    assert_eq!(
        gospa(&[x(0.0), bad], &[x(1.0)], &prm),
        Err(GospaError::NonFinite {
            set: "truth",
            index: 1
        })
    );
    assert_eq!(
        gospa(&[x(0.0)], &[Vector3::new(f64::INFINITY, 0.0, 0.0)], &prm),
        Err(GospaError::NonFinite {
            set: "estimate",
            index: 0
        })
    );
}

#[test]
fn params_read_from_toml_with_defaults_and_no_unknown_fields() {
    let p: GospaParams = toml::from_str("c = 5.0").unwrap();
    assert_eq!(p, params(5.0, 2.0));
    assert!(toml::from_str::<GospaParams>("cutoff = 5.0").is_err());
}

#[test]
fn series_averages_steps() {
    let mut s = GospaSeries::new();
    assert_eq!(
        (s.mean_d(), s.rms_d(), s.mean_localisation()),
        (None, None, None)
    );
    let prm = GospaParams::default();
    // d = 3 (one pair, localisation 9) and d = 10 (one missed, one false).
    s.push(&gospa(&[x(0.0)], &[x(3.0)], &prm).unwrap());
    s.push(&gospa(&[x(0.0)], &[x(30.0)], &prm).unwrap());
    assert_eq!(s.steps(), 2);
    assert!(close(s.mean_d().unwrap(), 6.5));
    assert!(close(s.rms_d().unwrap(), ((9.0 + 100.0) / 2.0_f64).sqrt()));
    assert!(close(s.mean_localisation().unwrap(), 4.5));
    assert_eq!((s.total_missed(), s.total_false()), (1, 1));
}

/// Points on a coarse grid (many equal distances and coincident points) or anywhere in a box
/// a few cut-offs wide.
fn point() -> impl Strategy<Value = Vector3<f64>> {
    prop_oneof![
        (-2_i32..=2, -2_i32..=2, -1_i32..=1).prop_map(|(a, b, c)| Vector3::new(
            a.into(),
            b.into(),
            c.into()
        ) * 1.5),
        (-6.0..6.0_f64, -6.0..6.0_f64, -3.0..3.0_f64).prop_map(|(a, b, c)| Vector3::new(a, b, c)),
    ]
}

fn set() -> impl Strategy<Value = Vec<Vector3<f64>>> {
    proptest::collection::vec(point(), 0..=4)
}

fn any_params() -> impl Strategy<Value = GospaParams> {
    (
        prop_oneof![Just(1.0), Just(3.0), Just(10.0), 0.5..8.0_f64],
        prop_oneof![Just(1.0), Just(2.0), Just(3.0), 1.0..4.0_f64],
    )
        .prop_map(|(c, p)| params(c, p))
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(1000))]

    #[test]
    fn matches_the_definition_by_brute_force_and_decomposes(
        t in set(), e in set(), prm in any_params()
    ) {
        let g = gospa(&t, &e, &prm).unwrap();
        let want = brute_force(&t, &e, prm.c, prm.p);
        prop_assert!(close(g.d, want), "gospa {} brute force {}", g.d, want);
        // d^p = localisation + c^p/2 · (missed + false), with consistent counts.
        let cp = prm.c.powf(prm.p);
        let rebuilt = g.localisation + cp / 2.0 * (g.missed + g.false_tracks) as f64;
        prop_assert!(close(g.d.powf(prm.p), rebuilt));
        prop_assert_eq!(g.missed, t.len() - g.pairs.len());
        prop_assert_eq!(g.false_tracks, e.len() - g.pairs.len());
        let loc: f64 = g.pairs.iter().map(|&(i, j)| (t[i] - e[j]).norm().powf(prm.p)).sum();
        prop_assert!(close(g.localisation, loc));
        for &(i, j) in &g.pairs {
            prop_assert!((t[i] - e[j]).norm() < prm.c);
        }
    }

    #[test]
    fn is_invariant_to_order_and_symmetric(
        t in set(), e in set(), prm in any_params(), seed in any::<u64>()
    ) {
        use rand::seq::SliceRandom;
        use rand::SeedableRng;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let (mut ts, mut es) = (t.clone(), e.clone());
        ts.shuffle(&mut rng);
        es.shuffle(&mut rng);
        let g = gospa(&t, &e, &prm).unwrap();
        let shuffled = gospa(&ts, &es, &prm).unwrap();
        prop_assert!(close(g.d, shuffled.d));
        let swapped = gospa(&e, &t, &prm).unwrap();
        prop_assert!(close(g.d, swapped.d));
    }

    #[test]
    fn satisfies_the_triangle_inequality(
        a in set(), b in set(), c in set(), prm in any_params()
    ) {
        let d = |x: &[Vector3<f64>], y: &[Vector3<f64>]| gospa(x, y, &prm).unwrap().d;
        let (ac, ab, bc) = (d(&a, &c), d(&a, &b), d(&b, &c));
        prop_assert!(ac <= ab + bc + 1e-9 * (1.0 + ac), "{} > {} + {}", ac, ab, bc);
        prop_assert!(d(&a, &a) <= 1e-9);
    }
}
