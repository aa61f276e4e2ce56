//! The shared-camera bank against a dense computation that shares none of its algebra: every
//! model's joint Gaussian as a full matrix, the textbook IMM mixing and prediction, the
//! textbook Kalman update of each joint with explicit inverses, and the conditional
//! re-projection onto the mixture of the camera posteriors, through the models' mean
//! regression, written out with `C_j⁺⁻¹`.

use super::*;
use crate::observe::BlockState;
use nalgebra::SMatrix;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const MC: usize = 10;
const N: usize = T + MC;
/// Block states: the target, then six of the ten shared states in an arbitrary order.
const IDX: [usize; 15] = [0, 1, 2, 3, 4, 5, 6, 7, 8, 11, 9, 14, 16, 17, 18];

fn random_pd(rng: &mut ChaCha8Rng, n: usize, scale: f64) -> DMatrix<f64> {
    let a = DMatrix::from_fn(n, n, |_, _| rng.random_range(-1.0..1.0));
    (&a * a.transpose() + DMatrix::identity(n, n) * 0.5) * scale
}

/// Three models over a shared `(c̄, C̄)` and one regression `K` on it: model j's joint is
/// `[[Ã_j + K C̄ Kᵀ, K C̄], [C̄ Kᵀ, C̄]]`, positive definite by construction.
fn bank_and_state(seed: u64) -> (TargetBank, DVector<f64>, DMatrix<f64>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut process = crate::config::ProcessNoiseConfig::default();
    process.imm.psd_factors = vec![0.2, 1.0, 3.0];
    process.imm.vertical_factors = vec![0.5, 1.0, 2.0];
    let mut bank = TargetBank::new(&process);
    let c_cov = random_pd(&mut rng, MC, 0.05);
    let c_mean = DVector::from_fn(MC, |_, _| rng.random_range(-0.1..0.1));
    let k = Matrix9xX::from_fn(MC, |_, _| rng.random_range(-2.0..2.0));
    let models = (0..3)
        .map(|_| {
            let a_cond = random_pd(&mut rng, T, 1.0);
            let b: Matrix9xX = &k * &c_cov;
            let a = Matrix9::from_fn(|i, j| a_cond[(i, j)]) + &b * k.transpose();
            TargetModel {
                // Small enough that no innovation wraps (the roll's period is π).
                t: Vector9::from_fn(|_, _| rng.random_range(-0.2..0.2)),
                a: (a + a.transpose()) * 0.5,
                b,
            }
        })
        .collect();
    bank.set_joints(models);
    bank.mu = vec![0.5, 0.3, 0.2];
    let mut x = DVector::zeros(N);
    let mut p = DMatrix::zeros(N, N);
    x.rows_mut(T, MC).copy_from(&c_mean);
    p.view_mut((T, T), (MC, MC)).copy_from(&c_cov);
    bank.write_combined(&mut x, &mut p);
    (bank, x, p)
}

/// Model j's joint `(x_j, P_j)` as full matrices.
fn joint(md: &TargetModel, x: &DVector<f64>, p: &DMatrix<f64>) -> (DVector<f64>, DMatrix<f64>) {
    let mut xj = x.clone();
    let mut pj = p.clone();
    for i in 0..T {
        xj[i] = md.t[i];
        for k in 0..T {
            pj[(i, k)] = md.a[(i, k)];
        }
        for c in 0..MC {
            pj[(i, T + c)] = md.b[(i, c)];
            pj[(T + c, i)] = md.b[(i, c)];
        }
    }
    (xj, pj)
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * (1.0 + a.abs().max(b.abs()))
}

fn assert_matches(bank: &TargetBank, want: &[(DVector<f64>, DMatrix<f64>)], tol: f64) {
    for (md, (xj, pj)) in bank.joints().iter().zip(want) {
        for i in 0..T {
            assert!(
                close(md.t[i], xj[i], tol),
                "t[{i}] {} vs {}",
                md.t[i],
                xj[i]
            );
            for k in 0..T {
                assert!(close(md.a[(i, k)], pj[(i, k)], tol), "A[{i},{k}]");
            }
            for c in 0..MC {
                assert!(
                    close(md.b[(i, c)], pj[(i, T + c)], tol),
                    "B[{i},{c}] {} vs {}",
                    md.b[(i, c)],
                    pj[(i, T + c)]
                );
            }
        }
    }
}

