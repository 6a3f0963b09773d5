//! Quantized decoder weights in llama.cpp's block formats, through candle's quantized tensors:
//! quantized at load from a checkpoint (`local:DIR(quant=q8_0)`, `quant=q4k`), or read from a
//! GGUF file as llama.cpp's `convert_hf_to_gguf.py` writes a Qwen2.5-VL text model
//! (`local:DIR(gguf=FILE)`: architecture `qwen2vl`, tensors `token_embd`, `blk.N.attn_q` ...,
//! `output`). The blocks are llama.cpp's: candle's q8_0 quantizer writes the bytes the `gguf`
//! Python package's does (`critics/tests/quant_parity.rs`).
//!
//! What is quantized is what llama.cpp quantizes in a text-model GGUF: the decoder's seven
//! projections per layer, the token embedding and the LM head. Norms and biases stay f32; the
//! vision tower stays in the checkpoint's dtype (llama.cpp keeps it in a separate f16 "mmproj"
//! file). Quantized weights are for inference: a training pass through one is refused, because
//! candle's quantized matmul has no backward pass.
//!
//! Speed: candle's fast x86 kernels take a weight whose input width is a multiple of 256 and whose
//! output width is a multiple of 16 (elsewhere a generic loop runs, slower than f32). Zero blocks
//! appended to a row, and zero rows appended to a matrix, change no product, so each weight is
//! padded to those multiples after it is quantized; the input is padded with zeros to match and
//! the output cut back.

use std::borrow::Cow;
use std::collections::HashMap;
use std::path::Path;
use std::str::FromStr;
use std::sync::Arc;

use candle_core::quantized::{gguf_file, GgmlDType, QMatMul, QStorage, QTensor};
use candle_core::{DType, Device, Module, Tensor};

use super::config::QwenVlConfig;
use super::LocalError;

type Result<T> = std::result::Result<T, LocalError>;

/// A block format for the decoder's weights.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Quant {
    /// llama.cpp's `Q8_0`: blocks of 32 weights, one f16 scale and 32 signed bytes (8.5 bits a weight).
    Q8_0,
    /// llama.cpp's `Q4_K`: super-blocks of 256 weights in 8 sub-blocks of 32 with 6-bit scales and
    /// minima (4.5 bits a weight). A weight whose input width is not a multiple of 256 takes
    /// `Q8_0` instead (llama.cpp falls back too, to `Q5_0`, which candle runs far slower).
    Q4K,
}

impl FromStr for Quant {
    type Err = String;

    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "q8_0" | "q8" => Ok(Quant::Q8_0),
            "q4k" | "q4_k" | "q4_k_m" => Ok(Quant::Q4K),
            other => Err(format!("{other:?} is not a quantization (q8_0 or q4k)")),
        }
    }
}

impl std::fmt::Display for Quant {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Quant::Q8_0 => "q8_0",
            Quant::Q4K => "q4k",
        })
    }
}

impl Quant {
    /// The block format a weight with rows of `in_width` values takes, or `None` when it must stay
    /// dense (a width not a multiple of 32).
    pub fn for_width(self, in_width: usize) -> Option<GgmlDType> {
        match self {
            Quant::Q4K if in_width.is_multiple_of(GgmlDType::Q4K.block_size()) => Some(GgmlDType::Q4K),
            _ if in_width.is_multiple_of(GgmlDType::Q8_0.block_size()) => Some(GgmlDType::Q8_0),
            _ => None,
        }
    }
}

/// The input width candle's fast quantized kernels need a multiple of.
const FAST_IN_MULTIPLE: usize = 256;
/// The output width they need a multiple of.
const FAST_OUT_MULTIPLE: usize = 16;

/// `x W^T` with `W` `[out, in]` in a block format.
#[derive(Debug, Clone)]
pub(crate) struct QLinear {
    matmul: QMatMul,
    in_width: usize,
    padded_in: usize,
    out_width: usize,
    padded_out: usize,
}

impl QLinear {
    /// Quantize `w` `[out, in]` (any float dtype).
    pub(crate) fn quantize(w: &Tensor, dtype: GgmlDType) -> Result<Self> {
        let w = w.to_dtype(DType::F32)?.contiguous()?;
        Self::from_qtensor(Arc::new(QTensor::quantize(&w, dtype)?))
    }

