//! TFRecord files and `tf.train.Example`, as AndroidControl ships them: a GZIP stream of records,
//! each `u64` length (little-endian), its masked CRC-32C, the payload, the payload's masked CRC-32C
//! (TensorFlow's `tensorflow/core/lib/io/record_writer.cc` framing). Both checksums are verified,
//! so a damaged shard is reported at the record where it breaks rather than parsed into garbage.
//!
//! The protobuf messages are declared here with `prost`'s derive (field numbers from TensorFlow's
//! `example.proto` / `feature.proto`), so no `protoc` is needed to build.

use std::collections::HashMap;
use std::io::Read;
use std::path::{Path, PathBuf};

use prost::Message;

use super::bad;
use crate::synth::SynthError;

/// `tf.train.Example`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Example {
    /// Its features.
    #[prost(message, optional, tag = "1")]
    pub features: Option<Features>,
}

/// `tf.train.Features`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Features {
    /// Feature name → value list.
    #[prost(map = "string, message", tag = "1")]
    pub feature: HashMap<String, Feature>,
}

/// `tf.train.Feature`: one of three lists.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Feature {
    /// The list.
    #[prost(oneof = "Kind", tags = "1, 2, 3")]
    pub kind: Option<Kind>,
}

/// The value list of a [`Feature`].
#[derive(Clone, PartialEq, prost::Oneof)]
pub enum Kind {
    /// `bytes_list`.
    #[prost(message, tag = "1")]
    BytesList(BytesList),
    /// `float_list`.
    #[prost(message, tag = "2")]
    FloatList(FloatList),
    /// `int64_list`.
    #[prost(message, tag = "3")]
    Int64List(Int64List),
}

/// `tf.train.BytesList`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct BytesList {
    /// The values.
    #[prost(bytes = "vec", repeated, tag = "1")]
    pub value: Vec<Vec<u8>>,
}

/// `tf.train.FloatList`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct FloatList {
    /// The values.
    #[prost(float, repeated, tag = "1")]
    pub value: Vec<f32>,
}

/// `tf.train.Int64List`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Int64List {
    /// The values.
    #[prost(int64, repeated, tag = "1")]
    pub value: Vec<i64>,
}

/// A decoded example and where it came from, for error messages.
#[derive(Debug)]
pub struct Record {
    /// The shard.
    pub path: PathBuf,
    /// `record N` (0-based, in shard order).
    pub name: String,
    /// The example.
    pub example: Example,
}

impl Record {
    fn feature(&self, field: &str) -> Result<&Kind, SynthError> {
        self.example
            .features
            .as_ref()
            .and_then(|f| f.feature.get(field))
            .and_then(|f| f.kind.as_ref())
            .ok_or_else(|| bad(&self.path, &self.name, field, "missing"))
    }

    /// The bytes list `field`.
    pub fn bytes(&self, field: &str) -> Result<&[Vec<u8>], SynthError> {
        match self.feature(field)? {
            Kind::BytesList(l) => Ok(&l.value),
            _ => Err(bad(&self.path, &self.name, field, "expected a bytes_list")),
        }
    }

    /// The bytes list `field`, each value as UTF-8 text.
    pub fn strings(&self, field: &str) -> Result<Vec<String>, SynthError> {
        self.bytes(field)?
            .iter()
            .enumerate()
            .map(|(i, b)| String::from_utf8(b.clone()).map_err(|_| bad(&self.path, &self.name, format!("{field}[{i}]"), "not UTF-8 text")))
            .collect()
    }

    /// The int64 list `field`.
    pub fn ints(&self, field: &str) -> Result<&[i64], SynthError> {
        match self.feature(field)? {
            Kind::Int64List(l) => Ok(&l.value),
            _ => Err(bad(&self.path, &self.name, field, "expected an int64_list")),
        }
    }
}

/// TensorFlow's masked CRC-32C (`crc32c::Mask`): a rotation and an offset, so the checksum of
/// data that itself holds checksums does not degenerate.
pub fn masked_crc(data: &[u8]) -> u32 {
    let crc = crc32c::crc32c(data);
    (crc.rotate_right(15)).wrapping_add(0xa282_ead8)
}

/// The examples of one TFRecord file, gzip-compressed (`compression=GZIP`, as AndroidControl's
/// shards are) or not (detected from the gzip magic bytes).
pub struct Records {
    path: PathBuf,
    input: Box<dyn Read + Send>,
    index: u64,
    broken: bool,
}

impl std::fmt::Debug for Records {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Records").field("path", &self.path).field("index", &self.index).finish()
    }
}

impl Records {
    /// Open `path`.
    pub fn open(path: &Path) -> Result<Records, SynthError> {
        let mut file = std::io::BufReader::new(std::fs::File::open(path).map_err(|e| SynthError::io(path, e))?);
        let magic = std::io::BufRead::fill_buf(&mut file).map_err(|e| SynthError::io(path, e))?;
        let input: Box<dyn Read + Send> = if magic.starts_with(&[0x1f, 0x8b]) { Box::new(flate2::bufread::MultiGzDecoder::new(file)) } else { Box::new(file) };
        Ok(Records { path: path.to_path_buf(), input, index: 0, broken: false })
    }

    fn err(&self, field: &str, message: impl Into<String>) -> SynthError {
        bad(&self.path, format!("record {}", self.index), field, message)
    }

