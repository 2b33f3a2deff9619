//! The hand-written training step's kernels timed alone at the paper
//! preset's sizes (batch 32, 49 × 7 latent tokens, width 256, FFN 1024):
//! where a step's time goes. `cargo run --release -p salad --example profile_train`.
//! Plain timings (median of 5 after one warm-up); the benchmark is
//! `cargo bench -p salad --bench train_step`.

use salad::backprop::attention::{self, Groups, Rows};
use salad::backprop::ops::{self, DropMask};
use std::time::Instant;

#[global_allocator]
static ALLOC: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn time(name: &str, flops: f64, mut f: impl FnMut()) {
    f();
    let mut s: Vec<f64> = (0..5)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64()
        })
        .collect();
    s.sort_by(f64::total_cmp);
    let gf = if flops > 0.0 { format!("{:6.1} GFLOP/s", flops / s[2] / 1e9) } else { String::new() };
    println!("{name:<40} {:8.2} ms {gf}", s[2] * 1e3);
}

fn main() {
    let (b, t, j, d, f, heads) = (32, 49, 7, 256, 1024, 8);
    let n = b * t * j;
    let x: Vec<f32> = (0..n * f).map(|i| ((i * 7919) % 1000) as f32 / 1000.0 - 0.5).collect();
    let w: Vec<f32> = (0..f * f).map(|i| ((i * 104729) % 1000) as f32 / 1e4 - 0.05).collect();
    let mut y = vec![0f32; n * f];
    let mm = |m: usize, k: usize, nn: usize| 2.0 * (m * k * nn) as f64;
    time("matmul x·W [n,256]·[256,256]", mm(n, d, d), || ops::matmul(&mut y, &x, &w, n, d, d, false, false, false));
    time("matmul dy·Wᵀ [n,256]·[256,256]ᵀ", mm(n, d, d), || {
        ops::matmul(&mut y, &x, &w, n, d, d, false, true, false)
    });
    time("matmul xᵀ·dy [256,n]·[n,256]", mm(d, n, d), || ops::matmul(&mut y, &x, &x, d, n, d, true, false, false));
    time("matmul x·W1 [n,256]·[256,1024]", mm(n, d, f), || ops::matmul(&mut y, &x, &w, n, d, f, false, false, false));
    time("matmul h·W2 [n,1024]·[1024,256]", mm(n, f, d), || {
        ops::matmul(&mut y, &x, &w, n, f, d, false, false, false)
    });
    let xs = &x[..n * d];
    let g = vec![1f32; d];
    let (out, xhat, rstd) = ops::layer_norm(xs, &g, &g, d);
    time("layer norm forward [n,256]", 0.0, || drop(ops::layer_norm(xs, &g, &g, d)));
    let (mut dx, mut gg, mut gb) = (vec![0f32; n * d], vec![0f32; d], vec![0f32; d]);
    time("layer norm backward", 0.0, || ops::layer_norm_backward(&out, &xhat, &rstd, &g, d, &mut dx, &mut gg, &mut gb));
    let mut h = x[..n * f].to_vec();
    time("gelu [n,1024]", 0.0, || drop(ops::gelu(&h)));
    time("gelu with backward [n,1024]", 0.0, || drop(ops::gelu_with_backward(&mut h, &x[..n * f])));
    let m = DropMask::new(0.1, 3).unwrap();
    time("dropout [n,256]", 0.0, || m.apply(&mut dx));
    let ss = vec![0.1f32; b * 2 * d];
    time("film + residual [n,256]", 0.0, || ops::film_residual(&mut dx, xs, &ss, d, t * j));
    time("film backward", 0.0, || drop(ops::film_backward(&out, xs, &ss, d, t * j)));
    time("add [n,256]", 0.0, || ops::add_assign(&mut dx, xs));
    time("alloc+zero [n,256]", 0.0, || drop(std::hint::black_box(vec![0f32; n * d])));
    let per = t * j;
    let temporal = Groups::new(
        (0..b * j).map(|g| Rows { start: (g / j) * per + g % j, stride: j, len: t }).collect(),
        (0..b * j).map(|g| Rows { start: (g / j) * per + g % j, stride: j, len: t }).collect(),
        heads,
    );
    let aflops = 2.0 * 2.0 * (b * j * t * t * d) as f64;
    let drop_mask = DropMask::new(0.1, 5);
    let (o, tape) = attention::forward(xs, xs, xs, d, heads, &temporal, drop_mask);
    time("temporal attention forward", aflops, || drop(attention::forward(xs, xs, xs, d, heads, &temporal, drop_mask)));
    time("temporal attention backward", 2.0 * aflops, || {
        drop(attention::backward(&o, xs, xs, xs, d, heads, &temporal, &tape))
    });
    let skeletal = Groups::new(
        (0..b * t).map(|g| Rows { start: g * j, stride: 1, len: j }).collect(),
        (0..b * t).map(|g| Rows { start: g * j, stride: 1, len: j }).collect(),
        heads,
    );
    let (o, tape) = attention::forward(xs, xs, xs, d, heads, &skeletal, drop_mask);
    time("skeletal attention forward", 0.0, || drop(attention::forward(xs, xs, xs, d, heads, &skeletal, drop_mask)));
    time("skeletal attention backward", 0.0, || drop(attention::backward(&o, xs, xs, xs, d, heads, &skeletal, &tape)));
}
