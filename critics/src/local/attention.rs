//! Fused causal attention for the decoder on CPU in f32, forward and backward, as a candle
//! custom op written the way FlashAttention-2 is: queries and keys in tiles, each tile's scores
//! one matrix product (`gemm`, the crate candle's own CPU matmul calls), an online softmax per
//! query row across key tiles, the row's log-sum-exp kept for the backward pass, which recomputes
//! each tile's probabilities from it and accumulates `dQ`, `dK`, `dV` as matrix products too. No
//! `[heads, L, T]` score tensor is ever materialised, tiles wholly past the causal diagonal are
//! never visited, grouped-query heads read their key/value head in place, rows of a left-padded
//! batch skip their padding keys, and the tiles are spread over the cores with rayon.
//!
//! Why: composed from candle ops, attention over a 3 500-token critic prompt spends most of a
//! training step in single-threaded element-wise passes over `heads × L²` scores and holds them
//! all for the backward pass; processed one query row at a time (this module's first version),
//! every row streams its head's keys and values from memory again, and a step was three quarters
//! attention. In tiles a key tile is read once per tile of query rows (64 or 128), from cache.
//! Checked against the composed path, values and gradients, in this module's tests.

use std::sync::{Arc, OnceLock};

use candle_core::{CpuStorage, CustomOp3, Layout, Shape, Tensor};
use rayon::prelude::*;

/// Query rows per tile.
const BLOCK_Q: usize = 128;
/// Keys per tile.
const BLOCK_K: usize = 256;
/// The backward pass's query rows and keys per tile.
const BWD_Q: usize = 64;
const BWD_K: usize = 128;

/// `softmax(q kᵀ · scale + causal) v` for `q` `[B, H, L, d]` and `k`, `v` `[B, KVH, T, d]`, where
/// query row `i` of batch row `b` sees keys `key_start[b] ..= i + (T − L)` and head `h` reads
/// key/value head `h / (H / KVH)`.
#[derive(Debug, Clone)]
pub(crate) struct CausalAttention {
    scale: f32,
    /// Leading keys each batch row does not see (its left padding); empty: none.
    key_start: Vec<usize>,
    /// Each query row's log-sum-exp of its scaled scores `[B, H, L]`, from the forward pass, for
    /// the backward one.
    lse: Arc<OnceLock<Vec<f32>>>,
}

/// Dimensions of one call.
#[derive(Debug, Clone, Copy)]
struct Dims {
    b: usize,
    h: usize,
    kvh: usize,
    l: usize,
    t: usize,
    d: usize,
}

impl Dims {
    fn rep(&self) -> usize {
        self.h / self.kvh
    }
    fn offset(&self) -> usize {
        self.t - self.l
    }
}

/// A read-only matrix view: element `(i, j)` at `data[i * rs + j * cs]`.
#[derive(Clone, Copy)]
struct Mat<'a> {
    data: &'a [f32],
    rs: usize,
    cs: usize,
}

impl<'a> Mat<'a> {
    /// Row-major with `cols` columns from `data`.
    fn rows(data: &'a [f32], cols: usize) -> Self {
        Mat { data, rs: cols, cs: 1 }
    }
    /// The transpose of a row-major matrix with `cols` columns.
    fn transposed(data: &'a [f32], cols: usize) -> Self {
        Mat { data, rs: 1, cs: cols }
    }
    fn fits(&self, rows: usize, cols: usize) -> bool {
        rows == 0 || cols == 0 || (rows - 1) * self.rs + (cols - 1) * self.cs < self.data.len()
    }
}

/// `dst[m × n] (row stride dst_rs) = (accumulate ? dst : 0) + scale · lhs[m × k] · rhs[k × n]`.
#[allow(clippy::too_many_arguments, unsafe_code)]
fn matmul(dst: &mut [f32], dst_rs: usize, m: usize, n: usize, k: usize, lhs: Mat<'_>, rhs: Mat<'_>, scale: f32, accumulate: bool) {
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        if !accumulate {
            for r in 0..m {
                dst[r * dst_rs..r * dst_rs + n].fill(0.0);
            }
        }
        return;
    }
    // The bounds gemm's raw pointers rely on.
    assert!(lhs.fits(m, k) && rhs.fits(k, n) && (m - 1) * dst_rs + n <= dst.len(), "attention tile out of bounds");
    // SAFETY: every element gemm reads or writes lies inside the slices, checked above; `dst`
    // does not alias `lhs` or `rhs` (it is borrowed mutably).
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            dst_rs as isize,
            accumulate,
            lhs.data.as_ptr(),
            lhs.cs as isize,
            lhs.rs as isize,
            rhs.data.as_ptr(),
            rhs.cs as isize,
            rhs.rs as isize,
            1.0,
            scale,
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
    }
}

