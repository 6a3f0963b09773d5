//! `config.json` of a Qwen2.5-VL checkpoint, in both shapes transformers writes: flat (text
//! fields at the top) or nested (`text_config`), with `rope_scaling` or `rope_parameters`.
//! Every field is read from the file; the class defaults of transformers describe other models.

use serde_json::Value;

use super::LocalError;

/// The text decoder's shape.
#[derive(Debug, Clone, PartialEq)]
pub struct TextConfig {
    /// Vocabulary size.
    pub vocab_size: usize,
    /// Hidden width.
    pub hidden_size: usize,
    /// MLP width.
    pub intermediate_size: usize,
    /// Decoder layers.
    pub num_hidden_layers: usize,
    /// Query heads.
    pub num_attention_heads: usize,
    /// Key/value heads (GQA).
    pub num_key_value_heads: usize,
    /// RMSNorm epsilon.
    pub rms_norm_eps: f64,
    /// RoPE base.
    pub rope_theta: f64,
    /// M-RoPE sections over half the head dimension (t, h, w).
    pub mrope_section: [usize; 3],
    /// Whether `lm_head` shares the embedding matrix.
    pub tie_word_embeddings: bool,
}

impl TextConfig {
    /// Per-head width.
    pub fn head_dim(&self) -> usize {
        self.hidden_size / self.num_attention_heads
    }
}

/// The vision tower's shape.
#[derive(Debug, Clone, PartialEq)]
pub struct VisionConfig {
    /// Blocks.
    pub depth: usize,
    /// Hidden width.
    pub hidden_size: usize,
    /// MLP width.
    pub intermediate_size: usize,
    /// Heads.
    pub num_heads: usize,
    /// Input channels.
    pub in_chans: usize,
    /// The merger's output width (the decoder's hidden size).
    pub out_hidden_size: usize,
    /// Patch side in pixels.
    pub patch_size: usize,
    /// Patches merged per side.
    pub spatial_merge_size: usize,
    /// Frames per temporal patch.
    pub temporal_patch_size: usize,
    /// Attention window side in pixels.
    pub window_size: usize,
    /// Blocks with full attention.
    pub fullatt_block_indexes: Vec<usize>,
}

impl VisionConfig {
    /// Per-head width.
    pub fn head_dim(&self) -> usize {
        self.hidden_size / self.num_heads
    }

    /// Values per patch row of `pixel_values` (C · T · P · P).
    pub fn patch_dim(&self) -> usize {
        self.in_chans * self.temporal_patch_size * self.patch_size * self.patch_size
    }
}

/// The whole configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct QwenVlConfig {
    /// Decoder.
    pub text: TextConfig,
    /// Vision tower.
    pub vision: VisionConfig,
    /// `<|image_pad|>`.
    pub image_token_id: u32,
    /// `<|vision_start|>`.
    pub vision_start_token_id: u32,
    /// `<|vision_end|>`.
    pub vision_end_token_id: u32,
}

fn get<'a>(v: &'a Value, path: &str, key: &str) -> Result<&'a Value, LocalError> {
    v.get(key).ok_or_else(|| LocalError::Config(format!("{path}: missing field `{key}`")))
}

fn usize_of(v: &Value, path: &str, key: &str) -> Result<usize, LocalError> {
    get(v, path, key)?.as_u64().map(|x| x as usize).ok_or_else(|| LocalError::Config(format!("{path}: field `{key}` is not a non-negative integer")))
}

fn f64_of(v: &Value, path: &str, key: &str) -> Result<f64, LocalError> {
    get(v, path, key)?.as_f64().ok_or_else(|| LocalError::Config(format!("{path}: field `{key}` is not a number")))
}

