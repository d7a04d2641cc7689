//! Regression test: K-FAC's fast option aliased with the conv layers' output grid.
//!
//! The fast option (`kfac_stat_rows_fraction` < 1) used to take every k-th row of a conv
//! layer's patch matrix. Rows are laid out `sample · S + position`, so a fixed stride picks the
//! same grid positions of every sample: with k = 8, conv2's 5 × 4 grid (S = 20) is seen only at
//! positions 0, 4, 8, 12, 16 (or 4, 12 in odd samples) — all in its first column, image columns
//! 0–19 of 48 — and conv3's 3 × 2 grid only in column 0. Those factors never saw the right part
//! of the image, every committed run before the fix used the option, and the real KL of its
//! steps was 40–3,600× the clip's target. The fix draws the rows (or whole samples) at random,
//! afresh every update, so the subsampled factors equal the exact ones in expectation.
//!
//! The test puts a bright band only in the right half of the image, where the aliased rows
//! never look, and compares the subsampled factors of conv1, conv2 and conv3 (averaged over
//! draws, i.e. in expectation) with the exact ones.

use corvid_env::rng::Rng;
use corvid_rl::kfac::{Kfac, KfacConfig, StatSubsample};
use corvid_rl::network::{Forward, Grads, Network, ACTION_DIM, IMAGE_HW, PROPRIO_IN, STACK};
use corvid_rl::policy;

const BATCH: usize = 24;
const FRACTION: f32 = 0.125;
/// Draws averaged for the expectation.
const DRAWS: u64 = 256;
/// Largest relative Frobenius error of the mean of `DRAWS` subsampled factors that counts as
/// unbiased, for A and for G. Measured (seed 2026): A 0.008–0.039, G 0.039–0.184. G's rows are
/// heavy-tailed (a few positions at the band carry most of it), so its mean converges slowly.
const UNBIASED_TOL: (f64, f64) = (0.08, 0.3);
/// The aliased stride's A of conv2 and conv3 is off by more than this (measured 0.99 and
/// 0.72; their G by 1.34 and 1.46), whatever the number of draws: it is deterministic.
const ALIASED_AT_LEAST: f64 = 0.5;

/// Images dark but for a bright vertical band at a random column of the right half.
fn right_half_band_batch(rng: &mut Rng) -> (Vec<u8>, Vec<f32>) {
    let (h, w) = IMAGE_HW;
    let mut px = vec![0u8; BATCH * STACK * h * w * 3];
    for b in 0..BATCH {
        let x0 = w / 2 + rng.below((w / 2 - 4) as u64) as usize;
        let level = 150 + rng.below(100) as u8;
        for f in 0..STACK {
            for y in 0..h {
                for x in 0..w {
                    let v = if (x0..x0 + 4).contains(&x) {
                        level
                    } else {
                        rng.below(12) as u8
                    };
                    let at = (((b * STACK + f) * h + y) * w + x) * 3;
                    px[at..at + 3].fill(v);
                }
            }
        }
    }
    let pr = (0..BATCH * PROPRIO_IN)
        .map(|_| rng.uniform(-1.0, 1.0))
        .collect();
    (px, pr)
}

/// The Fisher pass the trainer runs: sampled actions, a noisy value target.
fn fisher(net: &Network, f: &Forward, rng: &mut Rng) -> Grads {
    let n = f.batch as f32;
    let sampled = policy::sample(&f.mean, &f.std, rng);
    let w = vec![-1.0 / n; f.batch];
    let (dm, ds) = policy::log_prob_grads(&f.mean, &f.std, &sampled, &w, ACTION_DIM);
    let dv: Vec<f32> = (0..f.batch)
        .map(|_| 2.0 * policy::standard_normal(rng) / n)
        .collect();
    net.backward_layer_outputs(f, &dm, &ds, &dv)
}

