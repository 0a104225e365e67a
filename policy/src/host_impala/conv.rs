//! The 3x3 / stride 1 / zero-pad 1 convolutions of one `[H, W, C]` (NHWC) sample on host
//! slices: im2col into a scratch buffer (`[H W, 9 Cin]`, a row per pixel, its 9 neighbours'
//! channels side by side), then one `gemm` product ([`crate::dense::matmul`]) with the
//! kernel in the matching `[Cout, (ky, kx, Cin)]` order ([`Kernels`]). The input gradient is
//! itself such a convolution: the output gradient by the kernel flipped in space and
//! transposed in channels, so it needs no col2im scatter.

use crate::dense::{Dense, Mat, matmul};

/// `cols [h * w, 9 * c]` of `x [h, w, c]` (of `max(x, 0)` with `relu`): row `y * w + x`,
/// columns `(ky * 3 + kx) * c ..` hold pixel `(y + ky - 1, x + kx - 1)` (0 outside). For
/// one `ky` the three pixels `x - 1 ..= x + 1` are side by side in `x` too: one copy each.
fn im2col(x: &[f32], (h, w): (usize, usize), relu: bool, cols: &mut [f32]) {
    let c = x.len() / (h * w);
    for (pixel, row) in cols.chunks_exact_mut(9 * c).enumerate() {
        let (y, xx) = (pixel / w, pixel % w);
        let (lo, hi) = (xx.saturating_sub(1), (xx + 2).min(w));
        // Where the first copied pixel lands in a 3-pixel segment (after a left pad).
        let at = (lo + 1 - xx) * c;
        let len = (hi - lo) * c;
        for (ky, seg) in row.chunks_exact_mut(3 * c).enumerate() {
            let sy = (y + ky).wrapping_sub(1);
            if sy >= h {
                seg.fill(0.0);
                continue;
            }
            let src = &x[(sy * w + lo) * c..][..len];
            seg[..at].fill(0.0);
            seg[at + len..].fill(0.0);
            let dst = &mut seg[at..at + len];
            if relu {
                for (d, &v) in dst.iter_mut().zip(src) {
                    *d = v.max(0.0);
                }
            } else {
                dst.copy_from_slice(src);
            }
        }
    }
}

/// The columns of `x` in `cols`, resized to fit.
fn columns<'a>(x: &[f32], hw: (usize, usize), relu: bool, cols: &'a mut Vec<f32>) -> &'a [f32] {
    let len = 9 * x.len();
    if cols.len() < len {
        cols.resize(len, 0.0);
    }
    im2col(x, hw, relu, &mut cols[..len]);
    &cols[..len]
}

/// Every conv layer's kernels in the order the products need, from PyTorch's
/// `[Cout, Cin, 3, 3]` (as [`Dense`] holds it: `[Cout, Cin * 9]`).
pub(super) struct Kernels {
    /// `[Cout, 9 * Cin]`, columns `(ky * 3 + kx) * Cin + ci`: the forward kernel.
    pub(super) forward: Vec<f32>,
    /// `[Cin, 9 * Cout]`, `[ci][(ky, kx)][co] = W[co][ci][2 - ky][2 - kx]`: the kernel of
    /// the input gradient (convolving dL/dy, 0 outside the image, by it gives dL/dx).
    pub(super) input_grad: Vec<f32>,
}

impl Kernels {
    pub(super) fn new(layer: &Dense) -> Self {
        let cout = layer.outputs();
        let cin = layer.weight.len() / (cout * 9);
        let mut forward = vec![0f32; layer.weight.len()];
        let mut input_grad = vec![0f32; layer.weight.len()];
        for co in 0..cout {
            for ci in 0..cin {
                for k in 0..9 {
                    let w = layer.weight[(co * cin + ci) * 9 + k];
                    forward[(co * 9 + k) * cin + ci] = w;
                    input_grad[(ci * 9 + 8 - k) * cout + co] = w;
                }
            }
        }
        Self {
            forward,
            input_grad,
        }
    }
}

/// Adds a weight gradient in [`Kernels::forward`] order onto one in PyTorch's order.
pub(super) fn add_weight_grad_in_torch_order(hwc: &[f32], cout: usize, torch: &mut [f32]) {
    let cin = hwc.len() / (cout * 9);
    for co in 0..cout {
        for k in 0..9 {
            for ci in 0..cin {
                torch[(co * cin + ci) * 9 + k] += hwc[(co * 9 + k) * cin + ci];
            }
        }
    }
}

/// `out [h * w, cout]` = the convolution of `x [h, w, cin]` (of `max(x, 0)` with `relu`) by
/// `kernel [cout, 9 * cin]`, plus `bias` when given (else overwritten).
pub(super) fn conv(
    kernel: &[f32],
    bias: Option<&[f32]>,
    x: &[f32],
    (h, w): (usize, usize),
    relu: bool,
    cols: &mut Vec<f32>,
    out: &mut [f32],
) {
    let hw = h * w;
    let (cin, cout) = (x.len() / hw, out.len() / hw);
    assert_eq!(kernel.len(), cout * 9 * cin, "a {cout}x{cin}x3x3 kernel");
    let cols = columns(x, (h, w), relu, cols);
    if let Some(bias) = bias {
        for row in out.chunks_exact_mut(cout) {
            row.copy_from_slice(bias);
        }
    }
    matmul(
        out,
        Mat::row_major(cols, hw, 9 * cin),
        Mat::row_major(kernel, cout, 9 * cin).t(),
        bias.is_some(),
    );
}

/// Adds this sample's share to `grad` (weight in [`Kernels::forward`] order):
/// `dW += dy^T cols(x)`, `db += dy summed over pixels`, for the layer that computed `dy`'s
/// output from `x` (`max(x, 0)` with `relu`).
pub(super) fn accumulate_weight_grad(
    dy: &[f32],
    x: &[f32],
    (h, w): (usize, usize),
    relu: bool,
    cols: &mut Vec<f32>,
    grad: &mut Dense,
) {
    let hw = h * w;
    let (cin, cout) = (x.len() / hw, dy.len() / hw);
    let cols = columns(x, (h, w), relu, cols);
    matmul(
        &mut grad.weight,
        Mat::row_major(dy, hw, cout).t(),
        Mat::row_major(cols, hw, 9 * cin),
        true,
    );
    for row in dy.chunks_exact(cout) {
        for (g, &d) in grad.bias.iter_mut().zip(row) {
            *g += d;
        }
    }
}
