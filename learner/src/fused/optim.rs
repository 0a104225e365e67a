//! Gradient-norm clipping and the Adam step on host buffers, as [`crate::grad::clip_grad_norm`]
//! and [`crate::adam::Adam::step`] compute them; the fused MLPs and the fused IMPALA network
//! both keep their parameters, gradients and moments as [`Dense`] layers.

use headstart_policy::dense::Dense;

use crate::adam::{BETA1, BETA2};

/// The L2 norm of all gradients (squares summed in f64, a little more exact than candle's
/// f32 sums); scaled down to `max_norm` when above. Returns the norm before clipping.
pub(crate) fn clip_grad_norm(grads: &mut [Dense], max_norm: f64) -> f64 {
    let total: f64 = grads
        .iter()
        .flat_map(|d| [&d.weight, &d.bias])
        .flat_map(|g| g.iter())
        .map(|&x| f64::from(x) * f64::from(x))
        .sum();
    let norm = total.sqrt();
    let coef = max_norm / (norm + 1e-6);
    if coef < 1.0 {
        let coef = coef as f32;
        for g in grads.iter_mut().flat_map(|d| [&mut d.weight, &mut d.bias]) {
            g.iter_mut().for_each(|x| *x *= coef);
        }
    }
    norm
}

/// Adam's state beside the parameters: moments shaped as the layers, the step count.
pub(crate) struct AdamMoments<'a> {
    pub(crate) first: &'a mut [Dense],
    pub(crate) second: &'a mut [Dense],
    pub(crate) lr: f64,
    pub(crate) eps: f64,
    /// Steps taken before this one (the `t` of the bias corrections is one more).
    pub(crate) step: &'a mut u64,
}

/// One Adam step on every parameter, the same f32 arithmetic as [`crate::adam::Adam::step`]
/// (candle's scalar ops cast their f64 constants to f32 first, as here).
pub(crate) fn adam_step(params: &mut [Dense], grads: &[Dense], adam: AdamMoments) {
    *adam.step += 1;
    let t = *adam.step as i32;
    let step_size = (adam.lr / (1.0 - BETA1.powi(t))) as f32;
    let inv_bias2_sqrt = (1.0 / (1.0 - BETA2.powi(t)).sqrt()) as f32;
    let (b1, one_minus_b1) = (BETA1 as f32, (1.0 - BETA1) as f32);
    let (b2, one_minus_b2) = (BETA2 as f32, (1.0 - BETA2) as f32);
    let eps = adam.eps as f32;
    let layers = params
        .iter_mut()
        .zip(grads)
        .zip(adam.first.iter_mut())
        .zip(adam.second.iter_mut());
    for (((p, g), m), v) in layers {
        for (p, g, m, v) in [
            (&mut p.weight, &g.weight, &mut m.weight, &mut v.weight),
            (&mut p.bias, &g.bias, &mut m.bias, &mut v.bias),
        ] {
            for (((p, &g), m), v) in p.iter_mut().zip(g).zip(m.iter_mut()).zip(v.iter_mut()) {
                *m = *m * b1 + g * one_minus_b1;
                *v = *v * b2 + (g * g) * one_minus_b2;
                let denom = v.sqrt() * inv_bias2_sqrt + eps;
                *p -= (*m / denom) * step_size;
            }
        }
    }
}
