//! Qwen2.5-VL in candle: the vision tower (patch embedding as a matmul, 2-D RoPE, window
//! attention with full attention at the configured blocks, RMSNorm, SwiGLU with bias, the patch
//! merger with exact-erf GELU) and the Qwen2 decoder with multimodal RoPE, `get_rope_index`, a KV
//! cache and `rope_delta` decoding. Follows transformers' `modeling_qwen2_5_vl.py` (see
//! `shared/reference/models-and-training.md` §1); index bookkeeping (windows, positions) is done
//! on the CPU in plain integers.

use std::collections::HashMap;
use std::path::Path;
use std::sync::Arc;

use candle_core::quantized::{GgmlDType, QTensor};
use candle_core::{DType, Device, Tensor, Var, D};

use super::config::QwenVlConfig;
use super::quant::{Embedding, GgufDecoder, QLinear, Quant, QuantSummary};
use super::LocalError;

type Result<T> = std::result::Result<T, LocalError>;

/// The checkpoint's tensors, under one naming (`model.*`, `visual.*`, `lm_head.*`).
struct Weights {
    map: HashMap<String, Tensor>,
    dtype: DType,
    source: String,
    /// The decoder's tensors when they come from a GGUF file instead.
    gguf: Option<GgufDecoder>,
}

impl Weights {
    fn load(dir: &Path, dtype: DType, device: &Device, gguf: Option<GgufDecoder>) -> Result<Self> {
        let mut files: Vec<_> = std::fs::read_dir(dir)
            .map_err(|e| LocalError::Io(format!("{}: {e}", dir.display())))?
            .flatten()
            .map(|e| e.path())
            .filter(|p| p.extension().is_some_and(|x| x == "safetensors") && p.file_name().is_some_and(|n| n.to_string_lossy().starts_with("model")))
            .collect();
        files.sort();
        if files.is_empty() {
            return Err(LocalError::Io(format!("{}: no model*.safetensors", dir.display())));
        }
        let mut map = HashMap::new();
        for f in &files {
            let tensors = candle_core::safetensors::load(f, device).map_err(|e| LocalError::Io(format!("{}: {e}", f.display())))?;
            for (name, t) in tensors {
                // Checkpoints saved by newer transformers nest the decoder and the tower under `model.`.
                let name = if let Some(rest) = name.strip_prefix("model.language_model.") {
                    format!("model.{rest}")
                } else if let Some(rest) = name.strip_prefix("model.visual.") {
                    format!("visual.{rest}")
                } else {
                    name
                };
                // With a GGUF decoder only the vision tower comes from the checkpoint.
                if gguf.is_none() || name.starts_with("visual.") {
                    map.insert(name, t);
                }
            }
        }
        Ok(Weights { map, dtype, source: dir.display().to_string(), gguf })
    }

    fn get(&self, name: &str) -> Result<Tensor> {
        if let Some(g) = self.gguf.as_ref().filter(|_| !name.starts_with("visual.")) {
            let q = g
                .tensors
                .get(name)
                .ok_or_else(|| LocalError::MissingTensor { dir: g.source.clone(), name: super::quant::gguf_name(name).unwrap_or_else(|| name.to_string()) })?;
            return Ok(q.dequantize(&q.device())?.to_dtype(self.dtype)?);
        }
        let t = self.map.get(name).ok_or_else(|| LocalError::MissingTensor { dir: self.source.clone(), name: name.to_string() })?;
        Ok(t.to_dtype(self.dtype)?)
    }

    /// A GGUF decoder tensor kept in its block format; `None` for dense ones (f32, f16).
    fn quantized(&self, name: &str) -> Option<Arc<QTensor>> {
        let q = self.gguf.as_ref()?.tensors.get(name)?;
        (!matches!(q.dtype(), GgmlDType::F32 | GgmlDType::F16 | GgmlDType::BF16)).then(|| q.clone())
    }

    fn linear(&self, prefix: &str, bias: bool) -> Result<Linear> {
        let name = format!("{prefix}.weight");
        let w = match self.quantized(&name) {
            Some(q) => Weight::Quantized(QLinear::from_qtensor(q)?),
            None => Weight::Dense(self.get(&name)?.t()?.contiguous()?),
        };
        Ok(Linear { w, b: if bias { Some(self.get(&format!("{prefix}.bias"))?) } else { None }, lora: None })
    }

    fn norm(&self, name: &str, eps: f64) -> Result<RmsNorm> {
        Ok(RmsNorm { w: self.get(name)?, eps })
    }
}

/// A decoder tensor full-parameter training updates ([`QwenVl::trainable_decoder`]).
#[derive(Debug, Clone)]
pub struct TrainableTensor {
    /// Its name in the checkpoint (`model.layers.0.self_attn.q_proj.weight`, `lm_head.weight`).
    pub name: String,
    /// The values the model reads: a projection's `W^T` `[in, out]`, anything else as stored.
    pub var: Var,
    /// Whether the model holds the checkpoint's tensor transposed (projections).
    pub transposed: bool,
}

impl TrainableTensor {
    /// The tensor as the checkpoint stores it.
    pub fn checkpoint_value(&self) -> Result<Tensor> {
        let t = self.var.as_tensor().detach();
        Ok(if self.transposed { t.t()?.contiguous()? } else { t })
    }
}

/// `x W^T + b`, with `W^T` stored, plus a LoRA adapter's `(α/r)·B A x` when one is attached.
#[derive(Debug, Clone)]
pub(crate) struct Linear {
    w: Weight,
    b: Option<Tensor>,
    pub(crate) lora: Option<Lora>,
}

/// A projection's weight: `W^T` `[in, out]` dense, or `W` in a block format.
#[derive(Debug, Clone)]
enum Weight {
    Dense(Tensor),
    Quantized(QLinear),
}

/// A LoRA adapter on a [`Linear`]: `A` `[r, in]` and `B` `[out, r]` as PEFT stores them (f32,
/// trainable when they are `Var`s), scaled by `α/r`.
#[derive(Debug, Clone)]
pub(crate) struct Lora {
    pub(crate) a: Tensor,
    pub(crate) b: Tensor,
    pub(crate) scale: f64,
    pub(crate) dropout: f64,
    /// Distinguishes this layer's dropout masks from every other layer's.
    pub(crate) salt: u64,
}

impl Linear {
    /// Input and output widths.
    pub(crate) fn shape(&self) -> Result<(usize, usize)> {
        match &self.w {
            Weight::Dense(w) => Ok(w.dims2()?),
            Weight::Quantized(q) => Ok(q.shape()),
        }
    }

    /// `W^T` `[in, out]` as loaded; an error for a quantized weight (nothing merges into one).
    pub(crate) fn weight_t(&self) -> Result<&Tensor> {
        match &self.w {
            Weight::Dense(w) => Ok(w),
            Weight::Quantized(_) => Err(LocalError::Config("an adapter cannot be merged into quantized weights: merge it first, then quantize".into())),
        }
    }

    /// Replace `W^T` (a merge).
    pub(crate) fn set_weight_t(&mut self, w: Tensor) {
        self.w = Weight::Dense(w);
    }

