//! Qwen2.5-VL in candle: the vision tower (patch embedding as a matmul, 2-D RoPE, window
//! attention with full attention at the configured blocks, RMSNorm, SwiGLU with bias, the patch
//! merger with exact-erf GELU) and the Qwen2 decoder with multimodal RoPE, `get_rope_index`, a KV
//! cache and `rope_delta` decoding. Follows transformers' `modeling_qwen2_5_vl.py` (see
//! `shared/reference/models-and-training.md` §1); index bookkeeping (windows, positions) is done
//! on the CPU in plain integers.

use std::collections::HashMap;
use std::path::Path;

use candle_core::{DType, Device, Tensor, D};

use super::config::QwenVlConfig;
use super::LocalError;

type Result<T> = std::result::Result<T, LocalError>;

/// The checkpoint's tensors, under one naming (`model.*`, `visual.*`, `lm_head.*`).
struct Weights {
    map: HashMap<String, Tensor>,
    dtype: DType,
    source: String,
}

impl Weights {
    fn load(dir: &Path, dtype: DType, device: &Device) -> Result<Self> {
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
                map.insert(name, t);
            }
        }
        Ok(Weights { map, dtype, source: dir.display().to_string() })
    }

    fn get(&self, name: &str) -> Result<Tensor> {
        let t = self.map.get(name).ok_or_else(|| LocalError::MissingTensor { dir: self.source.clone(), name: name.to_string() })?;
        Ok(t.to_dtype(self.dtype)?)
    }

    fn linear(&self, prefix: &str, bias: bool) -> Result<Linear> {
        Ok(Linear { w: self.get(&format!("{prefix}.weight"))?.t()?.contiguous()?, b: if bias { Some(self.get(&format!("{prefix}.bias"))?) } else { None } })
    }

    fn norm(&self, name: &str, eps: f64) -> Result<RmsNorm> {
        Ok(RmsNorm { w: self.get(name)?, eps })
    }
}

/// `x W^T + b`, with `W^T` stored.
#[derive(Debug, Clone)]
struct Linear {
    w: Tensor,
    b: Option<Tensor>,
}

impl Linear {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let y = x.matmul(&self.w)?;
        Ok(match &self.b {
            Some(b) => y.broadcast_add(b)?,
            None => y,
        })
    }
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

/// Key/value cache of one sequence, with its M-RoPE offset.
#[derive(Debug, Clone, Default)]
pub struct Cache {
    kv: Vec<Option<(Tensor, Tensor)>>,
    /// Tokens cached.
    pub len: usize,
    /// `max(position) + 1 - prompt length`: decode positions are `len + rope_delta`.
    pub rope_delta: i64,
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

/// The decoder.
struct Text {
    embed: Tensor,
    layers: Vec<DecoderLayer>,
    norm: RmsNorm,
    lm_head: Tensor,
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
        let embed = w.get("model.embed_tokens.weight")?;
        let lm_head = if c.tie_word_embeddings { embed.clone() } else { w.get("lm_head.weight")? }.t()?.contiguous()?;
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

    /// cos and sin `[L, head_dim]` for positions `[3][L]`, the sections taken from t, h, w.
    fn mrope(&self, pos: &[Vec<i64>], device: &Device) -> Result<(Tensor, Tensor)> {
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
        let (mut c, mut s) = (Vec::with_capacity(l * d), Vec::with_capacity(l * d));
        // Each dimension reads its own axis's position, so the loop indexes `pos` by row.
        #[allow(clippy::needless_range_loop)]
        for i in 0..l {
            for (j, &axis) in axis_of.iter().enumerate() {
                let angle = (pos[axis][i] as f32) * inv[j % half];
                c.push(angle.cos());
                s.push(angle.sin());
            }
        }
        Ok((Tensor::from_vec(c, (l, d), device)?, Tensor::from_vec(s, (l, d), device)?))
    }

