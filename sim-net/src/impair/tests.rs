//! Tests of the parent module.
use super::*;

/// Sends `n` messages `dt_s` apart and returns their fates.
fn run(cfg: &ImpairmentConfig, seed: u64, n: usize, dt_s: f64) -> Vec<Fate> {
    let mut link = Link::new(cfg, seed).unwrap();
    (0..n).map(|i| link.transmit(i as f64 * dt_s)).collect()
}

fn lost(f: &Fate) -> bool {
    matches!(f, Fate::Dropped(_))
}

fn first_delay(f: &Fate) -> Option<f64> {
    match f {
        Fate::Delivered(d) => Some(d[0]),
        Fate::Dropped(_) => None,
    }
}

fn mean(xs: &[f64]) -> f64 {
    xs.iter().sum::<f64>() / xs.len() as f64
}

fn std_dev(xs: &[f64]) -> f64 {
    let m = mean(xs);
    (xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / xs.len() as f64).sqrt()
}

fn lag1_correlation(xs: &[f64]) -> f64 {
    let m = mean(xs);
    let var: f64 = xs.iter().map(|x| (x - m).powi(2)).sum();
    let cov: f64 = xs.windows(2).map(|w| (w[0] - m) * (w[1] - m)).sum();
    cov / var
}

fn rel_err(measured: f64, expected: f64) -> f64 {
    (measured - expected).abs() / expected
}

#[test]
fn no_impairment_by_default() {
    let cfg = ImpairmentConfig::default();
    assert_eq!(cfg.expected_loss(), 0.0);
    for f in run(&cfg, 1, 1000, 0.01) {
        assert_eq!(f, Fate::Delivered(vec![0.0]));
    }
    let link = Link::new(&cfg, 1).unwrap();
    assert_eq!(link.camera_clock(12.5), 12.5);
}

#[test]
fn bernoulli_loss_rate() {
    let cfg = ImpairmentConfig {
        loss: LossModel::Bernoulli { p: 0.1 },
        ..Default::default()
    };
    let fates = run(&cfg, 7, 200_000, 0.001);
    assert!(fates
        .iter()
        .all(|f| matches!(f, Fate::Delivered(_) | Fate::Dropped(DropReason::Loss))));
    let rate = fates.iter().filter(|f| lost(f)).count() as f64 / fates.len() as f64;
    assert_eq!(cfg.expected_loss(), 0.1);
    assert!(rel_err(rate, 0.1) < 0.05, "loss rate {rate}");
}

#[test]
fn gilbert_elliott_steady_state_and_bursts() {
    let cfg = ImpairmentConfig::demo_profile();
    assert!((cfg.expected_loss() - 0.03).abs() < 1e-12);
    let mut link = Link::new(&cfg, 11).unwrap();
    let n = 1_000_000;
    let (mut losses, mut bursts, mut prev) = (0usize, 0usize, false);
    for i in 0..n {
        let l = lost(&link.transmit(i as f64 * 0.001));
        losses += usize::from(l);
        bursts += usize::from(l && !prev);
        prev = l;
    }
    let rate = losses as f64 / n as f64;
    assert!(
        rel_err(rate, cfg.expected_loss()) < 0.05,
        "loss rate {rate}"
    );
    // With loss_in_bad = 1 and loss_in_good = 0 a burst is a stay in the bad state:
    // geometric with mean 1 / p_bad_to_good = 3.
    let burst = losses as f64 / bursts as f64;
    assert!(rel_err(burst, 3.0) < 0.05, "mean burst {burst}");

    // A leaky good state and a not-quite-dead bad state.
    let cfg = ImpairmentConfig {
        loss: LossModel::GilbertElliott {
            p_good_to_bad: 0.05,
            p_bad_to_good: 0.2,
            loss_in_good: 0.01,
            loss_in_bad: 0.6,
        },
        ..Default::default()
    };
    let expected = 0.8 * 0.01 + 0.2 * 0.6;
    assert!((cfg.expected_loss() - expected).abs() < 1e-12);
    let fates = run(&cfg, 12, 400_000, 0.001);
    let rate = fates.iter().filter(|f| lost(f)).count() as f64 / fates.len() as f64;
    assert!(rel_err(rate, expected) < 0.05, "loss rate {rate}");
}

