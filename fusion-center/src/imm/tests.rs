//! Unit tests of the IMM's private algebra.
use super::*;
use crate::config::{ImmConfig, ManeuverModel};

fn config(psd_factors: Vec<f64>, vertical_factors: Vec<f64>, sojourn_s: f64) -> FilterConfig {
    let mut cfg = FilterConfig::default();
    cfg.process.model = ManeuverModel::Imm;
    cfg.process.imm = ImmConfig {
        psd_factors,
        vertical_factors,
        sojourn_s,
        ..ImmConfig::default()
    };
    cfg
}

fn bank(factors: &[f64], sojourn_s: f64) -> ImmTracker {
    match ImmTracker::new(config(factors.to_vec(), Vec::new(), sojourn_s)) {
        Ok(t) => t,
        Err(e) => panic!("{e}"),
    }
}

/// Hand-worked: two unit-variance 1-D Gaussians at 0 and 2 with equal weight have mean 1 and
/// variance 1 + 1 (the spread of the means); weights 0.25/0.75 give mean 1.5 and variance
/// 1 + 0.25·1.5² + 0.75·0.5² = 1.75.
#[test]
fn mixture_moments_match_the_hand_worked_case() {
    let parts = [
        (
            DVector::from_element(1, 0.0),
            DMatrix::from_element(1, 1, 1.0),
        ),
        (
            DVector::from_element(1, 2.0),
            DMatrix::from_element(1, 1, 1.0),
        ),
    ];
    let parts: Vec<_> = parts.iter().map(|(x, p)| (x, p)).collect();
    let (x, p) = mixture(&parts, &[0.5, 0.5]);
    assert!((x[0] - 1.0).abs() < 1e-12 && (p[(0, 0)] - 2.0).abs() < 1e-12);
    let (x, p) = mixture(&parts, &[0.25, 0.75]);
    assert!((x[0] - 1.5).abs() < 1e-12, "{x}");
    assert!((p[(0, 0)] - 1.75).abs() < 1e-12, "{p}");
}

/// The in-place accumulation equals the textbook matrix expression `Σ wᵢ (Pᵢ + dᵢ dᵢᵀ)` bit
/// for bit on a bank-sized case (25 states, three models, off-diagonal terms), so mixing
/// without temporaries changed no result.
#[test]
fn mixture_in_place_equals_the_matrix_expression() {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    let n = 25;
    let owned: Vec<(DVector<f64>, DMatrix<f64>)> = (0..3)
        .map(|_| {
            let x = DVector::from_fn(n, |_, _| rng.random_range(-5.0..5.0));
            let a = DMatrix::from_fn(n, n, |_, _| rng.random_range(-1.0..1.0));
            (x, &a * a.transpose())
        })
        .collect();
    let w = [0.2, 0.5, 0.3];
    let mut x_ref = DVector::zeros(n);
    for ((xi, _), wi) in owned.iter().zip(&w) {
        x_ref.axpy(*wi, xi, 1.0);
    }
    let mut p_ref = DMatrix::zeros(n, n);
    for ((xi, pi), wi) in owned.iter().zip(&w) {
        let d = xi - &x_ref;
        p_ref += (pi + &d * d.transpose()) * *wi;
    }
    let parts: Vec<_> = owned.iter().map(|(x, p)| (x, p)).collect();
    let (x, p) = mixture(&parts, &w);
    let bits = |m: &[f64]| m.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(x.as_slice()), bits(x_ref.as_slice()));
    assert_eq!(bits(p.as_slice()), bits(p_ref.as_slice()));
    assert!(p_ref[(0, 1)] != 0.0 && p_ref[(0, 1)] == p_ref[(1, 0)]);
}

/// The switching chain is a continuous-time one: its rows sum to 1, P(a + b) = P(a)·P(b),
/// and the chance of still being in the first model after a mean sojourn is e^(-1) plus what
/// comes back (for two models: (1 + e^(-2))/2).
#[test]
fn model_switching_is_a_semigroup() {
    for m in [2usize, 3, 5] {
        let t = bank(&vec![1.0; m], 4.0);
        let matrix = |dt: f64| {
            let (stay, switch) = t.transition(dt);
            DMatrix::from_fn(m, m, |i, j| if i == j { stay } else { switch })
        };
        for dt in [0.01, 0.3, 2.0] {
            let p = matrix(dt);
            for i in 0..m {
                assert!((p.row(i).sum() - 1.0).abs() < 1e-12);
            }
            let twice = &p * &p;
            let direct = matrix(2.0 * dt);
            assert!((twice - direct).abs().max() < 1e-12, "m {m} dt {dt}");
        }
    }
    let (stay, _) = bank(&[1.0, 1.0], 4.0).transition(4.0);
    assert!(
        (stay - 0.5 * (1.0 + (-2.0f64).exp())).abs() < 1e-12,
        "{stay}"
    );
}

#[test]
fn invalid_banks_are_refused() {
    for (f, v, s) in [
        (vec![], vec![], 4.0),
        (vec![1.0, 0.0], vec![], 4.0),
        (vec![1.0], vec![], f64::NAN),
        (vec![1.0], vec![], 0.0),
        (vec![1.0, 2.0], vec![1.0], 4.0),
        (vec![1.0], vec![-1.0], 4.0),
    ] {
        let cfg = config(f.clone(), v.clone(), s);
        assert!(ImmTracker::new(cfg.clone()).is_err(), "{f:?} {v:?} {s}");
        assert!(
            cfg.validate().is_err(),
            "`config` refuses what `run` refuses"
        );
    }
    for eps in [-0.1, 1.0, f64::NAN] {
        let mut cfg = config(vec![1.0], vec![], 4.0);
        cfg.process.imm.tilt_outlier_probability = eps;
        assert!(cfg.validate().is_err(), "tilt_outlier_probability {eps}");
    }
    let mut cfg = config(vec![1.0], vec![], 4.0);
    cfg.process.imm.tilt_outlier_probability = 0.0;
    assert!(cfg.validate().is_ok());
}

/// Each model scales the horizontal and the vertical PSD by its own factor, runs with the
/// adaptation off, and is a single filter; no vertical factors means the horizontal ones.
#[test]
fn the_models_take_their_own_horizontal_and_vertical_levels() {
    let base = FilterConfig::default();
    let t = match ImmTracker::new(config(vec![0.1, 2.0], vec![0.5, 4.0], 4.0)) {
        Ok(t) => t,
        Err(e) => panic!("{e}"),
    };
    let got: Vec<(f64, f64)> = t
        .models()
        .iter()
        .map(|m| {
            (
                m.config().process.jerk_psd,
                m.config().process.jerk_psd_vertical,
            )
        })
        .collect();
    let (h, v) = (base.process.jerk_psd, base.process.jerk_psd_vertical);
    assert_eq!(got, vec![(0.1 * h, 0.5 * v), (2.0 * h, 4.0 * v)]);
    for m in t.models() {
        assert!(!m.config().process.adaptive.enabled);
        assert_eq!(m.config().process.model, ManeuverModel::Adaptive);
    }
    assert_eq!(
        ImmConfig {
            psd_factors: vec![0.3, 3.0],
            vertical_factors: Vec::new(),
            sojourn_s: 1.0,
            ..ImmConfig::default()
        }
        .factors(),
        vec![(0.3, 0.3), (3.0, 3.0)]
    );
}
