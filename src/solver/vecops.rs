//! The L-BFGS vector kernels over f32 fields: dot products (f64 sums), axpy, and the fused forms
//! of the two-loop recursion.
//!
//! Why a module of its own: a plain `acc += a·b` in f64 is one dependent add chain, so it runs at
//! the add latency (about 4 cycles an element) and does not vectorise — the compiler may not
//! reassociate floating-point sums. At 600 k unknowns that made the recursion's passes three
//! times slower than memory bandwidth allows, and half of each iteration's time. Each kernel
//! here keeps `LANES` independent f64 partial sums, which the compiler turns into SIMD adds; the
//! order of summation is fixed (lane by lane, chunk by chunk), so results do not depend on the
//! thread count.

use rayon::prelude::*;

/// Elements per parallel task: large enough that rayon's overhead is small next to the memory
/// traffic, small enough to split a level's field over both cores.
pub const CHUNK: usize = 1 << 15;

/// Independent partial sums per chunk.
const LANES: usize = 8;

/// Σ lanes, in a fixed order.
fn fold_lanes(acc: [f64; LANES]) -> f64 {
    acc.iter().sum()
}

/// Σ over chunks of `part(chunk index)`, summed in chunk order.
fn sum_parts(parts: Vec<f64>) -> f64 {
    parts.iter().sum()
}

/// Σ aᵢbᵢ of one chunk.
fn dot_chunk(a: &[f32], b: &[f32]) -> f64 {
    let mut acc = [0.0f64; LANES];
    let (ah, at) = a.split_at(a.len() / LANES * LANES);
    let (bh, bt) = b.split_at(ah.len());
    for (x, y) in ah.chunks_exact(LANES).zip(bh.chunks_exact(LANES)) {
        for l in 0..LANES {
            acc[l] += x[l] as f64 * y[l] as f64;
        }
    }
    for (l, (x, y)) in at.iter().zip(bt).enumerate() {
        acc[l] += *x as f64 * *y as f64;
    }
    fold_lanes(acc)
}

/// Σ aᵢbᵢ in f64.
pub fn dot(a: &[f32], b: &[f32]) -> f64 {
    debug_assert_eq!(a.len(), b.len());
    sum_parts(a.par_chunks(CHUNK).zip(b.par_chunks(CHUNK)).map(|(x, y)| dot_chunk(x, y)).collect())
}

/// y ← y + αx.
pub fn axpy(alpha: f32, x: &[f32], y: &mut [f32]) {
    y.par_chunks_mut(CHUNK).zip(x.par_chunks(CHUNK)).for_each(|(yc, xc)| yc.iter_mut().zip(xc).for_each(|(p, &q)| *p += alpha * q));
}

/// y ← y + αx, returning Σ y_newᵢ zᵢ: two steps of the two-loop recursion in one pass.
pub fn axpy_dot(alpha: f32, x: &[f32], y: &mut [f32], z: &[f32]) -> f64 {
    sum_parts(
        y.par_chunks_mut(CHUNK)
            .zip(x.par_chunks(CHUNK).zip(z.par_chunks(CHUNK)))
            .map(|(yc, (xc, zc))| {
                yc.iter_mut().zip(xc).for_each(|(p, &q)| *p += alpha * q);
                dot_chunk(yc, zc)
            })
            .collect(),
    )
}

/// y ← γ·d∘y (d = None: γ·y), returning Σ y_newᵢ zᵢ.
pub fn scale_dot(gamma: f32, d: Option<&[f32]>, y: &mut [f32], z: &[f32]) -> f64 {
    sum_parts(
        y.par_chunks_mut(CHUNK)
            .enumerate()
            .zip(z.par_chunks(CHUNK))
            .map(|((c, yc), zc)| {
                match d {
                    Some(d) => yc.iter_mut().zip(&d[c * CHUNK..]).for_each(|(p, &di)| *p *= gamma * di),
                    None => yc.iter_mut().for_each(|p| *p *= gamma),
                }
                dot_chunk(yc, zc)
            })
            .collect(),
    )
}

