//! The pipeline's step-wise jobs ([`crate::pipeline::Job`]) driven
//! asynchronously for the browser: the event loop runs between steps
//! (progress, cancel), and tensors are read back with `into_data_async`
//! (WebGPU has no synchronous readback). All arithmetic is the pipeline's;
//! the browser parity test checks it against native `Salad::generate` /
//! `Salad::edit` on the same bundle.

use crate::pipeline::{EditRequest, GenerateRequest, Job, Latents, Motion, Salad, SaladError};
use burn::tensor::Tensor;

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

/// A job that makes one motion, to the end.
pub async fn run_one(
    s: &Salad,
    job: impl Job,
    foot_lock: bool,
    ticker: &mut impl Ticker,
) -> Result<Motion, SaladError> {
    run(s, job, foot_lock, ticker)
        .await?
        .into_iter()
        .next()
        .ok_or_else(|| SaladError::Argument("the job made no motion (a timeline window could not start)".into()))
}

/// `Salad::generate`, asynchronously, with the foot lock on or off.
pub async fn generate(
    s: &Salad,
    r: &GenerateRequest,
    foot_lock: bool,
    ticker: &mut impl Ticker,
) -> Result<Motion, SaladError> {
    let job = s.start_generate(r)?;
    Ok(run(s, job, foot_lock, ticker).await?.remove(0))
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
