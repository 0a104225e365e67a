//! Dense layers on plain f32 slices: forward `y = x W^T + b` and its backward, every product
//! one single-threaded call of the `gemm` crate (the kernel candle's CPU matmul uses). The
//! actors' MiniGrid inference ([`crate::host_mlp`]) and the learner's fused training path
//! run on these, without candle's per-op allocations.

use gemm::{Parallelism, gemm};

/// A read-only matrix view: element `(r, c)` sits at `data[r * row_stride + c * col_stride]`.
#[derive(Clone, Copy)]
pub struct Mat<'a> {
    data: &'a [f32],
    rows: usize,
    cols: usize,
    row_stride: usize,
    col_stride: usize,
}

impl<'a> Mat<'a> {
    /// A row-major `rows x cols` matrix.
    pub fn row_major(data: &'a [f32], rows: usize, cols: usize) -> Self {
        assert_eq!(data.len(), rows * cols, "matrix of {rows}x{cols}");
        Self {
            data,
            rows,
            cols,
            row_stride: cols,
            col_stride: 1,
        }
    }

    /// The transpose (no copy: the strides swap).
    pub fn t(self) -> Self {
        Self {
            rows: self.cols,
            cols: self.rows,
            row_stride: self.col_stride,
            col_stride: self.row_stride,
            ..self
        }
    }
}

/// `dst = a b`, or `dst += a b` when `accumulate`; `dst` is row-major `a.rows x b.cols`.
pub fn matmul(dst: &mut [f32], a: Mat, b: Mat, accumulate: bool) {
    assert_eq!(a.cols, b.rows, "inner dimensions");
    assert_eq!(dst.len(), a.rows * b.cols, "destination size");
    if dst.is_empty() {
        return;
    }
    if a.cols == 0 {
        if !accumulate {
            dst.fill(0.0);
        }
        return;
    }
    // SAFETY: `row_major` checked that each view's data holds exactly rows x cols elements at
    // its strides (a transpose addresses the same elements), and `dst` was checked above, so
    // every address gemm forms lies inside the three slices; `dst` does not alias the inputs
    // (it is borrowed mutably while they are borrowed shared).
    unsafe {
        gemm(
            a.rows,
            b.cols,
            a.cols,
            dst.as_mut_ptr(),
            1,
            b.cols as isize,
            accumulate,
            a.data.as_ptr(),
            a.col_stride as isize,
            a.row_stride as isize,
            b.data.as_ptr(),
            b.col_stride as isize,
            b.row_stride as isize,
            // dst = alpha dst + beta (a b); alpha is only read when `accumulate`.
            1.0,
            1.0,
            false,
            false,
            false,
            Parallelism::None,
        )
    }
}

/// This machine's `gemm` throughput, the yardstick for the products above: the GFLOP/s of
/// one `n x n x n` product (best of 5 after a warm-up) on each of `threads` threads (1, or 2
/// on [`crate::host_impala::pair_pool`]) at once, summed.
pub fn square_sgemm_gflops(n: usize, threads: usize) -> f64 {
    let one = || {
        let a: Vec<f32> = (0..n * n).map(|i| (i % 7) as f32 * 0.1).collect();
        let mut c = vec![0f32; n * n];
        let m = Mat::row_major(&a, n, n);
        matmul(&mut c, m, m, false);
        let best = (0..5)
            .map(|_| {
                let t = std::time::Instant::now();
                matmul(&mut c, m, m, false);
                t.elapsed().as_secs_f64()
            })
            .fold(f64::INFINITY, f64::min);
        2.0 * (n * n * n) as f64 / best / 1e9
    };
    match crate::host_impala::pair_pool().filter(|_| threads >= 2) {
        Some(pool) => {
            let (x, y) = pool.install(|| rayon::join(one, one));
            x + y
        }
        None => one(),
    }
}

