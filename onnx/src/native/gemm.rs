//! The linear layers' matrix products: `y[rows, n] = x[rows, k] W[k, n] + b`, with `W` packed
//! into column panels once, when the model is loaded.
//!
//! Why not a library (measured with `--example native_vs_tract`, one lane, and `perf`): the
//! world model's products are tall and thin (`k` = 32 or 64, `n` = 32 to 288, ~1,000 rows per
//! lane), and `matrixmultiply` (through ndarray) packs both operands on every call and handles
//! C through its general `beta` path: its kernel, its packing and the bias copies before it
//! were ~30 % of a native call, the packing and copies a third of that. Here the weights are
//! packed at load, the rows of `x` are read where they lie, and the bias is added as the tile
//! is stored. Each output is one running sum over `k` in order, then the bias, so the copy
//! compiled for FMA computes what a `k`-ordered FMA kernel does.

/// Columns per panel: two AVX2 vectors.
const NR: usize = 16;
/// Rows per tile: 4 × 2 accumulators of 8 floats, the weights' two vectors and a broadcast
/// take 11 of AVX2's 16 registers (6 rows spilled an accumulator to the stack).
const MR: usize = 4;

/// `a * b + c`, fused into one rounding where the loops are compiled for a CPU with FMA
/// (`FMA`), as two roundings otherwise (a fused multiply-add without the instruction is a
/// library call).
#[inline(always)]
pub(crate) fn madd<const FMA: bool>(a: f32, b: f32, c: f32) -> f32 {
    if FMA { a.mul_add(b, c) } else { a * b + c }
}

/// A `[k, n]` weight matrix as panels of [`NR`] columns, each `[k, NR]` row-major, the last
/// one padded with zeros.
#[derive(Clone, Debug)]
pub(crate) struct Packed {
    panels: Vec<f32>,
    k: usize,
    n: usize,
}

impl Packed {
    /// Packs `w` (`[k, n]`, row-major; `k · n` values are expected, missing ones read as 0).
    pub(crate) fn new(w: &[f32], k: usize, n: usize) -> Self {
        let count = n.div_ceil(NR);
        let mut panels = vec![0.0; count * k * NR];
        for (p, panel) in panels.chunks_exact_mut((k * NR).max(1)).enumerate() {
            for (kk, row) in panel.chunks_exact_mut(NR).enumerate() {
                for (c, v) in row.iter_mut().enumerate() {
                    let col = p * NR + c;
                    if col < n {
                        *v = w.get(kk * n + col).copied().unwrap_or(0.0);
                    }
                }
            }
        }
        Self { panels, k, n }
    }
}

/// `y[rows, n] = x[rows, k] W + bias` for the first `rows` rows; `x`, `y` and `bias` must hold
/// at least `rows · k`, `rows · n` and `n` values (the caller checks).
#[inline(always)]
pub(crate) fn linear<const FMA: bool>(
    w: &Packed,
    bias: &[f32],
    x: &[f32],
    rows: usize,
    y: &mut [f32],
) {
    let (k, n) = (w.k, w.n);
    let (x, y, bias) = (&x[..rows * k], &mut y[..rows * n], &bias[..n]);
    if k == 0 {
        // No inputs: every output is its bias (the weight reader refuses such layers).
        for row in y.chunks_exact_mut(n.max(1)) {
            row.copy_from_slice(bias);
        }
        return;
    }
    let full = rows - rows % MR;
    for (p, panel) in w.panels.chunks_exact(k * NR).enumerate() {
        let c0 = p * NR;
        let width = NR.min(n - c0);
        let b = &bias[c0..c0 + width];
        for r0 in (0..full).step_by(MR) {
            tile::<MR, FMA>(
                panel,
                k,
                &x[r0 * k..(r0 + MR) * k],
                &mut y[r0 * n..],
                n,
                c0,
                b,
            );
        }
        for r in full..rows {
            tile::<1, FMA>(panel, k, &x[r * k..(r + 1) * k], &mut y[r * n..], n, c0, b);
        }
    }
}

/// `R` rows of `x` (`[R, k]`) times one panel, plus `b`, stored at columns `c0..c0 + b.len()`
/// of the `R` rows of `y` (row stride `n`).
#[inline(always)]
fn tile<const R: usize, const FMA: bool>(
    panel: &[f32],
    k: usize,
    x: &[f32],
    y: &mut [f32],
    n: usize,
    c0: usize,
    b: &[f32],
) {
    let mut acc = [[0.0f32; NR]; R];
    let rows: [&[f32]; R] = core::array::from_fn(|r| &x[r * k..(r + 1) * k]);
    for (kk, wk) in panel[..k * NR].chunks_exact(NR).enumerate() {
        let mut wv = [0.0f32; NR];
        wv.copy_from_slice(wk);
        for r in 0..R {
            let a = rows[r][kk];
            for c in 0..NR {
                acc[r][c] = madd::<FMA>(a, wv[c], acc[r][c]);
            }
        }
    }
    if b.len() == NR {
        for r in 0..R {
            let out = &mut y[r * n + c0..r * n + c0 + NR];
            for c in 0..NR {
                out[c] = acc[r][c] + b[c];
            }
        }
    } else {
        // A partial last panel reads the accumulators at run-time offsets: from a copy, so
        // that the loop above keeps them in registers.
        let done = acc;
        for (r, ar) in done.iter().enumerate() {
            let out = &mut y[r * n + c0..r * n + c0 + b.len()];
            for ((o, &v), &bc) in out.iter_mut().zip(ar).zip(b) {
                *o = v + bc;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The same product summed plainly in f64.
    fn reference(w: &[f32], b: &[f32], x: &[f32], rows: usize, k: usize, n: usize) -> Vec<f64> {
        let mut y = vec![0.0; rows * n];
        for r in 0..rows {
            for c in 0..n {
                let mut s = f64::from(b[c]);
                for kk in 0..k {
                    s += f64::from(x[r * k + kk]) * f64::from(w[kk * n + c]);
                }
                y[r * n + c] = s;
            }
        }
        y
    }

    #[test]
    fn products_of_every_edge_shape_match_a_plain_sum() {
        let mut s = 7u32;
        let mut rnd = || {
            s = s.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            (s >> 8) as f32 / 16_777_216.0 - 0.5
        };
        // Rows below, at and past a tile; columns below, at and past a panel (39: the head).
        for (rows, k, n) in [
            (1, 3, 1),
            (5, 32, 16),
            (6, 32, 39),
            (13, 64, 32),
            (20, 32, 288),
        ] {
            let w: Vec<f32> = (0..k * n).map(|_| rnd()).collect();
            let b: Vec<f32> = (0..n).map(|_| rnd()).collect();
            let x: Vec<f32> = (0..rows * k).map(|_| rnd()).collect();
            let want = reference(&w, &b, &x, rows, k, n);
            let packed = Packed::new(&w, k, n);
            let mut plain = vec![f32::NAN; rows * n];
            let mut fused = vec![f32::NAN; rows * n];
            linear::<false>(&packed, &b, &x, rows, &mut plain);
            linear::<true>(&packed, &b, &x, rows, &mut fused);
            for ((&p, &f), &e) in plain.iter().zip(&fused).zip(&want) {
                assert!(
                    (f64::from(p) - e).abs() < 1e-5,
                    "{rows}x{k}x{n}: {p} vs {e}"
                );
                assert!(
                    (f64::from(f) - e).abs() < 1e-5,
                    "{rows}x{k}x{n}: {f} vs {e}"
                );
            }
        }
    }
}