/// conv1..3's weight factors (A, G) after one batch, with the statistics of draw `draw`.
fn conv_factors(
    net: &Network,
    f: &Forward,
    g: &Grads,
    fraction: f32,
    how: StatSubsample,
    draw: u64,
) -> Vec<(Vec<f32>, Vec<f32>)> {
    let mut kfac = Kfac::new(
        KfacConfig {
            stat_rows_fraction: fraction,
            stat_subsample: how,
            ..Default::default()
        },
        net,
    );
    kfac.steps = draw; // the draws are seeded by the step count
    kfac.update_stats(&net.layer_inputs(f, None), g, f.batch);
    [
        "trunk.conv1.weight",
        "trunk.conv2.weight",
        "trunk.conv3.weight",
    ]
    .iter()
    .map(|p| {
        let b = kfac.blocks.iter().find(|b| b.param == *p).unwrap();
        (b.a.running.clone(), b.g.running.clone())
    })
    .collect()
}

fn rel_err(x: &[f64], exact: &[f32]) -> f64 {
    let num: f64 = x
        .iter()
        .zip(exact)
        .map(|(a, b)| (a - *b as f64).powi(2))
        .sum();
    let den: f64 = exact.iter().map(|b| (*b as f64).powi(2)).sum();
    (num / den).sqrt()
}

/// Relative error of the subsampled factors averaged over `DRAWS` draws, per conv layer (A, G).
fn expected_error(net: &Network, f: &Forward, g: &Grads, how: StatSubsample) -> Vec<(f64, f64)> {
    let exact = conv_factors(net, f, g, 1.0, how, 0);
    let mut sums: Vec<(Vec<f64>, Vec<f64>)> = exact
        .iter()
        .map(|(a, g)| (vec![0.0; a.len()], vec![0.0; g.len()]))
        .collect();
    for draw in 0..DRAWS {
        for (s, (a, g)) in sums
            .iter_mut()
            .zip(conv_factors(net, f, g, FRACTION, how, draw))
        {
            s.0.iter_mut().zip(&a).for_each(|(x, v)| *x += *v as f64);
            s.1.iter_mut().zip(&g).for_each(|(x, v)| *x += *v as f64);
        }
    }
    sums.iter()
        .zip(&exact)
        .map(|((sa, sg), (ea, eg))| {
            let k = DRAWS as f64;
            let ma: Vec<f64> = sa.iter().map(|v| v / k).collect();
            let mg: Vec<f64> = sg.iter().map(|v| v / k).collect();
            (rel_err(&ma, ea), rel_err(&mg, eg))
        })
        .collect()
}

#[test]
fn subsampled_conv_factors_see_the_whole_image() {
    let mut rng = Rng::new(2026);
    let net = Network::new(Default::default(), 7);
    let (px, pr) = right_half_band_batch(&mut rng);
    let f = net.forward(&px, &pr, BATCH);
    let g = fisher(&net, &f, &mut rng);

    let aliased = expected_error(&net, &f, &g, StatSubsample::AliasedStride);
    eprintln!("aliased stride, relative error (A, G) of conv1..3: {aliased:.3?}");
    for (layer, (ea, eg)) in ["conv2", "conv3"].iter().zip(&aliased[1..]) {
        assert!(
            *ea > ALIASED_AT_LEAST && *eg > ALIASED_AT_LEAST,
            "{layer}: the aliased stride should miss the right half ({ea:.3}, {eg:.3})"
        );
    }
    for how in [StatSubsample::RandomRows, StatSubsample::WholeSamples] {
        let err = expected_error(&net, &f, &g, how);
        eprintln!("{how:?}, relative error (A, G) of conv1..3: {err:.3?}");
        for (layer, (ea, eg)) in ["conv1", "conv2", "conv3"].iter().zip(&err) {
            assert!(
                *ea < UNBIASED_TOL.0 && *eg < UNBIASED_TOL.1,
                "{how:?} {layer}: subsampled factors are biased ({ea:.3}, {eg:.3})"
            );
        }
    }
}
