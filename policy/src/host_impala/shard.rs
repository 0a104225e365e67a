//! One shard of a batch: the samples one thread runs, with every activation the backward
//! pass needs, its own gradient sums and scratch, all kept between calls (resized only when
//! the shard's batch grows). Samples go through the trunk one at a time, so a sample's
//! activations and im2col columns stay in the core's cache between layers.

use crate::dense::Dense;

use super::conv::Kernels;
use super::{Geometry, StageShape, conv, layer, pool};

/// What one ConvSequence keeps per sample (all `[n, H', W', C]` at the pooled size).
#[derive(Default)]
pub(super) struct StageActs {
    /// The max-pool output (the first residual block's input) and where each came from.
    pub(super) pooled: Vec<f32>,
    pub(super) argmax: Vec<u32>,
    /// Per residual block: `relu(conv0(relu(input)))`, conv1's input. Its sign is also
    /// the mask of the ReLU it went through.
    pub(super) relu_mid: [Vec<f32>; 2],
    /// Per residual block: `input + conv1(...)`; `out[1]` is the stage's output.
    pub(super) out: [Vec<f32>; 2],
}

/// Scratch for one sample (sized for the largest layer).
#[derive(Default)]
pub(super) struct Scratch {
    pub(super) cols: Vec<f32>,
    /// The first conv's output before pooling; in the backward pass its gradient.
    pub(super) pre_pool: Vec<f32>,
    /// The gradient flowing down the residual stream, and two temporaries.
    pub(super) grad: Vec<f32>,
    pub(super) tmp: Vec<f32>,
    pub(super) tmp2: Vec<f32>,
}

#[derive(Default)]
pub(super) struct Shard {
    pub(super) batch: usize,
    /// `[n, H, W, C]`: the observations / 255.
    pub(super) x: Vec<f32>,
    pub(super) stages: Vec<StageActs>,
    /// `relu(flatten(trunk))` `[n, F]` (flattened in candle's `[C, H, W]` order, which
    /// the fc weight's columns follow) and `relu(fc(...))` `[n, hidden]`.
    pub(super) flat: Vec<f32>,
    pub(super) hidden: Vec<f32>,
    /// `[n, hidden]` gradients at the hidden layer (two heads' shares).
    pub(super) d_hidden: Vec<f32>,
    pub(super) d_hidden_critic: Vec<f32>,
    pub(super) d_flat: Vec<f32>,
    pub(super) scratch: Scratch,
    /// This shard's gradient sums, one per layer (as [`super::HostImpala::layers`]).
    pub(super) grads: Vec<Dense>,
}

/// `dst [cols, rows]` = `f` of each element of `src [rows, cols]` (a transpose): `[H W, C]`
/// to candle's `[C, H W]` flattening and back.
pub(super) fn transpose(src: &[f32], cols: usize, dst: &mut [f32], f: impl Fn(f32) -> f32) {
    let rows = src.len() / cols;
    for (r, row) in src.chunks_exact(cols).enumerate() {
        for (c, &v) in row.iter().enumerate() {
            dst[c * rows + r] = f(v);
        }
    }
}

pub(super) fn sized(v: &mut Vec<f32>, len: usize) -> &mut [f32] {
    v.resize(len, 0.0);
    &mut v[..]
}

fn relu_in_place(v: &mut [f32]) {
    v.iter_mut().for_each(|x| *x = x.max(0.0));
}

/// `d *= (h > 0)`: the gradient through a ReLU from its output (or input: same sign).
pub(super) fn relu_backward(d: &mut [f32], h: &[f32]) {
    for (d, &h) in d.iter_mut().zip(h) {
        if h <= 0.0 {
            *d = 0.0;
        }
    }
}

impl Shard {
    /// Sizes the buffers for `batch` samples of `geo`.
    pub(super) fn resize(&mut self, geo: &Geometry, layers: &[Dense], batch: usize) {
        self.batch = batch;
        let shapes = &geo.stages;
        self.x
            .resize(batch * geo.channels * geo.height * geo.width, 0.0);
        self.stages.resize_with(shapes.len(), StageActs::default);
        for (acts, s) in self.stages.iter_mut().zip(shapes) {
            let len = batch * s.pooled_len();
            acts.pooled.resize(len, 0.0);
            acts.argmax.resize(len, 0);
            for v in acts.relu_mid.iter_mut().chain(acts.out.iter_mut()) {
                v.resize(len, 0.0);
            }
        }
        if self.grads.len() != layers.len() {
            self.grads = layers
                .iter()
                .map(|l| Dense::zeros(l.inputs(), l.outputs()))
                .collect();
        }
    }

