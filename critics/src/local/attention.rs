//! Fused causal attention for the decoder on CPU in f32, forward and backward, as a candle
//! custom op: no `[heads, L, T]` score tensor is ever materialised (rows are processed one at a
//! time, the softmax statistics kept per row and recomputed in the backward pass, as
//! FlashAttention does), keys past a row's position are never visited, grouped-query heads read
//! their key/value head in place, and the work is spread over the cores with rayon.
//!
//! Why: composed from candle ops, attention over a 3 500-token critic prompt spends most of a
//! training step in single-threaded element-wise passes over `heads × L²` scores (mask, max,
//! exp, sum, divide — and as many again backwards), and holds them all for the backward pass.
//! Checked against the composed path, values and gradients, in this module's tests.

use candle_core::{CpuStorage, CustomOp3, Layout, Shape, Tensor};
use rayon::prelude::*;

/// `softmax(q kᵀ · scale + causal) v` for `q` `[B, H, L, d]` and `k`, `v` `[B, KVH, T, d]`, where
/// query row `i` sees keys `0 ..= i + (T − L)` and head `h` reads key/value head `h / (H / KVH)`.
#[derive(Debug, Clone, Copy)]
pub(crate) struct CausalAttention {
    pub(crate) scale: f32,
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

#[inline]
fn dot(a: &[f32], b: &[f32]) -> f32 {
    // Eight independent partial sums, so the loop vectorises (a single running sum of f32 cannot
    // be reassociated by the compiler).
    let mut acc = [0f32; 8];
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for i in 0..8 {
            acc[i] += x[i] * y[i];
        }
    }
    let mut s: f32 = acc.iter().sum();
    for (x, y) in ra.iter().zip(rb) {
        s += x * y;
    }
    s
}

#[inline]
fn axpy(y: &mut [f32], a: f32, x: &[f32]) {
    for (yi, xi) in y.iter_mut().zip(x) {
        *yi += a * xi;
    }
}

fn contiguous<'a>(s: &'a CpuStorage, l: &Layout) -> candle_core::Result<&'a [f32]> {
    let data = s.as_slice::<f32>()?;
    match l.contiguous_offsets() {
        Some((a, b)) => Ok(&data[a..b]),
        None => candle_core::bail!("fused attention needs contiguous inputs"),
    }
}

/// `[rows, d]` → `[d, rows]`: per feature, one contiguous vector over positions, so the inner
/// loops below run over long vectors (they vectorise) instead of `d`-long dot products.
fn transpose(x: &[f32], rows: usize, d: usize) -> Vec<f32> {
    let mut t = vec![0f32; x.len()];
    for r in 0..rows {
        for c in 0..d {
            t[c * rows + r] = x[r * d + c];
        }
    }
    t
}

/// One query row's probabilities over its `visible` keys (`kt` is `[d, t]`), into `probs`.
fn row_probs(q: &[f32], kt: &[f32], t: usize, visible: usize, scale: f32, probs: &mut Vec<f32>) {
    probs.clear();
    probs.resize(visible, 0.0);
    for (c, &qc) in q.iter().enumerate() {
        axpy(probs, qc * scale, &kt[c * t..c * t + visible]);
    }
    let max = probs.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let mut sum = 0f32;
    for p in probs.iter_mut() {
        *p = (*p - max).exp();
        sum += *p;
    }
    let inv = 1.0 / sum;
    for p in probs.iter_mut() {
        *p *= inv;
    }
}