    /// Quantize a dense weight in place; `None` when its width takes no block format.
    fn quantize(&mut self, quant: Quant) -> Result<Option<(GgmlDType, usize)>> {
        let Weight::Dense(w) = &self.w else { return Ok(None) };
        let (inp, out) = w.dims2()?;
        let Some(dtype) = quant.for_width(inp) else { return Ok(None) };
        self.w = Weight::Quantized(QLinear::quantize(&w.t()?, dtype)?);
        Ok(Some((dtype, inp * out)))
    }

    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.forward_mode(x, Mode::BASE)
    }

    fn forward_mode(&self, x: &Tensor, mode: Mode) -> Result<Tensor> {
        let dims = x.dims().to_vec();
        let (rows, width) = (dims[..dims.len() - 1].iter().product::<usize>(), dims[dims.len() - 1]);
        let flat = x.reshape((rows, width))?;
        let mut y = match &self.w {
            Weight::Dense(w) if flat.track_op() && !w.is_variable() && flat.device().is_cpu() && flat.dtype() == DType::F32 => frozen_matmul(&flat, w)?,
            Weight::Dense(w) => flat.matmul(w)?,
            Weight::Quantized(_) if mode.train => {
                return Err(LocalError::Config("quantized weights are for inference: train on the checkpoint's own weights".into()))
            }
            Weight::Quantized(q) => q.forward(&flat)?.to_dtype(flat.dtype())?,
        };
        if let Some(b) = &self.b {
            y = y.broadcast_add(b)?;
        }
        if let (true, Some(lora)) = (mode.adapters, &self.lora) {
            let mut input = flat.to_dtype(DType::F32)?;
            if mode.train && lora.dropout > 0.0 {
                input = (input * dropout_mask(rows, width, lora.dropout, mode.dropout_seed ^ lora.salt, x.device())?)?;
            }
            // Outside training the adapters are constants: detached, no pass records a graph (a
            // KV cache built from tracked tensors would chain every decoding step's tensors).
            let (a, b) = if mode.train { (lora.a.clone(), lora.b.clone()) } else { (lora.a.detach(), lora.b.detach()) };
            let delta = (input.matmul(&a.t()?)?.matmul(&b.t()?)? * lora.scale)?;
            let delta = delta.to_dtype(y.dtype())?;
            y = (y + delta)?;
        }
        let mut out = dims;
        let last = out.len() - 1;
        out[last] = y.dim(1)?;
        Ok(y.reshape(out)?)
    }
}

/// `x · w` for a weight no gradient is wanted for (a frozen base weight under LoRA, the LM
/// head): the same values, but its backward pass computes only `x`'s gradient. candle's matmul
/// backward also computes the weight's (`xᵀ · grad`, as many flops as the forward product) and
/// accumulates it into a weight-sized zero tensor — for the 151 936 x 896 LM head alone half a
/// gigabyte a step — which PEFT, with `requires_grad=False`, never does. (CPU and f32 only.)
fn frozen_matmul(x: &Tensor, w: &Tensor) -> Result<Tensor> {
    let product = x.detach().matmul(w)?;
    Ok(x.apply_op1(FrozenMatmul { w: w.clone(), product: std::sync::Mutex::new(Some(product)) })?)
}

/// The op of [`frozen_matmul`]: forward, the product already computed (handed over once, so the
/// graph holds it only as this op's output); backward, `grad · wᵀ`.
struct FrozenMatmul {
    w: Tensor,
    product: std::sync::Mutex<Option<Tensor>>,
}

impl candle_core::CustomOp1 for FrozenMatmul {
    fn name(&self) -> &'static str {
        "precritic-frozen-matmul"
    }

    fn cpu_fwd(&self, _: &candle_core::CpuStorage, _: &candle_core::Layout) -> candle_core::Result<(candle_core::CpuStorage, candle_core::Shape)> {
        let product = self.product.lock().map_err(|_| candle_core::Error::Msg("frozen matmul: poisoned".into()))?.take();
        let Some(product) = product else { candle_core::bail!("frozen matmul: run twice") };
        let shape = product.shape().clone();
        Ok((candle_core::CpuStorage::F32(product.flatten_all()?.to_vec1::<f32>()?), shape))
    }

    fn bwd(&self, _: &Tensor, _: &Tensor, grad: &Tensor) -> candle_core::Result<Option<Tensor>> {
        Ok(Some(grad.matmul(&self.w.t()?)?))
    }
}

/// Inverted dropout's mask `[rows, width]`: 0 with probability `p`, else `1/(1-p)`, from a seeded
/// generator so a resumed run draws the masks an uninterrupted one does.
fn dropout_mask(rows: usize, width: usize, p: f64, seed: u64, device: &Device) -> Result<Tensor> {
    let mut rng = harness::rng::Rng::new(seed);
    let keep = (1.0 / (1.0 - p)) as f32;
    let values: Vec<f32> = (0..rows * width).map(|_| if rng.next_f64() < p { 0.0 } else { keep }).collect();
    Ok(Tensor::from_vec(values, (rows, width), device)?)
}

/// RMSNorm computed in f32, as `Qwen2RMSNorm`.
#[derive(Debug, Clone)]
struct RmsNorm {
    w: Tensor,
    eps: f64,
}

impl RmsNorm {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let dtype = x.dtype();
        let xf = x.to_dtype(DType::F32)?;
        let var = xf.sqr()?.mean_keepdim(D::Minus1)?;
        let normed = xf.broadcast_mul(&(var + self.eps)?.sqrt()?.recip()?)?;
        Ok(normed.to_dtype(dtype)?.broadcast_mul(&self.w)?)
    }
}

fn rotate_half(x: &Tensor) -> Result<Tensor> {
    let d = x.dim(D::Minus1)?;
    let x1 = x.narrow(D::Minus1, 0, d / 2)?;
    let x2 = x.narrow(D::Minus1, d / 2, d - d / 2)?;
    Ok(Tensor::cat(&[&x2.neg()?, &x1], D::Minus1)?)
}

/// `x cos + rotate_half(x) sin` in f32; `cos`/`sin` broadcast over the head axis.
fn apply_rope(x: &Tensor, cos: &Tensor, sin: &Tensor) -> Result<Tensor> {
    let dtype = x.dtype();
    let xf = x.to_dtype(DType::F32)?;
    let out = (xf.broadcast_mul(cos)? + rotate_half(&xf)?.broadcast_mul(sin)?)?;
    Ok(out.to_dtype(dtype)?)
}

/// Softmax attention of `q` `[h, n, d]` over `k`, `v` `[h, m, d]`, with an optional additive mask
/// `[n, m]`; the softmax is taken in f32.
fn attention(q: &Tensor, k: &Tensor, v: &Tensor, scale: f64, mask: Option<&Tensor>) -> Result<Tensor> {
    // Query rows in chunks: a full-attention block over a 1920x1080 screenshot has ~10k patches,
    // and [heads, n, n] scores at once would take gigabytes. Rows are independent, so chunking
    // changes no number.
    const CHUNK: usize = 1024;
    let n = q.dim(1)?;
    if n <= CHUNK {
        return attention_rows(q, k, v, scale, mask);
    }
    let mut parts = Vec::with_capacity(n.div_ceil(CHUNK));
    for start in (0..n).step_by(CHUNK) {
        let len = CHUNK.min(n - start);
        let m = mask.map(|m| m.narrow(0, start, len)).transpose()?;
        parts.push(attention_rows(&q.narrow(1, start, len)?.contiguous()?, k, v, scale, m.as_ref())?);
    }
    Ok(Tensor::cat(&parts, 1)?)
}

fn attention_rows(q: &Tensor, k: &Tensor, v: &Tensor, scale: f64, mask: Option<&Tensor>) -> Result<Tensor> {
    let dtype = q.dtype();
    let mut scores = (q.matmul(&k.t()?)? * scale)?.to_dtype(DType::F32)?;
    if let Some(m) = mask {
        scores = scores.broadcast_add(m)?;
    }
    let probs = candle_nn::ops::softmax_last_dim(&scores)?.to_dtype(dtype)?;
    Ok(probs.matmul(v)?)
}

struct VisionBlock {
    norm1: RmsNorm,
    norm2: RmsNorm,
    qkv: Linear,
    proj: Linear,
    gate: Linear,
    up: Linear,
    down: Linear,
}

