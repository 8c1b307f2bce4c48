//! The instruction set the kernels run on, and the one matrix product they all use.
//!
//! Training must give the same bits on any x86-64 CPU. A float sum depends on its order,
//! and library GEMMs pick their kernel (FMA or a multiply then an add) and their blocking at
//! run time, by CPU. [`gemm`] fixes each output's arithmetic: `c ← fma(a_p, b_p, c)` for p
//! ascending, vectorised only across output columns. A fused multiply-add is exactly
//! rounded (IEEE 754), so the AVX2 and AVX-512 instructions and the baseline's `fmaf`
//! (glibc's, in software on a CPU without FMA: correct, but far slower) agree bit for bit.
//! The rest of the kernels never use FMA (Rust does not contract `a * b + c`), so their
//! clones (the `clones!` macro) agree across instruction sets too.
//!
//! It is the default: it costs 5–7% of an estimator training step against `matrixmultiply`
//! in the same build by median step (up to 15% by fastest step, on this shared, noisy
//! machine; docs/results.md, "Training speed"), taken as within the project's 10% budget for
//! CPU-independent bits.
//! `SNN_TRAIN_DETERMINISTIC=0` picks `matrixmultiply`, whose bits depend on the CPU
//! ([`Products`]).
//!
//! The instruction set is the best the CPU has, or what `SNN_TRAIN_SIMD` (`baseline`,
//! `avx2`, `avx512`) forces; both variables are read once per process (tests force each
//! level in a subprocess).

use rayon::prelude::*;
use std::sync::OnceLock;

/// An instruction set the kernels are compiled for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Simd {
    /// x86-64 baseline (SSE2), or the target's default elsewhere.
    Baseline,
    /// AVX2 and FMA.
    Avx2,
    /// AVX-512F.
    Avx512,
}

impl Simd {
    /// Every level, slowest first.
    pub const ALL: [Simd; 3] = [Simd::Baseline, Simd::Avx2, Simd::Avx512];

    /// The `SNN_TRAIN_SIMD` value that forces this level.
    pub fn name(self) -> &'static str {
        match self {
            Simd::Baseline => "baseline",
            Simd::Avx2 => "avx2",
            Simd::Avx512 => "avx512",
        }
    }

    /// Whether this CPU can run the level.
    pub fn available(self) -> bool {
        match self {
            Simd::Baseline => true,
            #[cfg(target_arch = "x86_64")]
            Simd::Avx2 => is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma"),
            #[cfg(target_arch = "x86_64")]
            Simd::Avx512 => is_x86_feature_detected!("avx512f"),
            #[cfg(not(target_arch = "x86_64"))]
            _ => false,
        }
    }
}

/// The level of this process: `SNN_TRAIN_SIMD` if set (panics when the CPU lacks it or the
/// value is unknown: a forced level silently replaced would defeat the test), else the best.
pub fn level() -> Simd {
    static LEVEL: OnceLock<Simd> = OnceLock::new();
    *LEVEL.get_or_init(|| match std::env::var("SNN_TRAIN_SIMD") {
        Ok(name) => {
            let level = Simd::ALL
                .into_iter()
                .find(|l| l.name() == name)
                .unwrap_or_else(|| panic!("SNN_TRAIN_SIMD={name}: expected baseline, avx2 or avx512"));
            assert!(level.available(), "SNN_TRAIN_SIMD={name}: this CPU does not support it");
            level
        }
        Err(_) => Simd::ALL.into_iter().rev().find(|l| l.available()).expect("baseline is always available"),
    })
}

/// Defines a function compiled once per [`Simd`] level (the body is copied, so closures in
/// it — rayon's tasks — get the level's instructions too) that runs the [`level`] clone.
macro_rules! clones {
    ($(#[$meta:meta])* $vis:vis fn $name:ident($($arg:ident: $ty:ty),* $(,)?) -> $ret:ty $body:block) => {
        $(#[$meta])*
        $vis fn $name($($arg: $ty),*) -> $ret {
            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = "avx512f")]
            fn avx512($($arg: $ty),*) -> $ret $body
            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = "avx2,fma")]
            fn avx2($($arg: $ty),*) -> $ret $body
            fn baseline($($arg: $ty),*) -> $ret $body
            match $crate::simd::level() {
                // SAFETY: `level` reports only levels the CPU supports.
                #[cfg(target_arch = "x86_64")]
                $crate::simd::Simd::Avx512 => unsafe { avx512($($arg),*) },
                // SAFETY: as above.
                #[cfg(target_arch = "x86_64")]
                $crate::simd::Simd::Avx2 => unsafe { avx2($($arg),*) },
                _ => baseline($($arg),*),
            }
        }
    };
}
pub(crate) use clones;

