use super::{folded_normal_mean, kalman_update, BlockStats, Masked};
use crate::observe::BlockState;
use nalgebra::{DMatrix, DVector, Matrix5, SMatrix, Vector3, Vector5};

/// `block_stats` (sin/cos shared between sigma points, the bias and drag columns taken
/// without evaluating h) against a plain unscented transform that evaluates
/// `BlockModel::predict` at every one of the 31 sigma points.
#[test]
fn block_stats_equal_a_plain_unscented_transform() {
    use super::{block_stats, BlockContext};
    use crate::config::UkfConfig;
    use crate::observe::BlockModel;
    use protocol::geometry::{world_from_cam_from_ypr, CameraPose};
    use rand::{Rng, SeedableRng};
    const NS: usize = 15;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
    let pose = CameraPose::new(
        Vector3::new(3.0, -4.0, -1.0),
        world_from_cam_from_ypr(0.4, 0.2, -0.1),
    );
    let mean = [
        70.0, 30.0, -25.0, 4.0, -3.0, 1.0, 2.0, 1.0, -0.5, 0.02, -0.01, 0.03, 0.2, 0.01, -0.02,
    ];
    let sd = [
        2.0, 2.0, 1.5, 1.0, 1.0, 0.8, 1.5, 1.5, 1.0, 0.01, 0.01, 0.02, 0.05, 0.02, 0.02,
    ];
    let b = SMatrix::<f64, NS, NS>::from_fn(|_, _| rng.random_range(-1.0..1.0));
    let corr = b * b.transpose() + SMatrix::<f64, NS, NS>::identity() * 3.0;
    let d = SMatrix::<f64, NS, NS>::from_fn(|i, j| {
        corr[(i, j)] / (corr[(i, i)] * corr[(j, j)]).sqrt() * sd[i] * sd[j]
    });
    let x = DVector::from_row_slice(&mean);
    let p = DMatrix::from_fn(NS, NS, |i, j| d[(i, j)]);
    let ukf = UkfConfig::default();
    let idx: [usize; NS] = std::array::from_fn(|i| i);
    for (with_tilt, pitch_abs) in [(true, false), (false, false), (true, true)] {
        let ctx = BlockContext {
            pose: &pose,
            with_tilt,
            has_drag: true,
            has_bias: true,
            pitch_abs,
            pitch_abs_sigma: 0.05,
            ukf: &ukf,
        };
        let stats = block_stats::<NS>(&x, &p, idx, &ctx).unwrap();
        // The plain transform.
        let w = crate::ukf::Weights::new(NS, &ukf);
        let l = d.cholesky().unwrap().l();
        let model = BlockModel::new(&pose);
        let h = |s: &[f64]| {
            let mut z =
                Vector5::from(model.predict(&BlockState::from_slice(s, true, true), with_tilt));
            if pitch_abs {
                z[4] = folded_normal_mean(z[4], 0.05);
            }
            z
        };
        let xm = nalgebra::SVector::<f64, NS>::from_row_slice(&mean);
        let mut pts = vec![(xm, w.mean0, w.cov0)];
        for j in 0..NS {
            let dj = l.column(j) * w.spread;
            pts.push((xm + dj, w.other, w.other));
            pts.push((xm - dj, w.other, w.other));
        }
        let zs: Vec<Vector5<f64>> = pts.iter().map(|(s, _, _)| h(s.as_slice())).collect();
        let zbar: Vector5<f64> = pts.iter().zip(&zs).map(|((_, wm, _), z)| z * *wm).sum();
        let mut s_ref = Matrix5::zeros();
        let mut p_sz = SMatrix::<f64, NS, 5>::zeros();
        for ((s, _, wc), z) in pts.iter().zip(&zs) {
            s_ref += (z - zbar) * (z - zbar).transpose() * *wc;
            p_sz += (s - xm) * (z - zbar).transpose() * *wc;
        }
        let what = format!("tilt {with_tilt}, |pitch| {pitch_abs}");
        assert!((stats.zbar - zbar).amax() < 1e-9, "{what}: zbar");
        assert!((stats.s - s_ref).amax() < 1e-9 * s_ref.amax(), "{what}: S");
        let p_sz_mine = stats.l * stats.m;
        assert!(
            (p_sz_mine - p_sz).amax() < 1e-9 * p_sz.amax(),
            "{what}: P_sz {}",
            (p_sz_mine - p_sz).amax()
        );
        if !with_tilt {
            assert_eq!(s_ref[(3, 3)], 0.0);
        }
    }
}

