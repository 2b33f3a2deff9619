//! The skeleto-temporal VAE (`models/vae/model.py`, `encdec.py`).
//!
//! ```text
//! x [B, N, 263] -> joint MLPs      [B, N,   22, C]
//!   -> 2 × ResSTConv(22), STPool   [B, N/2, 12, C]
//!   -> 2 × ResSTConv(12), STPool   [B, N/4,  7, C]
//!   -> per-part Linear -> (μ, log σ²), z = μ + ε·σ      [B, N/4, 7, C]
//! z -> STUnpool, 2 × ResSTConv(12) [B, N/2, 12, C]
//!   -> STUnpool, 2 × ResSTConv(22) [B, N,   22, C]
//!   -> joint MLPs                  [B, N, 263]
//! ```

use burn::module::Module;
use burn::tensor::{Device, Tensor, TensorData};
use rand::Rng;
use rand_distr::{Distribution as _, StandardNormal};

use super::config::VaeConfig;
use super::conv::{ResStConv, ResStConvConfig};
use super::joints::{JointDecoder, JointEncoder, PartLinear};
use super::pool::{StPool, StUnpool};
use super::VaeError;
use crate::skeleton::{Skeleton, Topology, HUMANML3D, HUMANML3D_TOPOLOGY};

/// Frames are halved twice, so clip lengths must be multiples of this.
pub const TIME_DOWNSAMPLE: usize = 4;

/// Encoder half of one pooling step: residual blocks on the finer graph, then STPool.
#[derive(Module, Debug)]
pub struct DownLevel {
    pub blocks: Vec<ResStConv>,
    pub pool: StPool,
}

/// Decoder half: STUnpool to the finer graph, then residual blocks on it.
#[derive(Module, Debug)]
pub struct UpLevel {
    pub unpool: StUnpool,
    pub blocks: Vec<ResStConv>,
}

#[derive(Module, Debug)]
pub struct Vae {
    pub joint_enc: JointEncoder,
    /// Finest level first.
    pub down: Vec<DownLevel>,
    /// One `Linear(C -> 2C)` per body part: mean and log-variance.
    pub dist: PartLinear,
    /// Coarsest level first.
    pub up: Vec<UpLevel>,
    pub joint_dec: JointDecoder,
    #[module(skip)]
    pub config: VaeConfig,
}

/// What [`Vae::forward`] returns: the reconstruction and the posterior.
#[derive(Debug, Clone)]
pub struct VaeOutput {
    pub recon: Tensor<3>,
    pub mu: Tensor<4>,
    pub logvar: Tensor<4>,
}

impl Vae {
    /// A freshly initialised VAE for HumanML3D's 22-joint skeleton.
    pub fn new(config: &VaeConfig, device: &Device) -> Result<Self, VaeError> {
        Self::with_skeleton(config, &HUMANML3D, &HUMANML3D_TOPOLOGY, device)
    }

    pub fn with_skeleton(
        config: &VaeConfig,
        skel: &Skeleton,
        topo: &Topology,
        device: &Device,
    ) -> Result<Self, VaeError> {
        config.validate()?;
        if topo.levels.len() < 2 || topo.levels[0].len() != skel.num_joints() {
            return Err(VaeError::Config("topology does not match the skeleton".into()));
        }
        let c = config.latent_dim;
        let block = ResStConvConfig { channels: c, kernel_size: config.kernel_size, dropout: config.dropout };
        let blocks = |level| (0..config.blocks_per_level).map(|_| block.init(level, device)).collect::<Vec<_>>();
        let pairs: Vec<_> = topo.levels.windows(2).map(|w| (&w[0], &w[1])).collect();
        let down = pairs
            .iter()
            .map(|(fine, coarse)| DownLevel { blocks: blocks(fine), pool: StPool::new(coarse, fine.len(), device) })
            .collect();
        let up = pairs
            .iter()
            .rev()
            .map(|(fine, coarse)| UpLevel { unpool: StUnpool::new(coarse, fine.len(), device), blocks: blocks(fine) })
            .collect();
        Ok(Vae {
            joint_enc: JointEncoder::new(skel, c, device),
            down,
            dist: PartLinear::new(topo.body_parts().len(), c, 2 * c, device),
            up,
            joint_dec: JointDecoder::new(skel, c, device),
            config: config.clone(),
        })
    }