/// `e^x` to within two ulps over the range softmax sees, written so the loop over a tile
/// vectorises (the libm call does not): Cody–Waite range reduction by ln 2, Cephes' degree-5
/// polynomial on the remainder, the power of two built in the exponent bits.
#[inline(always)]
fn exp_approx(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const LN2_HI: f32 = 0.693_359_4;
    const LN2_LO: f32 = -2.121_944_4e-4;
    // 1.5 · 2²³: adding it rounds to an integer held in the low mantissa bits.
    const ROUND: f32 = 12_582_912.0;
    let x = x.clamp(-87.0, 88.0);
    let shifted = x * LOG2E + ROUND;
    let n = shifted - ROUND;
    let r = x - n * LN2_HI - n * LN2_LO;
    let mut p = 1.987_569_1e-4f32;
    p = p * r + 1.398_199_9e-3;
    p = p * r + 8.333_452e-3;
    p = p * r + 4.166_579_6e-2;
    p = p * r + 1.666_666_5e-1;
    p = p * r + 0.5;
    let e = p * r * r + r + 1.0;
    let pow2 = f32::from_bits((shifted.to_bits().wrapping_sub(ROUND.to_bits()).wrapping_add(127)) << 23);
    e * pow2
}

/// `row[j] = e^(row[j] − max)` over `row`, returning the sum.
#[inline(always)]
fn exp_sub_sum(row: &mut [f32], max: f32) -> f32 {
    // Two simple passes: the element-wise one vectorises, and eight partial sums let the sum
    // vectorise (one running f32 sum cannot be reassociated by the compiler).
    for x in row.iter_mut() {
        *x = exp_approx(*x - max);
    }
    let mut acc = [0f32; 8];
    let chunks = row.chunks_exact(8);
    let rest: f32 = chunks.remainder().iter().sum();
    for c in chunks {
        for i in 0..8 {
            acc[i] += c[i];
        }
    }
    acc.iter().sum::<f32>() + rest
}

#[inline(always)]
fn row_max(row: &[f32]) -> f32 {
    let mut acc = [f32::NEG_INFINITY; 8];
    let chunks = row.chunks_exact(8);
    let rest = chunks.remainder();
    for c in chunks {
        for i in 0..8 {
            acc[i] = if c[i] > acc[i] { c[i] } else { acc[i] };
        }
    }
    acc.iter().chain(rest).copied().fold(f32::NEG_INFINITY, f32::max)
}

/// One key tile's step of the forward pass's online softmax: the scores `s` (`rows × cols`,
/// row stride [`BLOCK_K`]) become probabilities relative to each row's running maximum (zero
/// where a key is not seen), the running sums and maxima are updated, and the output rows
/// accumulated so far rescaled to the new maxima.
struct OnlineSoftmax<'a> {
    s: &'a mut [f32],
    rows: usize,
    cols: usize,
    j0: usize,
    vis: Visible,
    max: &'a mut [f32],
    sum: &'a mut [f32],
    o: &'a mut [f32],
    d: usize,
}

impl pulp::WithSimd for OnlineSoftmax<'_> {
    type Output = ();

    // Inlined into pulp's function compiled for the CPU's vector extensions, so the loops
    // vectorise at its width.
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _: S) {
        let OnlineSoftmax { s, rows, cols, j0, vis, max, sum, o, d } = self;
        for r in 0..rows {
            let row = &mut s[r * BLOCK_K..r * BLOCK_K + cols];
            let (skip, n) = vis.span(r, j0, cols);
            row[..skip].fill(0.0);
            if n == 0 {
                row[skip..].fill(0.0);
                continue;
            }
            let seen = &mut row[skip..skip + n];
            let m = max[r].max(row_max(seen));
            let correction = (max[r] - m).exp();
            let tile_sum = exp_sub_sum(seen, m);
            row[skip + n..].fill(0.0);
            sum[r] = sum[r] * correction + tile_sum;
            max[r] = m;
            if correction != 1.0 {
                o[r * d..(r + 1) * d].iter_mut().for_each(|x| *x *= correction);
            }
        }
    }
}