fn forward(q: &[f32], k: &[f32], v: &[f32], dims: Dims, scale: f32) -> Vec<f32> {
    let Dims { h, kvh, l, t, d, .. } = dims;
    let rep = dims.rep();
    // Keys and values transposed once per (batch, kv head).
    let kts: Vec<Vec<f32>> = (0..dims.b * kvh).map(|i| transpose(&k[i * t * d..(i + 1) * t * d], t, d)).collect();
    let vts: Vec<Vec<f32>> = (0..dims.b * kvh).map(|i| transpose(&v[i * t * d..(i + 1) * t * d], t, d)).collect();
    let mut out = vec![0f32; q.len()];
    // One task per (batch, head): each writes its own rows of the output.
    out.par_chunks_mut(l * d).enumerate().for_each(|(bh, o)| {
        let (bi, hi) = (bh / h, bh % h);
        let kv = bi * kvh + hi / rep;
        let (kt, vt) = (&kts[kv], &vts[kv]);
        let qs = &q[bh * l * d..(bh + 1) * l * d];
        let mut probs = Vec::with_capacity(t);
        for i in 0..l {
            let visible = i + dims.offset() + 1;
            row_probs(&qs[i * d..(i + 1) * d], kt, t, visible, scale, &mut probs);
            let row = &mut o[i * d..(i + 1) * d];
            for (c, out) in row.iter_mut().enumerate() {
                *out = dot(&probs, &vt[c * t..c * t + visible]);
            }
        }
    });
    out
}

/// Gradients of q, k, v given the output `o` and its gradient `g`.
fn backward(q: &[f32], k: &[f32], v: &[f32], o: &[f32], g: &[f32], dims: Dims, scale: f32) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let Dims { h, kvh, l, t, d, .. } = dims;
    let rep = dims.rep();
    let mut dq = vec![0f32; q.len()];
    let mut dk = vec![0f32; k.len()];
    let mut dv = vec![0f32; v.len()];
    // One task per (batch, key/value head): it owns that head's dk and dv (accumulated
    // transposed, then written back), and the dq rows of the query heads that read it.
    dq.par_chunks_mut(rep * l * d).zip(dk.par_chunks_mut(t * d).zip(dv.par_chunks_mut(t * d))).enumerate().for_each(|(bk, (dq_group, (dk_head, dv_head)))| {
        let (bi, ki) = (bk / kvh, bk % kvh);
        let kv = (bi * kvh + ki) * t * d;
        let (kt, vt) = (transpose(&k[kv..kv + t * d], t, d), transpose(&v[kv..kv + t * d], t, d));
        let (mut dkt, mut dvt) = (vec![0f32; t * d], vec![0f32; t * d]);
        let mut probs = Vec::with_capacity(t);
        let mut ds = Vec::with_capacity(t);
        for r in 0..rep {
            let head = (bi * h + ki * rep + r) * l * d;
            for i in 0..l {
                let at = head + i * d;
                let (qi, oi, gi) = (&q[at..at + d], &o[at..at + d], &g[at..at + d]);
                let visible = i + dims.offset() + 1;
                row_probs(qi, &kt, t, visible, scale, &mut probs);
                let delta = dot(gi, oi);
                // dp_j = g · v_j, over all visible j at once.
                ds.clear();
                ds.resize(visible, 0.0);
                for (c, &gc) in gi.iter().enumerate() {
                    axpy(&mut ds, gc, &vt[c * t..c * t + visible]);
                }
                for (dsj, &p) in ds.iter_mut().zip(probs.iter()) {
                    *dsj = p * (*dsj - delta) * scale;
                }
                let dqi = &mut dq_group[(r * l + i) * d..(r * l + i + 1) * d];
                for c in 0..d {
                    dqi[c] += dot(&ds, &kt[c * t..c * t + visible]);
                    axpy(&mut dkt[c * t..c * t + visible], qi[c], &ds);
                    axpy(&mut dvt[c * t..c * t + visible], gi[c], &probs);
                }
            }
        }
        for j in 0..t {
            for c in 0..d {
                dk_head[j * d + c] = dkt[c * t + j];
                dv_head[j * d + c] = dvt[c * t + j];
            }
        }
    });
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
        let out = forward(contiguous(s1, l1)?, contiguous(s2, l2)?, contiguous(s3, l3)?, dims, self.scale);
        Ok((CpuStorage::F32(out), l1.shape().clone()))
    }

    fn bwd(&self, q: &Tensor, k: &Tensor, v: &Tensor, res: &Tensor, grad: &Tensor) -> candle_core::Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let host = |t: &Tensor| -> candle_core::Result<Vec<f32>> { t.contiguous()?.flatten_all()?.to_vec1::<f32>() };
        let (b, h, l, d) = q.dims4()?;
        let (_, kvh, t, _) = k.dims4()?;
        let dims = Dims { b, h, kvh, l, t, d };
        let (dq, dk, dv) = backward(&host(q)?, &host(k)?, &host(v)?, &host(res)?, &host(grad)?, dims, self.scale);
        let dev = q.device();
        Ok((Some(Tensor::from_vec(dq, q.shape(), dev)?), Some(Tensor::from_vec(dk, k.shape(), dev)?), Some(Tensor::from_vec(dv, v.shape(), dev)?)))
    }
}