/// The vision tower.
struct Vision {
    patch: Tensor,
    blocks: Vec<VisionBlock>,
    ln_q: RmsNorm,
    mlp0: Linear,
    mlp2: Linear,
    heads: usize,
    head_dim: usize,
    merge: usize,
    window_merged: usize,
    full: Vec<usize>,
}

/// Window bookkeeping for a batch of images: the merged-token order and segment boundaries.
#[derive(Debug, Clone, PartialEq)]
pub struct WindowIndex {
    /// Merged-token indices in window order.
    pub window_index: Vec<usize>,
    /// Window boundaries in patch rows (deduplicated).
    pub cu_window_seqlens: Vec<usize>,
    /// Image boundaries in patch rows.
    pub cu_seqlens: Vec<usize>,
}

/// transformers' `get_window_index` (plus the per-image `cu_seqlens`).
pub fn window_index(grids: &[[usize; 3]], merge: usize, window_merged: usize) -> WindowIndex {
    let unit = merge * merge;
    let mut window_index = Vec::new();
    let mut cu = vec![0usize];
    let mut offset = 0;
    let mut cu_seqlens = vec![0usize];
    for &[t, gh, gw] in grids {
        let (h, w) = (gh / merge, gw / merge);
        let (pad_h, pad_w) = (window_merged - h % window_merged, window_merged - w % window_merged);
        let (nh, nw) = ((h + pad_h) / window_merged, (w + pad_w) / window_merged);
        for tt in 0..t {
            for wy in 0..nh {
                for wx in 0..nw {
                    let mut count = 0;
                    for iy in 0..window_merged {
                        for ix in 0..window_merged {
                            let (y, x) = (wy * window_merged + iy, wx * window_merged + ix);
                            if y < h && x < w {
                                window_index.push(offset + tt * h * w + y * w + x);
                                count += 1;
                            }
                        }
                    }
                    let last = *cu.last().unwrap_or(&0);
                    cu.push(last + count * unit);
                }
            }
            let last = *cu_seqlens.last().unwrap_or(&0);
            cu_seqlens.push(last + gh * gw);
        }
        offset += t * h * w;
    }
    cu.dedup();
    WindowIndex { window_index, cu_window_seqlens: cu, cu_seqlens }
}

impl Vision {
    fn load(w: &Weights, cfg: &QwenVlConfig) -> Result<Self> {
        let v = &cfg.vision;
        let patch = w.get("visual.patch_embed.proj.weight")?.reshape((v.hidden_size, v.patch_dim()))?.t()?.contiguous()?;
        let blocks = (0..v.depth)
            .map(|i| {
                let p = format!("visual.blocks.{i}");
                Ok(VisionBlock {
                    norm1: w.norm(&format!("{p}.norm1.weight"), 1e-6)?,
                    norm2: w.norm(&format!("{p}.norm2.weight"), 1e-6)?,
                    qkv: w.linear(&format!("{p}.attn.qkv"), true)?,
                    proj: w.linear(&format!("{p}.attn.proj"), true)?,
                    gate: w.linear(&format!("{p}.mlp.gate_proj"), true)?,
                    up: w.linear(&format!("{p}.mlp.up_proj"), true)?,
                    down: w.linear(&format!("{p}.mlp.down_proj"), true)?,
                })
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Vision {
            patch,
            blocks,
            ln_q: w.norm("visual.merger.ln_q.weight", 1e-6)?,
            mlp0: w.linear("visual.merger.mlp.0", true)?,
            mlp2: w.linear("visual.merger.mlp.2", true)?,
            heads: v.num_heads,
            head_dim: v.head_dim(),
            merge: v.spatial_merge_size,
            window_merged: v.window_size / v.spatial_merge_size / v.patch_size,
            full: v.fullatt_block_indexes.clone(),
        })
    }

    /// 2-D rotary angles per patch row, `[N, head_dim / 2]`, in pixel-values order.
    fn rotary(&self, grids: &[[usize; 3]]) -> Vec<f32> {
        let dim = self.head_dim / 2;
        let inv: Vec<f64> = (0..dim / 2).map(|i| 1.0 / 10000f64.powf((2 * i) as f64 / dim as f64)).collect();
        let mut out = Vec::new();
        for &[t, gh, gw] in grids {
            for _ in 0..t {
                for bh in 0..gh / self.merge {
                    for bw in 0..gw / self.merge {
                        for ih in 0..self.merge {
                            for iw in 0..self.merge {
                                let (h, w) = ((bh * self.merge + ih) as f64, (bw * self.merge + iw) as f64);
                                // outer(arange, inv_freq) in f32, as torch computes it
                                out.extend(inv.iter().map(|f| (h as f32) * (*f as f32)));
                                out.extend(inv.iter().map(|f| (w as f32) * (*f as f32)));
                            }
                        }
                    }
                }
            }
        }
        out
    }

    fn forward(&self, pixel_values: &Tensor, grids: &[[usize; 3]]) -> Result<Tensor> {
        let device = pixel_values.device().clone();
        let dtype = self.patch.dtype();
        let n = pixel_values.dim(0)?;
        let mut x = pixel_values.to_dtype(dtype)?.matmul(&self.patch)?;
        let hidden = x.dim(1)?;
        let unit = self.merge * self.merge;
        let win = window_index(grids, self.merge, self.window_merged);
        let order = Tensor::from_vec(win.window_index.iter().map(|&i| i as u32).collect::<Vec<_>>(), win.window_index.len(), &device)?;
        x = x.reshape((n / unit, unit * hidden))?.index_select(&order, 0)?.reshape((n, hidden))?;
        // Rotary angles, reordered the same way, then cos/sin of cat(angles, angles).
        let rot = self.rotary(grids);
        let half = self.head_dim / 2;
        let mut reordered = Vec::with_capacity(rot.len());
        for &mi in &win.window_index {
            reordered.extend_from_slice(&rot[mi * unit * half..(mi + 1) * unit * half]);
        }
        let angles = Tensor::from_vec(reordered, (n, half), &device)?;
        let emb = Tensor::cat(&[&angles, &angles], 1)?;
        let (cos, sin) = (emb.cos()?.unsqueeze(1)?, emb.sin()?.unsqueeze(1)?);
        let scale = 1.0 / (self.head_dim as f64).sqrt();
        for (i, b) in self.blocks.iter().enumerate() {
            let cu = if self.full.contains(&i) { &win.cu_seqlens } else { &win.cu_window_seqlens };
            let h = b.norm1.forward(&x)?;
            let qkv = b.qkv.forward(&h)?.reshape((n, 3, self.heads, self.head_dim))?;
            let q = apply_rope(&qkv.narrow(1, 0, 1)?.squeeze(1)?, &cos, &sin)?.transpose(0, 1)?.contiguous()?;
            let k = apply_rope(&qkv.narrow(1, 1, 1)?.squeeze(1)?, &cos, &sin)?.transpose(0, 1)?.contiguous()?;
            let v = qkv.narrow(1, 2, 1)?.squeeze(1)?.transpose(0, 1)?.contiguous()?;
            let mut parts = Vec::with_capacity(cu.len());
            for seg in cu.windows(2) {
                let (s, len) = (seg[0], seg[1] - seg[0]);
                if len == 0 {
                    continue;
                }
                parts.push(attention(&q.narrow(1, s, len)?, &k.narrow(1, s, len)?, &v.narrow(1, s, len)?, scale, None)?);
            }
            let a = Tensor::cat(&parts, 1)?.transpose(0, 1)?.reshape((n, hidden))?;
            x = (x + b.proj.forward(&a)?)?;
            let h = b.norm2.forward(&x)?;
            let m = b.down.forward(&(b.gate.forward(&h)?.silu()? * b.up.forward(&h)?)?)?;
            x = (x + m)?;
        }
        let merged = self.ln_q.forward(&x)?.reshape((n / unit, unit * hidden))?;
        let out = self.mlp2.forward(&self.mlp0.forward(&merged)?.gelu_erf()?)?;
        // Back to raster order of the merged grid.
        let mut reverse = vec![0u32; win.window_index.len()];
        for (pos, &mi) in win.window_index.iter().enumerate() {
            reverse[mi] = pos as u32;
        }
        let reverse = Tensor::from_vec(reverse, win.window_index.len(), &device)?;
        Ok(out.index_select(&reverse, 0)?)
    }
}

struct DecoderLayer {
    input_norm: RmsNorm,
    post_norm: RmsNorm,
    q: Linear,
    k: Linear,
    v: Linear,
    o: Linear,
    gate: Linear,
    up: Linear,
    down: Linear,
}

impl DecoderLayer {
    /// The projections LoRA can adapt, with the module paths PEFT names them by.
    fn projections_mut(&mut self) -> [(&'static str, &mut Linear); 7] {
        [
            ("self_attn.q_proj", &mut self.q),
            ("self_attn.k_proj", &mut self.k),
            ("self_attn.v_proj", &mut self.v),
            ("self_attn.o_proj", &mut self.o),
            ("mlp.gate_proj", &mut self.gate),
            ("mlp.up_proj", &mut self.up),
            ("mlp.down_proj", &mut self.down),
        ]
    }
}

/// Key/value cache of one sequence, with its M-RoPE offset.
#[derive(Debug, Clone, Default)]
pub struct Cache {
    /// Per layer `[1, kv_heads, len, head_dim]` keys and values.
    kv: Vec<Option<(Tensor, Tensor)>>,
    /// Tokens cached.
    pub len: usize,
    /// `max(position) + 1 - prompt length`: decode positions are `len + rope_delta`.
    pub rope_delta: i64,
}

impl Cache {
    /// Each layer's keys and values, `[1, kv_heads, len, head_dim]`.
    pub fn layers(&self) -> impl Iterator<Item = (&Tensor, &Tensor)> {
        self.kv.iter().flatten().map(|(k, v)| (k, v))
    }

