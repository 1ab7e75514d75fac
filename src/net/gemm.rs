//! Dense matrix products through the `gemm` crate, behind a safe, row-major interface.

use gemm::Parallelism;

/// Below this many multiply-adds a product runs on the calling thread: splitting it costs more
/// than it saves, and the batch loops above are already parallel.
const PARALLEL_WORK: usize = 1 << 21;

/// C = op(A)·op(B) (or C += … when `accumulate`), all row-major: C is m×n, op(A) m×k and
/// op(B) k×n, where op transposes an operand stored as k×m (`ta`) or n×k (`tb`).
#[allow(clippy::too_many_arguments)]
pub fn matmul(c: &mut [f32], a: &[f32], b: &[f32], m: usize, n: usize, k: usize, ta: bool, tb: bool, accumulate: bool) {
    assert_eq!(c.len(), m * n, "C is not m×n");
    assert_eq!(a.len(), m * k, "A is not m×k");
    assert_eq!(b.len(), k * n, "B is not k×n");
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        if !accumulate {
            c.fill(0.0);
        }
        return;
    }
    // (row stride, column stride) of each operand as stored.
    let (a_rs, a_cs) = if ta { (1, m as isize) } else { (k as isize, 1) };
    let (b_rs, b_cs) = if tb { (1, k as isize) } else { (n as isize, 1) };
    let par = if m * n * k >= PARALLEL_WORK { Parallelism::Rayon(rayon::current_num_threads()) } else { Parallelism::None };
    // SAFETY: the lengths were checked above against m, n and k, and the strides address only
    // elements inside each slice; `c` is borrowed mutably, so it cannot alias `a` or `b`.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            c.as_mut_ptr(),
            1,
            n as isize,
            accumulate,
            a.as_ptr(),
            a_cs,
            a_rs,
            b.as_ptr(),
            b_cs,
            b_rs,
            1.0,
            1.0,
            false,
            false,
            false,
            par,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn naive(a: &[f32], b: &[f32], m: usize, n: usize, k: usize, ta: bool, tb: bool) -> Vec<f32> {
        let mut c = vec![0.0f32; m * n];
        for i in 0..m {
            for j in 0..n {
                let mut s = 0.0f64;
                for p in 0..k {
                    let x = if ta { a[p * m + i] } else { a[i * k + p] };
                    let y = if tb { b[j * k + p] } else { b[p * n + j] };
                    s += x as f64 * y as f64;
                }
                c[i * n + j] = s as f32;
            }
        }
        c
    }

    #[test]
    fn matches_the_naive_product_in_every_transpose_case() {
        let mut rng = data_synth::rng::Rng::new(3);
        for &(m, n, k) in &[(3, 5, 7), (17, 130, 33), (64, 300, 200)] {
            let a: Vec<f32> = (0..m * k).map(|_| rng.uniform_in(-1.0, 1.0) as f32).collect();
            let b: Vec<f32> = (0..k * n).map(|_| rng.uniform_in(-1.0, 1.0) as f32).collect();
            for &(ta, tb) in &[(false, false), (true, false), (false, true), (true, true)] {
                let want = naive(&a, &b, m, n, k, ta, tb);
                let mut c = vec![1.0f32; m * n];
                matmul(&mut c, &a, &b, m, n, k, ta, tb, true);
                for (x, y) in c.iter().zip(&want) {
                    assert!((x - 1.0 - y).abs() < 1e-4 * (1.0 + y.abs()), "{m}x{n}x{k} {ta} {tb}: {x} vs {y}+1");
                }
                matmul(&mut c, &a, &b, m, n, k, ta, tb, false);
                for (x, y) in c.iter().zip(&want) {
                    assert!((x - y).abs() < 1e-4 * (1.0 + y.abs()));
                }
            }
        }
    }
}