/// One tile of the backward pass: the scores in `p` become the probabilities (from each row's
/// log-sum-exp; zero where a key is not seen) and `ds`, holding `g vᵀ`, becomes the scores'
/// gradient `p ∘ (g vᵀ − delta) · scale`.
struct SoftmaxGrad<'a> {
    p: &'a mut [f32],
    ds: &'a mut [f32],
    rows: usize,
    cols: usize,
    j0: usize,
    vis: Visible,
    lse: &'a [f32],
    delta: &'a [f32],
    scale: f32,
}

impl pulp::WithSimd for SoftmaxGrad<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _: S) {
        let SoftmaxGrad { p, ds, rows, cols, j0, vis, lse, delta, scale } = self;
        for r in 0..rows {
            let (skip, n) = vis.span(r, j0, cols);
            let (pr, dr) = (&mut p[r * BWD_K..r * BWD_K + cols], &mut ds[r * BWD_K..r * BWD_K + cols]);
            pr[..skip].fill(0.0);
            pr[skip + n..].fill(0.0);
            let row_lse = lse[r];
            for x in &mut pr[skip..skip + n] {
                *x = exp_approx(*x - row_lse);
            }
            let row_delta = delta[r];
            for (dsj, &pj) in dr.iter_mut().zip(pr.iter()) {
                *dsj = pj * (*dsj - row_delta) * scale;
            }
        }
    }
}

fn contiguous<'a>(s: &'a CpuStorage, l: &Layout) -> candle_core::Result<&'a [f32]> {
    let data = s.as_slice::<f32>()?;
    match l.contiguous_offsets() {
        Some((a, b)) => Ok(&data[a..b]),
        None => candle_core::bail!("fused attention needs contiguous inputs"),
    }
}

/// Which keys the rows of one query tile see: row `r` (query `i0 + r`) sees `start ..
/// i0 + r + offset + 1`.
#[derive(Clone, Copy)]
struct Visible {
    start: usize,
    i0: usize,
    offset: usize,
}

impl Visible {
    /// Keys `j0 .. j0 + cols` of row `r` seen: the first `n` of them from index `skip`.
    fn span(&self, r: usize, j0: usize, cols: usize) -> (usize, usize) {
        let end = (self.i0 + r + self.offset + 1).min(j0 + cols);
        let skip = self.start.saturating_sub(j0).min(cols);
        (skip, end.saturating_sub(j0).max(skip) - skip)
    }
}

/// The output `[B, H, L, d]` and each row's log-sum-exp `[B, H, L]`.
fn forward(q: &[f32], k: &[f32], v: &[f32], dims: Dims, scale: f32, key_start: &[usize]) -> (Vec<f32>, Vec<f32>) {
    let Dims { h, kvh, l, t, d, .. } = dims;
    let rep = dims.rep();
    let mut out = vec![0f32; q.len()];
    let mut lse = vec![0f32; dims.b * h * l];
    let q_blocks = l.div_ceil(BLOCK_Q);
    // One task per (batch row, head, query tile), each owning its rows of the output.
    let mut tasks: Vec<(usize, &mut [f32], &mut [f32])> = Vec::with_capacity(dims.b * h * q_blocks);
    for (bh, (o, s)) in out.chunks_mut(l * d).zip(lse.chunks_mut(l)).enumerate() {
        for (qb, (ob, sb)) in o.chunks_mut(BLOCK_Q * d).zip(s.chunks_mut(BLOCK_Q)).enumerate() {
            tasks.push((bh * q_blocks + qb, ob, sb));
        }
    }
    tasks.into_par_iter().for_each(|(task, o, row_lse)| {
        let (bh, qb) = (task / q_blocks, task % q_blocks);
        let (bi, hi) = (bh / h, bh % h);
        let kv = (bi * kvh + hi / rep) * t * d;
        let (kh, vh) = (&k[kv..kv + t * d], &v[kv..kv + t * d]);
        let i0 = qb * BLOCK_Q;
        let rows = row_lse.len();
        let qs = &q[(bh * l + i0) * d..(bh * l + i0 + rows) * d];
        let vis = Visible { start: key_start.get(bi).copied().unwrap_or(0), i0, offset: dims.offset() };
        let arch = pulp::Arch::new();
        let mut s = vec![0f32; rows * BLOCK_K];
        let mut max = vec![f32::NEG_INFINITY; rows];
        let mut sum = vec![0f32; rows];
        let end = i0 + rows + dims.offset();
        let first = vis.start.min(end) / BLOCK_K * BLOCK_K;
        for j0 in (first..end).step_by(BLOCK_K) {
            let cols = BLOCK_K.min(end - j0);
            matmul(&mut s, BLOCK_K, rows, cols, d, Mat::rows(qs, d), Mat::transposed(&kh[j0 * d..], d), scale, false);
            arch.dispatch(OnlineSoftmax { s: &mut s, rows, cols, j0, vis, max: &mut max, sum: &mut sum, o: &mut *o, d });
            matmul(o, d, rows, d, cols, Mat::rows(&s, BLOCK_K), Mat::rows(&vh[j0 * d..], d), 1.0, true);
        }
        for r in 0..rows {
            // A row that sees no key (all padding) gives zeros, as a fully masked softmax row
            // would give NaN; no real token is such a row.
            let inv = if sum[r] > 0.0 { 1.0 / sum[r] } else { 0.0 };
            o[r * d..(r + 1) * d].iter_mut().for_each(|x| *x *= inv);
            row_lse[r] = max[r] + sum[r].ln();
        }
    });
    (out, lse)
}

