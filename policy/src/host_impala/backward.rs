//! The backward pass of one [`Shard`]: from dL/dlogits and dL/dvalues of its samples to its
//! gradient sums of every layer, reading the activations its forward pass kept.

use crate::dense::Dense;

use super::conv::Kernels;
use super::shard::{Scratch, Shard, relu_backward, sized, transpose};
use super::{Geometry, conv, layer, pool};

impl Shard {
    /// Overwrites `self.grads` with this shard's gradients, given `d_logits [n, A]` and
    /// `d_values [n]` for the samples of the last [`Shard::forward`] (conv weights in
    /// [`Kernels::forward`] order).
    pub(super) fn backward(
        &mut self,
        geo: &Geometry,
        (layers, kernels): (&[Dense], &[Kernels]),
        d_logits: &[f32],
        d_values: &[f32],
    ) {
        for g in &mut self.grads {
            g.weight.fill(0.0);
            g.bias.fill(0.0);
        }
        let n = self.batch;
        if n == 0 {
            return;
        }
        assert_eq!(d_values.len(), n, "one value gradient per sample");
        let [fc, actor, critic] = layer::head(layers);
        let [g_fc, g_actor, g_critic] = layer::head_mut(&mut self.grads);
        let dh = sized(&mut self.d_hidden, n * fc.outputs());
        actor.backward(&self.hidden, d_logits, n, g_actor, Some(dh));
        let dh_critic = sized(&mut self.d_hidden_critic, n * fc.outputs());
        critic.backward(&self.hidden, d_values, n, g_critic, Some(dh_critic));
        for (d, &c) in dh.iter_mut().zip(dh_critic.iter()) {
            *d += c;
        }
        relu_backward(dh, &self.hidden);
        let d_flat = sized(&mut self.d_flat, n * fc.inputs());
        fc.backward(&self.flat, dh, n, g_fc, Some(d_flat));
        relu_backward(d_flat, &self.flat);
        for i in 0..n {
            self.sample_backward(geo, kernels, i);
        }
    }

    /// Sample `i` back through the trunk, adding its share to the conv layers' gradients.
    fn sample_backward(&mut self, geo: &Geometry, kernels: &[Kernels], i: usize) {
        let Scratch {
            cols,
            pre_pool,
            grad,
            tmp,
            tmp2,
        } = &mut self.scratch;
        let grads = &mut self.grads;
        // dL/d(trunk output), back from candle's [C, H, W] flattening to [H, W, C].
        let last = geo.stages.last().expect("at least one stage");
        let flat_len = last.pooled_len();
        let d_flat = &self.d_flat[i * flat_len..(i + 1) * flat_len];
        transpose(d_flat, flat_len / last.cout, sized(grad, flat_len), |v| v);
        for (s, shape) in geo.stages.iter().enumerate().rev() {
            let acts = &self.stages[s];
            let len = shape.pooled_len();
            let at = i * len..(i + 1) * len;
            let pooled_hw = (shape.ph, shape.pw);
            for b in (0..2).rev() {
                let block_in = if b == 0 {
                    &acts.pooled[at.clone()]
                } else {
                    &acts.out[0][at.clone()]
                };
                let mid = &acts.relu_mid[b][at.clone()];
                let (first, second) = (layer::res_index(s, b, 0), layer::res_index(s, b, 1));
                // out = block_in + conv1(mid), mid = relu(conv0(relu(block_in))).
                conv::accumulate_weight_grad(grad, mid, pooled_hw, false, cols, &mut grads[second]);
                let d_mid = sized(tmp, len);
                conv::conv(
                    &kernels[second].input_grad,
                    None,
                    grad,
                    pooled_hw,
                    false,
                    cols,
                    d_mid,
                );
                relu_backward(d_mid, mid);
                conv::accumulate_weight_grad(
                    d_mid,
                    block_in,
                    pooled_hw,
                    true,
                    cols,
                    &mut grads[first],
                );
                let d_in = sized(tmp2, len);
                conv::conv(
                    &kernels[first].input_grad,
                    None,
                    d_mid,
                    pooled_hw,
                    false,
                    cols,
                    d_in,
                );
                for ((g, &d), &x) in grad.iter_mut().zip(d_in.iter()).zip(block_in) {
                    if x > 0.0 {
                        *g += d;
                    }
                }
            }
            let full = (shape.h, shape.w);
            let d_pre = sized(pre_pool, shape.cout * shape.h * shape.w);
            pool::backward(grad, &acts.argmax[at], full, d_pre);
            let in_len = shape.input_len();
            let input = match s {
                0 => &self.x[i * in_len..(i + 1) * in_len],
                _ => &self.stages[s - 1].out[1][i * in_len..(i + 1) * in_len],
            };
            let index = layer::conv_index(s);
            conv::accumulate_weight_grad(d_pre, input, full, false, cols, &mut grads[index]);
            if s > 0 {
                let d_input = sized(grad, in_len);
                conv::conv(
                    &kernels[index].input_grad,
                    None,
                    d_pre,
                    full,
                    false,
                    cols,
                    d_input,
                );
            }
        }
    }
}
