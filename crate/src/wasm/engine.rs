//! The pipeline's step-wise jobs ([`crate::pipeline::Job`]) driven
//! asynchronously for the browser: the event loop runs between steps
//! (progress, cancel), and tensors are read back with `into_data_async`
//! (WebGPU has no synchronous readback). All arithmetic is the pipeline's;
//! the browser parity test checks it against native `Salad::generate` /
//! `Salad::edit` on the same bundle.

use super::generator::describe;
use crate::pipeline::{EditRequest, GenerateRequest, Job, Latents, Motion, Salad, SaladError, SplitStep};
use burn::tensor::{Tensor, TensorData};
use js_sys::{Array, Float32Array, Function, Promise, Uint32Array};
use wasm_bindgen::{JsCast, JsValue};
use wasm_bindgen_futures::JsFuture;

/// Told after every step; `Err(Cancelled)` stops the loop.
pub trait Ticker {
    #[allow(async_fn_in_trait)]
    async fn tick(&mut self, done: usize, total: usize) -> Result<(), SaladError>;
}

/// A host vector of a tensor, read asynchronously.
async fn read<const D: usize>(t: Tensor<D>) -> Result<Vec<f32>, SaladError> {
    let data = t
        .into_data_async()
        .await
        .map_err(|e| SaladError::Argument(format!("reading a result from the device failed: {e:?}")))?;
    data.convert::<f32>().try_into_vec::<f32>().map_err(|e| SaladError::Argument(format!("{e:?}")))
}

/// `Salad::finish` with asynchronous reads.
async fn finish(s: &Salad, l: Latents, foot_lock: bool) -> Result<Motion, SaladError> {
    let x = s.vae.decode(l.z)?;
    let dims = l.heat.dims();
    let decoded = read(x).await?;
    let heat = read(l.heat).await?;
    s.motion_with(decoded, &heat, dims, &l.tokens, foot_lock)
}

/// `Salad::run` with a tick (and a yield) after every step.
async fn run(
    s: &Salad,
    mut job: impl Job,
    foot_lock: bool,
    ticker: &mut impl Ticker,
) -> Result<Vec<Motion>, SaladError> {
    while job.done() < job.total() {
        job.step(s);
        ticker.tick(job.done(), job.total()).await?;
    }
    let mut out = Vec::new();
    for l in job.latents() {
        out.push(finish(s, l, foot_lock).await?);
    }
    Ok(out)
}

/// A job driven to the end; with `unconditional`, a JS function `(z, dims, t, frames)
/// => Promise<Float32Array>` (salad-web/worker's second worker), each step's
/// unconditional branch is computed there while this thread computes the
/// conditional one: the two halves of classifier-free guidance on two cores.
pub async fn run_split(
    s: &Salad,
    mut job: impl SplitStep,
    foot_lock: bool,
    ticker: &mut impl Ticker,
    unconditional: Option<&Function>,
) -> Result<Vec<Motion>, SaladError> {
    let Some(unconditional) = unconditional else { return run(s, job, foot_lock, ticker).await };
    let fail = |e: &JsValue| SaladError::Argument(format!("the unconditional branch failed: {}", describe(e)));
    while let Some((z, t, frames)) = job.pending(s) {
        let (dims, device) = (z.dims(), z.device());
        let frames: Vec<u32> = frames.iter().map(|&f| f as u32).collect();
        let host = read(z).await?;
        let shape: Array = dims.iter().map(|&d| JsValue::from(d as u32)).collect();
        let args = Array::of4(
            &Float32Array::from(&host[..]).into(),
            &shape.into(),
            &JsValue::from(t as u32),
            &Uint32Array::from(&frames[..]).into(),
        );
        // Posted first, so the other worker computes while this one does.
        let pending: Promise = unconditional
            .apply(&JsValue::NULL, &args)
            .map_err(|e| fail(&e))?
            .dyn_into()
            .map_err(|_| SaladError::Argument("the unconditional branch must return a Promise".into()))?;
        let vc = job.conditional_velocity(s).expect("a pending step");
        let vu = JsFuture::from(pending).await.map_err(|e| fail(&e))?;
        let vu: Float32Array = vu
            .dyn_into()
            .map_err(|_| SaladError::Argument("the unconditional branch must give a Float32Array".into()))?;
        if vu.length() as usize != host.len() {
            return Err(SaladError::Argument(format!(
                "the unconditional branch gave {} values for latents of {}",
                vu.length(),
                host.len()
            )));
        }
        job.guided_update(vc, Tensor::from_data(TensorData::new(vu.to_vec(), dims), &device))?;
        ticker.tick(job.done(), job.total()).await?;
    }
    let mut out = Vec::new();
    for l in job.latents() {
        out.push(finish(s, l, foot_lock).await?);
    }
    Ok(out)
}

/// [`run_split`] of a job that makes one motion.
pub async fn run_one_split(
    s: &Salad,
    job: impl SplitStep,
    foot_lock: bool,
    ticker: &mut impl Ticker,
    unconditional: Option<&Function>,
) -> Result<Motion, SaladError> {
    run_split(s, job, foot_lock, ticker, unconditional)
        .await?
        .into_iter()
        .next()
        .ok_or_else(|| SaladError::Argument("the job made no motion (a window could not start)".into()))
}

/// `Salad::generate` of one request or a batch (`Salad::start_generate_batch`: same
/// steps and guidance, each motion equal to its own generation), asynchronously,
/// the unconditional branch elsewhere as [`run_split`]'s.
pub async fn generate(
    s: &Salad,
    rs: &[GenerateRequest],
    foot_lock: bool,
    ticker: &mut impl Ticker,
    unconditional: Option<&Function>,
) -> Result<Vec<Motion>, SaladError> {
    run_split(s, s.start_generate_batch(rs)?, foot_lock, ticker, unconditional).await
}

/// The edit of a real motion's latent `z0`: DDIM inversion under the request's
/// prompt, then the edit from the inverted noise; progress counts both passes.
pub async fn edit_inverted(
    s: &Salad,
    r: &EditRequest,
    z0: Tensor<4>,
    foot_lock: bool,
    ticker: &mut impl Ticker,
) -> Result<(Motion, Motion), SaladError> {
    let n = r.source.steps;
    let mut inv = s.start_invert(z0, &r.source.prompt, n)?;
    while inv.done() < inv.total() {
        inv.step(s);
        ticker.tick(inv.done(), 2 * n).await?;
    }
    let noise = inv.latents().into_iter().next().expect("the inverted noise").z;
    let mut job = s.start_edit_from(r, noise)?;
    while job.done() < job.total() {
        job.step(s);
        ticker.tick(n + job.done(), 2 * n).await?;
    }
    let mut out = Vec::new();
    for l in job.latents() {
        out.push(finish(s, l, foot_lock).await?);
    }
    let mut out = out.into_iter();
    Ok((out.next().expect("source"), out.next().expect("edit")))
}

/// `Salad::edit`, asynchronously: the source motion and its edit.
pub async fn edit(
    s: &Salad,
    r: &EditRequest,
    foot_lock: bool,
    ticker: &mut impl Ticker,
) -> Result<(Motion, Motion), SaladError> {
    let job = s.start_edit(r)?;
    let mut out = run(s, job, foot_lock, ticker).await?.into_iter();
    Ok((out.next().expect("source"), out.next().expect("edit")))
}