    /// The state after its first `len` tokens (views, nothing copied): under causal attention
    /// the keys and values of a position depend on the tokens up to it only.
    pub fn truncated(&self, len: usize) -> Result<Cache> {
        let kv = self
            .kv
            .iter()
            .map(|layer| layer.as_ref().map(|(k, v)| Ok::<_, LocalError>((k.narrow(2, 0, len)?, v.narrow(2, 0, len)?))).transpose())
            .collect::<Result<_>>()?;
        Ok(Cache { kv, len, rope_delta: self.rope_delta })
    }
}

/// Key/value caches of several sequences decoded in lock-step: one row per sequence, each
/// left-padded to the longest, with the padding masked out of attention.
#[derive(Debug, Clone)]
pub struct BatchCache {
    /// Per layer `[rows, kv_heads, len, head_dim]`.
    kv: Vec<(Tensor, Tensor)>,
    /// Leading padding slots per row.
    pads: Vec<usize>,
    /// The M-RoPE position of each row's next token.
    next_position: Vec<i64>,
    /// Slots per row, padding included.
    len: usize,
}

impl BatchCache {
    /// Stack single-sequence caches (each used as many times as it appears) into one batch.
    pub fn stack(caches: &[&Cache]) -> Result<Self> {
        let first = caches.first().ok_or_else(|| LocalError::Input("a batch of no sequences".into()))?;
        let layers = first.kv.len();
        let len = caches.iter().map(|c| c.len).max().unwrap_or(0);
        let mut kv = Vec::with_capacity(layers);
        for li in 0..layers {
            let (mut ks, mut vs) = (Vec::with_capacity(caches.len()), Vec::with_capacity(caches.len()));
            for c in caches {
                let (k, v) = c.kv.get(li).and_then(|x| x.as_ref()).ok_or_else(|| LocalError::Input("stacking a cache that holds no tokens".into()))?;
                ks.push(left_pad(k, len - c.len)?);
                vs.push(left_pad(v, len - c.len)?);
            }
            kv.push((Tensor::cat(&ks, 0)?, Tensor::cat(&vs, 0)?));
        }
        Ok(BatchCache {
            kv,
            pads: caches.iter().map(|c| len - c.len).collect(),
            next_position: caches.iter().map(|c| c.len as i64 + c.rope_delta).collect(),
            len,
        })
    }

    /// Rows in the batch.
    pub fn rows(&self) -> usize {
        self.pads.len()
    }

    /// Keep only `rows` (in that order): finished sequences leave the batch.
    pub fn retain(&mut self, rows: &[usize]) -> Result<()> {
        if rows.iter().any(|&r| r >= self.rows()) {
            return Err(LocalError::Input(format!("row out of range of a batch of {}", self.rows())));
        }
        let device = self.kv.first().map(|(k, _)| k.device().clone()).unwrap_or(Device::Cpu);
        let index = Tensor::from_vec(rows.iter().map(|&r| r as u32).collect::<Vec<_>>(), rows.len(), &device)?;
        for (k, v) in &mut self.kv {
            *k = k.index_select(&index, 0)?;
            *v = v.index_select(&index, 0)?;
        }
        self.pads = rows.iter().map(|&r| self.pads[r]).collect();
        self.next_position = rows.iter().map(|&r| self.next_position[r]).collect();
        // Drop padding every remaining row has.
        let common = self.pads.iter().copied().min().unwrap_or(0);
        if common > 0 {
            for (k, v) in &mut self.kv {
                *k = k.narrow(2, common, self.len - common)?;
                *v = v.narrow(2, common, self.len - common)?;
            }
            self.pads.iter_mut().for_each(|p| *p -= common);
            self.len -= common;
        }
        Ok(())
    }