/// The operands of a product `C[i, j] (+)= Σ_p A(i, p)·B(p, j)`: `A(i, p)` at
/// `a[i·a_row + p·a_col]`, `B(p, j)` at `b[p·b_row + j·b_col]`, `C(i, j)` at
/// `c[i·c_row + j]`.
#[derive(Clone, Copy)]
struct Operands {
    m: usize,
    n: usize,
    depth: usize,
    a: *const f32,
    a_row: usize,
    a_col: usize,
    b: *const f32,
    b_row: usize,
    b_col: usize,
    c: *mut f32,
    c_row: usize,
}

// SAFETY: the pointers address the caller's buffers, which outlive the product; the blocks
// that run in parallel write disjoint parts of `C` and only read `A` and `B`.
unsafe impl Send for Operands {}
unsafe impl Sync for Operands {}

/// Multiply-adds above which a product is split among the worker threads, in blocks of
/// rows or columns of `C` (each output's chain is the same in any block, so the bits are
/// too), when it runs on the calling thread (the readout's); the kernels' own products run
/// whole on their workers.
const PARALLEL_MIN_WORK: usize = 1 << 22;

impl Operands {
    /// Rows `rows` of `C`.
    fn rows(self, rows: std::ops::Range<usize>) -> Operands {
        // SAFETY (pointer arithmetic): the rows lie inside the product.
        unsafe {
            Operands {
                m: rows.len(),
                a: self.a.add(rows.start * self.a_row),
                c: self.c.add(rows.start * self.c_row),
                ..self
            }
        }
    }

    /// Columns `columns` of `C`.
    fn columns(self, columns: std::ops::Range<usize>) -> Operands {
        // SAFETY (pointer arithmetic): the columns lie inside the product.
        unsafe {
            Operands {
                n: columns.len(),
                b: self.b.add(columns.start * self.b_col),
                c: self.c.add(columns.start),
                ..self
            }
        }
    }

    /// The blocks to run in parallel: the longer side of `C` cut into one block per
    /// worker thread (a small product is one block).
    fn blocks(self) -> Vec<Operands> {
        let threads = rayon::current_num_threads();
        // Inside a worker the other threads are busy with the kernel's other chunks.
        let outside_pool = rayon::current_thread_index().is_none();
        if threads < 2 || !outside_pool || self.m * self.n * self.depth < PARALLEL_MIN_WORK {
            return vec![self];
        }
        let side = self.m.max(self.n);
        let block = side.div_ceil(threads);
        let cut = |part| if self.m >= self.n { self.rows(part) } else { self.columns(part) };
        (0..side).step_by(block).map(|start| cut(start..(start + block).min(side))).collect()
    }
}

/// Depth per pass: the `A` and `B` rows of a pass stay in L2. Outputs are stored and
/// reloaded between passes, which is exact, so the blocking does not change the result.
const DEPTH_BLOCK: usize = 256;

/// The widest tile, in columns.
const MAX_NR: usize = 32;

/// One `R × NR` tile of `C` at `(i, j)`, depths `p0..p1`, added to `C` (or written, when
/// `fresh`), with `B(p, j + c)` at `b[(p − p0)·ldb + c]`. The `NR` columns are independent
/// lanes; each output is one chain of fused multiply-adds (or, without `FUSED`, of a
/// multiply then an add, each rounded), `p` ascending.
///
/// # Safety
/// The tile and the `A` and `B` elements it reads lie inside their buffers.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
unsafe fn tile<const R: usize, const NR: usize, const FUSED: bool>(
    o: &Operands,
    i: usize,
    j: usize,
    (p0, p1): (usize, usize),
    b: *const f32,
    ldb: usize,
    fresh: bool,
) {
    let mut acc = [[0.0_f32; NR]; R];
    // SAFETY (whole body): rows i..i+R, columns j..j+NR and depths p0..p1 are in bounds.
    unsafe {
        if !fresh {
            for (r, row) in acc.iter_mut().enumerate() {
                row.copy_from_slice(std::slice::from_raw_parts(o.c.add((i + r) * o.c_row + j), NR));
            }
        }
        for p in p0..p1 {
            let b: [f32; NR] = *b.add((p - p0) * ldb).cast::<[f32; NR]>();
            for (r, row) in acc.iter_mut().enumerate() {
                let a = *o.a.add((i + r) * o.a_row + p * o.a_col);
                for (c, b) in row.iter_mut().zip(&b) {
                    *c = if FUSED { a.mul_add(*b, *c) } else { *c + a * *b };
                }
            }
        }
        for (r, row) in acc.iter().enumerate() {
            std::slice::from_raw_parts_mut(o.c.add((i + r) * o.c_row + j), NR).copy_from_slice(row);
        }
    }
}

