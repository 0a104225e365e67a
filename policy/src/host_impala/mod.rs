//! The Procgen IMPALA network ([`crate::impala`]) on host f32 buffers: forward (logits and
//! values) and backward (every parameter's gradient from dL/dlogits and dL/dvalues), with
//! no tensor graph. candle's graph allocates every intermediate and took 9-14 s for a
//! forward+backward at batch 256 on the 2-core CPU (docs/BENCHMARKS.md); this path keeps
//! every buffer between calls (grown only when the batch grows) and spends its time in
//! `gemm` products.
//!
//! - `conv`: 3x3 convolutions as im2col + one `gemm` per sample; the input gradient is the
//!   flipped-kernel convolution of the output gradient.
//! - `pool`: the 3x3 / stride 2 / pad 1 max-pool with saved argmax indices.
//! - `shard` / `backward`: one thread's samples through the whole network and back.
//!
//! Layout: NHWC, each sample `[H, W, C]` as Procgen gives it, one sample per product,
//! chosen by measurement (`gemm` 0.19 on the 2-core AVX2 EPYC, best of 5, single thread):
//! with the pixels as rows (`[H W, 9 Cin] x [9 Cin, Cout]`, dW = `dy^T [Cout, H W] x cols`)
//! a 32x32, 16 -> 16 conv's forward product took 53 us (89 GFLOP/s) against 102 us for
//! NCHW's `[Cout, 9 Cin] x [9 Cin, H W]`, its weight gradient 66 us against 171 us, and a
//! 32x32, 32 -> 32 product 204 us against 757 us; only at 8x8 were the two even. NHWC
//! im2col also copies whole pixels (`Cin` contiguous floats), the pool runs along the
//! channels, and the observations need no transpose. candle's fc weight expects the trunk
//! flattened `[C, H, W]`: the last stage's output is transposed once per sample for it.
//!
//! Threads: the batch is cut into [`SHARDS`] fixed pieces, each run start to end by one
//! thread of a persistent pair ([`pair_pool`]), taken in turn by whichever thread is free,
//! with its own gradient sums, added in shard order at the end: the result does not depend
//! on which thread ran what, or whether the second ran at all. More pieces than threads, as
//! on the shared 2-core machine a thread that lost its core for a while stalled a
//! half-and-half split (two threads were then slower than one, load average 4-6). `gemm`'s
//! own `Parallelism::Rayon(2)` splits single products, too small here to pay for the
//! hand-off: slower than one thread for every weight gradient measured. Numbers:
//! docs/BENCHMARKS.md, "The host IMPALA path".

mod backward;
mod conv;
pub mod layer;
mod pool;
mod shard;

use std::collections::HashMap;

use candle_core::Tensor;

use crate::dense::Dense;
use crate::error::PolicyError;
use crate::params::check_tensors;
use crate::spec::ModelSpec;
use shard::Shard;

/// How many pieces a batch is cut into.
pub const SHARDS: usize = 8;

/// One ConvSequence's sizes: input `[h, w, cin]`, conv output `[h, w, cout]`, pooled (and
/// residual) `[ph, pw, cout]`.
#[derive(Clone, Copy, Debug, PartialEq)]
struct StageShape {
    cin: usize,
    cout: usize,
    h: usize,
    w: usize,
    ph: usize,
    pw: usize,
}

impl StageShape {
    fn input_len(&self) -> usize {
        self.cin * self.h * self.w
    }

    fn pooled_len(&self) -> usize {
        self.cout * self.ph * self.pw
    }
}

/// The sizes of an IMPALA [`ModelSpec`].
#[derive(Clone, Debug, PartialEq)]
struct Geometry {
    height: usize,
    width: usize,
    channels: usize,
    stages: Vec<StageShape>,
    num_actions: usize,
}

impl Geometry {
    fn new(spec: &ModelSpec) -> Result<Self, PolicyError> {
        let ModelSpec::Impala {
            height,
            width,
            channels,
            depths,
            num_actions,
            ..
        } = spec
        else {
            return Err(PolicyError::NotImpala);
        };
        let (mut cin, mut h, mut w) = (*channels, *height, *width);
        let mut stages = Vec::new();
        for &cout in depths {
            let (ph, pw) = (pool::pooled_len(h), pool::pooled_len(w));
            stages.push(StageShape {
                cin,
                cout,
                h,
                w,
                ph,
                pw,
            });
            (cin, h, w) = (cout, ph, pw);
        }
        Ok(Self {
            height: *height,
            width: *width,
            channels: *channels,
            stages,
            num_actions: *num_actions,
        })
    }

    fn obs_len(&self) -> usize {
        self.height * self.width * self.channels
    }
}

