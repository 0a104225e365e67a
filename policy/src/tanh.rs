//! A faster tanh for the CPU backend. candle's CPU `tanh` calls libm's scalar `tanhf` per
//! element, which was about 30% of a MiniGrid PPO update (profiled with perf). This op
//! evaluates tanh as an odd rational function p(x)/q(x) of degree 13/6 on x clamped to
//! [-7.9053, 7.9053] (beyond that tanh rounds to +-1 in f32), branch-free so the compiler
//! can vectorise it; its error against f64 tanh is below 5e-7 (tested; a few f32 ulp). The backward pass
//! uses the saved output: d tanh = 1 - y^2. Other devices use candle's own tanh.

use candle_core::{CpuStorage, CustomOp1, Layout, Result, Shape, Tensor};

/// Numerator coefficients (odd powers 1..13) and denominator coefficients (even powers
/// 0..6) of the rational approximation of tanh in f32 (the minimax fit used by Eigen's
/// `ptanh_float`).
const ALPHA: [f32; 7] = [
    4.893_524_6e-3,
    6.372_619_3e-4,
    1.485_722_4e-5,
    5.122_297e-8,
    -8.604_672e-11,
    2.000_188e-13,
    -2.760_768_5e-16,
];
const BETA: [f32; 4] = [4.893_525e-3, 2.268_434_6e-3, 1.185_347_1e-4, 1.198_258_4e-6];
const CLAMP: f32 = 7.905_311;

/// tanh of one value by the rational approximation.
#[inline(always)]
pub fn tanh_f32(x: f32) -> f32 {
    let x = x.clamp(-CLAMP, CLAMP);
    let x2 = x * x;
    let mut p = ALPHA[6];
    for &a in ALPHA[..6].iter().rev() {
        p = p * x2 + a;
    }
    let p = p * x;
    let mut q = BETA[3];
    for &b in BETA[..3].iter().rev() {
        q = q * x2 + b;
    }
    p / q
}

struct FastTanh;

impl CustomOp1 for FastTanh {
    fn name(&self) -> &'static str {
        "fast-tanh"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        let CpuStorage::F32(data) = storage else {
            candle_core::bail!("fast-tanh: only f32 is supported")
        };
        // `tanh` below hands this op contiguous tensors only.
        let Some((start, end)) = layout.contiguous_offsets() else {
            candle_core::bail!("fast-tanh: input must be contiguous")
        };
        let out: Vec<f32> = data[start..end].iter().map(|&x| tanh_f32(x)).collect();
        Ok((CpuStorage::F32(out), layout.shape().clone()))
    }

    fn bwd(&self, _arg: &Tensor, res: &Tensor, grad_res: &Tensor) -> Result<Option<Tensor>> {
        // d/dx tanh(x) = 1 - tanh(x)^2, from the saved output.
        let dy = (1.0 - res.sqr()?)?;
        Ok(Some((grad_res * dy)?))
    }
}

/// tanh: the fast op on CPU f32 tensors, candle's own elsewhere.
pub fn tanh(x: &Tensor) -> Result<Tensor> {
    if x.device().is_cpu() && x.dtype() == candle_core::DType::F32 {
        x.contiguous()?.apply_op1(FastTanh)
    } else {
        x.tanh()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Var};

    #[test]
    fn matches_f64_tanh_to_5e7_everywhere() {
        let mut worst = 0f64;
        let mut x = -20.0f32;
        while x <= 20.0 {
            let err = (tanh_f32(x) as f64 - (x as f64).tanh()).abs();
            worst = worst.max(err);
            x += 1e-4;
        }
        assert!(worst < 5e-7, "max error {worst}");
        assert_eq!(tanh_f32(0.0), 0.0);
        assert_eq!(tanh_f32(100.0), tanh_f32(7.905_311));
    }

    #[test]
    fn gradient_is_one_minus_y_squared() {
        let x =
            Var::from_tensor(&Tensor::new(&[-2f32, -0.5, 0.0, 0.3, 4.0], &Device::Cpu).unwrap())
                .unwrap();
        let y = tanh(x.as_tensor()).unwrap();
        let grads = y.sum_all().unwrap().backward().unwrap();
        let g: Vec<f32> = grads.get(x.as_tensor()).unwrap().to_vec1().unwrap();
        for (gi, xi) in g.iter().zip([-2f64, -0.5, 0.0, 0.3, 4.0]) {
            let want = 1.0 - xi.tanh().powi(2);
            assert!((*gi as f64 - want).abs() < 1e-6, "{gi} vs {want}");
        }
    }
}