/// One depth pass: columns in tiles of each width in turn (`B` packed contiguous first
/// when it is not), rows in tiles of `$mr`, then of 4, 2 and 1 for the rest.
macro_rules! columns {
    ($o:expr, $depths:expr, $fresh:expr, $fused:ident, $mr:literal, $($nr:literal),+) => {{
        let (o, (p0, p1)) = ($o, $depths);
        // Allocated only for a `B` to pack (not for the small per-step products).
        let mut packed = Vec::new();
        let mut j = 0;
        $(
            while o.n - j >= $nr {
                let (b, ldb) = if o.b_col == 1 {
                    (o.b.add(p0 * o.b_row + j), o.b_row)
                } else {
                    packed.resize(DEPTH_BLOCK * MAX_NR, 0.0);
                    for c in 0..$nr {
                        for p in p0..p1 {
                            packed[(p - p0) * $nr + c] = *o.b.add(p * o.b_row + (j + c) * o.b_col);
                        }
                    }
                    (packed.as_ptr(), $nr)
                };
                let mut i = 0;
                while o.m - i >= $mr {
                    tile::<$mr, $nr, $fused>(o, i, j, (p0, p1), b, ldb, $fresh);
                    i += $mr;
                }
                if o.m - i >= 4 {
                    tile::<4, $nr, $fused>(o, i, j, (p0, p1), b, ldb, $fresh);
                    i += 4;
                }
                if o.m - i >= 2 {
                    tile::<2, $nr, $fused>(o, i, j, (p0, p1), b, ldb, $fresh);
                    i += 2;
                }
                if o.m > i {
                    tile::<1, $nr, $fused>(o, i, j, (p0, p1), b, ldb, $fresh);
                }
                j += $nr;
            }
        )+
        debug_assert_eq!(j, o.n);
    }};
}

/// Runs `pass(p0, p1, fresh)` over the depth in blocks of [`DEPTH_BLOCK`].
#[inline(always)]
fn passes(depth: usize, fresh: bool, mut pass: impl FnMut(usize, usize, bool)) {
    for p0 in (0..depth).step_by(DEPTH_BLOCK) {
        pass(p0, (p0 + DEPTH_BLOCK).min(depth), fresh && p0 == 0);
    }
}

// Tiles of `MR × NR` accumulators (the first two numbers) fill about half of each level's
// vector registers; narrower tiles take the columns left over.

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn product_avx512<const FUSED: bool>(o: &Operands, fresh: bool) {
    // SAFETY: forwarded.
    passes(o.depth, fresh, |p0, p1, fresh| unsafe { columns!(o, (p0, p1), fresh, FUSED, 8, 32, 16, 8, 4, 2, 1) });
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn product_avx2<const FUSED: bool>(o: &Operands, fresh: bool) {
    // SAFETY: forwarded.
    passes(o.depth, fresh, |p0, p1, fresh| unsafe { columns!(o, (p0, p1), fresh, FUSED, 6, 16, 8, 4, 2, 1) });
}

/// # Safety
/// As for [`tile`], for the whole product.
unsafe fn product_baseline<const FUSED: bool>(o: &Operands, fresh: bool) {
    // SAFETY: forwarded.
    passes(o.depth, fresh, |p0, p1, fresh| unsafe { columns!(o, (p0, p1), fresh, FUSED, 4, 8, 4, 2, 1) });
}

/// How the products run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Products {
    /// `matrixmultiply`'s kernel for this CPU (FMA or not, blocking by CPU): a training step
    /// 5–7% faster here (median step), but its bits depend on the CPU.
    Fast,
    /// The fixed FMA chain, at this level: the same bits on every CPU.
    Deterministic(Simd),
    /// The fixed chain of a multiply then an add, each rounded, at this level: the same bits
    /// on every CPU, and the arithmetic of snn-infer's runtimes (no FMA there: Rust does not
    /// contract, and `core` has no fused multiply-add for a microcontroller's `f32`).
    Unfused(Simd),
}