impl QwenVlConfig {
    /// Parse `config.json`'s contents; `path` names the file in errors.
    pub fn parse(json: &str, path: &str) -> Result<Self, LocalError> {
        let root: Value = serde_json::from_str(json).map_err(|e| LocalError::Config(format!("{path}: line {}, column {}: {e}", e.line(), e.column())))?;
        let text = root.get("text_config").filter(|t| t.is_object()).unwrap_or(&root);
        let rope = text
            .get("rope_scaling")
            .filter(|r| r.is_object())
            .or_else(|| text.get("rope_parameters").filter(|r| r.is_object()))
            .or_else(|| root.get("rope_scaling").filter(|r| r.is_object()))
            .ok_or_else(|| LocalError::Config(format!("{path}: no `rope_scaling` or `rope_parameters` (M-RoPE needs `mrope_section`)")))?;
        let sections: Vec<usize> =
            get(rope, path, "mrope_section")?.as_array().map(|a| a.iter().filter_map(Value::as_u64).map(|x| x as usize).collect()).unwrap_or_default();
        let [t, h, w] = sections.as_slice() else {
            return Err(LocalError::Config(format!("{path}: `mrope_section` must list three integers")));
        };
        let rope_theta = text.get("rope_theta").and_then(Value::as_f64).or_else(|| rope.get("rope_theta").and_then(Value::as_f64)).unwrap_or(1_000_000.0);
        let text_cfg = TextConfig {
            vocab_size: usize_of(text, path, "vocab_size").or_else(|_| usize_of(&root, path, "vocab_size"))?,
            hidden_size: usize_of(text, path, "hidden_size")?,
            intermediate_size: usize_of(text, path, "intermediate_size")?,
            num_hidden_layers: usize_of(text, path, "num_hidden_layers")?,
            num_attention_heads: usize_of(text, path, "num_attention_heads")?,
            num_key_value_heads: usize_of(text, path, "num_key_value_heads")?,
            rms_norm_eps: f64_of(text, path, "rms_norm_eps")?,
            rope_theta,
            mrope_section: [*t, *h, *w],
            tie_word_embeddings: root.get("tie_word_embeddings").or_else(|| text.get("tie_word_embeddings")).and_then(Value::as_bool).unwrap_or(false),
        };
        if !text_cfg.hidden_size.is_multiple_of(text_cfg.num_attention_heads)
            || !text_cfg.num_attention_heads.is_multiple_of(text_cfg.num_key_value_heads.max(1))
        {
            return Err(LocalError::Config(format!("{path}: the head counts do not divide the hidden size")));
        }
        if t + h + w != text_cfg.head_dim() / 2 {
            return Err(LocalError::Config(format!("{path}: `mrope_section` sums to {}, not half the head dimension {}", t + h + w, text_cfg.head_dim() / 2)));
        }
        let vpath = format!("{path}: vision_config");
        let v = get(&root, path, "vision_config")?;
        let vision = VisionConfig {
            depth: usize_of(v, &vpath, "depth")?,
            hidden_size: usize_of(v, &vpath, "hidden_size")?,
            intermediate_size: usize_of(v, &vpath, "intermediate_size")?,
            num_heads: usize_of(v, &vpath, "num_heads")?,
            in_chans: usize_of(v, &vpath, "in_chans").or_else(|_| usize_of(v, &vpath, "in_channels")).unwrap_or(3),
            out_hidden_size: usize_of(v, &vpath, "out_hidden_size")?,
            patch_size: usize_of(v, &vpath, "patch_size")?,
            spatial_merge_size: usize_of(v, &vpath, "spatial_merge_size")?,
            temporal_patch_size: usize_of(v, &vpath, "temporal_patch_size")?,
            window_size: usize_of(v, &vpath, "window_size")?,
            fullatt_block_indexes: get(v, &vpath, "fullatt_block_indexes")?
                .as_array()
                .map(|a| a.iter().filter_map(Value::as_u64).map(|x| x as usize).collect())
                .unwrap_or_default(),
        };
        let id = |k: &str| -> Result<u32, LocalError> { Ok(usize_of(&root, path, k).or_else(|_| usize_of(text, path, k))? as u32) };
        Ok(QwenVlConfig {
            text: text_cfg,
            vision,
            image_token_id: id("image_token_id")?,
            vision_start_token_id: id("vision_start_token_id")?,
            vision_end_token_id: id("vision_end_token_id")?,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const FLAT: &str = include_str!("../../tests/data/qwen25vl_tiny/config.json");

    #[test]
    fn flat_and_nested_shapes_read_the_same() {
        let flat = QwenVlConfig::parse(FLAT, "config.json").unwrap();
        assert_eq!(flat.text.mrope_section, [2, 3, 3]);
        assert_eq!((flat.vision.depth, flat.vision.fullatt_block_indexes.clone()), (4, vec![1, 3]));
        // The nested form newer transformers writes, with rope_parameters.
        let mut v: Value = serde_json::from_str(FLAT).unwrap();
        let obj = v.as_object_mut().unwrap();
        let mut text = serde_json::Map::new();
        for k in
            ["vocab_size", "hidden_size", "intermediate_size", "num_hidden_layers", "num_attention_heads", "num_key_value_heads", "rms_norm_eps", "rope_theta"]
        {
            text.insert(k.into(), obj.remove(k).unwrap());
        }
        obj.remove("rope_scaling");
        text.insert("rope_parameters".into(), serde_json::json!({"rope_type": "default", "mrope_section": [2, 3, 3], "rope_theta": 1e6}));
        obj.insert("text_config".into(), Value::Object(text));
        let nested = QwenVlConfig::parse(&v.to_string(), "nested.json").unwrap();
        assert_eq!(nested, flat);
        let e = QwenVlConfig::parse("{}", "x/config.json").unwrap_err().to_string();
        assert!(e.contains("x/config.json") && e.contains("rope"), "{e}");
    }
}
