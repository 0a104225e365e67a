//! Max-pool 3x3 / stride 2 / pad 1 over `[H, W, C]` (NHWC) samples, keeping each output's
//! argmax for the backward pass. Padding never wins (PyTorch's -inf padding; candle's graph
//! repeats the edge, which gives the same maxima). Ties between equal inputs go to the
//! first in the window (row-major); candle's graph would split the gradient between them,
//! which only matters for exactly equal floats.

/// Output size of one axis: `(n - 1) / 2 + 1`.
pub(super) fn pooled_len(n: usize) -> usize {
    (n - 1) / 2 + 1
}

/// The window of output `o` along an axis of length `n`: inputs `2o - 1 ..= 2o + 1` inside.
fn window(o: usize, n: usize) -> std::ops::Range<usize> {
    (2 * o).saturating_sub(1)..(2 * o + 2).min(n)
}

/// `out [oh, ow, c]` = the window maxima of `x [h, w, c]`; `argmax` the pixel (`y * w + x`)
/// each came from.
pub(super) fn forward(x: &[f32], (h, w): (usize, usize), out: &mut [f32], argmax: &mut [u32]) {
    let (oh, ow) = (pooled_len(h), pooled_len(w));
    let c = x.len() / (h * w);
    assert_eq!(out.len(), oh * ow * c, "pool output size");
    assert_eq!(argmax.len(), out.len(), "argmax size");
    for oy in 0..oh {
        for ox in 0..ow {
            let o = (oy * ow + ox) * c;
            let (dst, idx) = (&mut out[o..o + c], &mut argmax[o..o + c]);
            let mut pixels = window(oy, h).flat_map(|y| window(ox, w).map(move |xx| y * w + xx));
            let first = pixels.next().expect("every window holds a pixel");
            dst.copy_from_slice(&x[first * c..(first + 1) * c]);
            idx.fill(first as u32);
            for pixel in pixels {
                // Bit masks, not selects: the build targets baseline x86-64 (SSE2, no blend),
                // where a select became a branch per lane; masks vectorise along channels.
                let src = &x[pixel * c..(pixel + 1) * c];
                let pixel = pixel as u32;
                for ((d, i), &v) in dst.iter_mut().zip(idx.iter_mut()).zip(src) {
                    let mask = 0u32.wrapping_sub(u32::from(v > *d));
                    *d = f32::from_bits((d.to_bits() & !mask) | (v.to_bits() & mask));
                    *i = (*i & !mask) | (pixel & mask);
                }
            }
        }
    }
}

/// `dx [h, w, c]` (overwritten) = each output's gradient `dy` added onto its argmax.
pub(super) fn backward(dy: &[f32], argmax: &[u32], (h, w): (usize, usize), dx: &mut [f32]) {
    let c = dx.len() / (h * w);
    dx.fill(0.0);
    for (o, (&g, &pixel)) in dy.iter().zip(argmax).enumerate() {
        dx[pixel as usize * c + o % c] += g;
    }
}