/// Mixing and prediction: each model's joint restarts from the mixture of all joints with
/// the weights of the Markov chain, and is propagated by `F` (identity on the shared states)
/// with its own `Q` plus the shared random walk.
#[test]
fn the_prediction_is_the_textbook_imm_interaction_and_propagation() {
    let (mut bank, mut x, mut p) = bank_and_state(3);
    let dt = 0.07;
    let (stay, switch) = bank.transition(dt);
    let mu = bank.mu.clone();
    let joints: Vec<_> = bank.joints().iter().map(|m| joint(m, &x, &p)).collect();
    let rw = DVector::from_fn(N, |i, _| {
        if i >= T {
            1e-3 * (i - T + 1) as f64
        } else {
            0.0
        }
    });
    let mut f = DMatrix::identity(N, N);
    let tr = transition(dt, [1.0; 3]);
    f.view_mut((0, 0), (T, T)).copy_from(&tr.f);
    let want: Vec<(DVector<f64>, DMatrix<f64>)> = (0..3)
        .map(|j| {
            let c: f64 = (0..3)
                .map(|i| if i == j { stay } else { switch } * mu[i])
                .sum();
            let w: Vec<f64> = (0..3)
                .map(|i| if i == j { stay } else { switch } * mu[i] / c)
                .collect();
            let mut x0 = DVector::zeros(N);
            for ((xi, _), wi) in joints.iter().zip(&w) {
                x0 += xi * *wi;
            }
            let mut p0 = DMatrix::zeros(N, N);
            for ((xi, pi), wi) in joints.iter().zip(&w) {
                let d = xi - &x0;
                p0 += (pi + &d * d.transpose()) * *wi;
            }
            let mut q = DMatrix::zeros(N, N);
            q.view_mut((0, 0), (T, T))
                .copy_from(&transition(dt, bank.psd[j]).q);
            for i in T..N {
                q[(i, i)] = rw[i] * dt;
            }
            (&f * x0, &f * p0 * f.transpose() + q)
        })
        .collect();
    bank.predict(dt, &mut x, &mut p, &rw);
    assert_matches(&bank, &want, 1e-12);
    // The shared block of every model's joint is the tracker's.
    for (_, pj) in &want {
        for i in T..N {
            for k in T..N {
                assert!(close(p[(i, k)], pj[(i, k)], 1e-12));
            }
        }
    }
    for (j, got) in bank.mu.iter().enumerate() {
        let c: f64 = (0..3)
            .map(|i| if i == j { stay } else { switch } * mu[i])
            .sum();
        assert!(close(*got, c, 1e-14));
    }
}

/// A linear observation `z = z̄ + H (s − s̄) + v` with nonlinearity `Ω`, and the block
/// statistics the sigma points of the combined prediction `(x̄, P̄)` would give it.
struct Linear {
    xbar: DVector<f64>,
    stats: BlockStats<15>,
    h: SMatrix<f64, 5, 15>,
    omega: Matrix5<f64>,
}

fn linear_stats(rng: &mut ChaCha8Rng, x: &DVector<f64>, p: &DMatrix<f64>) -> Linear {
    linear_stats_scaled(rng, x, p, [1.0; 5])
}

/// [`linear_stats`] with each component's row of `H` and of the nonlinearity's factor
/// scaled (a component the models predict sharply).
fn linear_stats_scaled(
    rng: &mut ChaCha8Rng,
    x: &DVector<f64>,
    p: &DMatrix<f64>,
    scale: [f64; 5],
) -> Linear {
    let h = SMatrix::<f64, 5, 15>::from_fn(|k, _| scale[k] * rng.random_range(-1.0..1.0));
    let o = SMatrix::<f64, 5, 5>::from_fn(|k, _| scale[k] * rng.random_range(-0.1..0.1));
    let omega = o * o.transpose();
    let p_ss = SMatrix::<f64, 15, 15>::from_fn(|i, j| p[(IDX[i], IDX[j])]);
    let l = cholesky_lower(&p_ss).expect("positive definite");
    let m = l
        .solve_lower_triangular(&(p_ss * h.transpose()))
        .expect("solvable");
    let mean: Vec<f64> = IDX.iter().map(|&i| x[i]).collect();
    let stats = BlockStats {
        idx: IDX,
        l,
        zbar: Vector5::from_fn(|_, _| rng.random_range(-0.5..0.5)),
        s: h * p_ss * h.transpose() + omega,
        m,
        mean: BlockState::from_slice(&mean, true, true),
        repaired: false,
        pitch_abs: false,
    };
    Linear {
        xbar: x.clone(),
        stats,
        h,
        omega,
    }
}