/// A weight matrix `[outputs, inputs]` (PyTorch's and candle's Linear layout) and a bias
/// `[outputs]`; the same shape holds parameters, gradients and Adam moments.
#[derive(Clone, Debug, PartialEq)]
pub struct Dense {
    pub weight: Vec<f32>,
    pub bias: Vec<f32>,
}

impl Dense {
    /// No values yet (filled tensor by tensor).
    pub fn empty() -> Self {
        Self {
            weight: Vec::new(),
            bias: Vec::new(),
        }
    }

    pub fn zeros(inputs: usize, outputs: usize) -> Self {
        Self {
            weight: vec![0.0; outputs * inputs],
            bias: vec![0.0; outputs],
        }
    }

    pub fn outputs(&self) -> usize {
        self.bias.len()
    }

    pub fn inputs(&self) -> usize {
        self.weight.len() / self.bias.len()
    }

    /// `y[B, out] = x[B, in] W^T + b`: every row of `y` starts as the bias, then the product
    /// is accumulated onto it.
    pub fn forward(&self, x: &[f32], batch: usize, y: &mut [f32]) {
        let (inputs, outputs) = (self.inputs(), self.outputs());
        for row in y.chunks_exact_mut(outputs) {
            row.copy_from_slice(&self.bias);
        }
        let w = Mat::row_major(&self.weight, outputs, inputs);
        matmul(y, Mat::row_major(x, batch, inputs), w.t(), true);
    }

    /// From `dy = dL/dy [B, out]`: `grad.weight = dy^T x`, `grad.bias = sum over rows of dy`
    /// (both overwritten), and `dx = dy W` when asked for (the first layer's input needs none).
    pub fn backward(
        &self,
        x: &[f32],
        dy: &[f32],
        batch: usize,
        grad: &mut Dense,
        dx: Option<&mut [f32]>,
    ) {
        let (inputs, outputs) = (self.inputs(), self.outputs());
        let dy_mat = Mat::row_major(dy, batch, outputs);
        matmul(
            &mut grad.weight,
            dy_mat.t(),
            Mat::row_major(x, batch, inputs),
            false,
        );
        grad.bias.fill(0.0);
        for row in dy.chunks_exact(outputs) {
            for (g, d) in grad.bias.iter_mut().zip(row) {
                *g += d;
            }
        }
        if let Some(dx) = dx {
            matmul(
                dx,
                dy_mat,
                Mat::row_major(&self.weight, outputs, inputs),
                false,
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn naive(a: &[f32], b: &[f32], m: usize, k: usize, n: usize) -> Vec<f32> {
        let mut out = vec![0f32; m * n];
        for i in 0..m {
            for j in 0..n {
                out[i * n + j] = (0..k).map(|p| a[i * k + p] * b[p * n + j]).sum();
            }
        }
        out
    }

    #[test]
    fn matmul_and_transposes_agree_with_the_naive_product() {
        let (m, k, n) = (5, 7, 3);
        let a: Vec<f32> = (0..m * k).map(|i| (i as f32 * 0.37).sin()).collect();
        let b: Vec<f32> = (0..k * n).map(|i| (i as f32 * 0.11).cos()).collect();
        let want = naive(&a, &b, m, k, n);
        let mut got = vec![0f32; m * n];
        matmul(
            &mut got,
            Mat::row_major(&a, m, k),
            Mat::row_major(&b, k, n),
            false,
        );
        for (g, w) in got.iter().zip(&want) {
            assert!((g - w).abs() < 1e-5);
        }
        // b stored transposed ([n, k]) and viewed back through `t()`.
        let bt: Vec<f32> = (0..n * k).map(|i| b[(i % k) * n + i / k]).collect();
        let mut got_t = vec![1f32; m * n];
        matmul(
            &mut got_t,
            Mat::row_major(&a, m, k),
            Mat::row_major(&bt, n, k).t(),
            true,
        );
        for (g, w) in got_t.iter().zip(&want) {
            assert!((g - (w + 1.0)).abs() < 1e-5, "accumulates onto dst");
        }
    }
}