#[test]
fn duplication_rate_and_gap() {
    let cfg = ImpairmentConfig {
        delay_ms: 5.0,
        duplicate: 0.01,
        ..Default::default()
    };
    let fates = run(&cfg, 3, 200_000, 0.001);
    let mut dups = 0usize;
    for f in &fates {
        match f {
            Fate::Delivered(d) if d.len() == 2 => {
                dups += 1;
                let gap = d[1] - d[0];
                assert!((0.0..DUPLICATE_GAP_MAX_S).contains(&gap), "gap {gap}");
            }
            Fate::Delivered(d) => assert_eq!(d.len(), 1),
            Fate::Dropped(_) => panic!("nothing should be dropped"),
        }
    }
    let rate = dups as f64 / fates.len() as f64;
    assert!(rel_err(rate, 0.01) < 0.1, "duplicate rate {rate}");
}

#[test]
fn demo_profile_uniform_delay_and_late_fraction() {
    let cfg = ImpairmentConfig::demo_profile();
    let fates = run(&cfg, 5, 200_000, 0.01);
    let delays: Vec<f64> = fates.iter().filter_map(first_delay).collect();
    // On-time messages: 20–200 ms; late ones: 20–200 ms + 300–800 ms = 320–1000 ms.
    let (on_time, late): (Vec<f64>, Vec<f64>) = delays.iter().partition(|&&d| d <= 0.2);
    for &d in &on_time {
        assert!((0.020..=0.200).contains(&d), "on-time delay {d}");
    }
    for &d in &late {
        assert!((0.320..=1.000).contains(&d), "late delay {d}");
    }
    let m = mean(&on_time);
    assert!((m - 0.110).abs() < 0.001, "mean delay {m}");
    let lo = on_time.iter().cloned().fold(f64::INFINITY, f64::min);
    let hi = on_time.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    assert!(lo < 0.021 && hi > 0.199, "range {lo}..{hi}");
    // Uniform: σ = 180 ms / √12.
    let s = std_dev(&on_time);
    assert!(rel_err(s, 0.180 / 12f64.sqrt()) < 0.02, "std {s}");
    let late_fraction = late.len() as f64 / delays.len() as f64;
    assert!(rel_err(late_fraction, 0.02) < 0.1, "late {late_fraction}");
}

#[test]
fn late_fraction_and_extra_delay() {
    let cfg = ImpairmentConfig {
        delay_ms: 10.0,
        distribution: DelayDistribution::Constant,
        jitter_ms: 50.0, // ignored by `constant`
        late: LateConfig {
            probability: 0.2,
            min_ms: 50.0,
            max_ms: 100.0,
        },
        ..Default::default()
    };
    let delays: Vec<f64> = run(&cfg, 9, 100_000, 0.01)
        .iter()
        .filter_map(first_delay)
        .collect();
    let late: Vec<f64> = delays.iter().cloned().filter(|&d| d > 0.010).collect();
    assert!(delays
        .iter()
        .all(|&d| d == 0.010 || (0.060..=0.110).contains(&d)));
    let fraction = late.len() as f64 / delays.len() as f64;
    assert!(rel_err(fraction, 0.2) < 0.05, "late fraction {fraction}");
    assert!((mean(&late) - 0.085).abs() < 0.001);
}