/// One backward task's results: its (batch row, key/value head), its chunk of key tiles, and the
/// dQ of that head's query heads, dK and dV (each over all keys; only its tiles written).
type TaskGrads = (usize, usize, Vec<f32>, Vec<f32>, Vec<f32>);

/// Gradients of q, k, v given the output `o`, its gradient `g` and the forward's `lse`.
#[allow(clippy::too_many_arguments)]
fn backward(q: &[f32], k: &[f32], v: &[f32], o: &[f32], g: &[f32], lse: &[f32], dims: Dims, scale: f32, key_start: &[usize]) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let Dims { b, h, kvh, l, t, d } = dims;
    let rep = dims.rep();
    // delta_i = g_i · o_i, the softmax backward's row term.
    let delta: Vec<f32> = g.par_chunks(d).zip(o.par_chunks(d)).map(|(gi, oi)| gi.iter().zip(oi).map(|(x, y)| x * y).sum()).collect();
    let k_blocks = t.div_ceil(BWD_K);
    // Key tiles of one key/value head are split over `chunks` tasks (interleaved: causal tiles
    // near the start have the most query rows), each with its own dQ, summed afterwards.
    let chunks = (rayon::current_num_threads().div_ceil(b * kvh)).clamp(1, k_blocks.max(1));
    let tasks: Vec<(usize, usize)> = (0..b * kvh).flat_map(|bk| (0..chunks).map(move |c| (bk, c))).collect();
    let parts: Vec<TaskGrads> = tasks
        .into_par_iter()
        .map(|(bk, chunk)| {
            let bi = bk / kvh;
            let kv = bk * t * d;
            let (kh, vh) = (&k[kv..kv + t * d], &v[kv..kv + t * d]);
            let (mut dq, mut dk, mut dv) = (vec![0f32; rep * l * d], vec![0f32; t * d], vec![0f32; t * d]);
            let arch = pulp::Arch::new();
            let mut p = vec![0f32; BWD_Q * BWD_K];
            let mut ds = vec![0f32; BWD_Q * BWD_K];
            let start = key_start.get(bi).copied().unwrap_or(0);
            for kb in (chunk..k_blocks).step_by(chunks) {
                let j0 = kb * BWD_K;
                let cols = BWD_K.min(t - j0);
                if j0 + cols <= start {
                    continue;
                }
                for r in 0..rep {
                    let head = bi * h + bk % kvh * rep + r;
                    // The first query tile whose last row reaches key j0.
                    let first = (j0.saturating_sub(dims.offset())) / BWD_Q;
                    for qb in first..l.div_ceil(BWD_Q) {
                        let i0 = qb * BWD_Q;
                        let rows = BWD_Q.min(l - i0);
                        let at = (head * l + i0) * d;
                        let (qi, gi) = (&q[at..at + rows * d], &g[at..at + rows * d]);
                        let vis = Visible { start, i0, offset: dims.offset() };
                        matmul(&mut p, BWD_K, rows, cols, d, Mat::rows(qi, d), Mat::transposed(&kh[j0 * d..], d), scale, false);
                        matmul(&mut ds, BWD_K, rows, cols, d, Mat::rows(gi, d), Mat::transposed(&vh[j0 * d..], d), 1.0, false);
                        let at_row = head * l + i0;
                        let tile = SoftmaxGrad {
                            p: &mut p,
                            ds: &mut ds,
                            rows,
                            cols,
                            j0,
                            vis,
                            lse: &lse[at_row..at_row + rows],
                            delta: &delta[at_row..at_row + rows],
                            scale,
                        };
                        arch.dispatch(tile);
                        // dV += Pᵀ g, dK += dSᵀ q, dQ += dS k.
                        matmul(&mut dv[j0 * d..], d, cols, d, rows, Mat::transposed(&p, BWD_K), Mat::rows(gi, d), 1.0, true);
                        matmul(&mut dk[j0 * d..], d, cols, d, rows, Mat::transposed(&ds, BWD_K), Mat::rows(qi, d), 1.0, true);
                        matmul(&mut dq[(r * l + i0) * d..], d, rows, d, cols, Mat::rows(&ds, BWD_K), Mat::rows(&kh[j0 * d..], d), 1.0, true);
                    }
                }
            }
            (bk, chunk, dq, dk, dv)
        })
        .collect();
    let mut dq = vec![0f32; q.len()];
    let mut dk = vec![0f32; k.len()];
    let mut dv = vec![0f32; v.len()];
    for (bk, chunk, pq, pk, pv) in parts {
        let (bi, ki) = (bk / kvh, bk % kvh);
        let group = (bi * h + ki * rep) * l * d;
        dq[group..group + rep * l * d].iter_mut().zip(&pq).for_each(|(a, x)| *a += x);
        for kb in (chunk..k_blocks).step_by(chunks) {
            let (a, z) = ((bk * t + kb * BWD_K) * d, (bk * t + (kb * BWD_K + BWD_K).min(t)) * d);
            let local = kb * BWD_K * d..(kb * BWD_K + BWD_K).min(t) * d;
            dk[a..z].copy_from_slice(&pk[local.clone()]);
            dv[a..z].copy_from_slice(&pv[local]);
        }
    }
    (dq, dk, dv)
}

