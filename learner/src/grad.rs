//! Global grad-norm clipping (PyTorch's `clip_grad_norm_`, which candle lacks).

use candle_core::Var;
use candle_core::backprop::GradStore;

use crate::error::LearnerError;

/// Scales the gradients of `vars` so their joint L2 norm is at most `max_norm`; returns the
/// norm before clipping. As PyTorch: `coef = max_norm / (norm + 1e-6)`, applied when < 1.
/// Squares are summed per var in name order, then in f64 on the host (a fixed order, so
/// the result is reproducible bit for bit).
pub fn clip_grad_norm(
    vars: &[(String, Var)],
    grads: &mut GradStore,
    max_norm: f64,
) -> Result<f64, LearnerError> {
    let mut total = 0f64;
    for (_, var) in vars {
        if let Some(g) = grads.get(var.as_tensor()) {
            total += g.sqr()?.sum_all()?.to_scalar::<f32>()? as f64;
        }
    }
    let norm = total.sqrt();
    let coef = max_norm / (norm + 1e-6);
    if coef < 1.0 {
        for (_, var) in vars {
            if let Some(g) = grads.remove(var.as_tensor()) {
                grads.insert(var.as_tensor(), (g * coef)?);
            }
        }
    }
    Ok(norm)
}