impl Linear {
    /// The textbook update of a joint with the components of `m` and `R·inflation + Ω`, and
    /// the log-likelihood of its innovation.
    fn kalman(
        &self,
        xj: &DVector<f64>,
        pj: &DMatrix<f64>,
        m: &Masked,
        inflation: f64,
    ) -> (DVector<f64>, DMatrix<f64>, f64) {
        let rows: Vec<usize> = (0..5).filter(|k| m.present[*k]).collect();
        let r = rows.len();
        let mut hf = DMatrix::zeros(r, N);
        for (a, &k) in rows.iter().enumerate() {
            for (q, &i) in IDX.iter().enumerate() {
                hf[(a, i)] = self.h[(k, q)];
            }
        }
        let nu = DVector::from_fn(r, |a, _| {
            let k = rows[a];
            let dz: f64 = (0..15)
                .map(|q| self.h[(k, q)] * (xj[IDX[q]] - self.xbar[IDX[q]]))
                .sum();
            m.value[k] - (self.stats.zbar[k] + dz)
        });
        let rm = DMatrix::from_fn(r, r, |a, b| {
            let noise = if a == b {
                inflation * m.sigma[rows[a]].powi(2)
            } else {
                0.0
            };
            self.omega[(rows[a], rows[b])] + noise
        });
        let s = &hf * pj * hf.transpose() + rm;
        let s_inv = s.clone().try_inverse().expect("invertible");
        let k = pj * hf.transpose() * &s_inv;
        let ll = -0.5
            * ((nu.transpose() * &s_inv * &nu)[(0, 0)]
                + s.determinant().ln()
                + r as f64 * (2.0 * std::f64::consts::PI).ln());
        (xj + &k * &nu, pj - &k * &s * k.transpose(), ll)
    }
}

fn masked(present: [bool; 5], rng: &mut ChaCha8Rng) -> Masked {
    Masked {
        present,
        value: std::array::from_fn(|k| {
            if present[k] {
                rng.random_range(-0.5..0.5)
            } else {
                0.0
            }
        }),
        sigma: std::array::from_fn(|k| {
            if present[k] {
                rng.random_range(0.05..0.3)
            } else {
                1.0
            }
        }),
    }
}

type Posterior = (DVector<f64>, DMatrix<f64>, f64);

/// The likelihood with the default outlier probability ε of the tilts in `scored` that
/// `fused` lacks: `ln((1 − ε) N(all) + ε π⁻ⁿ N(fused))`, written out.
fn robust(
    ll_all: f64,
    lin: &Linear,
    xj: &DVector<f64>,
    pj: &DMatrix<f64>,
    fused: &Masked,
    scored: &Masked,
) -> f64 {
    let eps = crate::config::ImmConfig::default().tilt_outlier_probability;
    let n = (0..5)
        .filter(|&k| scored.present[k] && !fused.present[k])
        .count();
    if n == 0 {
        return ll_all;
    }
    let (_, _, ll_kept) = lin.kalman(xj, pj, fused, 1.0);
    ((1.0 - eps) * ll_all.exp() + eps * std::f64::consts::PI.powi(-(n as i32)) * ll_kept.exp()).ln()
}

fn shared_part(q: &Posterior) -> (DVector<f64>, DMatrix<f64>) {
    (
        q.0.rows(T, MC).into_owned(),
        q.1.view((T, T), (MC, MC)).into_owned(),
    )
}