/// The parameters of one IMPALA network on the host, layer by layer in [`layer::names`]
/// order; a conv's weight is PyTorch's `[Cout, Cin, 3, 3]` flattened to `[Cout, Cin * 9]`.
#[derive(Clone, Debug, PartialEq)]
pub struct HostImpala {
    geo: Geometry,
    pub layers: Vec<Dense>,
}

/// Buffers for forward and backward passes, kept between calls: the activations of the
/// last forward pass (which [`HostImpala::backward`] reads), its outputs, the threads.
pub struct ImpalaWork {
    shards: Vec<Shard>,
    logits: Vec<f32>,
    values: Vec<f32>,
    parallel: bool,
}

impl ImpalaWork {
    /// `parallel`: run the two shards on [`pair_pool`] (else one after the other, the same
    /// arithmetic).
    pub fn new(parallel: bool) -> Self {
        Self {
            shards: (0..SHARDS).map(|_| Shard::default()).collect(),
            logits: Vec::new(),
            values: Vec::new(),
            parallel,
        }
    }

    /// `[B, num_actions]` logits of the last forward pass.
    pub fn logits(&self) -> &[f32] {
        &self.logits
    }

    /// `[B]` values of the last forward pass.
    pub fn values(&self) -> &[f32] {
        &self.values
    }
}

/// Runs `f` on each shard with its own input, on [`pair_pool`] when `parallel`.
fn run_shards<I: Send>(
    shards: &mut [Shard],
    parallel: bool,
    inputs: Vec<I>,
    f: impl Fn(&mut Shard, I) + Sync + Send,
) {
    match pair_pool().filter(|_| parallel) {
        Some(pool) => pool.install(|| {
            use rayon::prelude::*;
            shards
                .par_iter_mut()
                .zip(inputs)
                .with_max_len(1)
                .for_each(|(shard, input)| f(shard, input));
        }),
        None => shards.iter_mut().zip(inputs).for_each(|(s, i)| f(s, i)),
    }
}

/// The shards' pieces of a per-sample slice of `batch` samples (`per_row` values each):
/// `ceil(batch / SHARDS)` samples each, the last ones shorter or empty.
fn split_rows<T>(mut rest: &[T], batch: usize, per_row: usize) -> Vec<&[T]> {
    let rows = batch.div_ceil(SHARDS);
    (0..SHARDS)
        .map(|_| {
            let (piece, tail) = rest.split_at((rows * per_row).min(rest.len()));
            rest = tail;
            piece
        })
        .collect()
}

/// [`split_rows`] of a mutable slice.
fn split_rows_mut<T>(mut rest: &mut [T], batch: usize, per_row: usize) -> Vec<&mut [T]> {
    let rows = batch.div_ceil(SHARDS);
    (0..SHARDS)
        .map(|_| {
            let len = (rows * per_row).min(rest.len());
            let (piece, tail) = std::mem::take(&mut rest).split_at_mut(len);
            rest = tail;
            piece
        })
        .collect()
}

/// The process's two worker threads, kept for its lifetime (`None`, and work meant for
/// them runs in turn, if they cannot be started): the host IMPALA path's shards, the dense
/// layers' halves, and the fused MLP update's actor and critic halves (`headstart-learner`).
///
/// Persistent and woken per call, not spawned per call: a new thread starts on its
/// parent's core and preempts it, and on the 2-core machine the scheduler then took up to
/// ~3 ms to move one of the two to the idle core (`perf sched timehist`), every update.
pub fn pair_pool() -> Option<&'static rayon::ThreadPool> {
    static POOL: std::sync::OnceLock<Option<rayon::ThreadPool>> = std::sync::OnceLock::new();
    POOL.get_or_init(|| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .thread_name(|i| format!("pair-{i}"))
            .build()
            .map_err(
                |error| tracing::warn!(%error, "no worker threads; running their work in turn"),
            )
            .ok()
    })
    .as_ref()
}

impl HostImpala {
    /// Copies every parameter of `spec` (an IMPALA spec) out of `tensors` (checked against
    /// the spec: names, shapes, dtype), e.g. a [`crate::Params::tensor_map`] or decoded
    /// weights.
    pub fn from_tensors(
        spec: &ModelSpec,
        tensors: &HashMap<String, Tensor>,
    ) -> Result<Self, PolicyError> {
        let geo = Geometry::new(spec)?;
        check_tensors(spec, tensors)?;
        let copy = |name: String| -> Result<Vec<f32>, PolicyError> {
            let t = tensors
                .get(&name)
                .ok_or(PolicyError::MissingParam { name: name.clone() })?;
            Ok(t.flatten_all()?.to_vec1::<f32>()?)
        };
        let layers = layer::names(geo.stages.len())
            .into_iter()
            .map(|l| {
                Ok(Dense {
                    weight: copy(format!("{l}.weight"))?,
                    bias: copy(format!("{l}.bias"))?,
                })
            })
            .collect::<Result<_, PolicyError>>()?;
        Ok(Self { geo, layers })
    }

