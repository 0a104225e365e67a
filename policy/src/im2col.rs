//! im2col for 3x3 / stride 1 / zero-pad 1 convolutions on CPU, as a custom op with a
//! hand-written backward (col2im). Built from candle's narrow/stack instead, the backward
//! pass allocated and added 18 full-size padded tensors per convolution.

use candle_core::{CpuStorage, CustomOp1, Layout, Result, Shape, Tensor};

/// `[B, C, H, W]` -> `[B, C * 9, H * W]`: row `c * 9 + ky * 3 + kx`, column `y * W + x` holds
/// `x[b, c, y + ky - 1, x + kx - 1]` (0 outside the image).
struct Im2Col;

/// The adjoint of [`Im2Col`]: `[B, C * 9, H * W]` -> `[B, C, H, W]`, summing every column
/// entry back onto the input pixel it was copied from.
struct Col2Im {
    dims: (usize, usize, usize, usize),
}

/// For kernel offset `k` (0..3) along an axis of length `n`: the output positions whose
/// input `pos + k - 1` is inside, as (first output, first input, count).
fn span(k: usize, n: usize) -> (usize, usize, usize) {
    match k {
        0 => (1, 0, n.saturating_sub(1)),
        1 => (0, 0, n),
        _ => (0, 1, n.saturating_sub(1)),
    }
}

fn contiguous<'a>(storage: &'a CpuStorage, layout: &Layout, op: &str) -> Result<&'a [f32]> {
    let CpuStorage::F32(data) = storage else {
        candle_core::bail!("{op}: only f32 is supported")
    };
    let Some((start, end)) = layout.contiguous_offsets() else {
        candle_core::bail!("{op}: input must be contiguous")
    };
    Ok(&data[start..end])
}

impl CustomOp1 for Im2Col {
    fn name(&self) -> &'static str {
        "im2col-3x3"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        let x = contiguous(storage, layout, "im2col")?;
        let (b, c, h, w) = layout.shape().dims4()?;
        let hw = h * w;
        let mut out = vec![0f32; b * c * 9 * hw];
        for plane in 0..b * c {
            let src = &x[plane * hw..(plane + 1) * hw];
            for ky in 0..3 {
                let (oy, iy, ny) = span(ky, h);
                for kx in 0..3 {
                    let (ox, ix, nx) = span(kx, w);
                    let row = (plane * 9 + ky * 3 + kx) * hw;
                    for r in 0..ny {
                        let d = row + (oy + r) * w + ox;
                        let s = (iy + r) * w + ix;
                        out[d..d + nx].copy_from_slice(&src[s..s + nx]);
                    }
                }
            }
        }
        Ok((CpuStorage::F32(out), Shape::from((b, c * 9, hw))))
    }

    fn bwd(&self, arg: &Tensor, _res: &Tensor, grad_res: &Tensor) -> Result<Option<Tensor>> {
        let dims = arg.dims4()?;
        Ok(Some(
            grad_res.contiguous()?.apply_op1_no_bwd(&Col2Im { dims })?,
        ))
    }
}

impl CustomOp1 for Col2Im {
    fn name(&self) -> &'static str {
        "col2im-3x3"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        let g = contiguous(storage, layout, "col2im")?;
        let (b, c, h, w) = self.dims;
        let hw = h * w;
        let mut out = vec![0f32; b * c * hw];
        for plane in 0..b * c {
            let dst = &mut out[plane * hw..(plane + 1) * hw];
            for ky in 0..3 {
                let (oy, iy, ny) = span(ky, h);
                for kx in 0..3 {
                    let (ox, ix, nx) = span(kx, w);
                    let row = (plane * 9 + ky * 3 + kx) * hw;
                    for r in 0..ny {
                        let s = row + (oy + r) * w + ox;
                        let d = (iy + r) * w + ix;
                        for (o, &v) in dst[d..d + nx].iter_mut().zip(&g[s..s + nx]) {
                            *o += v;
                        }
                    }
                }
            }
        }
        Ok((CpuStorage::F32(out), Shape::from((b, c, h, w))))
    }
}

/// im2col of a `[B, C, H, W]` CPU f32 tensor (differentiable).
pub fn im2col_3x3(x: &Tensor) -> Result<Tensor> {
    x.contiguous()?.apply_op1(Im2Col)
}