#[test]
fn correlation_makes_successive_delays_correlated() {
    let base = ImpairmentConfig {
        delay_ms: 100.0,
        jitter_ms: 10.0,
        distribution: DelayDistribution::Normal,
        ..Default::default()
    };
    let series = |rho: f64| -> Vec<f64> {
        let cfg = ImpairmentConfig {
            correlation: rho,
            ..base.clone()
        };
        run(&cfg, 21, 100_000, 0.01)
            .iter()
            .filter_map(first_delay)
            .collect()
    };
    let uncorrelated = series(0.0);
    let r0 = lag1_correlation(&uncorrelated);
    assert!(r0.abs() < 0.02, "rho 0 gives lag-1 {r0}");
    assert!((mean(&uncorrelated) - 0.100).abs() < 0.0002);
    assert!(rel_err(std_dev(&uncorrelated), 0.010) < 0.02);
    for rho in [0.5, 0.9] {
        let xs = series(rho);
        let r = lag1_correlation(&xs);
        // An AR(1) process x = (1 − ρ)·f + ρ·x' has lag-1 correlation ρ.
        assert!((r - rho).abs() < 0.03, "rho {rho} gives lag-1 {r}");
        // ...and stationary spread σ·√((1 − ρ)/(1 + ρ)).
        let s = std_dev(&xs);
        let expected = 0.010 * ((1.0 - rho) / (1.0 + rho)).sqrt();
        assert!(rel_err(s, expected) < 0.05, "rho {rho} std {s}");
    }
}

#[test]
fn pareto_jitter_is_zero_mean_and_right_skewed() {
    let cfg = ImpairmentConfig {
        delay_ms: 100.0,
        jitter_ms: 10.0,
        distribution: DelayDistribution::Pareto,
        ..Default::default()
    };
    let delays: Vec<f64> = run(&cfg, 4, 200_000, 0.01)
        .iter()
        .filter_map(first_delay)
        .collect();
    let lo = delays.iter().cloned().fold(f64::INFINITY, f64::min);
    let hi = delays.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    assert!((0.095 - 1e-12..0.0955).contains(&lo), "min {lo}");
    assert!(hi > 0.150, "max {hi}");
    let m = mean(&delays);
    assert!((m - 0.100).abs() < 0.0003, "mean {m}");
    let median = {
        let mut s = delays.clone();
        s.sort_by(f64::total_cmp);
        s[s.len() / 2]
    };
    assert!(median < m, "median {median} mean {m}");
}

#[test]
fn delay_is_clamped_at_zero() {
    let cfg = ImpairmentConfig {
        delay_ms: 0.0,
        jitter_ms: 10.0,
        distribution: DelayDistribution::Uniform,
        ..Default::default()
    };
    let delays: Vec<f64> = run(&cfg, 2, 20_000, 0.01)
        .iter()
        .filter_map(first_delay)
        .collect();
    assert!(delays.iter().all(|&d| (0.0..0.010).contains(&d)));
    let zeros = delays.iter().filter(|&&d| d == 0.0).count() as f64 / delays.len() as f64;
    assert!((zeros - 0.5).abs() < 0.02, "zero fraction {zeros}");
}

#[test]
fn outage_drops_exactly_the_messages_inside_it() {
    let outage = Outage {
        start_s: 2.0,
        duration_s: 1.5,
    };
    let cfg = ImpairmentConfig {
        delay_ms: 20.0,
        jitter_ms: 5.0,
        outages: vec![
            outage,
            Outage {
                start_s: 7.0,
                duration_s: 0.0,
            },
        ],
        ..Default::default()
    };
    let mut link = Link::new(&cfg, 8).unwrap();
    let mut dropped = 0;
    for i in 0..1000 {
        let t = i as f64 / 100.0;
        let fate = link.transmit(t);
        if (2.0..3.5).contains(&t) {
            assert_eq!(fate, Fate::Dropped(DropReason::Outage), "t = {t}");
            dropped += 1;
        } else {
            assert!(matches!(fate, Fate::Delivered(_)), "t = {t}: {fate:?}");
        }
    }
    assert_eq!(dropped, 150);
    // Outages come before loss: with everything lost, the outage still names the reason.
    let cfg = ImpairmentConfig {
        loss: LossModel::Bernoulli { p: 1.0 },
        outages: vec![outage],
        ..Default::default()
    };
    let mut link = Link::new(&cfg, 8).unwrap();
    assert_eq!(link.transmit(1.0), Fate::Dropped(DropReason::Loss));
    assert_eq!(link.transmit(2.5), Fate::Dropped(DropReason::Outage));
}