/// s ← x − x_old, y ← g − g_old, returning (sᵀy, yᵀDy) with D the diagonal `d` (None: I).
pub fn difference_pair(x: &[f32], x_old: &[f32], g: &[f32], g_old: &[f32], d: Option<&[f32]>, s: &mut [f32], y: &mut [f32]) -> (f64, f64) {
    let parts: Vec<(f64, f64)> = s
        .par_chunks_mut(CHUNK)
        .zip(y.par_chunks_mut(CHUNK))
        .enumerate()
        .map(|(c, (sc, yc))| {
            let r = c * CHUNK..c * CHUNK + sc.len();
            sc.iter_mut().zip(&x[r.clone()]).zip(&x_old[r.clone()]).for_each(|((o, &a), &b)| *o = a - b);
            yc.iter_mut().zip(&g[r.clone()]).zip(&g_old[r.clone()]).for_each(|((o, &a), &b)| *o = a - b);
            let sy = dot_chunk(sc, yc);
            let ypy = match d {
                Some(d) => {
                    let d = &d[r];
                    let mut acc = [0.0f64; LANES];
                    let head = yc.len() / LANES * LANES;
                    for (yv, dv) in yc[..head].chunks_exact(LANES).zip(d[..head].chunks_exact(LANES)) {
                        for l in 0..LANES {
                            acc[l] += yv[l] as f64 * yv[l] as f64 * dv[l] as f64;
                        }
                    }
                    for (l, (&yv, &dv)) in yc[head..].iter().zip(&d[head..]).enumerate() {
                        acc[l] += yv as f64 * yv as f64 * dv as f64;
                    }
                    fold_lanes(acc)
                }
                None => dot_chunk(yc, yc),
            };
            (sy, ypy)
        })
        .collect();
    parts.iter().fold((0.0, 0.0), |a, b| (a.0 + b.0, a.1 + b.1))
}

/// o ← x + αd.
pub fn step(x: &[f32], alpha: f32, d: &[f32], o: &mut [f32]) {
    o.par_chunks_mut(CHUNK).zip(x.par_chunks(CHUNK).zip(d.par_chunks(CHUNK))).for_each(|(oc, (xc, dc))| {
        oc.iter_mut().zip(xc).zip(dc).for_each(|((o, &xi), &di)| *o = xi + alpha * di);
    });
}

/// max |aᵢ| (NaN-free input assumed; a NaN is not propagated).
pub fn max_abs(a: &[f32]) -> f32 {
    a.par_chunks(CHUNK)
        .map(|c| {
            let mut m = [0.0f32; LANES];
            let head = c.len() / LANES * LANES;
            for v in c[..head].chunks_exact(LANES) {
                for l in 0..LANES {
                    m[l] = m[l].max(v[l].abs());
                }
            }
            c[head..].iter().chain(&m).fold(0.0f32, |a, &b| a.max(b.abs()))
        })
        .reduce(|| 0.0, f32::max)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn field(n: usize, seed: u32) -> Vec<f32> {
        let mut s = seed;
        (0..n)
            .map(|_| {
                s = s.wrapping_mul(1664525).wrapping_add(1013904223);
                (s >> 8) as f32 / (1u32 << 24) as f32 - 0.5
            })
            .collect()
    }

    fn naive_dot(a: &[f32], b: &[f32]) -> f64 {
        a.iter().zip(b).map(|(&x, &y)| x as f64 * y as f64).sum()
    }

    #[test]
    fn kernels_agree_with_the_plain_loops() {
        // Lengths around the chunk and lane boundaries.
        for n in [1, 7, 8, 9, CHUNK - 1, CHUNK + 5, 3 * CHUNK + 13] {
            let (a, b, c, d) = (field(n, 1), field(n, 2), field(n, 3), field(n, 4));
            let tol = 1e-12 * n as f64;
            assert!((dot(&a, &b) - naive_dot(&a, &b)).abs() < tol, "dot n={n}");

            let mut y = b.clone();
            let got = axpy_dot(0.3, &a, &mut y, &c);
            let want: Vec<f32> = b.iter().zip(&a).map(|(&q, &p)| q + 0.3 * p).collect();
            assert_eq!(y, want, "axpy_dot update n={n}");
            assert!((got - naive_dot(&want, &c)).abs() < tol, "axpy_dot sum n={n}");

            let mut y = b.clone();
            let got = scale_dot(1.7, Some(&d), &mut y, &c);
            let want: Vec<f32> = b.iter().zip(&d).map(|(&q, &di)| q * (1.7 * di)).collect();
            assert_eq!(y, want, "scale_dot update n={n}");
            assert!((got - naive_dot(&want, &c)).abs() < tol, "scale_dot sum n={n}");

            let (mut s, mut yy) = (vec![0.0; n], vec![0.0; n]);
            let (sy, ypy) = difference_pair(&a, &b, &c, &d, Some(&a), &mut s, &mut yy);
            let s_want: Vec<f32> = a.iter().zip(&b).map(|(&p, &q)| p - q).collect();
            let y_want: Vec<f32> = c.iter().zip(&d).map(|(&p, &q)| p - q).collect();
            assert_eq!((&s, &yy), (&s_want, &y_want), "difference_pair n={n}");
            let ypy_want: f64 = y_want.iter().zip(&a).map(|(&y, &p)| y as f64 * y as f64 * p as f64).sum();
            assert!((sy - naive_dot(&s_want, &y_want)).abs() < tol && (ypy - ypy_want).abs() < tol, "difference_pair sums n={n}");

            let m = a.iter().fold(0.0f32, |m, &v| m.max(v.abs()));
            assert_eq!(max_abs(&a), m, "max_abs n={n}");
        }
    }
}