    fn forward(&self, embeds: &Tensor, pos: &[Vec<i64>], cache: &mut Cache, all_logits: bool) -> Result<Tensor> {
        let device = embeds.device().clone();
        let l = embeds.dim(0)?;
        let (cos, sin) = self.mrope(pos, &device)?;
        let (cos, sin) = (cos.unsqueeze(0)?, sin.unsqueeze(0)?);
        let offset = cache.len;
        let total = offset + l;
        let mask = if l > 1 {
            let m: Vec<f32> = (0..l).flat_map(|i| (0..total).map(move |j| if j > offset + i { f32::NEG_INFINITY } else { 0.0 })).collect();
            Some(Tensor::from_vec(m, (l, total), &device)?)
        } else {
            None
        };
        if cache.kv.len() < self.layers.len() {
            cache.kv.resize(self.layers.len(), None);
        }
        let rep = self.heads / self.kv_heads;
        let scale = 1.0 / (self.head_dim as f64).sqrt();
        let mut x = embeds.clone();
        for (li, layer) in self.layers.iter().enumerate() {
            let h = layer.input_norm.forward(&x)?;
            let q = layer.q.forward(&h)?.reshape((l, self.heads, self.head_dim))?.transpose(0, 1)?;
            let k = layer.k.forward(&h)?.reshape((l, self.kv_heads, self.head_dim))?.transpose(0, 1)?;
            let v = layer.v.forward(&h)?.reshape((l, self.kv_heads, self.head_dim))?.transpose(0, 1)?.contiguous()?;
            let q = apply_rope(&q, &cos, &sin)?.contiguous()?;
            let k = apply_rope(&k, &cos, &sin)?.contiguous()?;
            let (k, v) = match &cache.kv[li] {
                Some((pk, pv)) => (Tensor::cat(&[pk, &k], 1)?, Tensor::cat(&[pv, &v], 1)?),
                None => (k, v),
            };
            cache.kv[li] = Some((k.clone(), v.clone()));
            let expand = |t: &Tensor| -> Result<Tensor> {
                if rep == 1 {
                    return Ok(t.clone());
                }
                let (kh, tl, hd) = t.dims3()?;
                Ok(t.unsqueeze(1)?.expand((kh, rep, tl, hd))?.reshape((kh * rep, tl, hd))?)
            };
            let a = attention(&q, &expand(&k)?.contiguous()?, &expand(&v)?.contiguous()?, scale, mask.as_ref())?;
            let a = a.transpose(0, 1)?.reshape((l, self.heads * self.head_dim))?;
            x = (x + layer.o.forward(&a)?)?;
            let h = layer.post_norm.forward(&x)?;
            x = (x + layer.down.forward(&(layer.gate.forward(&h)?.silu()? * layer.up.forward(&h)?)?)?)?;
        }
        cache.len = total;
        let x = self.norm.forward(&x)?;
        let x = if all_logits { x } else { x.narrow(0, l - 1, 1)? };
        Ok(x.matmul(&self.lm_head)?.to_dtype(DType::F32)?)
    }
}

/// A loaded Qwen2.5-VL.
pub struct QwenVl {
    /// Its configuration.
    pub config: QwenVlConfig,
    vision: Vision,
    text: Text,
    device: Device,
}

impl std::fmt::Debug for QwenVl {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("QwenVl").field("config", &self.config).field("device", &self.device).finish_non_exhaustive()
    }
}

impl QwenVl {
    /// Load `config.json` and `model*.safetensors` from `dir`.
    pub fn load(dir: &Path, dtype: DType, device: &Device) -> Result<Self> {
        let cfg_path = dir.join("config.json");
        let json = std::fs::read_to_string(&cfg_path).map_err(|e| LocalError::Io(format!("{}: {e}", cfg_path.display())))?;
        let config = QwenVlConfig::parse(&json, &cfg_path.display().to_string())?;
        let w = Weights::load(dir, dtype, device)?;
        Ok(QwenVl { vision: Vision::load(&w, &config)?, text: Text::load(&w, &config)?, config, device: device.clone() })
    }

    /// The device it runs on.
    pub fn device(&self) -> &Device {
        &self.device
    }

    /// Image embeddings `[tokens, hidden]` for `pixel_values` `[patches, patch_dim]`.
    pub fn encode_images(&self, pixel_values: &Tensor, grids: &[[usize; 3]]) -> Result<Tensor> {
        self.vision.forward(pixel_values, grids)
    }

    /// Run the prompt `ids` (with its images) into a fresh cache; logits for every position when
    /// `all_logits`, else for the last one, `[rows, vocab]` in f32.
    pub fn prefill(&self, ids: &[u32], pixel_values: Option<&Tensor>, grids: &[[usize; 3]], cache: &mut Cache, all_logits: bool) -> Result<Tensor> {
        let id_t = Tensor::from_vec(ids.to_vec(), ids.len(), &self.device)?;
        let mut embeds = self.text.embed.index_select(&id_t, 0)?;
        if let Some(pv) = pixel_values {
            let img = self.encode_images(pv, grids)?.to_dtype(embeds.dtype())?;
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
            embeds = both.index_select(&Tensor::from_vec(gather, ids.len(), &self.device)?, 0)?;
        }
        let (pos, delta) = rope_index(ids, grids, self.config.image_token_id, self.config.vision_start_token_id, self.config.vision.spatial_merge_size)?;
        *cache = Cache::default();
        cache.rope_delta = delta;
        self.text.forward(&embeds, &pos, cache, all_logits)
    }

    /// Feed more tokens after the cached ones (decoding, or a continuation to score); logits as
    /// in [`QwenVl::prefill`].
    pub fn extend(&self, ids: &[u32], cache: &mut Cache, all_logits: bool) -> Result<Tensor> {
        let id_t = Tensor::from_vec(ids.to_vec(), ids.len(), &self.device)?;
        let embeds = self.text.embed.index_select(&id_t, 0)?;
        let start = cache.len as i64 + cache.rope_delta;
        let p: Vec<i64> = (0..ids.len() as i64).map(|i| start + i).collect();
        self.text.forward(&embeds, &[p.clone(), p.clone(), p], cache, all_logits)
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