/// The update: each model's joint updated by the textbook Kalman equations, the shared
/// states collapsed to the mixture of the models' camera posteriors (weights from the
/// likelihood of the scored components with the plain R), and each model re-joined with that
/// mixture through the models' mean regression `K̄⁺ = Σ μ_j K_j⁺` (`K_j⁺ = B_j⁺ C_j⁺⁻¹`, the
/// exact conditional of each posterior): its target mean the exact conditional mean at the
/// mixture's mean, `B_j = K̄⁺ C̄⁺`, `A_j = Ã_j⁺ + K̄⁺ C̄⁺ K̄⁺ᵀ + (K_j⁺ − K̄⁺) C̄⁺ (K_j⁺ − K̄⁺)ᵀ`
/// — so the mixture of the models is that of the exact posteriors. Both with the
/// likelihood's components equal to the fused ones and with a roll left out of the fusion
/// under a soft gate's inflation.
#[test]
fn the_update_is_the_textbook_update_of_each_joint_projected_on_the_shared_mixture() {
    for (seed, fused_present, scored_present, inflation) in [
        (
            5,
            [true, true, false, true, true],
            [true, true, false, true, true],
            1.0,
        ),
        (6, [true, true, true, false, true], [true; 5], 2.5),
    ] {
        let (mut bank, mut x, mut p) = bank_and_state(seed);
        let mut rng = ChaCha8Rng::seed_from_u64(seed + 100);
        let lin = linear_stats(&mut rng, &x, &p);
        let scored = masked(scored_present, &mut rng);
        let mut fused = scored;
        for (k, keep) in fused_present.iter().enumerate() {
            if !keep {
                fused.present[k] = false;
                fused.value[k] = 0.0;
                fused.sigma[k] = 1.0;
            }
        }
        let posts: Vec<Posterior> = bank
            .joints()
            .iter()
            .map(|md| {
                let (xj, pj) = joint(md, &x, &p);
                let (xu, pu, _) = lin.kalman(&xj, &pj, &fused, inflation);
                let (_, _, ll) = lin.kalman(&xj, &pj, &scored, 1.0);
                (xu, pu, robust(ll, &lin, &xj, &pj, &fused, &scored))
            })
            .collect();
        let top = posts.iter().map(|q| q.2).fold(f64::NEG_INFINITY, f64::max);
        let w: Vec<f64> = bank
            .mu
            .iter()
            .zip(&posts)
            .map(|(m, q)| m * (q.2 - top).exp())
            .collect();
        let total: f64 = w.iter().sum();
        let mu: Vec<f64> = w.iter().map(|v| v / total).collect();
        let mut c_bar = DVector::zeros(MC);
        for (q, m) in posts.iter().zip(&mu) {
            c_bar += shared_part(q).0 * *m;
        }
        let mut c_cov = DMatrix::zeros(MC, MC);
        for (q, m) in posts.iter().zip(&mu) {
            let (c, cc) = shared_part(q);
            let d = c - &c_bar;
            c_cov += (cc + &d * d.transpose()) * *m;
        }
        // Each posterior's conditional: K_j⁺ = B_j⁺ C_j⁺⁻¹, Ã_j⁺ = A_j⁺ − K_j⁺ B_j⁺ᵀ and
        // the target mean at c̄⁺; then the mean regression.
        let conds: Vec<(DVector<f64>, DMatrix<f64>, DMatrix<f64>)> = posts
            .iter()
            .map(|q| {
                let (c, cc) = shared_part(q);
                let a = q.1.view((0, 0), (T, T)).into_owned();
                let b = q.1.view((0, T), (T, MC)).into_owned();
                let k = &b * cc.try_inverse().expect("invertible");
                let t = q.0.rows(0, T) + &k * (&c_bar - c);
                let a_cond = &a - &k * b.transpose();
                (t, a_cond, k)
            })
            .collect();
        let mut k_bar = DMatrix::zeros(T, MC);
        for (q, m) in conds.iter().zip(&mu) {
            k_bar += &q.2 * *m;
        }
        let want: Vec<(DVector<f64>, DMatrix<f64>)> = conds
            .iter()
            .map(|(t, a_cond, k)| {
                let dk = k - &k_bar;
                let mut xj = DVector::zeros(N);
                let mut pj = DMatrix::zeros(N, N);
                xj.rows_mut(0, T).copy_from(t);
                pj.view_mut((0, 0), (T, T)).copy_from(
                    &(a_cond + &k_bar * &c_cov * k_bar.transpose() + &dk * &c_cov * dk.transpose()),
                );
                pj.view_mut((0, T), (T, MC)).copy_from(&(&k_bar * &c_cov));
                (xj, pj)
            })
            .collect();
        let applied = bank.update(&mut x, &mut p, &lin.stats, &fused, &scored, inflation);
        assert!(applied.is_some(), "seed {seed}");
        for (a, b) in bank.mu.iter().zip(&mu) {
            assert!(close(*a, *b, 1e-9), "μ {a} vs {b}");
        }
        for i in 0..MC {
            assert!(
                close(x[T + i], c_bar[i], 1e-9),
                "c̄[{i}] {} vs {}",
                x[T + i],
                c_bar[i]
            );
            for k in 0..MC {
                assert!(close(p[(T + i, T + k)], c_cov[(i, k)], 1e-9), "C̄[{i},{k}]");
            }
        }
        assert_matches(&bank, &want, 1e-8);
        // The tracker's (x, P) is the mixture of the new joints.
        let mix = mixture(&bank.joints(), &bank.mu);
        for i in 0..T {
            assert!(close(x[i], mix.t[i], 1e-12));
            for c in 0..MC {
                assert!(close(p[(i, T + c)], mix.b[(i, c)], 1e-12));
            }
        }
        // …and that of the exact posteriors, each re-joined with its own regression.
        let mut t_exact = DVector::zeros(T);
        for ((t, _, _), m) in conds.iter().zip(&mu) {
            t_exact += t * *m;
        }
        let mut a_exact = DMatrix::zeros(T, T);
        let mut b_exact = DMatrix::zeros(T, MC);
        for ((t, a_cond, k), m) in conds.iter().zip(&mu) {
            let d = t - &t_exact;
            a_exact += (a_cond + k * &c_cov * k.transpose() + &d * d.transpose()) * *m;
            b_exact += k * &c_cov * *m;
        }
        for i in 0..T {
            assert!(close(x[i], t_exact[i], 1e-8), "t̄[{i}]");
            for c in 0..T {
                assert!(close(p[(i, c)], a_exact[(i, c)], 1e-8), "Ā[{i},{c}]");
            }
            for c in 0..MC {
                assert!(close(p[(i, T + c)], b_exact[(i, c)], 1e-8), "B̄[{i},{c}]");
            }
        }
    }
}