    pub fn feature_dim(&self) -> usize {
        self.joint_enc.dims.iter().sum()
    }

    pub fn body_parts(&self) -> usize {
        self.dist.weight.dims()[0]
    }

    /// Checks `x: [B, N, 263]` with `N` a positive multiple of 4.
    pub fn check_input(&self, dims: [usize; 3]) -> Result<(), VaeError> {
        let [_, n, d] = dims;
        if d != self.feature_dim() {
            return Err(VaeError::Shape(format!("features have {d} channels, the VAE expects {}", self.feature_dim())));
        }
        if n == 0 || n % TIME_DOWNSAMPLE != 0 {
            return Err(VaeError::Shape(format!(
                "clip length {n} is not a positive multiple of {TIME_DOWNSAMPLE} (the VAE halves time twice); \
                 crop or pad it to {} frames",
                (n / TIME_DOWNSAMPLE).max(1) * TIME_DOWNSAMPLE
            )));
        }
        Ok(())
    }

    /// Posterior of normalised features `[B, N, 263]`: `(μ, log σ²)`, each `[B, N/4, 7, C]`.
    pub fn encode(&self, x: Tensor<3>) -> Result<(Tensor<4>, Tensor<4>), VaeError> {
        self.check_input(x.dims())?;
        let mut h = self.joint_enc.forward(x);
        for level in &self.down {
            for block in &level.blocks {
                h = block.forward(h);
            }
            h = level.pool.forward(h);
        }
        let stats = self.dist.forward(h);
        let c = self.config.latent_dim;
        let mu = stats.clone().narrow(3, 0, c);
        let logvar = stats.narrow(3, c, c);
        Ok((mu, logvar))
    }

    /// Normalised features `[B, 4T, 263]` of latents `z: [B, T, 7, C]`.
    pub fn decode(&self, z: Tensor<4>) -> Result<Tensor<3>, VaeError> {
        let [_, t, p, c] = z.dims();
        if p != self.body_parts() || c != self.config.latent_dim || t == 0 {
            return Err(VaeError::Shape(format!(
                "latents have shape [_, {t}, {p}, {c}], the VAE expects [_, T > 0, {}, {}]",
                self.body_parts(),
                self.config.latent_dim
            )));
        }
        let mut h = z;
        for level in &self.up {
            h = level.unpool.forward(h);
            for block in &level.blocks {
                h = block.forward(h);
            }
        }
        Ok(self.joint_dec.forward(h))
    }

    /// Encode, sample the posterior with `rng`, decode.
    pub fn forward(&self, x: Tensor<3>, rng: &mut impl Rng) -> Result<VaeOutput, VaeError> {
        let (mu, logvar) = self.encode(x)?;
        let z = self.sample(mu.clone(), logvar.clone(), rng);
        let recon = self.decode(z)?;
        Ok(VaeOutput { recon, mu, logvar })
    }

    /// `z = μ + ε · exp(log σ² / 2)` with ε ~ N(0, I) drawn from `rng`
    /// (on the host, so that a seed gives the same ε on every backend).
    pub fn sample(&self, mu: Tensor<4>, logvar: Tensor<4>, rng: &mut impl Rng) -> Tensor<4> {
        let dims = mu.dims();
        let eps = Tensor::from_data(TensorData::new(posterior_noise(dims.iter().product(), rng), dims), &mu.device());
        reparameterize(mu, logvar, eps)
    }
}

/// The ε of [`Vae::sample`]: `n` standard normal draws from `rng`, in the order every
/// training step (burn's and the hand-written one) takes them.
pub fn posterior_noise(n: usize, rng: &mut impl Rng) -> Vec<f32> {
    (0..n).map(|_| StandardNormal.sample(rng)).collect()
}

/// `μ + ε · exp(log σ² / 2)`.
pub fn reparameterize(mu: Tensor<4>, logvar: Tensor<4>, eps: Tensor<4>) -> Tensor<4> {
    mu + eps * (logvar * 0.5).exp()
}