#[test]
fn rate_limit_at_twice_the_limit() {
    let rate = 100.0;
    let cfg = ImpairmentConfig {
        rate_limit_per_s: Some(rate),
        ..Default::default()
    };
    let mut link = Link::new(&cfg, 1).unwrap();
    // 200 messages/s for 30 s.
    let sent: Vec<(f64, Fate)> = (0..6000)
        .map(|i| {
            let t = i as f64 / 200.0;
            (t, link.transmit(t))
        })
        .collect();
    for (_, f) in &sent {
        match f {
            Fate::Delivered(d) => assert!(d[0] <= MAX_BACKLOG_S + 1e-6, "wait {}", d[0]),
            Fate::Dropped(r) => assert_eq!(*r, DropReason::RateLimit),
        }
    }
    // The first second's worth goes through the full bucket without waiting.
    assert!(sent[..150]
        .iter()
        .all(|(_, f)| matches!(f, Fate::Delivered(d) if d[0] == 0.0)));
    // Once the queue is full (after ~3 s): half dropped, the other half about 1 s late.
    let steady: Vec<&Fate> = sent
        .iter()
        .filter(|(t, _)| *t >= 5.0)
        .map(|(_, f)| f)
        .collect();
    let drop_fraction = steady.iter().filter(|f| lost(f)).count() as f64 / steady.len() as f64;
    assert!(
        (drop_fraction - 0.5).abs() < 0.01,
        "dropped {drop_fraction}"
    );
    let waits: Vec<f64> = steady.iter().filter_map(|f| first_delay(f)).collect();
    assert!(waits.iter().all(|&w| w > 0.98), "steady waits near 1 s");
    // Delivered throughput equals the limit: departures t + wait are 1 / rate apart.
    let mut departures: Vec<f64> = sent
        .iter()
        .filter_map(|(t, f)| first_delay(f).map(|w| t + w))
        .filter(|&d| d >= 5.0)
        .collect();
    departures.sort_by(f64::total_cmp);
    let span = departures[departures.len() - 1] - departures[0];
    let throughput = (departures.len() - 1) as f64 / span;
    assert!(rel_err(throughput, rate) < 0.01, "throughput {throughput}");

    // Under the limit nothing waits or drops.
    let fates = run(&cfg, 1, 2000, 1.0 / 50.0);
    assert!(fates.iter().all(|f| *f == Fate::Delivered(vec![0.0])));
}

#[test]
fn rate_limit_below_one_message_per_second() {
    let cfg = ImpairmentConfig {
        rate_limit_per_s: Some(0.5),
        ..Default::default()
    };
    let mut link = Link::new(&cfg, 1).unwrap();
    // The bucket still holds one message; the next one would wait 2 s > 1 s.
    assert_eq!(link.transmit(0.0), Fate::Delivered(vec![0.0]));
    assert_eq!(link.transmit(0.1), Fate::Dropped(DropReason::RateLimit));
    // After 1.5 s the token is 3/4 back: a wait of 0.5 s.
    match link.transmit(1.5) {
        Fate::Delivered(d) => assert!((d[0] - 0.5).abs() < 1e-9, "{d:?}"),
        f => panic!("{f:?}"),
    }
}

#[test]
fn determinism() {
    let mut cfg = ImpairmentConfig::demo_profile();
    cfg.rate_limit_per_s = Some(80.0);
    cfg.correlation = 0.3;
    let a = run(&cfg, 42, 10_000, 0.01);
    let b = run(&cfg, 42, 10_000, 0.01);
    let c = run(&cfg, 43, 10_000, 0.01);
    assert_eq!(a, b);
    assert_ne!(a, c);
    // Common random numbers: removing loss leaves the survivors' delays unchanged.
    let mut no_loss = cfg.clone();
    no_loss.loss = LossModel::None;
    no_loss.rate_limit_per_s = None;
    let mut lossy = no_loss.clone();
    lossy.loss = LossModel::Bernoulli { p: 0.3 };
    let clean = run(&no_loss, 42, 5_000, 0.01);
    let dirty = run(&lossy, 42, 5_000, 0.01);
    for (c, d) in clean.iter().zip(&dirty) {
        if let Fate::Delivered(_) = d {
            assert_eq!(c, d);
        }
    }
}