    /// Add another batch's rows after this one's (a request joining a running batch).
    pub fn append(&mut self, other: BatchCache) -> Result<()> {
        let len = self.len.max(other.len);
        let (grow_self, grow_other) = (len - self.len, len - other.len);
        let mut kv = Vec::with_capacity(self.kv.len());
        for ((k, v), (ok, ov)) in self.kv.iter().zip(&other.kv) {
            kv.push((
                Tensor::cat(&[&left_pad(k, grow_self)?, &left_pad(ok, grow_other)?], 0)?,
                Tensor::cat(&[&left_pad(v, grow_self)?, &left_pad(ov, grow_other)?], 0)?,
            ));
        }
        self.kv = kv;
        self.pads = self.pads.iter().map(|p| p + grow_self).chain(other.pads.iter().map(|p| p + grow_other)).collect();
        self.next_position.extend(other.next_position);
        self.len = len;
        Ok(())
    }
}

/// `t` `[rows, heads, len, d]` with `n` zero slots in front of `len`.
fn left_pad(t: &Tensor, n: usize) -> Result<Tensor> {
    if n == 0 {
        return Ok(t.clone());
    }
    let (b, h, _, d) = t.dims4()?;
    Ok(Tensor::cat(&[&Tensor::zeros((b, h, n, d), t.dtype(), t.device())?, t], 2)?)
}

/// transformers' `get_rope_index` for one unpadded sequence of images and text: positions
/// `[3][L]` (t, h, w) and `rope_delta`.
pub fn rope_index(ids: &[u32], grids: &[[usize; 3]], image_token: u32, vision_start: u32, merge: usize) -> Result<(Vec<Vec<i64>>, i64)> {
    let mut pos: [Vec<i64>; 3] = [vec![], vec![], vec![]];
    let images = ids.windows(2).filter(|w| w[0] == vision_start && w[1] == image_token).count();
    if images != grids.len() {
        return Err(LocalError::Input(format!("{images} image placeholder(s) in the prompt but {} image(s) given", grids.len())));
    }
    let mut st = 0usize;
    let mut next = 0i64;
    for &[t, gh, gw] in grids {
        let ed = ids[st..]
            .iter()
            .position(|&x| x == image_token)
            .map(|p| p + st)
            .ok_or_else(|| LocalError::Input("an image without <|image_pad|> tokens".into()))?;
        let text_len = ed - st;
        for i in 0..text_len as i64 {
            for p in pos.iter_mut() {
                p.push(next + i);
            }
        }
        let base = next + text_len as i64;
        let (lh, lw) = (gh / merge, gw / merge);
        for _tt in 0..t {
            for y in 0..lh {
                for x in 0..lw {
                    // Images have second_per_grid_t = 0, so every frame's t index is 0.
                    pos[0].push(base);
                    pos[1].push(base + y as i64);
                    pos[2].push(base + x as i64);
                }
            }
        }
        next = pos.iter().filter_map(|p| p.iter().max()).max().copied().unwrap_or(-1) + 1;
        st = ed + t * lh * lw;
    }
    for i in 0..(ids.len() - st.min(ids.len())) as i64 {
        for p in pos.iter_mut() {
            p.push(next + i);
        }
    }
    let max = pos.iter().filter_map(|p| p.iter().max()).max().copied().unwrap_or(-1);
    let [a, b, c] = pos;
    Ok((vec![a, b, c], max + 1 - ids.len() as i64))
}

/// How a decoder pass runs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mode {
    /// Apply the LoRA adapters; `false` is the base model (GRPO's reference).
    pub adapters: bool,
    /// Build a graph gradients can flow through: differentiable softmax (candle's fused one has
    /// no backward), LoRA dropout on, no attention chunking.
    pub train: bool,
    /// Seed of the LoRA dropout masks of this pass (train only).
    pub dropout_seed: u64,
}

impl Mode {
    /// Inference with the adapters.
    pub const INFER: Mode = Mode { adapters: true, train: false, dropout_seed: 0 };
    /// Inference without the adapters.
    pub const BASE: Mode = Mode { adapters: false, train: false, dropout_seed: 0 };

    /// A training pass whose dropout masks derive from `seed`.
    pub fn train(seed: u64) -> Mode {
        Mode { adapters: true, train: true, dropout_seed: seed }
    }
}

/// Which keys each query row sees.
#[derive(Debug, Clone, Copy)]
enum AttnMask<'a> {
    /// Row `i` of `L` sees keys `0 ..= i + (T − L)`: prefill, extension, training.
    Causal,
    /// Causal, and batch row `b`'s first `pads[b]` keys are padding it never sees (batched
    /// decoding over left-padded rows).
    LeftPadded(&'a [usize]),
}

/// The additive causal mask `[1, 1, L, T]` of rows that follow `T − L` earlier keys.
fn causal_mask(l: usize, total: usize, device: &Device) -> Result<Tensor> {
    let offset = total - l;
    let m: Vec<f32> = (0..l).flat_map(|i| (0..total).map(move |j| if j > offset + i { f32::NEG_INFINITY } else { 0.0 })).collect();
    Ok(Tensor::from_vec(m, (1, 1, l, total), device)?)
}

/// The additive mask `[B, 1, L, T]` of causal rows whose first `pads[b]` keys are padding.
fn left_padded_mask(pads: &[usize], l: usize, total: usize, device: &Device) -> Result<Tensor> {
    let offset = total - l;
    let m: Vec<f32> = pads
        .iter()
        .flat_map(|&pad| (0..l).flat_map(move |i| (0..total).map(move |j| if j < pad || j > offset + i { f32::NEG_INFINITY } else { 0.0 })))
        .collect();
    Ok(Tensor::from_vec(m, (pads.len(), 1, l, total), device)?)
}

/// Softmax attention of `q` `[B, heads, L, d]` over `k`, `v` `[B, kv_heads, T, d]` (grouped
/// query heads read their key/value head without copying it), with an optional additive mask
/// `[B or 1, 1, L, T]`; scores and softmax in f32.
fn attention_gqa(q: &Tensor, k: &Tensor, v: &Tensor, scale: f64, mask: Option<&Tensor>, mode: Mode) -> Result<Tensor> {
    const CHUNK: usize = 1024;
    let (b, heads, l, d) = q.dims4()?;
    let kv_heads = k.dim(1)?;
    let rep = heads / kv_heads;
    let rows = |q: &Tensor, mask: Option<&Tensor>| -> Result<Tensor> {
        let c = q.dim(2)?;
        let dtype = q.dtype();
        let grouped = q.contiguous()?.reshape((b, kv_heads, rep * c, d))?;
        let mut scores = (grouped.matmul(&k.t()?)? * scale)?.to_dtype(DType::F32)?;
        if let Some(m) = mask {
            let t = scores.dim(3)?;
            scores = scores.reshape((b, kv_heads, rep, c, t))?.broadcast_add(&m.unsqueeze(1)?)?.reshape((b, kv_heads, rep * c, t))?;
        }
        let probs = if mode.train { candle_nn::ops::softmax(&scores, D::Minus1)? } else { candle_nn::ops::softmax_last_dim(&scores)? };
        Ok(probs.to_dtype(dtype)?.matmul(v)?.reshape((b, heads, c, d))?)
    };
    // Query rows in chunks at inference: [heads, L, T] scores at once would take gigabytes over a
    // long prompt, and rows are independent, so chunking changes no number.
    if mode.train || l <= CHUNK {
        return rows(q, mask);
    }
    let mut parts = Vec::with_capacity(l.div_ceil(CHUNK));
    for start in (0..l).step_by(CHUNK) {
        let len = CHUNK.min(l - start);
        let m = mask.map(|m| m.narrow(2, start, len)).transpose()?;
        parts.push(rows(&q.narrow(2, start, len)?, m.as_ref())?);
    }
    Ok(Tensor::cat(&parts, 2)?)
}

/// The decoder.
struct Text {
    embed: Embedding,
    layers: Vec<DecoderLayer>,
    norm: RmsNorm,
    lm_head: Linear,
    heads: usize,
    kv_heads: usize,
    head_dim: usize,
    theta: f64,
    sections: [usize; 3],
}

impl Text {
    fn load(w: &Weights, cfg: &QwenVlConfig) -> Result<Self> {
        let c = &cfg.text;
        let layers = (0..c.num_hidden_layers)
            .map(|i| {
                let p = format!("model.layers.{i}");
                Ok(DecoderLayer {
                    input_norm: w.norm(&format!("{p}.input_layernorm.weight"), c.rms_norm_eps)?,
                    post_norm: w.norm(&format!("{p}.post_attention_layernorm.weight"), c.rms_norm_eps)?,
                    q: w.linear(&format!("{p}.self_attn.q_proj"), true)?,
                    k: w.linear(&format!("{p}.self_attn.k_proj"), true)?,
                    v: w.linear(&format!("{p}.self_attn.v_proj"), true)?,
                    o: w.linear(&format!("{p}.self_attn.o_proj"), false)?,
                    gate: w.linear(&format!("{p}.mlp.gate_proj"), false)?,
                    up: w.linear(&format!("{p}.mlp.up_proj"), false)?,
                    down: w.linear(&format!("{p}.mlp.down_proj"), false)?,
                })
            })
            .collect::<Result<Vec<_>>>()?;
        let embed_name = "model.embed_tokens.weight";
        let embed = match w.quantized(embed_name) {
            Some(table) => Embedding::Quantized { table, dtype: w.dtype },
            None => Embedding::Dense(w.get(embed_name)?),
        };
        // A tied head is the embedding's matrix; a GGUF file of a tied model has no `output`.
        let tied = c.tie_word_embeddings || w.gguf.as_ref().is_some_and(|g| !g.tensors.contains_key("lm_head.weight"));
        let lm_head = w.linear(if tied { "model.embed_tokens" } else { "lm_head" }, false)?;
        Ok(Text {
            embed,
            layers,
            norm: w.norm("model.norm.weight", c.rms_norm_eps)?,
            lm_head,
            heads: c.num_attention_heads,
            kv_heads: c.num_key_value_heads,
            head_dim: c.head_dim(),
            theta: c.rope_theta,
            sections: c.mrope_section,
        })
    }

