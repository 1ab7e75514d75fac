//! Dense matrix products through the `gemm` crate, behind a safe, row-major interface.

use gemm::Parallelism;

/// Below this many multiply-adds a product runs on the calling thread: splitting it costs more
/// than it saves, and the batch loops above are already parallel.
const PARALLEL_WORK: usize = 1 << 21;

/// The deepest inner dimension handed to `gemm` in one call, where gemm would block it by the
/// cache. On its general path gemm sums the inner dimension in blocks whose depth it derives
/// from the L1 cache (512 on a 32 KiB 8-way L1d, 1024 on a 48 KiB 12-way one) and adds each
/// block's sum to C, so the blocking sets the rounding: the same network gave other bits, and
/// through the re-match's decisions other flows, on the two. Split here into ⌈K/512⌉ blocks of
/// equal depth (gemm's own balancing at 512), every call is one block on every cache, and a
/// product is the same bits on every x86-64 CPU with FMA.
const DEPTH_BLOCK: usize = 512;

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
    let ((a_rs, a_cs), (b_rs, b_cs)) = strides(m, n, k, ta, tb);
    let par = if m * n * k >= PARALLEL_WORK { Parallelism::Rayon(rayon::current_num_threads()) } else { Parallelism::None };
    let blocks = if blocked_by_cache(m, n, k, a_rs, a_cs, b_rs, b_cs) { k.div_ceil(DEPTH_BLOCK) } else { 1 };
    let depth = k.div_ceil(blocks);
    let mut p0 = 0;
    while p0 < k {
        let kb = depth.min(k - p0);
        // Element (i, p) of op(A) is at i·a_rs + p·a_cs, element (p, j) of op(B) at p·b_rs + j·b_cs.
        let (a_off, b_off) = (p0 as isize * a_cs, p0 as isize * b_rs);
        // SAFETY: the lengths were checked above against m, n and k; the block's operands start
        // at depth p0 < k and their strides address only elements of depth p0..p0 + kb ≤ k, inside
        // each slice; `c` is borrowed mutably, so it cannot alias `a` or `b`.
        unsafe {
            gemm::gemm(
                m,
                n,
                kb,
                c.as_mut_ptr(),
                1,
                n as isize,
                accumulate || p0 > 0,
                a.as_ptr().offset(a_off),
                a_cs,
                a_rs,
                b.as_ptr().offset(b_off),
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
        p0 += kb;
    }
}

/// The (row stride, column stride) of op(A) and of op(B) as `matmul` stores them.
fn strides(m: usize, n: usize, k: usize, ta: bool, tb: bool) -> ((isize, isize), (isize, isize)) {
    let a = if ta { (1, m as isize) } else { (k as isize, 1) };
    let b = if tb { (1, k as isize) } else { (n as isize, 1) };
    (a, b)
}

/// Whether gemm 0.19 (as locked) would block this product's inner dimension by the cache, given
/// C row-major and op(A), op(B) at column strides `a_cs`, `b_cs` and row strides `a_rs`, `b_rs`.
/// This mirrors `gemm::gemm` and `gemm_common::gemm::gemm_basic_generic` in their order: a
/// row-major C is taken as the transposed product; then its small products (at most 16×16
/// outputs with both operands contiguous along the inner dimension), outer products (K ≤ 2) and
/// matrix-vector products have a fixed blocking, and so do products of at most 64×64 outputs;
/// only the rest asks the cache.
fn blocked_by_cache(m: usize, n: usize, k: usize, a_rs: isize, a_cs: isize, b_rs: isize, b_cs: isize) -> bool {
    let (dst_rs, dst_cs) = (n as isize, 1isize);
    let (m, n, dst_cs, dst_rs, lhs_cs, lhs_rs, rhs_cs, rhs_rs) = if dst_cs.abs() < dst_rs.abs() {
        (n, m, dst_rs, dst_cs, b_rs, b_cs, a_rs, a_cs)
    } else {
        (m, n, dst_cs, dst_rs, a_cs, a_rs, b_cs, b_rs)
    };
    let small = lhs_cs == 1 && rhs_rs == 1 && m * n <= 16 * 16;
    let vector = (n <= 1 && lhs_rs == 1 && dst_rs == 1)
        || (n <= 1 && lhs_cs == 1 && rhs_rs == 1)
        || (m <= 1 && rhs_cs == 1 && dst_cs == 1)
        || (m <= 1 && rhs_rs == 1 && lhs_cs == 1);
    k > DEPTH_BLOCK && !small && !vector && (m > 64 || n > 64)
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

    /// The arithmetic the product is meant to do whatever the cache: the inner dimension in
    /// ⌈K/512⌉ blocks of equal depth, each an f32 FMA chain from zero, the blocks' sums added to
    /// C in order.
    #[allow(clippy::too_many_arguments)]
    fn blocked_fma_chain(c0: Option<f32>, a: &[f32], b: &[f32], m: usize, n: usize, k: usize, ta: bool, tb: bool) -> Vec<f32> {
        let depth = k.div_ceil(k.div_ceil(DEPTH_BLOCK));
        let mut c = vec![c0.unwrap_or(0.0); m * n];
        for i in 0..m {
            for j in 0..n {
                let mut p0 = 0;
                while p0 < k {
                    let mut acc = 0.0f32;
                    for p in p0..(p0 + depth).min(k) {
                        let x = if ta { a[p * m + i] } else { a[i * k + p] };
                        let y = if tb { b[j * k + p] } else { b[p * n + j] };
                        acc = x.mul_add(y, acc);
                    }
                    c[i * n + j] = if p0 == 0 && c0.is_none() { acc } else { c[i * n + j] + acc };
                    p0 += depth;
                }
            }
        }
        c
    }

    /// Uniform random A (m×k) and B (k×n), stored for either transpose.
    fn operands(rng: &mut data_synth::rng::Rng, m: usize, n: usize, k: usize) -> (Vec<f32>, Vec<f32>) {
        let a = (0..m * k).map(|_| rng.uniform_in(-1.0, 1.0) as f32).collect();
        let b = (0..k * n).map(|_| rng.uniform_in(-1.0, 1.0) as f32).collect();
        (a, b)
    }

    #[test]
    fn deep_products_are_the_same_bits_whatever_the_cache() {
        // On the general path gemm would sum these depths in one block on a 48 KiB L1d and in
        // two or three on a 32 KiB one; split here, both give the blocked chain's bits.
        let mut rng = data_synth::rng::Rng::new(5);
        for &(m, n, k) in &[(100, 70, 700), (90, 130, 1100), (300, 8, 576)] {
            let (a, b) = operands(&mut rng, m, n, k);
            for &(ta, tb) in &[(false, false), (true, false), (false, true), (true, true)] {
                let ((a_rs, a_cs), (b_rs, b_cs)) = strides(m, n, k, ta, tb);
                assert!(blocked_by_cache(m, n, k, a_rs, a_cs, b_rs, b_cs), "{m}x{n}x{k} {ta} {tb} takes gemm's general path");
                for c0 in [None, Some(1.0)] {
                    let want = blocked_fma_chain(c0, &a, &b, m, n, k, ta, tb);
                    let mut c = vec![c0.unwrap_or(f32::NAN); m * n];
                    matmul(&mut c, &a, &b, m, n, k, ta, tb, c0.is_some());
                    let differ = c.iter().zip(&want).filter(|(x, y)| x.to_bits() != y.to_bits()).count();
                    assert_eq!(differ, 0, "{m}x{n}x{k} {ta} {tb} {c0:?}: {differ} of {} outputs differ from the blocked FMA chain", m * n);
                }
            }
        }
    }

    #[test]
    fn matches_the_naive_product_in_every_transpose_case() {
        let mut rng = data_synth::rng::Rng::new(3);
        for &(m, n, k) in &[(3, 5, 7), (17, 130, 33), (64, 300, 200)] {
            let (a, b) = operands(&mut rng, m, n, k);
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
