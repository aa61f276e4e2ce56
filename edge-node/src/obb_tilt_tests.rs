//! Tests of the tilt read-out: round trips through the forward model, σ behaviour,
//! clamping, and the axis-aligned leak.

use super::*;

fn roll_sigma(t: &ObbTilt) -> f64 {
    t.roll.map_or(f64::NAN, |m| m.sigma)
}

fn pitch_sigma(t: &ObbTilt) -> f64 {
    t.pitch_abs.map_or(f64::NAN, |m| m.sigma)
}

fn strictly_increasing(v: &[f64]) -> bool {
    v.windows(2).all(|p| p[0] < p[1])
}

#[test]
fn round_trip_recovers_roll_mod_pi_and_pitch_magnitude() {
    let cfg = TiltConfig::default();
    for roll_deg in (-80..=80).step_by(5) {
        for pitch_deg in (0..=60).step_by(5) {
            let (roll, pitch) = (
                f64::from(roll_deg).to_radians(),
                f64::from(pitch_deg).to_radians(),
            );
            // A negative pitch gives the same box: only |pitch| is observable.
            for sign in [1.0, -1.0] {
                let (_, _, w, h, angle) =
                    obb_from_tilt(320.0, 200.0, 64.0, roll, sign * pitch, &cfg);
                assert!(w >= h);
                let t = tilt_from_obb(w, h, angle, 0.9, &cfg);
                let (Some(r), Some(p)) = (t.roll, t.pitch_abs) else {
                    panic!("roll {roll_deg}°, pitch {pitch_deg}°: {t:?}");
                };
                let roll_err = wrap_half_turn(r.value - roll);
                assert!(
                    roll_err.abs() < 1e-9,
                    "roll {roll_deg}°: got {}",
                    r.value.to_degrees()
                );
                assert!(
                    (p.value - pitch).abs() < 1e-9,
                    "pitch {pitch_deg}°: got {}",
                    p.value.to_degrees()
                );
                assert!(r.sigma > 0.0 && p.sigma > 0.0);
            }
        }
    }
}

#[test]
fn roll_is_pi_periodic_and_tall_boxes_are_canonicalised() {
    let cfg = TiltConfig::default();
    let a = tilt_from_obb(90.0, 40.0, 0.3, 1.0, &cfg);
    let b = tilt_from_obb(90.0, 40.0, 0.3 + PI, 1.0, &cfg);
    let c = tilt_from_obb(40.0, 90.0, 0.3 - FRAC_PI_2, 1.0, &cfg);
    for other in [b, c] {
        let (Some(ra), Some(ro)) = (a.roll, other.roll) else {
            panic!("{a:?} {other:?}");
        };
        assert!((ra.value - ro.value).abs() < 1e-12 && (ra.sigma - ro.sigma).abs() < 1e-12);
        assert_eq!(a.pitch_abs, other.pitch_abs);
    }
}

#[test]
fn roll_sigma_grows_as_box_gets_square_then_roll_is_undefined() {
    let cfg = TiltConfig::default();
    let sigmas: Vec<f64> = [10.0, 30.0, 50.0, 70.0, 90.0, 95.0]
        .iter()
        .map(|&h| roll_sigma(&tilt_from_obb(100.0, h, 0.2, 1.0, &cfg)))
        .collect();
    assert!(strictly_increasing(&sigmas), "{sigmas:?}");
    assert!(sigmas[0] > cfg.sigma_roll, "base is a floor");
    // README: a 100×95 px box gets ≈ 35° (σ_c = hypot(0.7, 2) px over w·e = 5 px), where a
    // fixed 0.7 px corner noise gave ≈ 11°.
    let near_square = roll_sigma(&tilt_from_obb(100.0, 95.0, 0.2, 1.0, &cfg)).to_degrees();
    assert!((33.0..36.0).contains(&near_square), "{near_square}");
    // e = 1 − 96/100 = 0.04 < 0.05: no long axis to speak of.
    let square = tilt_from_obb(100.0, 96.0, 0.2, 1.0, &cfg);
    assert!(square.roll.is_none());
    assert!(
        square.pitch_abs.is_none(),
        "a square box is outside the box model: no pitch either"
    );
    assert!(
        tilt_from_obb(100.0, 68.0, 0.2, 1.0, &cfg)
            .pitch_abs
            .is_some(),
        "pitch is still defined for a box without a long axis inside the model"
    );
    assert!(tilt_from_obb(100.0, 100.0, 0.2, 1.0, &cfg).roll.is_none());
}