#[test]
fn invalid_configs_name_the_field() {
    type Mutate = fn(&mut ImpairmentConfig);
    let ge = |c: &mut ImpairmentConfig| {
        c.loss = LossModel::GilbertElliott {
            p_good_to_bad: 0.1,
            p_bad_to_good: 0.1,
            loss_in_good: 0.0,
            loss_in_bad: 1.0,
        }
    };
    let cases: Vec<(&str, Mutate)> = vec![
        ("delay_ms", |c| c.delay_ms = -1.0),
        ("delay_ms", |c| c.delay_ms = f64::INFINITY),
        ("jitter_ms", |c| c.jitter_ms = f64::NAN),
        ("correlation", |c| c.correlation = 1.5),
        ("loss.p", |c| c.loss = LossModel::Bernoulli { p: 1.2 }),
        ("loss.p", |c| c.loss = LossModel::Bernoulli { p: f64::NAN }),
        ("loss.p_good_to_bad", |c| {
            c.loss = LossModel::GilbertElliott {
                p_good_to_bad: -0.1,
                p_bad_to_good: 0.1,
                loss_in_good: 0.0,
                loss_in_bad: 1.0,
            }
        }),
        ("loss.p_bad_to_good", |c| {
            c.loss = LossModel::GilbertElliott {
                p_good_to_bad: 0.1,
                p_bad_to_good: 1.1,
                loss_in_good: 0.0,
                loss_in_bad: 1.0,
            }
        }),
        ("loss.loss_in_good", |c| {
            c.loss = LossModel::GilbertElliott {
                p_good_to_bad: 0.1,
                p_bad_to_good: 0.1,
                loss_in_good: -0.5,
                loss_in_bad: 1.0,
            }
        }),
        ("loss.loss_in_bad", |c| {
            c.loss = LossModel::GilbertElliott {
                p_good_to_bad: 0.1,
                p_bad_to_good: 0.1,
                loss_in_good: 0.0,
                loss_in_bad: 2.0,
            }
        }),
        ("duplicate", |c| c.duplicate = -0.01),
        ("late.probability", |c| c.late.probability = 2.0),
        ("late.min_ms", |c| c.late.min_ms = -1.0),
        ("late.max_ms", |c| {
            c.late = LateConfig {
                probability: 0.1,
                min_ms: 10.0,
                max_ms: 5.0,
            }
        }),
        ("rate_limit_per_s", |c| c.rate_limit_per_s = Some(0.0)),
        ("rate_limit_per_s", |c| c.rate_limit_per_s = Some(f64::NAN)),
        ("outages.start_s", |c| {
            c.outages = vec![Outage {
                start_s: -1.0,
                duration_s: 1.0,
            }]
        }),
        ("outages.duration_s", |c| {
            c.outages = vec![
                Outage {
                    start_s: 1.0,
                    duration_s: 1.0,
                },
                Outage {
                    start_s: 5.0,
                    duration_s: f64::INFINITY,
                },
            ]
        }),
        ("clock_offset_ms", |c| c.clock_offset_ms = f64::NEG_INFINITY),
        ("clock_drift_ppm", |c| c.clock_drift_ppm = -2e6),
    ];
    for (expected, mutate) in cases {
        let mut cfg = ImpairmentConfig::demo_profile();
        mutate(&mut cfg);
        let err = Link::new(&cfg, 0).err().unwrap();
        let ImpairmentError::Invalid { field, .. } = &err;
        assert_eq!(*field, expected, "{err}");
        assert!(
            err.to_string()
                .starts_with(&format!("impairment: `{expected}` ")),
            "{err}"
        );
    }
    // Edges are valid.
    let mut cfg = ImpairmentConfig::demo_profile();
    ge(&mut cfg);
    cfg.correlation = 1.0;
    cfg.duplicate = 1.0;
    cfg.clock_offset_ms = -500.0;
    cfg.clock_drift_ppm = -100.0;
    cfg.late.min_ms = cfg.late.max_ms;
    assert!(Link::new(&cfg, 0).is_ok());
}