/// The products of this process: deterministic unless `SNN_TRAIN_DETERMINISTIC=0`, read once.
pub fn products() -> Products {
    static PRODUCTS: OnceLock<Products> = OnceLock::new();
    *PRODUCTS.get_or_init(|| match std::env::var("SNN_TRAIN_DETERMINISTIC").as_deref() {
        Ok("1") | Err(_) => Products::Deterministic(level()),
        Ok("0") => Products::Fast,
        Ok(other) => panic!("SNN_TRAIN_DETERMINISTIC={other}: expected 0 or 1"),
    })
}

/// Runs the product, a large one in parallel blocks; an empty depth with `fresh` zeroes `C`
/// (contiguous, `c_row = n`).
fn run(products: Products, o: Operands, fresh: bool) {
    if o.m == 0 || o.n == 0 {
        return;
    }
    if o.depth == 0 {
        if fresh {
            // SAFETY: `C` holds m·n elements.
            unsafe { std::slice::from_raw_parts_mut(o.c, o.m * o.n) }.fill(0.0);
        }
        return;
    }
    match o.blocks().as_slice() {
        [whole] => run_block(products, *whole, fresh),
        blocks => blocks.par_iter().for_each(|block| run_block(products, *block, fresh)),
    }
}

/// Runs one block of a product (a non-empty depth).
fn run_block(products: Products, o: Operands, fresh: bool) {
    let (level, fused) = match products {
        Products::Deterministic(level) => (level, true),
        Products::Unfused(level) => (level, false),
        Products::Fast => {
            let stride = |s: usize| s as isize;
            // SAFETY: the callers checked that the buffers hold what the strides address;
            // `c` is borrowed mutably, so it aliases neither `a` nor `b`.
            unsafe {
                matrixmultiply::sgemm(
                    o.m,
                    o.depth,
                    o.n,
                    1.0,
                    o.a,
                    stride(o.a_row),
                    stride(o.a_col),
                    o.b,
                    stride(o.b_row),
                    stride(o.b_col),
                    if fresh { 0.0 } else { 1.0 },
                    o.c,
                    stride(o.c_row),
                    1,
                );
            }
            return;
        }
    };
    assert!(level.available(), "{level:?} is not available on this CPU");
    // SAFETY: the callers checked the buffer sizes; the level is supported.
    unsafe {
        match level {
            #[cfg(target_arch = "x86_64")]
            Simd::Avx512 if fused => product_avx512::<true>(&o, fresh),
            #[cfg(target_arch = "x86_64")]
            Simd::Avx512 => product_avx512::<false>(&o, fresh),
            #[cfg(target_arch = "x86_64")]
            Simd::Avx2 if fused => product_avx2::<true>(&o, fresh),
            #[cfg(target_arch = "x86_64")]
            Simd::Avx2 => product_avx2::<false>(&o, fresh),
            _ if fused => product_baseline::<true>(&o, fresh),
            _ => product_baseline::<false>(&o, fresh),
        }
    }
}

/// `c ← a·b (+ c when accumulate)` for row-major `a: [m, k]`, `b: [k, n]` (stored `[n, k]`
/// when `b_transposed`), `c: [m, n]`. Deterministic products give the same bits at every
/// level and for either storage of `b`.
pub fn gemm_at(
    products: Products,
    (m, k, n): (usize, usize, usize),
    a: &[f32],
    b: &[f32],
    b_transposed: bool,
    accumulate: bool,
    c: &mut [f32],
) {
    assert!(a.len() >= m * k && b.len() >= k * n && c.len() >= m * n, "gemm operand sizes");
    let (b_row, b_col) = if b_transposed { (1, k) } else { (n, 1) };
    let o = Operands {
        m,
        n,
        depth: k,
        a: a.as_ptr(),
        a_row: k,
        a_col: 1,
        b: b.as_ptr(),
        b_row,
        b_col,
        c: c.as_mut_ptr(),
        c_row: n,
    };
    run(products, o, !accumulate);
}