/// The factored update (`P − U Uᵀ`, `x + U w`) against the textbook Kalman update written
/// with dense inverses, `K = P_xz P_zz⁻¹`, `P_xz = P_xs P_ss⁻¹ P_sz`, on a random
/// covariance with one slot masked: the two share nothing but the inputs.
/// `a` equals `b` to `rel` of `b`'s largest entry.
pub(super) fn assert_close<R: nalgebra::Dim, C: nalgebra::Dim>(
    a: &nalgebra::OMatrix<f64, R, C>,
    b: &nalgebra::OMatrix<f64, R, C>,
    rel: f64,
) where
    nalgebra::DefaultAllocator: nalgebra::allocator::Allocator<R, C>,
{
    let d = (a - b).amax();
    assert!(d < rel * b.amax(), "differs by {d} (largest {})", b.amax());
}

/// A random 20-state case with a 12-state block scattered over the vector and its block
/// statistics: `(x, P, stats, P_sz)` (also the mixture update's, [`super::mixture`]).
pub(super) fn random_case(
    seed: u64,
) -> (
    DVector<f64>,
    DMatrix<f64>,
    BlockStats<12>,
    SMatrix<f64, 12, 5>,
) {
    use rand::{Rng, SeedableRng};
    const NS: usize = 12;
    let n = 20;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let a = DMatrix::<f64>::from_fn(n, n, |_, _| rng.random_range(-1.0..1.0));
    let p = &a * a.transpose() + DMatrix::<f64>::identity(n, n) * 0.5;
    let x = DVector::<f64>::from_fn(n, |_, _| rng.random_range(-3.0..3.0));
    // Block states scattered over the vector, as a camera's block is.
    let idx: [usize; NS] = [0, 1, 2, 3, 4, 5, 6, 7, 8, 14, 15, 16];
    let p_ss = SMatrix::<f64, NS, NS>::from_fn(|i, j| p[(idx[i], idx[j])]);
    let l = p_ss.cholesky().unwrap().l();
    let p_sz = SMatrix::<f64, NS, 5>::from_fn(|_, _| rng.random_range(-0.2..0.2));
    let b = Matrix5::<f64>::from_fn(|_, _| rng.random_range(-0.3..0.3));
    let s = b * b.transpose() + p_sz.transpose() * p_ss.try_inverse().unwrap() * p_sz;
    let m = l.solve_lower_triangular(&p_sz).unwrap();
    let stats = BlockStats::<NS> {
        idx,
        l,
        zbar: Vector5::new(0.1, -0.2, 40.0, 0.05, 0.02),
        s,
        m,
        mean: BlockState {
            p: Vector3::zeros(),
            v: Vector3::zeros(),
            a: Vector3::zeros(),
            attitude_error: Vector3::zeros(),
            k_d: 0.0,
            bias: [0.0; 2],
        },
        repaired: false,
        pitch_abs: false,
    };
    (x, p, stats, p_sz)
}

#[test]
fn factored_update_equals_the_dense_kalman_update() {
    const NS: usize = 12;
    let n = 20;
    let (x, p, stats, p_sz) = random_case(5);
    let (idx, s) = (stats.idx, stats.s);
    let p_ss = SMatrix::<f64, NS, NS>::from_fn(|i, j| p[(idx[i], idx[j])]);
    let masked = Masked {
        present: [true, true, false, true, true],
        value: [0.13, -0.17, 0.0, 0.02, 0.04],
        sigma: [0.01, 0.02, 1.0, 0.05, 0.07],
    };
    let inflation = 2.0;
    let (mut x1, mut p1) = (x.clone(), p.clone());
    kalman_update(&mut x1, &mut p1, &stats, &masked, inflation).unwrap();

    // Dense reference over the present slots only.
    let slots = [0usize, 1, 3, 4];
    let k_dim = slots.len();
    let nu = DVector::from_fn(k_dim, |r, _| masked.value[slots[r]] - stats.zbar[slots[r]]);
    let pzz = DMatrix::from_fn(k_dim, k_dim, |r, c| {
        s[(slots[r], slots[c])]
            + if r == c {
                inflation * masked.sigma[slots[r]].powi(2)
            } else {
                0.0
            }
    });
    let p_xs = DMatrix::from_fn(n, NS, |i, j| p[(i, idx[j])]);
    let p_ss_inv = DMatrix::from_fn(NS, NS, |i, j| p_ss[(i, j)])
        .try_inverse()
        .unwrap();
    let p_sz_d = DMatrix::from_fn(NS, k_dim, |i, c| p_sz[(i, slots[c])]);
    let p_xz = &p_xs * p_ss_inv * p_sz_d;
    let gain = &p_xz * pzz.try_inverse().unwrap();
    let x2 = &x + &gain * nu;
    let p2 = &p - &gain * p_xz.transpose();
    assert_close(&x1, &x2, 1e-10);
    assert_close(&p1, &p2, 1e-10);
    assert_eq!(p1, p1.transpose());
    assert!(x1 != x, "the update moved the state");
}
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