fn dims_of(q: &Layout, k: &Layout) -> candle_core::Result<Dims> {
    let (b, h, l, d) = q.shape().dims4()?;
    let (kb, kvh, t, kd) = k.shape().dims4()?;
    if kb != b || kd != d || kvh == 0 || h % kvh != 0 || t < l {
        candle_core::bail!("fused attention: q {:?} does not fit k {:?}", q.shape(), k.shape());
    }
    Ok(Dims { b, h, kvh, l, t, d })
}

impl CustomOp3 for CausalAttention {
    fn name(&self) -> &'static str {
        "precritic-causal-attention"
    }

    fn cpu_fwd(&self, s1: &CpuStorage, l1: &Layout, s2: &CpuStorage, l2: &Layout, s3: &CpuStorage, l3: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let dims = dims_of(l1, l2)?;
        if l3.shape() != l2.shape() {
            candle_core::bail!("fused attention: v {:?} differs from k {:?}", l3.shape(), l2.shape());
        }
        if !self.key_start.is_empty() && self.key_start.len() != dims.b {
            candle_core::bail!("fused attention: {} key starts for a batch of {}", self.key_start.len(), dims.b);
        }
        let (out, lse) = forward(contiguous(s1, l1)?, contiguous(s2, l2)?, contiguous(s3, l3)?, dims, self.scale, &self.key_start);
        // Only the first forward of this op is ever differentiated (candle runs it once).
        let _ = self.lse.set(lse);
        Ok((CpuStorage::F32(out), l1.shape().clone()))
    }

    fn bwd(&self, q: &Tensor, k: &Tensor, v: &Tensor, res: &Tensor, grad: &Tensor) -> candle_core::Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let host = |t: &Tensor| -> candle_core::Result<Vec<f32>> { t.contiguous()?.flatten_all()?.to_vec1::<f32>() };
        let (b, h, l, d) = q.dims4()?;
        let (_, kvh, t, _) = k.dims4()?;
        let dims = Dims { b, h, kvh, l, t, d };
        let (qh, kh, vh) = (host(q)?, host(k)?, host(v)?);
        let recomputed;
        let lse = match self.lse.get() {
            Some(lse) => lse,
            None => {
                recomputed = forward(&qh, &kh, &vh, dims, self.scale, &self.key_start).1;
                &recomputed
            }
        };
        let (dq, dk, dv) = backward(&qh, &kh, &vh, &host(res)?, &host(grad)?, lse, dims, self.scale, &self.key_start);
        let dev = q.device();
        Ok((Some(Tensor::from_vec(dq, q.shape(), dev)?), Some(Tensor::from_vec(dk, k.shape(), dev)?), Some(Tensor::from_vec(dv, v.shape(), dev)?)))
    }
}