#[test]
fn sigmas_grow_as_confidence_falls_with_a_floor_at_one_tenth() {
    let cfg = TiltConfig::default();
    let at = |c: f64| tilt_from_obb(64.0, 28.0, 0.4, c, &cfg);
    let confs = [1.0, 0.8, 0.5, 0.2, 0.1];
    let rolls: Vec<f64> = confs.iter().map(|&c| roll_sigma(&at(c))).collect();
    let pitches: Vec<f64> = confs.iter().map(|&c| pitch_sigma(&at(c))).collect();
    assert!(strictly_increasing(&rolls), "{rolls:?}");
    assert!(strictly_increasing(&pitches), "{pitches:?}");
    // √(1/0.1) = 3.16× the full-confidence σ, and no more.
    assert!((rolls[4] / rolls[0] - 10f64.sqrt()).abs() < 1e-9);
    for c in [0.05, 0.0, -1.0, f64::NAN] {
        assert_eq!(at(c), at(0.1), "confidence {c}");
    }
    assert_eq!(at(1.7), at(1.0), "confidence above 1 is clamped");
}

#[test]
fn sigmas_grow_as_box_gets_smaller() {
    let cfg = TiltConfig::default();
    let spans = [400.0, 200.0, 100.0, 50.0, 20.0, 10.0];
    let tilts: Vec<ObbTilt> = spans
        .iter()
        .map(|&s| {
            let (_, _, w, h, a) = obb_from_tilt(0.0, 0.0, s, 0.5, 0.3, &cfg);
            tilt_from_obb(w, h, a, 0.9, &cfg)
        })
        .collect();
    let rolls: Vec<f64> = tilts.iter().map(roll_sigma).collect();
    let pitches: Vec<f64> = tilts.iter().map(pitch_sigma).collect();
    assert!(strictly_increasing(&rolls), "{rolls:?}");
    assert!(strictly_increasing(&pitches), "{pitches:?}");
    // Large boxes approach the base σ and the relative side noise (scaled by confidence).
    let (_, _, w, h, _) = obb_from_tilt(0.0, 0.0, 400.0, 0.5, 0.3, &cfg);
    let e = 1.0 - h / w;
    let floor = cfg
        .sigma_roll
        .hypot(cfg.sigma_rel * std::f64::consts::SQRT_2 / e)
        / 0.9f64.sqrt();
    assert!(
        rolls[0] > floor && rolls[0] < floor * 1.01,
        "{} vs {floor}",
        rolls[0]
    );
}

#[test]
fn pitch_sigma_matches_the_documented_formula() {
    let cfg = TiltConfig::default();
    let (w, h, conf) = (90.0, 40.0, 0.64);
    let t = tilt_from_obb(w, h, 0.0, conf, &cfg);
    let rho: f64 = h / w;
    let s = 3.0 * rho - 1.0;
    let sigma_c = 0.7f64.hypot(0.02 * w);
    let sigma_rho = rho * ((sigma_c / h).powi(2) + (sigma_c / w).powi(2)).sqrt();
    let sigma_s = 3.0 * sigma_rho;
    let sigma_q = 0.5 * ((s + sigma_s).asin() - (s - sigma_s).asin());
    let want = (4f64.to_radians().powi(2) + sigma_q.powi(2)).sqrt() / 0.8;
    let got = pitch_sigma(&t);
    assert!((got - want).abs() < 1e-12, "{got} vs {want}");
    // First order, the interval is the slope: σ_s / cos q.
    assert!((sigma_q / (sigma_s / s.asin().cos()) - 1.0).abs() < 0.02);
    let e = 1.0 - rho;
    let geom = sigma_c * 2f64.sqrt() / (w * e);
    let want_roll = (3f64.to_radians().powi(2) + geom * geom).sqrt() / 0.8;
    assert!((roll_sigma(&t) - want_roll).abs() < 1e-12);
}