/// The slots filled without collecting the components are those of the collected
/// components, for every shape of detection and both pitch modes (slot by slot: value,
/// σ, presence; a slot left empty is the unit placeholder), and a hand-written case.
#[test]
fn slots_of_a_detection_are_those_of_its_components() {
    use protocol::{Detection, Measured, ObjectClass};
    let m = |v: f64, s: f64| Some(Measured::new(v, s));
    let full = Detection {
        az: Measured::new(0.1, 0.001),
        el: Measured::new(-0.2, 0.002),
        range: m(150.0, 3.0),
        roll: m(0.3, 0.05),
        pitch: m(-0.4, 0.06),
        pitch_abs: m(0.45, 0.07),
        confidence: 0.9,
        class: ObjectClass::Uav,
    };
    let shapes = [
        full.clone(),
        Detection {
            range: None,
            ..full.clone()
        },
        Detection {
            pitch: None,
            ..full.clone()
        },
        Detection {
            roll: None,
            pitch: None,
            pitch_abs: None,
            ..full.clone()
        },
    ];
    let mut seen_abs = false;
    for det in &shapes {
        for (use_tilt, pitch_abs) in [(false, false), (true, false), (true, true)] {
            let comps = crate::observe::components(det, use_tilt, pitch_abs);
            let mut expected = Masked::EMPTY;
            for c in &comps {
                let k = c.component.slot();
                expected.present[k] = true;
                expected.value[k] = c.value;
                expected.sigma[k] = c.sigma;
            }
            let got = Masked::of_detection(det, use_tilt, pitch_abs);
            assert_eq!(got, expected, "{det:?} tilt {use_tilt} |pitch| {pitch_abs}");
            assert_eq!(got.present.iter().filter(|p| **p).count(), comps.len());
            seen_abs |= pitch_abs && got.present[4] && got.value[4] == 0.4;
        }
    }
    assert!(seen_abs, "a signed pitch is folded in magnitude mode");
    // By hand: no range, tilt on, magnitude mode (the signed pitch −0.4 folded to 0.4).
    let m = Masked::of_detection(&shapes[1], true, true);
    assert_eq!(m.present, [true, true, false, true, true]);
    assert_eq!(m.value, [0.1, -0.2, 0.0, 0.3, 0.4]);
    assert_eq!(m.sigma, [0.001, 0.002, 1.0, 0.05, 0.06]);
}

/// Against a Monte-Carlo average of `|μ + n|`.
#[test]
fn folded_normal_mean_matches_sampling() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    for (mu, sigma) in [
        (0.0, 0.05),
        (0.03, 0.05),
        (-0.08, 0.05),
        (0.5, 0.05),
        (0.2, 0.0),
    ] {
        let n = 200_000;
        let mc: f64 = if sigma > 0.0 {
            let d: Normal<f64> = Normal::new(mu, sigma).unwrap();
            (0..n).map(|_| f64::abs(d.sample(&mut rng))).sum::<f64>() / n as f64
        } else {
            f64::abs(mu)
        };
        let f = folded_normal_mean(mu, sigma);
        assert!((f - mc).abs() < 5e-4, "mu {mu} sigma {sigma}: {f} vs {mc}");
    }
    assert!(
        (folded_normal_mean(0.0, 0.1) - 0.1 * (2.0 / std::f64::consts::PI).sqrt()).abs() < 1e-15
    );
}