    /// cos and sin `[L, head_dim]` (as f32 values) for positions `[3][L]`, the sections taken from
    /// t, h, w.
    fn mrope_values(&self, pos: &[Vec<i64>], c: &mut Vec<f32>, s: &mut Vec<f32>) {
        let d = self.head_dim;
        let half = d / 2;
        let inv: Vec<f32> = (0..half).map(|i| (1.0 / self.theta.powf((2 * i) as f64 / d as f64)) as f32).collect();
        let mut axis_of = Vec::with_capacity(d);
        for _ in 0..2 {
            for (a, &s) in self.sections.iter().enumerate() {
                axis_of.extend(std::iter::repeat_n(a, s));
            }
        }
        let l = pos[0].len();
        // Each dimension reads its own axis's position, so the loop indexes `pos` by row.
        #[allow(clippy::needless_range_loop)]
        for i in 0..l {
            for (j, &axis) in axis_of.iter().enumerate() {
                let angle = (pos[axis][i] as f32) * inv[j % half];
                c.push(angle.cos());
                s.push(angle.sin());
            }
        }
    }

    /// cos and sin `[rows, L, head_dim]` for each row's positions `[3][L]` (all rows of one length).
    fn mrope(&self, rows: &[&[Vec<i64>]], device: &Device) -> Result<(Tensor, Tensor)> {
        let l = rows.first().map(|p| p[0].len()).unwrap_or(0);
        let (mut c, mut s) = (Vec::new(), Vec::new());
        for pos in rows {
            self.mrope_values(pos, &mut c, &mut s);
        }
        let shape = (rows.len(), l, self.head_dim);
        Ok((Tensor::from_vec(c, shape, device)?, Tensor::from_vec(s, shape, device)?))
    }

    /// The decoder over `x` `[B, L, hidden]` with rotary tables `[B, L, head_dim]`, the additive
    /// attention mask `[B or 1, 1, L, T]` and the cached keys/values per layer (`[B, kv_heads,
    /// T - L, d]`, updated); the final-normed hidden states `[B, L, hidden]`.
    fn run(&self, mut x: Tensor, cos: &Tensor, sin: &Tensor, mask: AttnMask<'_>, kv: &mut [Option<(Tensor, Tensor)>], mode: Mode) -> Result<Tensor> {
        let (b, l, _) = x.dims3()?;
        // The additive mask of the composed path (not CPU f32), built at the first layer.
        let mut composed_mask: Option<Tensor> = None;
        let (cos, sin) = (cos.unsqueeze(1)?, sin.unsqueeze(1)?);
        let scale = 1.0 / (self.head_dim as f64).sqrt();
        for (li, layer) in self.layers.iter().enumerate() {
            let h = layer.input_norm.forward(&x)?;
            let q = layer.q.forward_mode(&h, mode)?.reshape((b, l, self.heads, self.head_dim))?.transpose(1, 2)?;
            let k = layer.k.forward_mode(&h, mode)?.reshape((b, l, self.kv_heads, self.head_dim))?.transpose(1, 2)?;
            let v = layer.v.forward_mode(&h, mode)?.reshape((b, l, self.kv_heads, self.head_dim))?.transpose(1, 2)?.contiguous()?;
            let q = apply_rope(&q, &cos, &sin)?;
            let k = apply_rope(&k, &cos, &sin)?.contiguous()?;
            let (k, v) = match &kv[li] {
                Some((pk, pv)) => (Tensor::cat(&[pk, &k], 2)?, Tensor::cat(&[pv, &v], 2)?),
                None => (k, v),
            };
            kv[li] = Some(if mode.train { (k.clone(), v.clone()) } else { (k.detach(), v.detach()) });
            let a = match mask {
                AttnMask::Causal if super::attention::supported(&q) => super::attention::causal_attention(&q, &k, &v, scale, &[])?,
                AttnMask::LeftPadded(pads) if super::attention::supported(&q) => super::attention::causal_attention(&q, &k, &v, scale, pads)?,
                mask => {
                    if composed_mask.is_none() {
                        composed_mask = Some(match mask {
                            AttnMask::Causal => causal_mask(l, k.dim(2)?, x.device())?,
                            AttnMask::LeftPadded(pads) => left_padded_mask(pads, l, k.dim(2)?, x.device())?,
                        });
                    }
                    attention_gqa(&q, &k, &v, scale, composed_mask.as_ref(), mode)?
                }
            };
            let a = a.transpose(1, 2)?.reshape((b, l, self.heads * self.head_dim))?;
            x = (x + layer.o.forward_mode(&a, mode)?)?;
            let h = layer.post_norm.forward(&x)?;
            x = (x + layer.down.forward_mode(&(layer.gate.forward_mode(&h, mode)?.silu()? * layer.up.forward_mode(&h, mode)?)?, mode)?)?;
        }
        self.norm.forward(&x)
    }

    /// Logits `[rows, vocab]` in f32 of hidden states `[rows, hidden]`.
    fn logits(&self, hidden: &Tensor) -> Result<Tensor> {
        Ok(self.lm_head.forward(hidden)?.to_dtype(DType::F32)?)
    }

    /// One sequence's tokens `embeds` `[L, hidden]` after its cache.
    fn forward(&self, embeds: &Tensor, pos: &[Vec<i64>], cache: &mut Cache, all_logits: bool, mode: Mode) -> Result<Tensor> {
        let device = embeds.device().clone();
        let l = embeds.dim(0)?;
        let (cos, sin) = self.mrope(&[pos], &device)?;
        let total = cache.len + l;
        if cache.kv.len() < self.layers.len() {
            cache.kv.resize(self.layers.len(), None);
        }
        let x = self.run(embeds.unsqueeze(0)?, &cos, &sin, AttnMask::Causal, &mut cache.kv, mode)?.squeeze(0)?;
        cache.len = total;
        let x = if all_logits { x } else { x.narrow(0, l - 1, 1)? };
        self.logits(&x)
    }

    /// One new token per row of `cache`; logits `[rows, vocab]`.
    fn decode(&self, ids: &[u32], cache: &mut BatchCache, mode: Mode) -> Result<Tensor> {
        let rows = cache.rows();
        if ids.len() != rows {
            return Err(LocalError::Input(format!("{} tokens for a batch of {rows}", ids.len())));
        }
        let device = self.norm.w.device().clone();
        let embeds = self.embed.lookup(&Tensor::from_vec(ids.to_vec(), rows, &device)?)?.unsqueeze(1)?;
        let positions: Vec<Vec<Vec<i64>>> = cache.next_position.iter().map(|&p| vec![vec![p]; 3]).collect();
        let refs: Vec<&[Vec<i64>]> = positions.iter().map(|p| p.as_slice()).collect();
        let (cos, sin) = self.mrope(&refs, &device)?;
        let total = cache.len + 1;
        let mut kv: Vec<Option<(Tensor, Tensor)>> = cache.kv.drain(..).map(Some).collect();
        let pads = cache.pads.clone();
        let x = self.run(embeds, &cos, &sin, AttnMask::LeftPadded(&pads), &mut kv, mode)?.squeeze(1)?;
        cache.kv = kv.into_iter().flatten().collect();
        cache.len = total;
        cache.next_position.iter_mut().for_each(|p| *p += 1);
        self.logits(&x)
    }
}

/// One sequence of a training batch: its token ids and images.
#[derive(Debug, Clone, Copy)]
pub struct SeqInput<'a> {
    /// Token ids, image placeholders expanded.
    pub ids: &'a [u32],
    /// `[patches, patch_dim]`, when it has images.
    pub pixel_values: Option<&'a Tensor>,
    /// The images' grids.
    pub grids: &'a [[usize; 3]],
}