/// [`gemm_at`] with the process's [`products`].
#[allow(clippy::too_many_arguments)]
pub fn gemm(m: usize, k: usize, n: usize, a: &[f32], b: &[f32], b_transposed: bool, accumulate: bool, c: &mut [f32]) {
    gemm_at(products(), (m, k, n), a, b, b_transposed, accumulate, c);
}

/// `c ← c + a·b` (each term added to `c` in turn) with [`Products::Unfused`] at the
/// process's level, whatever [`products`] says: the LIF layers' projections, which the
/// exported runtimes must reproduce bit for bit.
pub fn gemm_unfused(m: usize, k: usize, n: usize, a: &[f32], b: &[f32], c: &mut [f32]) {
    gemm_at(Products::Unfused(level()), (m, k, n), a, b, false, true, c);
}

/// `c ← aᵀ·b + c` for row-major `a: [rows, m]`, `b: [rows, n]`, `c: [m, n]`: the sum over
/// rows (ascending, when deterministic) of the outer products `a[r]ᵀ b[r]`.
pub fn gemm_sum_outer_at(products: Products, rows: usize, m: usize, n: usize, a: &[f32], b: &[f32], c: &mut [f32]) {
    assert!(a.len() >= rows * m && b.len() >= rows * n && c.len() >= m * n, "gemm operand sizes");
    let o = Operands {
        m,
        n,
        depth: rows,
        a: a.as_ptr(),
        a_row: 1,
        a_col: m,
        b: b.as_ptr(),
        b_row: n,
        b_col: 1,
        c: c.as_mut_ptr(),
        c_row: n,
    };
    run(products, o, false);
}

