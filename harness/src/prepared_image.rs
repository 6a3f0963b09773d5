//! What a screenshot becomes before a model call: the policy that prepares it (resize bounds,
//! encoding) and the prepared bytes. These are types of the core, below the model client
//! (`model`), so that a screenshot (`observation::Screenshot`) can keep its prepared forms without the
//! observation types depending on the client.

use std::fmt;
use std::sync::{Arc, OnceLock};

use serde::{Deserialize, Serialize};
use sha2::Digest as _;

use crate::geometry::ResizeParams;

/// How images are prepared before they are sent.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ImagePolicy {
    /// Resize with `smart_resize` to these bounds first (Lanczos), or send as is.
    pub resize: Option<ResizeParams>,
    /// Encode as JPEG of this quality (1–100), or as PNG when `None`.
    pub jpeg_quality: Option<u8>,
}

impl ImagePolicy {
    /// OS-Oracle's API critic path (`inferencer.OaiInferencer`): smart-resize with its critic
    /// bounds, then JPEG at quality 95.
    pub const OS_ORACLE_API: ImagePolicy = ImagePolicy { resize: Some(ResizeParams::OS_ORACLE), jpeg_quality: Some(95) };
    /// Send the screenshot as a PNG at its own size.
    pub const NATIVE_PNG: ImagePolicy = ImagePolicy { resize: None, jpeg_quality: None };
}

/// Encoded image bytes ready to send, with their content hash (for the cache key).
#[derive(Clone)]
pub struct ImageData {
    /// MIME type (`image/png`, `image/jpeg`).
    pub mime: &'static str,
    /// The bytes.
    pub bytes: Arc<[u8]>,
    /// Hex SHA-256 of the bytes, given or computed on the first [`ImageData::sha256`] and shared
    /// by the clones.
    sha256: Arc<OnceLock<String>>,
    /// Width and height as sent.
    pub size: crate::Size,
}

impl ImageData {
    /// Bytes of `mime` whose hex SHA-256 is `sha256`, `size` as the model sees them.
    pub fn new(mime: &'static str, bytes: Arc<[u8]>, sha256: String, size: crate::Size) -> Self {
        ImageData { mime, bytes, sha256: Arc::new(OnceLock::from(sha256)), size }
    }

    /// Bytes whose hash is computed only if something asks for it. Only the response cache's key
    /// and `inspect` do, so a prepared image (the critic's JPEG, hundreds of kilobytes every step)
    /// is not hashed on a run without a cache.
    pub fn hashed_on_demand(mime: &'static str, bytes: Arc<[u8]>, size: crate::Size) -> Self {
        ImageData { mime, bytes, sha256: Arc::default(), size }
    }

    /// Hex SHA-256 of the bytes (or the hash [`ImageData::new`] was given).
    pub fn sha256(&self) -> &str {
        self.sha256.get_or_init(|| hex_sha256(&self.bytes))
    }

    /// Append the bytes in standard base64 (with padding) to `out`. Not kept: a history
    /// screenshot's base64 held for the episode would cost a third more memory than its bytes.
    ///
    /// `base64-simd` (AVX2/SSE/NEON, chosen at run time) rather than the `base64` crate's scalar
    /// engine: a UI-TARS request carries some 4 MB of history screenshots, which the scalar engine
    /// took ~3.9 ms to encode and this takes ~0.65 ms (one command, this 2-core machine).
    pub fn append_base64(&self, out: &mut Vec<u8>) {
        // Into the spare capacity: zeroing megabytes first to overwrite them cost as much again.
        base64_simd::STANDARD.encode_append(&self.bytes, out);
    }

    /// Length of [`ImageData::append_base64`]'s text.
    pub fn base64_len(&self) -> usize {
        self.bytes.len().div_ceil(3) * 4
    }
}

impl PartialEq for ImageData {
    fn eq(&self, other: &Self) -> bool {
        self.mime == other.mime && self.size == other.size && self.bytes == other.bytes && self.sha256() == other.sha256()
    }
}

impl Eq for ImageData {}

impl fmt::Debug for ImageData {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        // Not computed for a debug line: a hash not asked for yet shows as `-`.
        let sha256 = self.sha256.get().map_or("-", |h| &h[..12.min(h.len())]);
        write!(f, "ImageData({}, {}, {} bytes, {})", self.mime, self.size, self.bytes.len(), sha256)
    }
}

/// Lower-case hex SHA-256 of `bytes`.
pub fn hex_sha256(bytes: &[u8]) -> String {
    crate::cpu_stages::measure(crate::cpu_stages::Stage::ContentHash, || hex(&sha2::Sha256::digest(bytes)))
}

pub(crate) fn hex(bytes: &[u8]) -> String {
    const DIGITS: &[u8; 16] = b"0123456789abcdef";
    let mut s = String::with_capacity(bytes.len() * 2);
    for b in bytes {
        s.push(char::from(DIGITS[usize::from(b >> 4)]));
        s.push(char::from(DIGITS[usize::from(b & 15)]));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use base64::Engine as _;

    #[test]
    fn base64_is_the_standard_padded_alphabet_after_what_was_there() {
        // Every padding case, short inputs and one long enough for the vector loops.
        let long: Vec<u8> = (0..100_003u32).map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8).collect();
        for len in (0..70).chain([4_096, 100_003]) {
            let img = ImageData::new("image/png", Arc::from(&long[..len]), String::new(), crate::Size::new(1, 1));
            let mut out = b"prefix".to_vec();
            img.append_base64(&mut out);
            let expected = base64::engine::general_purpose::STANDARD.encode(&long[..len]);
            assert_eq!(out.len(), 6 + img.base64_len(), "{len} bytes");
            assert!(out[..6] == *b"prefix" && out[6..] == *expected.as_bytes(), "{len} bytes");
        }
    }
}