/// A bank whose models all hold the tracker's own state is the plain Kalman update of it.
#[test]
fn a_bank_reset_to_one_state_updates_like_one_filter() {
    let (mut bank, mut x, mut p) = bank_and_state(9);
    bank.reset(&x, &p);
    let mut rng = ChaCha8Rng::seed_from_u64(19);
    let lin = linear_stats(&mut rng, &x, &p);
    let m = masked([true, true, true, true, false], &mut rng);
    let (xu, pu, _) = lin.kalman(&x, &p, &m, 1.0);
    assert!(bank
        .update(&mut x, &mut p, &lin.stats, &m, &m, 1.0)
        .is_some());
    for i in 0..N {
        assert!(close(x[i], xu[i], 1e-9), "x[{i}] {} vs {}", x[i], xu[i]);
        for k in 0..N {
            assert!(close(p[(i, k)], pu[(i, k)], 1e-9), "P[{i},{k}]");
        }
    }
}

/// A roll the tilt gate left out because it is grossly wrong (a near-square box's roll, far
/// outside what every model predicts) leaves the model probabilities where the fused
/// components put them; weighed as Gaussian (ε = 0), it hands the bank to whichever model
/// predicts the widest roll.
#[test]
fn a_grossly_wrong_roll_left_out_by_the_gate_does_not_move_the_model_probabilities() {
    let (bank, x, p) = bank_and_state(8);
    let mut rng = ChaCha8Rng::seed_from_u64(108);
    let lin = linear_stats_scaled(&mut rng, &x, &p, [1.0, 1.0, 1.0, 0.01, 1.0]);
    let mut scored = masked([true, true, false, true, true], &mut rng);
    scored.sigma[3] = 0.01;
    scored.value[3] = lin.stats.zbar[3] + 1.2;
    let mut fused = scored;
    fused.present[3] = false;
    fused.value[3] = 0.0;
    fused.sigma[3] = 1.0;
    let probabilities = |eps: f64, scored: &Masked| {
        let (mut b, mut x, mut p) = (bank.clone(), x.clone(), p.clone());
        b.tilt_outlier = eps;
        assert!(b
            .update(&mut x, &mut p, &lin.stats, &fused, scored, 1.0)
            .is_some());
        b.mu
    };
    let without_roll = probabilities(1e-3, &fused);
    let robust = probabilities(1e-3, &scored);
    let gaussian = probabilities(0.0, &scored);
    let gap = |a: &[f64], b: &[f64]| {
        a.iter()
            .zip(b)
            .map(|(u, v)| (u - v).abs())
            .fold(0.0, f64::max)
    };
    assert!(
        gap(&robust, &without_roll) < 1e-6,
        "{robust:?} vs {without_roll:?}"
    );
    assert!(
        gap(&gaussian, &without_roll) > 0.1,
        "{gaussian:?} vs {without_roll:?}"
    );
}