    /// Take a quantized `[out, in]` weight as it was stored (shared, unless it needs padding).
    pub(crate) fn from_qtensor(q: Arc<QTensor>) -> Result<Self> {
        let (out_width, in_width) = q.shape().dims2()?;
        let block = q.dtype().block_size();
        // Padding appends whole blocks, so it needs the row to end on a block already.
        let pad_in = FAST_IN_MULTIPLE.is_multiple_of(block) && in_width.is_multiple_of(block);
        let padded_in = if pad_in { in_width.next_multiple_of(FAST_IN_MULTIPLE) } else { in_width };
        let padded_out = out_width.next_multiple_of(FAST_OUT_MULTIPLE);
        let q = if (padded_in, padded_out) == (in_width, out_width) { q } else { Arc::new(pad_blocks(&q, padded_in, padded_out)?) };
        Ok(QLinear { matmul: QMatMul::from_arc(q)?, in_width, padded_in, out_width, padded_out })
    }

    /// Input and output widths.
    pub(crate) fn shape(&self) -> (usize, usize) {
        (self.in_width, self.out_width)
    }

    /// `x` `[rows, in]` to `[rows, out]`.
    pub(crate) fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let x = if self.padded_in > self.in_width { x.pad_with_zeros(1, 0, self.padded_in - self.in_width)? } else { x.contiguous()? };
        let y = self.matmul.forward(&x)?;
        Ok(if self.padded_out > self.out_width { y.narrow(1, 0, self.out_width)? } else { y })
    }
}

/// `q` `[out, in]` with zero blocks appended to each row up to `padded_in` and zero rows up to
/// `padded_out`: an all-zero block has scale 0 in every format here, so it holds zeros.
fn pad_blocks(q: &QTensor, padded_in: usize, padded_out: usize) -> Result<QTensor> {
    let (out_width, in_width) = q.shape().dims2()?;
    let dtype = q.dtype();
    let row_bytes = in_width / dtype.block_size() * dtype.type_size();
    let padded_row = padded_in / dtype.block_size() * dtype.type_size();
    let data = q.data()?;
    let mut bytes = vec![0u8; padded_row * padded_out];
    for (src, dst) in data.chunks_exact(row_bytes).zip(bytes.chunks_exact_mut(padded_row)).take(out_width) {
        dst[..row_bytes].copy_from_slice(src);
    }
    let storage = QStorage::from_data(Cow::Owned(bytes), &q.device(), dtype)?;
    Ok(QTensor::new(storage, (padded_out, padded_in))?)
}

/// The token embedding: a dense matrix, or quantized rows read back one token at a time.
#[derive(Debug, Clone)]
pub(crate) enum Embedding {
    Dense(Tensor),
    Quantized { table: Arc<QTensor>, dtype: DType },
}

impl Embedding {
    /// Rows of `ids` `[n]`, `[n, hidden]` in the model's dtype.
    pub(crate) fn lookup(&self, ids: &Tensor) -> Result<Tensor> {
        Ok(match self {
            Embedding::Dense(t) => t.index_select(ids, 0)?,
            Embedding::Quantized { table, dtype } => table.embedding(ids)?.to_dtype(*dtype)?,
        })
    }

    /// The dtype of the rows it returns.
    pub(crate) fn dtype(&self) -> DType {
        match self {
            Embedding::Dense(t) => t.dtype(),
            Embedding::Quantized { dtype, .. } => *dtype,
        }
    }
}

/// How many tensors took each format (for logs and benchmarks).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct QuantSummary {
    /// Format name (`q8_0`, `q4k`, `f32` ...) to tensor count.
    pub tensors: std::collections::BTreeMap<String, usize>,
    /// Bytes of the quantized tensors as stored (before padding).
    pub bytes: usize,
}

impl QuantSummary {
    pub(crate) fn add(&mut self, dtype: GgmlDType, elements: usize) {
        *self.tensors.entry(ggml_name(dtype).to_string()).or_default() += 1;
        self.bytes += elements / dtype.block_size() * dtype.type_size();
    }
}

impl std::fmt::Display for QuantSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let parts: Vec<String> = self.tensors.iter().map(|(k, v)| format!("{v} {k}")).collect();
        write!(f, "{} ({:.1} MB)", parts.join(", "), self.bytes as f64 / 1e6)
    }
}

/// llama.cpp's lower-case name of a block format.
pub fn ggml_name(dtype: GgmlDType) -> &'static str {
    match dtype {
        GgmlDType::F32 => "f32",
        GgmlDType::F16 => "f16",
        GgmlDType::BF16 => "bf16",
        GgmlDType::Q4_0 => "q4_0",
        GgmlDType::Q4_1 => "q4_1",
        GgmlDType::Q5_0 => "q5_0",
        GgmlDType::Q5_1 => "q5_1",
        GgmlDType::Q8_0 => "q8_0",
        GgmlDType::Q8_1 => "q8_1",
        GgmlDType::Q2K => "q2_k",
        GgmlDType::Q3K => "q3_k",
        GgmlDType::Q4K => "q4_k",
        GgmlDType::Q5K => "q5_k",
        GgmlDType::Q6K => "q6_k",
        GgmlDType::Q8K => "q8_k",
    }
}

