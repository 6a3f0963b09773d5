#!/usr/bin/env python3
"""Goldens for precritic's quantized weights, made by llama.cpp's own Python package `gguf`
(gguf-py, the code `convert_hf_to_gguf.py` writes GGUF files with).

    python3 -m venv /tmp/hf && /tmp/hf/bin/pip install gguf numpy safetensors
    /tmp/hf/bin/python scripts/golden_gguf.py

Writes two files under critics/tests/golden/:

- `qwen25vl_tiny_q8_0.gguf`: the decoder of the tiny fixture (critics/tests/data/qwen25vl_tiny) as
  llama.cpp's converter writes a Qwen2.5-VL text model with `--outtype q8_0`: architecture
  `qwen2vl`, llama.cpp's tensor names (from gguf-py's own name table), every 2-D weight quantized
  to Q8_0 by gguf-py's quantizer, norms and biases in F32, the hyper-parameters as metadata.
- `q4k_blocks.gguf`: Q4_K blocks (gguf-py has no Q4_K quantizer, only the dequantizer): seeded
  random super-blocks with finite scales, stored as `blocks` (Q4_K, 4 x 512), and gguf-py's
  dequantization of them as `values` (F32), so a reader's block layout can be checked.

critics/tests/quant_parity.rs compares candle's q8_0 quantization with the first byte for byte,
loads it as `local:DIR(gguf=FILE)`, and dequantizes the second's blocks.
"""
import os

import gguf
import numpy as np
from gguf import GGMLQuantizationType as Q
from gguf import quants
from safetensors.numpy import load_file

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
FIXTURE = os.path.join(ROOT, "critics", "tests", "data", "qwen25vl_tiny")
OUT = os.path.join(ROOT, "critics", "tests", "golden")


def tiny_q8_0():
    import json

    cfg = json.load(open(os.path.join(FIXTURE, "config.json")))
    tensors = load_file(os.path.join(FIXTURE, "model.safetensors"))
    arch = gguf.MODEL_ARCH.QWEN2VL
    names = gguf.get_tensor_name_map(arch, cfg["num_hidden_layers"])
    path = os.path.join(OUT, "qwen25vl_tiny_q8_0.gguf")
    w = gguf.GGUFWriter(path, gguf.MODEL_ARCH_NAMES[arch])
    w.add_name("qwen25vl_tiny")
    w.add_context_length(cfg["max_position_embeddings"])
    w.add_embedding_length(cfg["hidden_size"])
    w.add_block_count(cfg["num_hidden_layers"])
    w.add_feed_forward_length(cfg["intermediate_size"])
    w.add_head_count(cfg["num_attention_heads"])
    w.add_head_count_kv(cfg["num_key_value_heads"])
    w.add_rope_freq_base(cfg["rope_theta"])
    w.add_layer_norm_rms_eps(cfg["rms_norm_eps"])
    w.add_rope_dimension_sections(cfg["rope_scaling"]["mrope_section"] + [0])
    w.add_file_type(gguf.LlamaFileType.MOSTLY_Q8_0)
    for name in sorted(tensors):
        if name.startswith("visual."):
            continue
        module, suffix = name.rsplit(".", 1)
        mapped = names.get_name(module)
        assert mapped is not None, name
        data = tensors[name].astype(np.float32)
        if data.ndim == 2:
            q = quants.quantize(data, Q.Q8_0)
            w.add_tensor(f"{mapped}.{suffix}", q, raw_dtype=Q.Q8_0)
        else:
            w.add_tensor(f"{mapped}.{suffix}", data)
    w.write_header_to_file()
    w.write_kv_data_to_file()
    w.write_tensors_to_file()
    w.close()
    print(path, os.path.getsize(path), "bytes")


def q4k_blocks():
    rng = np.random.default_rng(20261221)
    rows, cols = 4, 512
    block_bytes = 144  # d, dmin (f16), 12 bytes of 6-bit scales and minima, 128 bytes of nibbles
    blocks = rng.integers(0, 256, size=(rows * cols // 256, block_bytes), dtype=np.uint8)
    scales = rng.uniform(0.001, 0.05, size=(blocks.shape[0], 2)).astype(np.float16)
    blocks[:, 0:4] = scales.view(np.uint8).reshape(-1, 4)
    raw = blocks.reshape(rows, cols // 256 * block_bytes)
    values = quants.dequantize(raw, Q.Q4_K)
    path = os.path.join(OUT, "q4k_blocks.gguf")
    w = gguf.GGUFWriter(path, "q4k_blocks")
    w.add_tensor("blocks", raw, raw_dtype=Q.Q4_K)
    w.add_tensor("values", values.astype(np.float32))
    w.write_header_to_file()
    w.write_kv_data_to_file()
    w.write_tensors_to_file()
    w.close()
    print(path, os.path.getsize(path), "bytes")


if __name__ == "__main__":
    os.makedirs(OUT, exist_ok=True)
    tiny_q8_0()
    q4k_blocks()