    /// Forward pass of `obs` (`[n, H, W, C]` u8) into `logits [n, A]` and `values [n]`.
    pub(super) fn forward(
        &mut self,
        geo: &Geometry,
        (layers, kernels): (&[Dense], &[Kernels]),
        obs: &[u8],
        logits: &mut [f32],
        values: &mut [f32],
    ) {
        let n = values.len();
        self.resize(geo, layers, n);
        if n == 0 {
            return;
        }
        // Divided (not multiplied by 1/255) as candle's graph does.
        for (d, &v) in self.x.iter_mut().zip(obs) {
            *d = f32::from(v) / 255.0;
        }
        let shapes = &geo.stages;
        for i in 0..n {
            for (s, shape) in shapes.iter().enumerate() {
                self.stage_forward(layers, kernels, s, shape, i);
            }
        }
        let last = geo.stages.last().expect("at least one stage");
        let trunk_out = &self.stages.last().expect("at least one stage").out[1];
        let flat = sized(&mut self.flat, trunk_out.len());
        for (dst, src) in flat
            .chunks_exact_mut(last.pooled_len())
            .zip(trunk_out.chunks_exact(last.pooled_len()))
        {
            transpose(src, last.cout, dst, |v| v.max(0.0));
        }
        let [fc, actor, critic] = layer::head(layers);
        let hidden = sized(&mut self.hidden, n * fc.outputs());
        fc.forward(flat, n, hidden);
        relu_in_place(hidden);
        actor.forward(hidden, n, logits);
        critic.forward(hidden, n, values);
    }

    /// Sample `i` through ConvSequence `s`.
    fn stage_forward(
        &mut self,
        layers: &[Dense],
        kernels: &[Kernels],
        s: usize,
        shape: &StageShape,
        i: usize,
    ) {
        let (before, rest) = self.stages.split_at_mut(s);
        let acts = &mut rest[0];
        let in_len = shape.input_len();
        let input = match before.last() {
            None => &self.x[i * in_len..(i + 1) * in_len],
            Some(prev) => &prev.out[1][i * in_len..(i + 1) * in_len],
        };
        let sc = &mut self.scratch;
        let full = (shape.h, shape.w);
        let pooled_hw = (shape.ph, shape.pw);
        let index = layer::conv_index(s);
        let pre_pool = sized(&mut sc.pre_pool, shape.cout * shape.h * shape.w);
        conv::conv(
            &kernels[index].forward,
            Some(&layers[index].bias),
            input,
            full,
            false,
            &mut sc.cols,
            pre_pool,
        );
        let len = shape.pooled_len();
        let at = i * len..(i + 1) * len;
        pool::forward(
            pre_pool,
            full,
            &mut acts.pooled[at.clone()],
            &mut acts.argmax[at.clone()],
        );
        for b in 0..2 {
            let (first, second) = (layer::res_index(s, b, 0), layer::res_index(s, b, 1));
            let (block_in, out): (&[f32], &mut [f32]) = if b == 0 {
                (&acts.pooled[at.clone()], &mut acts.out[0][at.clone()])
            } else {
                let (out0, out1) = acts.out.split_at_mut(1);
                (&out0[0][at.clone()], &mut out1[0][at.clone()])
            };
            let mid = &mut acts.relu_mid[b][at.clone()];
            conv::conv(
                &kernels[first].forward,
                Some(&layers[first].bias),
                block_in,
                pooled_hw,
                true,
                &mut sc.cols,
                mid,
            );
            relu_in_place(mid);
            conv::conv(
                &kernels[second].forward,
                Some(&layers[second].bias),
                mid,
                pooled_hw,
                false,
                &mut sc.cols,
                out,
            );
            for (o, &r) in out.iter_mut().zip(block_in) {
                *o += r;
            }
        }
    }
}