/// Whether the fused op can run these tensors (CPU, f32).
pub(crate) fn supported(q: &Tensor) -> bool {
    q.device().is_cpu() && q.dtype() == candle_core::DType::F32
}

/// Fused causal attention (see [`CausalAttention`]); `key_start[b]` leading keys of batch row
/// `b` are padding it does not see (empty: no padding).
pub(crate) fn causal_attention(q: &Tensor, k: &Tensor, v: &Tensor, scale: f64, key_start: &[usize]) -> candle_core::Result<Tensor> {
    let op = CausalAttention { scale: scale as f32, key_start: key_start.to_vec(), lse: Arc::default() };
    q.contiguous()?.apply_op3(&k.contiguous()?, &v.contiguous()?, op)
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Var, D};

    /// The composed reference: explicit scores, an additive causal and padding mask, softmax. The
    /// mask is large but finite so a row that sees no key (padding itself) stays finite.
    fn composed(q: &Tensor, k: &Tensor, v: &Tensor, scale: f64, key_start: &[usize]) -> Tensor {
        let (b, h, l, d) = q.dims4().unwrap();
        let (_, kvh, t, _) = k.dims4().unwrap();
        let rep = h / kvh;
        let expand = |x: &Tensor| x.unsqueeze(2).unwrap().expand((b, kvh, rep, t, d)).unwrap().reshape((b, h, t, d)).unwrap();
        let (k, v) = (expand(k), expand(v));
        let off = t - l;
        let start = |bi: usize| key_start.get(bi).copied().unwrap_or(0);
        let mask: Vec<f32> =
            (0..b).flat_map(|bi| (0..l).flat_map(move |i| (0..t).map(move |j| if j > i + off || j < start(bi) { -1e9 } else { 0.0 }))).collect();
        let mask = Tensor::from_vec(mask, (b, 1, l, t), q.device()).unwrap();
        let s = (q.matmul(&k.t().unwrap()).unwrap() * scale).unwrap().broadcast_add(&mask).unwrap();
        candle_nn::ops::softmax(&s, D::Minus1).unwrap().matmul(&v).unwrap()
    }

    fn max_diff(a: &Tensor, b: &Tensor) -> f32 {
        (a - b).unwrap().abs().unwrap().flatten_all().unwrap().max(0).unwrap().to_scalar::<f32>().unwrap()
    }

    /// Values and dq/dk/dv of the tiled kernel against the composed path.
    fn check(b: usize, h: usize, kvh: usize, l: usize, t: usize, d: usize, key_start: &[usize]) {
        let dev = Device::Cpu;
        let q = Var::randn(0f32, 1.0, (b, h, l, d), &dev).unwrap();
        let k = Var::randn(0f32, 1.0, (b, kvh, t, d), &dev).unwrap();
        let v = Var::randn(0f32, 1.0, (b, kvh, t, d), &dev).unwrap();
        // Rows that see no key (a padded prefill's padding rows) are left out of the comparison:
        // the kernel gives them zeros, a softmax over nothing has no value.
        let off = t - l;
        let seen: Vec<f32> = (0..b).flat_map(|bi| (0..l).map(move |i| if i + off >= key_start.get(bi).copied().unwrap_or(0) { 1.0 } else { 0.0 })).collect();
        let seen = Tensor::from_vec(seen, (b, 1, l, 1), &dev).unwrap();
        let w = Tensor::randn(0f32, 1.0, (b, h, l, d), &dev).unwrap().broadcast_mul(&seen).unwrap();
        let scale = 1.0 / (d as f64).sqrt();
        let fused = causal_attention(&q, &k, &v, scale, key_start).unwrap();
        let reference = composed(&q, &k, &v, scale, key_start).broadcast_mul(&seen).unwrap();
        let case = format!("b={b} h={h} kvh={kvh} l={l} t={t} d={d} key_start={key_start:?}");
        assert!(max_diff(&fused, &reference) < 2e-5, "values differ at {case}: {}", max_diff(&fused, &reference));
        let gf = (&fused * &w).unwrap().sum_all().unwrap().backward().unwrap();
        let gr = (&reference * &w).unwrap().sum_all().unwrap().backward().unwrap();
        for (name, var) in [("q", &q), ("k", &k), ("v", &v)] {
            let (a, b) = (gf.get(var.as_tensor()).unwrap(), gr.get(var.as_tensor()).unwrap());
            assert!(max_diff(a, b) < 2e-4, "d{name} differs at {case}: {}", max_diff(a, b));
        }
    }

    #[test]
    fn values_and_gradients_equal_the_composed_path_within_one_tile() {
        // GQA (4 query heads on 2 key/value heads), a cache offset (T > L), d not a multiple of 8.
        for (l, t, d) in [(7, 7, 12), (5, 9, 16), (1, 6, 8)] {
            check(2, 4, 2, l, t, d, &[]);
        }
    }

    #[test]
    fn values_and_gradients_equal_the_composed_path_across_tiles() {
        // Lengths that are not multiples of the tiles, a cache offset that moves the diagonal off
        // the tile grid, a single query row after a long cache, GQA ratios 1 and 7.
        check(1, 2, 2, 200, 200, 16, &[]);
        check(1, 7, 1, 130, 300, 32, &[]);
        check(1, 14, 2, 1, 257, 64, &[]);
        check(2, 4, 2, 65, 129, 8, &[]);
    }

    #[test]
    fn left_padded_rows_never_see_their_padding() {
        // Batched decoding (one query row after a left-padded cache) and a padded prefill, with
        // padding that ends inside a key tile and one that covers whole tiles.
        check(3, 4, 2, 1, 300, 16, &[0, 5, 170]);
        check(2, 4, 2, 150, 150, 16, &[3, 140]);
    }

    #[test]
    fn exp_approx_is_within_two_ulps_of_libm_over_softmax_range() {
        let mut worst = 0f32;
        for i in 0..=200_000 {
            let x = -87.0 + 87.0 * i as f32 / 200_000.0;
            let (a, b) = (exp_approx(x), x.exp());
            worst = worst.max((a - b).abs() / b);
        }
        assert!(worst < 2.5e-7, "relative error {worst}");
        assert_eq!(exp_approx(0.0), 1.0);
        assert!(exp_approx(f32::NEG_INFINITY) < 1e-37);
    }
}