    /// Fill `buf`; `Ok(false)` at a clean end of file before the first byte.
    fn read_exact_or_eof(&mut self, buf: &mut [u8], field: &str) -> Result<bool, SynthError> {
        let mut filled = 0;
        while filled < buf.len() {
            match self.input.read(&mut buf[filled..]) {
                Ok(0) if filled == 0 => return Ok(false),
                Ok(0) => return Err(self.err(field, format!("the file ends inside the record ({filled} of {} bytes)", buf.len()))),
                Ok(n) => filled += n,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => return Err(self.err(field, format!("cannot be read: {e}"))),
            }
        }
        Ok(true)
    }

    fn next_payload(&mut self) -> Result<Option<Vec<u8>>, SynthError> {
        let mut header = [0u8; 12];
        if !self.read_exact_or_eof(&mut header, "length")? {
            return Ok(None);
        }
        let (len_bytes, len_crc) = header.split_at(8);
        let want = u32::from_le_bytes([len_crc[0], len_crc[1], len_crc[2], len_crc[3]]);
        if masked_crc(len_bytes) != want {
            return Err(self.err("length", "its checksum does not match (the file is damaged or not a TFRecord)"));
        }
        let len = u64::from_le_bytes([len_bytes[0], len_bytes[1], len_bytes[2], len_bytes[3], len_bytes[4], len_bytes[5], len_bytes[6], len_bytes[7]]);
        // One record is one episode; a length beyond 4 GiB is damage, not data.
        let len = usize::try_from(len).ok().filter(|&l| l < 1 << 32).ok_or_else(|| self.err("length", format!("{len} bytes is not a plausible record")))?;
        let mut payload = vec![0u8; len];
        let mut footer = [0u8; 4];
        if !self.read_exact_or_eof(&mut payload, "payload")? && len > 0 {
            return Err(self.err("payload", "the file ends after the record's header"));
        }
        if !self.read_exact_or_eof(&mut footer, "payload checksum")? {
            return Err(self.err("payload checksum", "the file ends before the record's checksum"));
        }
        if masked_crc(&payload) != u32::from_le_bytes(footer) {
            return Err(self.err("payload", "its checksum does not match (the record is damaged)"));
        }
        Ok(Some(payload))
    }
}

impl Iterator for Records {
    type Item = Result<Record, SynthError>;

    fn next(&mut self) -> Option<Self::Item> {
        // After a framing error the stream position is unknown: nothing after it can be trusted.
        if self.broken {
            return None;
        }
        let item = match self.next_payload() {
            Ok(None) => return None,
            Ok(Some(payload)) => Example::decode(payload.as_slice())
                .map(|example| Record { path: self.path.clone(), name: format!("record {}", self.index), example })
                .map_err(|e| self.err("(tf.train.Example)", format!("not a tf.train.Example: {e}"))),
            Err(e) => {
                self.broken = true;
                Err(e)
            }
        };
        self.index += 1;
        Some(item)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_masked_crc_is_tensorflows() {
        // crc32c("123456789") = 0xE3069283, the standard check value; masked per TensorFlow.
        assert_eq!(crc32c::crc32c(b"123456789"), 0xe306_9283);
        assert_eq!(masked_crc(b"123456789"), 0xe306_9283u32.rotate_right(15).wrapping_add(0xa282_ead8));
    }

    fn frame(payload: &[u8]) -> Vec<u8> {
        let mut out = Vec::new();
        let len = (payload.len() as u64).to_le_bytes();
        out.extend_from_slice(&len);
        out.extend_from_slice(&masked_crc(&len).to_le_bytes());
        out.extend_from_slice(payload);
        out.extend_from_slice(&masked_crc(payload).to_le_bytes());
        out
    }

    #[test]
    fn records_round_trip_and_damage_is_named() {
        let mut features = HashMap::new();
        features.insert("goal".to_string(), Feature { kind: Some(Kind::BytesList(BytesList { value: vec![b"open the clock".to_vec()] })) });
        let ex = Example { features: Some(Features { feature: features }) };
        let dir = tempfile::tempdir().unwrap_or_else(|e| panic!("{e}"));
        let path = dir.path().join("shard");
        let mut bytes = frame(&ex.encode_to_vec());
        bytes.extend(frame(&ex.encode_to_vec()));
        std::fs::write(&path, &bytes).unwrap_or_else(|e| panic!("{e}"));
        let got: Vec<_> = Records::open(&path).unwrap_or_else(|e| panic!("{e}")).collect();
        assert_eq!(got.len(), 2);
        let r = got[1].as_ref().unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(r.strings("goal").unwrap_or_else(|e| panic!("{e}")), vec!["open the clock"]);
        assert!(r.ints("goal").is_err() && r.bytes("actions").is_err());

        let last = bytes.len() - 6;
        bytes[last] ^= 0xff;
        std::fs::write(&path, &bytes).unwrap_or_else(|e| panic!("{e}"));
        let got: Vec<_> = Records::open(&path).unwrap_or_else(|e| panic!("{e}")).collect();
        assert!(got[0].is_ok());
        let msg = got[1].as_ref().map(|_| ()).unwrap_err().to_string();
        assert!(msg.contains("record 1") && msg.contains("checksum"), "{msg}");

        std::fs::write(&path, &bytes[..bytes.len() / 2 + 7]).unwrap_or_else(|e| panic!("{e}"));
        let got: Vec<_> = Records::open(&path).unwrap_or_else(|e| panic!("{e}")).collect();
        assert_eq!(got.len(), 2, "a truncated record ends the shard");
        assert!(got[1].as_ref().map(|_| ()).unwrap_err().to_string().contains("ends"));
    }
}
