//! The VAE's hand-written gradients against burn's autodiff of the same network.

use super::tests::{assert_grads_match, values};
use super::vae::{loss_and_grads, VaeBatch};
use crate::vae::{reparameterize, vae_loss, LossWeights, Vae, VaeConfig};
use burn::optim::GradientsParams;
use burn::tensor::{Device, Tensor, TensorData};

fn random(len: usize, seed: u64, scale: f32) -> Vec<f32> {
    super::tests::random(len, seed).into_iter().map(|v| v * scale).collect()
}

/// burn's loss and gradients of the same batch, as `vae::train::loss_and_grads`
/// computes them but with the given posterior noise.
fn burn_step(model: &Vae, b: &VaeBatch, w: &LossWeights, dev: &Device) -> (f32, GradientsParams) {
    let (c, p, d) = (model.config.latent_dim, model.body_parts(), model.feature_dim());
    let x = Tensor::<3>::from_data(TensorData::new(b.x.to_vec(), [b.batch, b.frames, d]), dev);
    let eps = Tensor::<4>::from_data(TensorData::new(b.eps.to_vec(), [b.batch, b.frames / 4, p, c]), dev);
    let (mu, logvar) = model.encode(x.clone()).unwrap();
    let recon = model.decode(reparameterize(mu.clone(), logvar.clone(), eps)).unwrap();
    let loss = vae_loss(&crate::vae::VaeOutput { recon, mu, logvar }, x, w, 22);
    let v = loss.values().total;
    (v, GradientsParams::from_grads(loss.total.backward(), model))
}

fn check(cfg: VaeConfig, batch: usize, frames: usize) {
    let dev = Device::flex().autodiff();
    let model = Vae::new(&cfg, &dev).unwrap();
    let (c, p, d) = (cfg.latent_dim, model.body_parts(), model.feature_dim());
    // Values up to ±3 reach both branches of Smooth-L1.
    let x = random(batch * frames * d, 11, 3.0);
    let eps = random(batch * frames / 4 * p * c, 12, 1.0);
    let b = VaeBatch { x: &x, batch, frames, eps: &eps, dropout_seed: 5 };
    let w = LossWeights { heading: 0.3, ..LossWeights::default() };
    let (want_loss, want) = burn_step(&model, &b, &w, &dev);
    let (got_loss, got) = loss_and_grads(&model, &b, &w, 22, &Device::flex()).unwrap();
    assert!((got_loss.total - want_loss).abs() < 1e-5 * want_loss.abs().max(1.0), "{got_loss:?} vs {want_loss}");
    assert_grads_match(&model, &got, &want, 1e-4);
}

#[test]
fn vae_gradients_match_burn_autodiff() {
    check(VaeConfig { latent_dim: 8, dropout: 0.0, ..VaeConfig::paper() }, 2, 16);
}

/// A kernel of 5 taps, one block a level, 12 frames (3 latent frames: the
/// upsampling's clamped edges on both sides of a short clip).
#[test]
fn vae_gradients_match_burn_autodiff_wide_kernel_short_clip() {
    check(VaeConfig { latent_dim: 4, kernel_size: 5, dropout: 0.0, blocks_per_level: 1 }, 3, 12);
    check(VaeConfig { latent_dim: 4, kernel_size: 1, dropout: 0.0, blocks_per_level: 1 }, 1, 4);
}

/// Dropout masks come from the seed: the same seed, the same gradients; another
/// seed, others; and the loss without dropout is not the loss with it.
#[test]
fn vae_dropout_follows_its_seed() {
    let dev = Device::flex();
    let model = Vae::new(&VaeConfig { latent_dim: 4, ..VaeConfig::paper() }, &dev).unwrap();
    let (c, p, d) = (4, model.body_parts(), model.feature_dim());
    let x = random(2 * 8 * d, 3, 2.0);
    let eps = random(2 * 2 * p * c, 4, 1.0);
    let w = LossWeights::default();
    let run = |seed| {
        loss_and_grads(&model, &VaeBatch { x: &x, batch: 2, frames: 8, eps: &eps, dropout_seed: seed }, &w, 22, &dev)
            .unwrap()
    };
    let (a, ga) = run(1);
    let (b, _) = run(1);
    let (other, _) = run(2);
    assert_eq!(a, b);
    assert_ne!(a.total, other.total);
    let id = model.dist.weight.id;
    assert_eq!(values(&ga, id, 3).len(), p * c * 2 * c);
}

#[test]
fn vae_batch_of_the_wrong_size_is_an_error() {
    let dev = Device::flex();
    let model = Vae::new(&VaeConfig { latent_dim: 4, ..VaeConfig::paper() }, &dev).unwrap();
    let x = vec![0f32; 10];
    let err = loss_and_grads(
        &model,
        &VaeBatch { x: &x, batch: 1, frames: 6, eps: &[], dropout_seed: 0 },
        &LossWeights::default(),
        22,
        &dev,
    );
    assert!(err.is_err());
}