/// The architecture name llama.cpp gives Qwen2-VL and Qwen2.5-VL text models.
pub const GGUF_ARCH: &str = "qwen2vl";

/// The GGUF name of a decoder tensor precritic names as transformers does (`model.layers.3.mlp.up_proj.weight`),
/// by llama.cpp's tensor-name table for `qwen2vl`; `None` for a tensor GGUF does not hold.
pub fn gguf_name(hf: &str) -> Option<String> {
    let (module, suffix) = hf.rsplit_once('.')?;
    let mapped = match module {
        "model.embed_tokens" => "token_embd".to_string(),
        "model.norm" => "output_norm".to_string(),
        "lm_head" => "output".to_string(),
        _ => {
            let rest = module.strip_prefix("model.layers.")?;
            let (layer, part) = rest.split_once('.')?;
            let part = match part {
                "self_attn.q_proj" => "attn_q",
                "self_attn.k_proj" => "attn_k",
                "self_attn.v_proj" => "attn_v",
                "self_attn.o_proj" => "attn_output",
                "mlp.gate_proj" => "ffn_gate",
                "mlp.up_proj" => "ffn_up",
                "mlp.down_proj" => "ffn_down",
                "input_layernorm" => "attn_norm",
                "post_attention_layernorm" => "ffn_norm",
                _ => return None,
            };
            format!("blk.{layer}.{part}")
        }
    };
    Some(format!("{mapped}.{suffix}"))
}

/// The decoder's tensors from a GGUF file, under transformers' names.
pub(crate) struct GgufDecoder {
    pub(crate) tensors: HashMap<String, Arc<QTensor>>,
    pub(crate) source: String,
}

impl GgufDecoder {
    /// Read `path` and check its metadata against the checkpoint's configuration.
    pub(crate) fn read(path: &Path, config: &QwenVlConfig, device: &Device) -> Result<Self> {
        let source = path.display().to_string();
        let err = |message: String| LocalError::Config(format!("{source}: {message}"));
        let mut file = std::fs::File::open(path).map_err(|e| LocalError::Io(format!("{source}: {e}")))?;
        let content = gguf_file::Content::read(&mut file).map_err(|e| err(format!("not a GGUF file: {e}")))?;
        let arch = content.metadata.get("general.architecture").and_then(|v| v.to_string().ok()).cloned().unwrap_or_default();
        if arch != GGUF_ARCH {
            return Err(err(format!("general.architecture is {arch:?}, not {GGUF_ARCH:?} (llama.cpp's name for Qwen2-VL and Qwen2.5-VL text models)")));
        }
        let text = &config.text;
        let expect = [
            ("block_count", text.num_hidden_layers),
            ("embedding_length", text.hidden_size),
            ("feed_forward_length", text.intermediate_size),
            ("attention.head_count", text.num_attention_heads),
            ("attention.head_count_kv", text.num_key_value_heads),
        ];
        for (key, want) in expect {
            let full = format!("{GGUF_ARCH}.{key}");
            let value = content.metadata.get(&full).ok_or_else(|| err(format!("no metadata key {full}")))?;
            let got = integer(value).ok_or_else(|| err(format!("{full} is not an integer ({value:?})")))?;
            if got != want as i64 {
                return Err(err(format!("{full} is {got}, but config.json says {want}")));
            }
        }
        let sections_key = format!("{GGUF_ARCH}.rope.dimension_sections");
        if let Some(v) = content.metadata.get(&sections_key) {
            let got: Vec<i64> = v.to_vec().map_err(|e| err(format!("{sections_key}: {e}")))?.iter().filter_map(integer).collect();
            let want: Vec<i64> = text.mrope_section.iter().map(|&s| s as i64).collect();
            if got.get(..3) != Some(&want[..]) {
                return Err(err(format!("{sections_key} is {got:?}, but config.json's mrope_section is {want:?}")));
            }
        }
        let mut tensors = HashMap::new();
        let names: Vec<String> = content.tensor_infos.keys().cloned().collect();
        let by_gguf: HashMap<String, String> = decoder_names(config).into_iter().filter_map(|hf| gguf_name(&hf).map(|g| (g, hf))).collect();
        for name in names {
            let Some(hf) = by_gguf.get(&name) else { continue };
            let t = content.tensor(&mut file, &name, device).map_err(|e| err(format!("tensor {name}: {e}")))?;
            tensors.insert(hf.clone(), Arc::new(t));
        }
        Ok(GgufDecoder { tensors, source })
    }
}