/// `dir/config.json`.
fn read_config(dir: &Path) -> Result<QwenVlConfig> {
    let path = dir.join("config.json");
    let json = std::fs::read_to_string(&path).map_err(|e| LocalError::Io(format!("{}: {e}", path.display())))?;
    QwenVlConfig::parse(&json, &path.display().to_string())
}

/// A loaded Qwen2.5-VL.
pub struct QwenVl {
    /// Its configuration.
    pub config: QwenVlConfig,
    vision: Vision,
    text: Text,
    device: Device,
    dir: std::path::PathBuf,
}

impl std::fmt::Debug for QwenVl {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("QwenVl").field("config", &self.config).field("device", &self.device).finish_non_exhaustive()
    }
}

impl QwenVl {
    /// Load `config.json` and `model*.safetensors` from `dir`.
    pub fn load(dir: &Path, dtype: DType, device: &Device) -> Result<Self> {
        let config = read_config(dir)?;
        let w = Weights::load(dir, dtype, device, None)?;
        Ok(QwenVl { vision: Vision::load(&w, &config)?, text: Text::load(&w, &config)?, config, device: device.clone(), dir: dir.to_path_buf() })
    }

    /// Load the vision tower from `dir` and the decoder from the GGUF file `gguf` (a Qwen2.5-VL
    /// text model as llama.cpp writes it), its quantized weights kept in their block formats.
    pub fn load_gguf(dir: &Path, gguf: &Path, dtype: DType, device: &Device) -> Result<Self> {
        let config = read_config(dir)?;
        let decoder = GgufDecoder::read(gguf, &config, device)?;
        let w = Weights::load(dir, dtype, device, Some(decoder))?;
        Ok(QwenVl { vision: Vision::load(&w, &config)?, text: Text::load(&w, &config)?, config, device: device.clone(), dir: dir.to_path_buf() })
    }

    /// Quantize the decoder's projections, its token embedding and its LM head in place, as
    /// llama.cpp quantizes a text model (norms, biases and the vision tower stay as they are).
    pub fn quantize(&mut self, quant: Quant) -> Result<QuantSummary> {
        let mut summary = QuantSummary::default();
        let mut linears: Vec<&mut Linear> = self.text.layers.iter_mut().flat_map(|l| l.projections_mut().map(|(_, lin)| lin)).collect();
        linears.push(&mut self.text.lm_head);
        for lin in linears {
            if let Some((dtype, n)) = lin.quantize(quant)? {
                summary.add(dtype, n);
            }
        }
        if let Embedding::Dense(table) = &self.text.embed {
            let (_, hidden) = table.dims2()?;
            if let Some(dtype) = quant.for_width(hidden) {
                let q = QTensor::quantize(&table.to_dtype(DType::F32)?.contiguous()?, dtype)?;
                summary.add(dtype, table.elem_count());
                self.text.embed = Embedding::Quantized { table: Arc::new(q), dtype: table.dtype() };
            }
        }
        Ok(summary)
    }

    /// The device it runs on.
    pub fn device(&self) -> &Device {
        &self.device
    }

    /// The checkpoint directory it was loaded from.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The dtype of its frozen weights.
    pub fn dtype(&self) -> DType {
        self.text.embed.dtype()
    }

    /// Whether any decoder weight is in a block format.
    pub fn is_quantized(&self) -> bool {
        matches!(self.text.embed, Embedding::Quantized { .. }) || self.text.layers.iter().any(|l| matches!(l.q.w, Weight::Quantized(_)))
    }

    /// Image embeddings `[tokens, hidden]` for `pixel_values` `[patches, patch_dim]`.
    pub fn encode_images(&self, pixel_values: &Tensor, grids: &[[usize; 3]]) -> Result<Tensor> {
        self.vision.forward(pixel_values, grids)
    }

    /// Token embeddings of `ids` `[L, hidden]`, image rows in the placeholders' places; the
    /// vision tower is frozen, so its output carries no graph.
    fn embed(&self, ids: &[u32], pixel_values: Option<&Tensor>, grids: &[[usize; 3]]) -> Result<Tensor> {
        let id_t = Tensor::from_vec(ids.to_vec(), ids.len(), &self.device)?;
        let embeds = self.text.embed.lookup(&id_t)?;
        let Some(pv) = pixel_values else { return Ok(embeds) };
        let img = self.encode_images(pv, grids)?.to_dtype(embeds.dtype())?.detach();
        let slots: Vec<usize> = ids.iter().enumerate().filter(|(_, &t)| t == self.config.image_token_id).map(|(i, _)| i).collect();
        if slots.len() != img.dim(0)? {
            return Err(LocalError::Input(format!("{} <|image_pad|> tokens for {} image embeddings", slots.len(), img.dim(0)?)));
        }
        // Scatter image rows into their placeholder positions: gather from [text; image].
        let both = Tensor::cat(&[&embeds, &img], 0)?;
        let mut gather: Vec<u32> = (0..ids.len() as u32).collect();
        for (k, &s) in slots.iter().enumerate() {
            gather[s] = (ids.len() + k) as u32;
        }
        Ok(both.index_select(&Tensor::from_vec(gather, ids.len(), &self.device)?, 0)?)
    }

    fn positions(&self, ids: &[u32], grids: &[[usize; 3]]) -> Result<(Vec<Vec<i64>>, i64)> {
        rope_index(ids, grids, self.config.image_token_id, self.config.vision_start_token_id, self.config.vision.spatial_merge_size)
    }

    /// Run the prompt `ids` (with its images) into a fresh cache; logits for every position when
    /// `all_logits`, else for the last one, `[rows, vocab]` in f32.
    pub fn prefill(&self, ids: &[u32], pixel_values: Option<&Tensor>, grids: &[[usize; 3]], cache: &mut Cache, all_logits: bool) -> Result<Tensor> {
        self.prefill_with(ids, pixel_values, grids, cache, all_logits, Mode::INFER)
    }

    /// [`QwenVl::prefill`] in a given [`Mode`].
    pub fn prefill_with(
        &self,
        ids: &[u32],
        pixel_values: Option<&Tensor>,
        grids: &[[usize; 3]],
        cache: &mut Cache,
        all_logits: bool,
        mode: Mode,
    ) -> Result<Tensor> {
        let embeds = self.embed(ids, pixel_values, grids)?;
        let (pos, delta) = self.positions(ids, grids)?;
        *cache = Cache::default();
        cache.rope_delta = delta;
        self.text.forward(&embeds, &pos, cache, all_logits, mode)
    }

    /// Feed more tokens after the cached ones (decoding, or a continuation to score); logits as
    /// in [`QwenVl::prefill`].
    pub fn extend(&self, ids: &[u32], cache: &mut Cache, all_logits: bool) -> Result<Tensor> {
        self.extend_with(ids, cache, all_logits, Mode::INFER)
    }

    /// [`QwenVl::extend`] in a given [`Mode`].
    pub fn extend_with(&self, ids: &[u32], cache: &mut Cache, all_logits: bool, mode: Mode) -> Result<Tensor> {
        let id_t = Tensor::from_vec(ids.to_vec(), ids.len(), &self.device)?;
        let embeds = self.text.embed.lookup(&id_t)?;
        let start = cache.len as i64 + cache.rope_delta;
        let p: Vec<i64> = (0..ids.len() as i64).map(|i| start + i).collect();
        self.text.forward(&embeds, &[p.clone(), p.clone(), p], cache, all_logits, mode)
    }

