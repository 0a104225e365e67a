//! The 3x3 / stride 1 / zero-pad 1 convolutions of one `[C, H, W]` sample on host slices:
//! im2col ([`crate::im2col::im2col_3x3_into`]) into a scratch buffer, then one `gemm` product
//! ([`crate::dense::matmul`]). The input gradient is itself such a convolution: the output
//! gradient convolved with the kernel flipped in space and transposed in channels
//! ([`flipped`]), so it needs no col2im scatter.

use crate::dense::{Dense, Mat, matmul};
use crate::im2col::im2col_3x3_into;

/// A conv layer's weight as [`Dense`] holds it: `[Cout, Cin * 9]`, PyTorch's
/// `[Cout, Cin, 3, 3]` flattened.
fn inputs_of(weight: &[f32], outputs: usize) -> usize {
    weight.len() / (outputs * 9)
}

/// The columns of `x` (`[cin, h, w]`, `max(x, 0)` with `relu`) in `cols`, resized to fit.
fn columns<'a>(x: &[f32], h: usize, w: usize, relu: bool, cols: &'a mut Vec<f32>) -> &'a [f32] {
    let cin = x.len() / (h * w);
    let len = cin * 9 * h * w;
    if cols.len() < len {
        cols.resize(len, 0.0);
    }
    im2col_3x3_into(x, cin, h, w, relu, &mut cols[..len]);
    &cols[..len]
}

/// `out [cout, h * w]` = the convolution of `x [cin, h, w]` (of `max(x, 0)` with `relu`) by
/// `weight [cout, cin * 9]`, plus `bias` when given (else overwritten).
pub(super) fn conv(
    weight: &[f32],
    bias: Option<&[f32]>,
    x: &[f32],
    (h, w): (usize, usize),
    relu: bool,
    cols: &mut Vec<f32>,
    out: &mut [f32],
) {
    let hw = h * w;
    let cout = out.len() / hw;
    let cin = inputs_of(weight, cout);
    assert_eq!(x.len(), cin * hw, "conv input of {cin}x{h}x{w}");
    let cols = columns(x, h, w, relu, cols);
    if let Some(bias) = bias {
        for (row, &b) in out.chunks_exact_mut(hw).zip(bias) {
            row.fill(b);
        }
    }
    matmul(
        out,
        Mat::row_major(weight, cout, cin * 9),
        Mat::row_major(cols, cin * 9, hw),
        bias.is_some(),
    );
}

/// Adds this sample's share to `grad`: `dW += dy cols(x)^T`, `db += dy summed over pixels`,
/// for the layer that computed `dy`'s output from `x` (`max(x, 0)` with `relu`).
pub(super) fn accumulate_weight_grad(
    dy: &[f32],
    x: &[f32],
    (h, w): (usize, usize),
    relu: bool,
    cols: &mut Vec<f32>,
    grad: &mut Dense,
) {
    let hw = h * w;
    let cout = dy.len() / hw;
    let cin = x.len() / hw;
    let cols = columns(x, h, w, relu, cols);
    matmul(
        &mut grad.weight,
        Mat::row_major(dy, cout, hw),
        Mat::row_major(cols, cin * 9, hw).t(),
        true,
    );
    for (g, row) in grad.bias.iter_mut().zip(dy.chunks_exact(hw)) {
        *g += row.iter().sum::<f32>();
    }
}

/// The kernel of the input gradient: `[Cin, Cout * 9]` with
/// `flipped[ci][co][ky][kx] = weight[co][ci][2 - ky][2 - kx]`. Convolving `dL/dy` by it
/// (zero padding, as `dy` is 0 outside the image) gives `dL/dx`.
pub(super) fn flipped(layer: &Dense) -> Vec<f32> {
    let cout = layer.outputs();
    let cin = inputs_of(&layer.weight, cout);
    let mut out = vec![0f32; layer.weight.len()];
    for co in 0..cout {
        for ci in 0..cin {
            for k in 0..9 {
                out[(ci * cout + co) * 9 + 8 - k] = layer.weight[(co * cin + ci) * 9 + k];
            }
        }
    }
    out
}