/// [`gemm_sum_outer_at`] with the process's [`products`].
pub fn gemm_sum_outer(rows: usize, m: usize, n: usize, a: &[f32], b: &[f32], c: &mut [f32]) {
    gemm_sum_outer_at(products(), rows, m, n, a, b, c);
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The arithmetic the products promise, written out plainly.
    fn naive(m: usize, k: usize, n: usize, a: impl Fn(usize, usize) -> f32, b: &[f32], c: &mut [f32]) {
        for i in 0..m {
            for j in 0..n {
                let mut acc = c[i * n + j];
                for p in 0..k {
                    acc = a(i, p).mul_add(b[p * n + j], acc);
                }
                c[i * n + j] = acc;
            }
        }
    }

    fn values(len: usize, seed: u32) -> Vec<f32> {
        // Irregular magnitudes, so that another order, or a multiply and an add, would
        // change bits.
        (0..len)
            .map(|k| ((k as f32 * 0.618 + seed as f32).sin() * 1.7).powi(3) * 1e3_f32.powf((k % 5) as f32 - 2.0))
            .collect()
    }

    #[test]
    fn every_level_computes_the_plain_fma_chain_bit_for_bit() {
        // Sizes with every tile width and row tail; a depth over DEPTH_BLOCK; two products
        // large enough to run in parallel blocks, of rows and of columns.
        for (m, k, n) in [
            (1, 1, 1),
            (7, 5, 3),
            (16, 150, 150),
            (9, 300, 61),
            (3, 600, 150),
            (33, 6, 47),
            (5, 0, 4),
            (201, 150, 149),
            (3, 1500, 1001),
        ] {
            let (a, b, c0) = (values(m * k, 1), values(k * n, 2), values(m * n, 3));
            let b_by_column: Vec<f32> = (0..n * k).map(|x| b[(x % k) * n + x / k]).collect();
            let mut fresh = vec![0.0; m * n];
            naive(m, k, n, |i, p| a[i * k + p], &b, &mut fresh);
            let mut added = c0.clone();
            naive(m, k, n, |i, p| a[i * k + p], &b, &mut added);
            let mut outer = c0.clone();
            // aᵀ with a read as [k, m]: A(i, p) = a[p·m + i].
            naive(m, k, n, |i, p| a[p * m + i], &b, &mut outer);
            for level in Simd::ALL.into_iter().filter(|l| l.available()) {
                let mut c = vec![f32::NAN; m * n];
                gemm_at(Products::Deterministic(level), (m, k, n), &a, &b, false, false, &mut c);
                assert_eq!(bits(&c), bits(&fresh), "{level:?} {m}×{k}×{n}");
                let mut c = vec![f32::NAN; m * n];
                gemm_at(Products::Deterministic(level), (m, k, n), &a, &b_by_column, true, false, &mut c);
                assert_eq!(bits(&c), bits(&fresh), "{level:?} {m}×{k}×{n}, b stored transposed");
                let mut c = c0.clone();
                gemm_at(Products::Deterministic(level), (m, k, n), &a, &b, false, true, &mut c);
                assert_eq!(bits(&c), bits(&added), "{level:?} {m}×{k}×{n} accumulating");
                let mut c = c0.clone();
                gemm_sum_outer_at(Products::Deterministic(level), k, m, n, &a, &b, &mut c);
                assert_eq!(bits(&c), bits(&outer), "{level:?} {m}×{k}×{n} outer");
            }
        }
    }

    #[test]
    fn the_unfused_products_compute_the_plain_multiply_then_add_chain_bit_for_bit() {
        for (m, k, n) in [(1, 1, 1), (7, 5, 3), (16, 150, 150), (9, 300, 61), (33, 6, 47), (5, 0, 4)] {
            let (a, b, c0) = (values(m * k, 4), values(k * n, 5), values(m * n, 6));
            let mut plain = c0.clone();
            for i in 0..m {
                for j in 0..n {
                    plain[i * n + j] = (0..k).fold(c0[i * n + j], |acc, p| acc + a[i * k + p] * b[p * n + j]);
                }
            }
            let mut fused = c0.clone();
            gemm_at(Products::Deterministic(Simd::Baseline), (m, k, n), &a, &b, false, true, &mut fused);
            if k > 1 {
                assert_ne!(bits(&fused), bits(&plain), "{m}×{k}×{n}: the values must tell FMA apart");
            }
            for level in Simd::ALL.into_iter().filter(|l| l.available()) {
                let mut c = vec![f32::NAN; m * n];
                gemm_at(Products::Unfused(level), (m, k, n), &a, &b, false, false, &mut c);
                let fresh: Vec<f32> = (0..m * n)
                    .map(|x| (0..k).fold(0.0, |acc, p| acc + a[(x / n) * k + p] * b[p * n + x % n]))
                    .collect();
                assert_eq!(bits(&c), bits(&fresh), "{level:?} {m}×{k}×{n} fresh");
                let mut c = c0.clone();
                gemm_at(Products::Unfused(level), (m, k, n), &a, &b, false, true, &mut c);
                assert_eq!(bits(&c), bits(&plain), "{level:?} {m}×{k}×{n} accumulating");
            }
        }
    }

    #[test]
    fn a_large_product_is_cut_into_one_block_per_thread_covering_c() {
        let (a, b, mut c) = (vec![0.0_f32; 3 * 1500], vec![0.0_f32; 1500 * 1001], vec![0.0_f32; 3 * 1001]);
        let whole = Operands {
            m: 3,
            n: 1001,
            depth: 1500,
            a: a.as_ptr(),
            a_row: 1500,
            a_col: 1,
            b: b.as_ptr(),
            b_row: 1001,
            b_col: 1,
            c: c.as_mut_ptr(),
            c_row: 1001,
        };
        let threads = rayon::current_num_threads();
        let blocks = whole.blocks();
        assert_eq!(blocks.len(), threads.clamp(1, 1001), "one block per thread, when there are several");
        // Columns, in order, end to end, each block's C starting at its first column.
        let mut next = 0;
        for block in &blocks {
            assert_eq!((block.m, block.c_row, block.depth), (3, 1001, 1500));
            assert_eq!(block.c, whole.c.wrapping_add(next));
            assert_eq!(block.b, whole.b.wrapping_add(next));
            next += block.n;
        }
        assert_eq!(next, 1001);
        // Inside a worker of the pool the product stays whole.
        rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap().install(|| assert_eq!(whole.blocks().len(), 1));
        // A small product too.
        assert_eq!(Operands { depth: 10, ..whole }.blocks().len(), 1);
    }

    fn bits(values: &[f32]) -> Vec<u32> {
        values.iter().map(|v| v.to_bits()).collect()
    }
}
