//! Seeded parameter initialisers (candle's own CPU RNG cannot be seeded, so every random
//! number comes from the caller's `Pcg64`).

use rand::Rng;
use rand_distr::StandardNormal;
use rand_pcg::Pcg64;

use crate::spec::Init;

/// Host values for one parameter of `shape` drawn with `init`.
pub fn init_values(shape: &[usize], init: Init, rng: &mut Pcg64) -> Vec<f32> {
    let n: usize = shape.iter().product();
    match init {
        Init::Zeros => vec![0.0; n],
        Init::TorchDefault { fan_in } => {
            // kaiming_uniform_(a = sqrt(5)) gives bound = gain * sqrt(3 / fan_in) with
            // gain = sqrt(2 / (1 + 5)), i.e. bound = 1 / sqrt(fan_in).
            let bound = 1.0 / (fan_in as f64).sqrt();
            (0..n)
                .map(|_| rng.random_range(-bound..bound) as f32)
                .collect()
        }
        Init::Orthogonal { gain } => {
            let rows = shape[0];
            let cols = n / rows.max(1);
            orthogonal(rows, cols, gain, rng)
        }
    }
}

/// A `rows x cols` matrix (row-major) with orthonormal rows or columns (whichever are fewer),
/// times `gain`, as `torch.nn.init.orthogonal_`: QR of a standard normal matrix, with the
/// signs fixed so that R has a positive diagonal (modified Gram-Schmidt gives that directly).
pub fn orthogonal(rows: usize, cols: usize, gain: f64, rng: &mut Pcg64) -> Vec<f32> {
    // Orthonormalise the `short` vectors of length `long` (the columns of the tall
    // orientation), each stored contiguously: vecs[j * long + i] = tall[i][j].
    let (long, short) = if rows >= cols {
        (rows, cols)
    } else {
        (cols, rows)
    };
    let mut vecs = vec![0f64; long * short];
    // Draws fill the tall matrix in row-major order.
    for i in 0..long {
        for j in 0..short {
            vecs[j * long + i] = rng.sample(StandardNormal);
        }
    }
    for j in 0..short {
        let (done, rest) = vecs.split_at_mut(j * long);
        let v = &mut rest[..long];
        for k in 0..j {
            let u = &done[k * long..(k + 1) * long];
            let dot: f64 = u.iter().zip(v.iter()).map(|(a, b)| a * b).sum();
            for (x, &y) in v.iter_mut().zip(u) {
                *x -= dot * y;
            }
        }
        let norm = v.iter().map(|x| x * x).sum::<f64>().sqrt();
        for x in v.iter_mut() {
            *x /= norm;
        }
    }
    let mut out = vec![0f32; rows * cols];
    for r in 0..rows {
        for c in 0..cols {
            // Tall orientation is the matrix itself when rows >= cols, its transpose otherwise.
            let v = if rows >= cols {
                vecs[c * long + r]
            } else {
                vecs[r * long + c]
            };
            out[r * cols + c] = (gain * v) as f32;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn gram(m: &[f32], rows: usize, cols: usize, by_rows: bool) -> Vec<f64> {
        let k = if by_rows { rows } else { cols };
        let mut g = vec![0f64; k * k];
        for a in 0..k {
            for b in 0..k {
                g[a * k + b] = if by_rows {
                    (0..cols)
                        .map(|c| m[a * cols + c] as f64 * m[b * cols + c] as f64)
                        .sum()
                } else {
                    (0..rows)
                        .map(|r| m[r * cols + a] as f64 * m[r * cols + b] as f64)
                        .sum()
                };
            }
        }
        g
    }

    #[test]
    fn orthogonal_is_orthonormal_times_gain_in_both_orientations() {
        let mut rng = Pcg64::seed_from_u64(3);
        for (rows, cols, by_rows) in [(64, 147, true), (147, 64, false), (7, 64, true)] {
            let gain = 2f64.sqrt();
            let m = orthogonal(rows, cols, gain, &mut rng);
            let k = if by_rows { rows } else { cols };
            let g = gram(&m, rows, cols, by_rows);
            for a in 0..k {
                for b in 0..k {
                    let want = if a == b { gain * gain } else { 0.0 };
                    assert!(
                        (g[a * k + b] - want).abs() < 1e-4,
                        "{rows}x{cols} G[{a},{b}]={}",
                        g[a * k + b]
                    );
                }
            }
        }
    }

    #[test]
    fn same_seed_same_values_different_seed_different_values() {
        let a = orthogonal(8, 5, 1.0, &mut Pcg64::seed_from_u64(1));
        let b = orthogonal(8, 5, 1.0, &mut Pcg64::seed_from_u64(1));
        let c = orthogonal(8, 5, 1.0, &mut Pcg64::seed_from_u64(2));
        assert_eq!(a, b);
        assert_ne!(a, c);
    }

    #[test]
    fn torch_default_respects_its_bound() {
        let v = init_values(
            &[16, 3, 3, 3],
            Init::TorchDefault { fan_in: 27 },
            &mut Pcg64::seed_from_u64(0),
        );
        let bound = 1.0 / 27f32.sqrt();
        assert!(v.iter().all(|x| x.abs() <= bound));
        assert!(
            v.iter().any(|x| x.abs() > bound * 0.9),
            "values should spread up to the bound"
        );
    }
}