/// Whether the fused op can run these tensors (CPU, f32).
pub(crate) fn supported(q: &Tensor) -> bool {
    q.device().is_cpu() && q.dtype() == candle_core::DType::F32
}

/// Fused causal attention (see [`CausalAttention`]).
pub(crate) fn causal_attention(q: &Tensor, k: &Tensor, v: &Tensor, scale: f64) -> candle_core::Result<Tensor> {
    q.contiguous()?.apply_op3(&k.contiguous()?, &v.contiguous()?, CausalAttention { scale: scale as f32 })
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Var, D};

    /// The composed reference: explicit scores, additive causal mask, softmax.
    fn composed(q: &Tensor, k: &Tensor, v: &Tensor, scale: f64) -> Tensor {
        let (b, h, l, d) = q.dims4().unwrap();
        let (_, kvh, t, _) = k.dims4().unwrap();
        let rep = h / kvh;
        let expand = |x: &Tensor| x.unsqueeze(2).unwrap().expand((b, kvh, rep, t, d)).unwrap().reshape((b, h, t, d)).unwrap();
        let (k, v) = (expand(k), expand(v));
        let off = t - l;
        let mask: Vec<f32> = (0..l).flat_map(|i| (0..t).map(move |j| if j > i + off { f32::NEG_INFINITY } else { 0.0 })).collect();
        let mask = Tensor::from_vec(mask, (1, 1, l, t), q.device()).unwrap();
        let s = (q.matmul(&k.t().unwrap()).unwrap() * scale).unwrap().broadcast_add(&mask).unwrap();
        candle_nn::ops::softmax(&s, D::Minus1).unwrap().matmul(&v).unwrap()
    }

    fn max_diff(a: &Tensor, b: &Tensor) -> f32 {
        (a - b).unwrap().abs().unwrap().flatten_all().unwrap().max(0).unwrap().to_scalar::<f32>().unwrap()
    }

    #[test]
    fn values_and_gradients_equal_the_composed_path() {
        let dev = Device::Cpu;
        // GQA (4 query heads on 2 key/value heads), a cache offset (T > L), d not a multiple of 8.
        for (l, t, d) in [(7, 7, 12), (5, 9, 16), (1, 6, 8)] {
            let q = Var::randn(0f32, 1.0, (2, 4, l, d), &dev).unwrap();
            let k = Var::randn(0f32, 1.0, (2, 2, t, d), &dev).unwrap();
            let v = Var::randn(0f32, 1.0, (2, 2, t, d), &dev).unwrap();
            let w = Tensor::randn(0f32, 1.0, (2, 4, l, d), &dev).unwrap();
            let scale = 1.0 / (d as f64).sqrt();
            let fused = causal_attention(&q, &k, &v, scale).unwrap();
            let reference = composed(&q, &k, &v, scale);
            assert!(max_diff(&fused, &reference) < 1e-5, "values differ at l={l} t={t}");
            let gf = (&fused * &w).unwrap().sum_all().unwrap().backward().unwrap();
            let gr = (&reference * &w).unwrap().sum_all().unwrap().backward().unwrap();
            for (name, var) in [("q", &q), ("k", &k), ("v", &v)] {
                let (a, b) = (gf.get(var.as_tensor()).unwrap(), gr.get(var.as_tensor()).unwrap());
                assert!(max_diff(a, b) < 1e-4, "d{name} differs at l={l} t={t}: {}", max_diff(a, b));
            }
        }
    }
}