#[test]
fn camera_clock_offset_and_drift() {
    let cfg = ImpairmentConfig {
        clock_offset_ms: 50.0,
        clock_drift_ppm: 100.0,
        ..Default::default()
    };
    let link = Link::new(&cfg, 0).unwrap();
    assert!((link.camera_clock(0.0) - 0.05).abs() < 1e-12);
    assert!((link.camera_clock(1000.0) - (1000.1 + 0.05)).abs() < 1e-9);
    let cfg = ImpairmentConfig {
        clock_offset_ms: -20.0,
        clock_drift_ppm: -50.0,
        ..Default::default()
    };
    let link = Link::new(&cfg, 0).unwrap();
    assert!((link.camera_clock(100.0) - (100.0 - 0.005 - 0.02)).abs() < 1e-9);
}

#[test]
fn scenario_file_syntax() {
    let cfg: ImpairmentConfig = toml::from_str(
        r#"
        delay_ms = 50
        jitter_ms = 10.0
        correlation = 0.25
        distribution = "normal"
        duplicate = 0.01
        rate_limit_per_s = 30
        clock_offset_ms = -12.5
        clock_drift_ppm = 40
        [loss]
        model = "gilbert_elliott"
        p_good_to_bad = 0.01
        p_bad_to_good = 0.3
        [late]
        probability = 0.02
        min_ms = 300
        max_ms = 800
        [[outages]]
        start_s = 5.0
        duration_s = 2.0
        "#,
    )
    .unwrap();
    assert_eq!(cfg.delay_ms, 50.0);
    assert_eq!(cfg.distribution, DelayDistribution::Normal);
    assert_eq!(
        cfg.loss,
        LossModel::GilbertElliott {
            p_good_to_bad: 0.01,
            p_bad_to_good: 0.3,
            loss_in_good: 0.0,
            loss_in_bad: 1.0,
        }
    );
    assert_eq!(cfg.rate_limit_per_s, Some(30.0));
    assert_eq!(cfg.outages.len(), 1);
    assert!(cfg.validate().is_ok());

    let empty: ImpairmentConfig = toml::from_str("").unwrap();
    assert_eq!(empty, ImpairmentConfig::default());
    let bern: ImpairmentConfig =
        toml::from_str("loss = { model = \"bernoulli\", p = 0.05 }").unwrap();
    assert_eq!(bern.loss, LossModel::Bernoulli { p: 0.05 });
    let none: ImpairmentConfig = toml::from_str("loss = { model = \"none\" }").unwrap();
    assert_eq!(none.loss, LossModel::None);

    for bad in [
        "delay = 5",
        "loss = { model = \"bernoulli\", p = 0.1, q = 0.2 }",
        "loss = { model = \"burst\" }",
        "distribution = \"lognormal\"",
        "late = { probability = 0.1, extra_ms = 5 }",
        "outages = [{ start_s = 1.0 }]",
    ] {
        assert!(toml::from_str::<ImpairmentConfig>(bad).is_err(), "{bad}");
    }

    let demo = ImpairmentConfig::demo_profile();
    let text = toml::to_string(&demo).unwrap();
    let back: ImpairmentConfig = toml::from_str(&text).unwrap();
    assert_eq!(back, demo);
}

#[test]
fn clock_steps_move_the_camera_clock_inside_their_window_only() {
    let cfg: ImpairmentConfig = toml::from_str(
        r#"
        clock_offset_ms = 10
        [[clock_steps]]
        start_s = 20.0
        duration_s = 5.0
        step_ms = -1000
        [[clock_steps]]
        start_s = 40.0
        step_ms = 1000
        "#,
    )
    .unwrap();
    cfg.validate().unwrap();
    let link = Link::new(&cfg, 1).unwrap();
    let skew = |t: f64| link.camera_clock(t) - t;
    assert!((skew(19.99) - 0.01).abs() < 1e-12);
    assert!((skew(20.0) + 0.99).abs() < 1e-12);
    assert!((skew(24.99) + 0.99).abs() < 1e-12);
    assert!((skew(25.0) - 0.01).abs() < 1e-12);
    assert!((skew(1e4) - 1.01).abs() < 1e-9);
    let mut bad = cfg.clone();
    bad.clock_steps[0].duration_s = Some(f64::NAN);
    assert!(bad.validate().is_err());
}