    /// One token per row of a batch of caches; logits `[rows, vocab]` in f32.
    pub fn decode_batch(&self, ids: &[u32], cache: &mut BatchCache, mode: Mode) -> Result<Tensor> {
        self.text.decode(ids, cache, mode)
    }

    /// Teacher-forced logits of a batch: for sequence `i`, the next-token logits after each
    /// position in `positions[i]`, all rows concatenated `[Σ positions, vocab]` in f32. The
    /// sequences run together, right-padded (a causal mask keeps padding out of every real
    /// token's attention); only the rows asked for reach the vocabulary projection.
    pub fn logits_at(&self, seqs: &[SeqInput<'_>], positions: &[Vec<usize>], mode: Mode) -> Result<Tensor> {
        if seqs.len() != positions.len() || seqs.is_empty() {
            return Err(LocalError::Input(format!("{} sequences and {} position lists", seqs.len(), positions.len())));
        }
        let l = seqs.iter().map(|s| s.ids.len()).max().unwrap_or(0);
        let hidden = self.config.text.hidden_size;
        let mut embeds = Vec::with_capacity(seqs.len());
        let mut rope = Vec::with_capacity(seqs.len());
        let mut rows = Vec::new();
        for (b, (s, wanted)) in seqs.iter().zip(positions).enumerate() {
            let n = s.ids.len();
            if let Some(&p) = wanted.iter().find(|&&p| p >= n) {
                return Err(LocalError::Input(format!("position {p} past a sequence of {n} tokens")));
            }
            let e = self.embed(s.ids, s.pixel_values, s.grids)?;
            embeds.push(if n < l { Tensor::cat(&[&e, &Tensor::zeros((l - n, hidden), e.dtype(), &self.device)?], 0)? } else { e });
            let (mut pos, _) = self.positions(s.ids, s.grids)?;
            for p in pos.iter_mut() {
                p.resize(l, 0);
            }
            rope.push(pos);
            rows.extend(wanted.iter().map(|&p| (b * l + p) as u32));
        }
        let refs: Vec<&[Vec<i64>]> = rope.iter().map(|p| p.as_slice()).collect();
        let (cos, sin) = self.text.mrope(&refs, &self.device)?;
        let mut kv = vec![None; self.text.layers.len()];
        let x = self.text.run(Tensor::stack(&embeds, 0)?, &cos, &sin, AttnMask::Causal, &mut kv, mode)?;
        let n_rows = rows.len();
        let picked = x.reshape((seqs.len() * l, hidden))?.index_select(&Tensor::from_vec(rows, n_rows, &self.device)?, 0)?;
        self.text.logits(&picked)
    }

    /// Make every decoder weight trainable for full-parameter training: the token embedding, each
    /// layer's norms, projections and biases, the final norm and the LM head become `Var`s the
    /// model reads in place (an optimizer step updates what the next pass sees). The vision tower
    /// stays frozen, as under LoRA. Refused for quantized weights, attached adapters and a tied
    /// head (one matrix read two ways would need its two gradients summed).
    pub fn trainable_decoder(&mut self) -> Result<Vec<TrainableTensor>> {
        if self.is_quantized() {
            return Err(LocalError::Config("quantized weights are for inference: train on the checkpoint's own weights".into()));
        }
        if self.config.text.tie_word_embeddings {
            return Err(LocalError::Config("full-parameter training of a model with a tied LM head is not supported; train LoRA adapters".into()));
        }
        fn make(name: String, t: &mut Tensor, transposed: bool, out: &mut Vec<TrainableTensor>) -> Result<()> {
            let var = Var::from_tensor(t)?;
            *t = var.as_tensor().clone();
            out.push(TrainableTensor { name, var, transposed });
            Ok(())
        }
        fn linear(prefix: &str, lin: &mut Linear, out: &mut Vec<TrainableTensor>) -> Result<()> {
            if lin.lora.is_some() {
                return Err(LocalError::Config(format!("{prefix}: full-parameter training with LoRA adapters attached")));
            }
            let Weight::Dense(w) = &mut lin.w else { return Err(LocalError::Config(format!("{prefix}: not a dense weight"))) };
            make(format!("{prefix}.weight"), w, true, out)?;
            if let Some(b) = &mut lin.b {
                make(format!("{prefix}.bias"), b, false, out)?;
            }
            Ok(())
        }
        let mut out = Vec::new();
        let Embedding::Dense(table) = &mut self.text.embed else { return Err(LocalError::Config("the token embedding is not dense".into())) };
        make("model.embed_tokens.weight".into(), table, false, &mut out)?;
        for (i, layer) in self.text.layers.iter_mut().enumerate() {
            let p = format!("model.layers.{i}");
            make(format!("{p}.input_layernorm.weight"), &mut layer.input_norm.w, false, &mut out)?;
            make(format!("{p}.post_attention_layernorm.weight"), &mut layer.post_norm.w, false, &mut out)?;
            for (name, lin) in layer.projections_mut() {
                linear(&format!("{p}.{name}"), lin, &mut out)?;
            }
        }
        make("model.norm.weight".into(), &mut self.text.norm.w, false, &mut out)?;
        linear("lm_head", &mut self.text.lm_head, &mut out)?;
        Ok(out)
    }

    /// The decoder's adaptable projections as `(PEFT module path, layer)`, e.g.
    /// `model.layers.0.self_attn.q_proj`.
    pub(crate) fn projections_mut(&mut self) -> Vec<(String, &mut Linear)> {
        let mut out = Vec::new();
        for (i, layer) in self.text.layers.iter_mut().enumerate() {
            for (name, lin) in layer.projections_mut() {
                out.push((format!("model.layers.{i}.{name}"), lin));
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chunked_attention_equals_one_pass() {
        let dev = Device::Cpu;
        let (h, n, d) = (2, 2500, 8);
        let q = Tensor::randn(0f32, 1.0, (h, n, d), &dev).unwrap();
        let k = Tensor::randn(0f32, 1.0, (h, n, d), &dev).unwrap();
        let v = Tensor::randn(0f32, 1.0, (h, n, d), &dev).unwrap();
        let mask: Vec<f32> = (0..n).flat_map(|i| (0..n).map(move |j| if j > i { f32::NEG_INFINITY } else { 0.0 })).collect();
        let mask = Tensor::from_vec(mask, (n, n), &dev).unwrap();
        let a = attention(&q, &k, &v, 0.35, Some(&mask)).unwrap();
        let b = attention_rows(&q, &k, &v, 0.35, Some(&mask)).unwrap();
        let diff = (a - b).unwrap().abs().unwrap().flatten_all().unwrap().max(0).unwrap().to_scalar::<f32>().unwrap();
        assert_eq!(diff, 0.0);
    }

    #[test]
    fn windows_cover_partial_grids_once() {
        // 16x22 patches -> 8x11 merged, windows of 4x4 merged tokens: 2 x 3 windows, the last column partial.
        let w = window_index(&[[1, 16, 22]], 2, 4);
        assert_eq!(w.window_index.len(), 88);
        let mut sorted = w.window_index.clone();
        sorted.sort_unstable();
        assert_eq!(sorted, (0..88).collect::<Vec<_>>());
        assert_eq!(w.cu_window_seqlens, vec![0, 64, 128, 176, 240, 304, 352]);
        assert_eq!(w.cu_seqlens, vec![0, 352]);
        assert_eq!(&w.window_index[..5], &[0, 1, 2, 3, 11]);
    }
}