#[test]
fn ratios_outside_the_model_give_no_pitch_and_the_edges_are_clamped() {
    let cfg = TiltConfig::default();
    // h/w = 0.25: (k_w/k_h)ρ − 1 = −0.25, flatter than the model allows: no pitch.
    let flat = tilt_from_obb(100.0, 25.0, 0.0, 1.0, &cfg);
    assert!(flat.pitch_abs.is_none() && flat.roll.is_some(), "{flat:?}");
    assert!(flatter_than_model(100.0, 25.0, &cfg) && out_of_model(100.0, 25.0, &cfg));
    assert!(
        flatter_than_model(25.0, 100.0, &cfg),
        "order of sides does not matter"
    );
    // h/w = 0.32: −0.04, within tolerance: 0, with the slope-1 σ of asin at 0.
    let slightly = tilt_from_obb(100.0, 32.0, 0.0, 1.0, &cfg);
    assert_eq!(slightly.pitch_abs.map(|m| m.value), Some(0.0));
    assert!(!out_of_model(100.0, 32.0, &cfg));
    // h/w = 0.8 (and the 100×95 box): squarer than the model allows: no pitch.
    for h in [80.0, 95.0] {
        assert!(squarer_than_model(100.0, h, &cfg));
        assert!(tilt_from_obb(100.0, h, 0.0, 1.0, &cfg).pitch_abs.is_none());
    }
    // h/w = 0.7: 1.1, inside the tolerance: π/2, and a σ that reflects how steep asin is
    // there (far above the 9° the old cos-floored slope gave a 100 px box).
    let steep = tilt_from_obb(100.0, 70.0, 0.0, 1.0, &cfg);
    let (v, sg) = steep.pitch_abs.map(|m| (m.value, m.sigma)).unwrap();
    assert!((v - FRAC_PI_2).abs() < 1e-12);
    assert!(
        sg > 12f64.to_radians() && sg.is_finite(),
        "{}",
        sg.to_degrees()
    );
    // Just inside 90° the σ grows as the box approaches the model's squarest box.
    let near: Vec<f64> = [50.0, 58.0, 63.0, 65.0]
        .iter()
        .map(|&h| pitch_sigma(&tilt_from_obb(100.0, h, 0.0, 1.0, &cfg)))
        .collect();
    assert!(strictly_increasing(&near), "{near:?}");
}

#[test]
fn bad_sizes_give_nothing_and_bad_angle_only_loses_roll() {
    let cfg = TiltConfig::default();
    for (w, h) in [
        (0.0, 10.0),
        (10.0, 0.0),
        (-5.0, 3.0),
        (f64::NAN, 3.0),
        (10.0, f64::INFINITY),
    ] {
        let t = tilt_from_obb(w, h, 0.1, 1.0, &cfg);
        assert!(t.roll.is_none() && t.pitch_abs.is_none(), "{w}x{h}: {t:?}");
    }
    let t = tilt_from_obb(90.0, 40.0, f64::NAN, 1.0, &cfg);
    assert!(t.roll.is_none() && t.pitch_abs.is_some());
}

#[test]
fn axis_aligned_extents_leak_roll_into_pitch() {
    let cfg = TiltConfig::default();
    let roll = 20f64.to_radians();
    // A level drone (pitch 0): H/W = k_h/k_w = 1/3, rolled 20° in the image.
    let (_, _, w, h, angle) = obb_from_tilt(0.0, 0.0, 60.0, roll, 0.0, &cfg);
    let (sin, cos) = angle.sin_cos();
    let (ux, uy) = (0.5 * w * cos, 0.5 * w * sin);
    let (vx, vy) = (-0.5 * h * sin, 0.5 * h * cos);
    let corners = [
        (ux + vx, uy + vy),
        (ux - vx, uy - vy),
        (-ux - vx, -uy - vy),
        (-ux + vx, -uy + vy),
    ];
    let extent = |f: fn(&(f64, f64)) -> f64| {
        let vals = corners.iter().map(f);
        vals.clone().fold(f64::MIN, f64::max) - vals.fold(f64::MAX, f64::min)
    };
    let (aa_w, aa_h) = (extent(|p| p.0), extent(|p| p.1));
    // Axis-aligned extents: W cos20° + H sin20° = 1.054 W, W sin20° + H cos20° = 0.655 W.
    assert!((aa_w / w - 1.0537).abs() < 1e-3 && (aa_h / w - 0.6552).abs() < 1e-3);

    let leaked = tilt_from_obb(aa_w, aa_h, 0.0, 1.0, &cfg);
    let leak_deg = leaked.pitch_abs.map_or(f64::NAN, |m| m.value.to_degrees());
    // 3 · 0.6219 − 1 = 0.8656 → asin → 59.9°: most of the pitch range, from roll alone.
    assert!((leak_deg - 59.95).abs() < 0.05, "leak {leak_deg}°");

    let own = tilt_from_obb(w, h, angle, 1.0, &cfg);
    let own_deg = own.pitch_abs.map_or(f64::NAN, |m| m.value.to_degrees());
    assert!(own_deg.abs() < 1e-9, "OBB sides give {own_deg}°");
    let own_roll = own.roll.map_or(f64::NAN, |m| m.value);
    assert!((own_roll - roll).abs() < 1e-12);
}