/// A GGUF integer of any width (llama.cpp writes the rope sections as i32, counts as u32).
fn integer(v: &gguf_file::Value) -> Option<i64> {
    use gguf_file::Value as V;
    match *v {
        V::U8(x) => Some(x.into()),
        V::I8(x) => Some(x.into()),
        V::U16(x) => Some(x.into()),
        V::I16(x) => Some(x.into()),
        V::U32(x) => Some(x.into()),
        V::I32(x) => Some(x.into()),
        V::U64(x) => i64::try_from(x).ok(),
        V::I64(x) => Some(x),
        _ => None,
    }
}

/// transformers' names of every decoder tensor of `config` (the LM head included even when tied).
pub fn decoder_names(config: &QwenVlConfig) -> Vec<String> {
    let mut names = vec!["model.embed_tokens.weight".to_string(), "model.norm.weight".to_string(), "lm_head.weight".to_string()];
    for i in 0..config.text.num_hidden_layers {
        let p = format!("model.layers.{i}");
        names.push(format!("{p}.input_layernorm.weight"));
        names.push(format!("{p}.post_attention_layernorm.weight"));
        for proj in ["q_proj", "k_proj", "v_proj"] {
            names.push(format!("{p}.self_attn.{proj}.weight"));
            names.push(format!("{p}.self_attn.{proj}.bias"));
        }
        names.push(format!("{p}.self_attn.o_proj.weight"));
        for proj in ["gate_proj", "up_proj", "down_proj"] {
            names.push(format!("{p}.mlp.{proj}.weight"));
        }
    }
    names
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn padded_blocks_change_no_product() {
        let dev = Device::Cpu;
        for (out, inp, dtype) in [(40, 96, GgmlDType::Q8_0), (17, 512, GgmlDType::Q4K), (64, 256, GgmlDType::Q8_0)] {
            let w = Tensor::randn(0f32, 0.05, (out, inp), &dev).unwrap();
            let x = Tensor::randn(0f32, 1.0, (3, inp), &dev).unwrap();
            let q = QTensor::quantize(&w, dtype).unwrap();
            let reference = x.matmul(&q.dequantize(&dev).unwrap().t().unwrap()).unwrap();
            let lin = QLinear::from_qtensor(Arc::new(q)).unwrap();
            assert!(lin.padded_in.is_multiple_of(FAST_IN_MULTIPLE) && lin.padded_out.is_multiple_of(FAST_OUT_MULTIPLE));
            let y = lin.forward(&x).unwrap();
            assert_eq!(y.dims(), &[3, out]);
            // The activations are quantized to 8 bits too, so the product is close, not equal.
            let err = (y - &reference).unwrap().abs().unwrap().max_all().unwrap().to_scalar::<f32>().unwrap();
            let scale = reference.abs().unwrap().max_all().unwrap().to_scalar::<f32>().unwrap();
            assert!(err < 0.02 * scale, "{out}x{inp} {dtype:?}: {err} against {scale}");
        }
    }

    #[test]
    fn padding_keeps_every_row_and_block() {
        let dev = Device::Cpu;
        let w = Tensor::randn(0f32, 1.0, (5, 64), &dev).unwrap();
        let q = QTensor::quantize(&w, GgmlDType::Q8_0).unwrap();
        let padded = pad_blocks(&q, 256, 16).unwrap();
        let d = padded.dequantize(&dev).unwrap();
        let back = d.narrow(0, 0, 5).unwrap().narrow(1, 0, 64).unwrap();
        let diff = (back - q.dequantize(&dev).unwrap()).unwrap().abs().unwrap().max_all().unwrap().to_scalar::<f32>().unwrap();
        assert_eq!(diff, 0.0);
        let rest = d.abs().unwrap().sum_all().unwrap().to_scalar::<f32>().unwrap()
            - q.dequantize(&dev).unwrap().abs().unwrap().sum_all().unwrap().to_scalar::<f32>().unwrap();
        assert!(rest.abs() < 1e-3, "the padding holds {rest}");
    }

    #[test]
    fn names_follow_llama_cpp() {
        assert_eq!(gguf_name("model.layers.3.mlp.up_proj.weight").as_deref(), Some("blk.3.ffn_up.weight"));
        assert_eq!(gguf_name("model.layers.0.self_attn.k_proj.bias").as_deref(), Some("blk.0.attn_k.bias"));
        assert_eq!(gguf_name("model.layers.12.post_attention_layernorm.weight").as_deref(), Some("blk.12.ffn_norm.weight"));
        assert_eq!(gguf_name("lm_head.weight").as_deref(), Some("output.weight"));
        assert_eq!(gguf_name("visual.blocks.0.attn.qkv.weight"), None);
        assert_eq!(Quant::Q4K.for_width(896), Some(GgmlDType::Q8_0));
        assert_eq!(Quant::Q4K.for_width(4864), Some(GgmlDType::Q4K));
        assert_eq!(Quant::Q8_0.for_width(40), None);
    }
}