#[cfg(test)]
mod timing {
    use super::*;
    use std::time::Instant;

    /// `cargo test -p precritic-critics --release --lib attention::timing -- --ignored --nocapture`
    #[test]
    #[ignore = "timing, not a check"]
    fn kernel_times() {
        let mut seed = 1u32;
        let mut rand = |n: usize| -> Vec<f32> {
            (0..n)
                .map(|_| {
                    seed = seed.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                    (seed >> 8) as f32 / (1u32 << 24) as f32 - 0.5
                })
                .collect()
        };
        for (h, kvh, l, d) in [(4, 2, 3584, 16), (4, 2, 1024, 16), (14, 2, 512, 64), (4, 2, 1400, 32)] {
            let dims = Dims { b: 1, h, kvh, l, t: l, d };
            let (q, k, v, g) = (rand(h * l * d), rand(kvh * l * d), rand(kvh * l * d), rand(h * l * d));
            let scale = 1.0 / (d as f32).sqrt();
            let (o, lse) = forward(&q, &k, &v, dims, scale, &[]);
            // The fastest of several runs: this machine's neighbours move single runs by 30 %.
            let fastest = |f: &dyn Fn()| {
                (0..8)
                    .map(|_| {
                        let t0 = Instant::now();
                        f();
                        t0.elapsed().as_secs_f64()
                    })
                    .fold(f64::INFINITY, f64::min)
            };
            let fwd = fastest(&|| {
                std::hint::black_box(forward(&q, &k, &v, dims, scale, &[]));
            });
            let bwd = fastest(&|| {
                std::hint::black_box(backward(&q, &k, &v, &o, &g, &lse, dims, scale, &[]));
            });
            let flops = 2.0 * (h * l * l * d) as f64; // QKᵀ and PV over the causal half
            println!("h={h} kvh={kvh} l={l} d={d}: forward {:.2} ms ({:.1} GFLOP/s), backward {:.2} ms", fwd * 1e3, flops / fwd / 1e9, bwd * 1e3);
        }
    }
}