    /// Bytes of one observation.
    pub fn obs_len(&self) -> usize {
        self.geo.obs_len()
    }

    /// Number of ConvSequences.
    pub fn stages(&self) -> usize {
        self.geo.stages.len()
    }

    /// Floating-point operations (a multiply-add is 2) of the products in one
    /// [`Self::forward`] + [`Self::backward`] of `batch` samples: forward, weight gradients
    /// and input gradients (all but the first conv's, whose input is the observation).
    pub fn fwd_bwd_flops(&self, batch: usize) -> f64 {
        let mut per_sample = 0f64;
        for (s, shape) in self.geo.stages.iter().enumerate() {
            let first = (shape.h * shape.w * shape.cout * shape.cin * 9) as f64;
            let res = (shape.ph * shape.pw * shape.cout * shape.cout * 9) as f64;
            let passes = if s == 0 { 2.0 } else { 3.0 };
            per_sample += 2.0 * (passes * first + 3.0 * 4.0 * res);
        }
        let dense: usize = layer::head(&self.layers)
            .iter()
            .map(|l| l.weight.len())
            .sum();
        per_sample += 2.0 * 3.0 * dense as f64;
        per_sample * batch as f64
    }

    /// Gradient buffers shaped as the layers, all 0.
    pub fn zero_grads(&self) -> Vec<Dense> {
        self.layers
            .iter()
            .map(|l| Dense::zeros(l.inputs(), l.outputs()))
            .collect()
    }

    /// Forward pass of `obs` (`[B, H, W, C]` u8, slot-major, as the model takes) into
    /// `work` (its logits and values, and what a backward pass needs).
    pub fn forward(&self, obs: &[u8], work: &mut ImpalaWork) -> Result<(), PolicyError> {
        let obs_len = self.geo.obs_len();
        if obs.is_empty() || !obs.len().is_multiple_of(obs_len) {
            return Err(PolicyError::ObsShape {
                len: obs.len(),
                obs_len,
            });
        }
        let batch = obs.len() / obs_len;
        let actions = self.geo.num_actions;
        work.logits.resize(batch * actions, 0.0);
        work.values.resize(batch, 0.0);
        let inputs = split_rows(obs, batch, obs_len)
            .into_iter()
            .zip(split_rows_mut(&mut work.logits, batch, actions))
            .zip(split_rows_mut(&mut work.values, batch, 1))
            .collect();
        let kernels = self.kernels();
        let (geo, net) = (&self.geo, (&self.layers[..], &kernels[..]));
        run_shards(
            &mut work.shards,
            work.parallel,
            inputs,
            |shard, ((obs, logits), values)| shard.forward(geo, net, obs, logits, values),
        );
        Ok(())
    }

    /// The gradients of every parameter (into `grads`, overwritten, shaped as
    /// [`Self::zero_grads`]) of the loss whose gradients at the outputs of the last
    /// [`Self::forward`] in `work` are `d_logits [B, num_actions]` and `d_values [B]`.
    pub fn backward(
        &self,
        work: &mut ImpalaWork,
        d_logits: &[f32],
        d_values: &[f32],
        grads: &mut [Dense],
    ) {
        let batch = work.values.len();
        assert_eq!(d_values.len(), batch, "one value gradient per sample");
        assert_eq!(
            d_logits.len(),
            work.logits.len(),
            "one logit gradient per logit"
        );
        assert_eq!(grads.len(), self.layers.len(), "one gradient per layer");
        let kernels = self.kernels();
        let inputs = split_rows(d_logits, batch, self.geo.num_actions)
            .into_iter()
            .zip(split_rows(d_values, batch, 1))
            .collect();
        let (geo, net) = (&self.geo, (&self.layers[..], &kernels[..]));
        run_shards(
            &mut work.shards,
            work.parallel,
            inputs,
            |shard, (dl, dv)| shard.backward(geo, net, dl, dv),
        );
        let convs = kernels.len();
        for (j, g) in grads.iter_mut().enumerate() {
            g.weight.fill(0.0);
            g.bias.fill(0.0);
            for shard in &work.shards {
                let sg = &shard.grads[j];
                for (d, &x) in g.bias.iter_mut().zip(&sg.bias) {
                    *d += x;
                }
                if j < convs {
                    conv::add_weight_grad_in_torch_order(&sg.weight, g.outputs(), &mut g.weight);
                } else {
                    for (d, &x) in g.weight.iter_mut().zip(&sg.weight) {
                        *d += x;
                    }
                }
            }
        }
    }

    /// The conv layers' kernels in the orders the products need.
    fn kernels(&self) -> Vec<conv::Kernels> {
        self.layers[..self.layers.len() - 3]
            .iter()
            .map(conv::Kernels::new)
            .collect()
    }
}

#[cfg(test)]
mod tests;