/// A bank whose models hold cross-covariances of their own (a snapshot of the first version,
/// a regression per model) does not fit one regression: restoring it drops the models, which
/// the track then starts again from its combined state; a bank of one regression is restored
/// as it was.
#[test]
fn a_restored_bank_with_a_regression_per_model_starts_again() {
    let (bank, _, _) = bank_and_state(9);
    let mut fresh = TargetBank::new(&crate::config::ProcessNoiseConfig::default());
    assert!(fresh.restore(bank.to_state(), N).is_some());
    assert_eq!(fresh.to_state(), bank.to_state());
    let mut own = bank.to_state();
    own.models[1].b[(0, 0)] += 1e-3;
    assert!(fresh.restore(own, N).is_some());
    assert!(!fresh.has_models());
    assert_eq!(fresh.probabilities(), bank.probabilities());
}

/// The outlier density of a left-out tilt integrates to one over the range the measurement
/// can take: 1/π for a roll or a signed pitch, 2/π for a magnitude-only pitch, the product
/// for both.
#[test]
fn a_left_out_tilt_is_uniform_over_the_range_it_can_take() {
    use std::f64::consts::PI;
    let density = |left: &[usize], abs: bool| super::outlier_ln_density(left, abs).exp();
    assert!(close(density(&[3], false), 1.0 / PI, 1e-15));
    assert!(close(density(&[3], true), 1.0 / PI, 1e-15));
    assert!(close(density(&[4], false), 1.0 / PI, 1e-15));
    assert!(close(density(&[4], true), 2.0 / PI, 1e-15));
    assert!(close(density(&[3, 4], true), 2.0 / (PI * PI), 1e-15));
    assert_eq!(density(&[], false), 1.0);
}

/// The camera covariance's merge is `C̄ − P_cz M P_czᵀ` on the shared block, exactly
/// symmetric, the target rows untouched; a merge that would leave a variance non-positive
/// changes nothing.
#[test]
fn the_camera_covariance_merge_is_the_dense_product_or_nothing() {
    let (_, _, p) = bank_and_state(21);
    let mut rng = ChaCha8Rng::seed_from_u64(121);
    let p_cz: Vec<Vector5<f64>> = (0..MC)
        .map(|_| Vector5::from_fn(|_, _| rng.random_range(-0.05..0.05)))
        .collect();
    let b = Matrix5::<f64>::from_fn(|_, _| rng.random_range(-1.0..1.0));
    let m = b * b.transpose() * 0.1;
    let p_mat = DMatrix::from_fn(MC, 5, |i, k| p_cz[i][k]);
    let mdyn = DMatrix::from_fn(5, 5, |i, k| m[(i, k)]);
    let want = p.view((T, T), (MC, MC)) - &p_mat * mdyn * p_mat.transpose();
    let mut got = p.clone();
    assert!(super::algebra::merge_cov(&mut got, T, &p_cz, &m));
    for i in 0..N {
        for k in 0..N {
            if i < T || k < T {
                assert_eq!(got[(i, k)], p[(i, k)]);
            } else {
                assert!(
                    close(got[(i, k)], want[(i - T, k - T)], 1e-12),
                    "C⁺[{i},{k}]"
                );
                assert_eq!(got[(i, k)], got[(k, i)]);
            }
        }
    }
    let mut refused = p.clone();
    assert!(!super::algebra::merge_cov(
        &mut refused,
        T,
        &p_cz,
        &(m * 1e6)
    ));
    assert_eq!(refused, p);
}
