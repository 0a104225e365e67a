//! Max-pool 3x3 / stride 2 / pad 1 over `[C, H, W]` planes, keeping each output's argmax for
//! the backward pass. Padding never wins (PyTorch's -inf padding; candle's graph repeats the
//! edge, which gives the same maxima). Ties between equal inputs go to the first in the
//! window (row-major); candle's graph would split the gradient between them, which only
//! matters for exactly equal floats.

/// Output size of one axis: `(n - 1) / 2 + 1`.
pub(super) fn pooled_len(n: usize) -> usize {
    (n - 1) / 2 + 1
}

/// The window of output `o` along an axis of length `n`: inputs `2o - 1 ..= 2o + 1` inside.
fn window(o: usize, n: usize) -> std::ops::Range<usize> {
    (2 * o).saturating_sub(1)..(2 * o + 2).min(n)
}

/// `out [planes, oh, ow]` = the window maxima of `x [planes, h, w]`; `argmax` the index
/// (`y * w + x`, within its plane) each came from.
pub(super) fn forward(x: &[f32], (h, w): (usize, usize), out: &mut [f32], argmax: &mut [u32]) {
    let (oh, ow) = (pooled_len(h), pooled_len(w));
    let planes = x.len() / (h * w);
    assert_eq!(out.len(), planes * oh * ow, "pool output size");
    assert_eq!(argmax.len(), out.len(), "argmax size");
    for ((src, dst), idx) in x
        .chunks_exact(h * w)
        .zip(out.chunks_exact_mut(oh * ow))
        .zip(argmax.chunks_exact_mut(oh * ow))
    {
        for oy in 0..oh {
            for ox in 0..ow {
                let (mut best, mut at) = (f32::NEG_INFINITY, 0);
                for y in window(oy, h) {
                    for xx in window(ox, w) {
                        let v = src[y * w + xx];
                        if v > best {
                            (best, at) = (v, y * w + xx);
                        }
                    }
                }
                dst[oy * ow + ox] = best;
                idx[oy * ow + ox] = at as u32;
            }
        }
    }
}

/// `dx [planes, h, w]` (overwritten) = each output's gradient `dy` added onto its argmax.
pub(super) fn backward(dy: &[f32], argmax: &[u32], (h, w): (usize, usize), dx: &mut [f32]) {
    let out_len = pooled_len(h) * pooled_len(w);
    dx.fill(0.0);
    for ((dst, g), idx) in dx
        .chunks_exact_mut(h * w)
        .zip(dy.chunks_exact(out_len))
        .zip(argmax.chunks_exact(out_len))
    {
        for (&g, &i) in g.iter().zip(idx) {
            dst[i as usize] += g;
        }
    }
}
