//! Baseline JPEG, written byte for byte as Pillow writes it: `img.save(buf, "JPEG", quality=Q)`
//! through the libjpeg-turbo it links, at its defaults — JFIF header, the specification's tables
//! scaled by libjpeg's quality formula (clamped for baseline), 4:2:0 chroma, the fixed-point
//! colour conversion, the accurate integer DCT (`JDCT_ISLOW`), the specification's Huffman
//! tables, no restart markers. OS-Oracle's API client sends every screenshot through that call
//! at quality 95, so the same pixels give the same bytes here (`harness/tests/image_parity.rs`
//! against goldens that `scripts/golden_jpeg.py` makes with Pillow).
//!
//! Why not the `jpeg-encoder` crate (the well-kept pure-Rust one, used before this): its output
//! is a valid JPEG but not Pillow's (its own DCT and rounding), and at screenshot sizes it was
//! the largest part of a coordinator's step (17–21 ms at 1876x1036 in `perf fleet`; this one is
//! 2.3–2.7x its speed on the same pixels, 0.71–0.84x libjpeg-turbo's). libjpeg-turbo itself
//! (the `turbojpeg` feature) needs cmake and nasm to build. What makes this one fast: eight
//! blocks go through the DCT and the quantisation at once, one a vector lane, as plain loops
//! that `pulp` has compiled for the widest vector unit it finds (AVX2 where there is one, picked
//! at run time; the same code without it elsewhere); the division by each quantiser is a
//! multiplication; eight flat blocks side by side (a screenshot's panels) skip the DCT, whose
//! exact output for them is the DC alone; the entropy coder skips zero coefficients by a bit mask
//! and writes 32 bits at a time when none of their bytes needs stuffing.
//!
//! The edges follow libjpeg exactly, since they change bytes: the last column and row are
//! repeated out to whole blocks (chroma is averaged from repeated columns but repeated as rows),
//! and the blocks of a partial MCU that lie wholly outside the image are zero with the DC of
//! their neighbour.

use super::ImageError;
use crate::geometry::Size;

/// Where the coefficient at each zigzag position sits in a row-major 8x8 block.
const ZIGZAG: [usize; 64] = [
    0, 1, 8, 16, 9, 2, 3, 10, 17, 24, 32, 25, 18, 11, 4, 5, 12, 19, 26, 33, 40, 48, 41, 34, 27, 20, 13, 6, 7, 14, 21, 28, 35, 42, 49, 56, 57, 50, 43, 36, 29,
    22, 15, 23, 30, 37, 44, 51, 58, 59, 52, 45, 38, 31, 39, 46, 53, 60, 61, 54, 47, 55, 62, 63,
];

/// The specification's luminance quantisation table (Annex K.1), row-major.
const LUMA_QUANT: [u16; 64] = [
    16, 11, 10, 16, 24, 40, 51, 61, 12, 12, 14, 19, 26, 58, 60, 55, 14, 13, 16, 24, 40, 57, 69, 56, 14, 17, 22, 29, 51, 87, 80, 62, 18, 22, 37, 56, 68, 109,
    103, 77, 24, 35, 55, 64, 81, 104, 113, 92, 49, 64, 78, 87, 103, 121, 120, 101, 72, 92, 95, 98, 112, 100, 103, 99,
];

/// The specification's chrominance quantisation table (Annex K.1), row-major.
const CHROMA_QUANT: [u16; 64] = [
    17, 18, 24, 47, 99, 99, 99, 99, 18, 21, 26, 66, 99, 99, 99, 99, 24, 26, 56, 99, 99, 99, 99, 99, 47, 66, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99,
    99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99, 99,
];

/// The specification's Huffman tables (Annex K.3): how many codes of each length 1–16, then the
/// symbols in code order.
const DC_LUMA_COUNTS: [u8; 16] = [0, 1, 5, 1, 1, 1, 1, 1, 1, 0, 0, 0, 0, 0, 0, 0];
const DC_CHROMA_COUNTS: [u8; 16] = [0, 3, 1, 1, 1, 1, 1, 1, 1, 1, 1, 0, 0, 0, 0, 0];
const DC_SYMBOLS: [u8; 12] = [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11];
const AC_LUMA_COUNTS: [u8; 16] = [0, 2, 1, 3, 3, 2, 4, 3, 5, 5, 4, 4, 0, 0, 1, 0x7d];
const AC_LUMA_SYMBOLS: [u8; 162] = [
    0x01, 0x02, 0x03, 0x00, 0x04, 0x11, 0x05, 0x12, 0x21, 0x31, 0x41, 0x06, 0x13, 0x51, 0x61, 0x07, 0x22, 0x71, 0x14, 0x32, 0x81, 0x91, 0xa1, 0x08, 0x23, 0x42,
    0xb1, 0xc1, 0x15, 0x52, 0xd1, 0xf0, 0x24, 0x33, 0x62, 0x72, 0x82, 0x09, 0x0a, 0x16, 0x17, 0x18, 0x19, 0x1a, 0x25, 0x26, 0x27, 0x28, 0x29, 0x2a, 0x34, 0x35,
    0x36, 0x37, 0x38, 0x39, 0x3a, 0x43, 0x44, 0x45, 0x46, 0x47, 0x48, 0x49, 0x4a, 0x53, 0x54, 0x55, 0x56, 0x57, 0x58, 0x59, 0x5a, 0x63, 0x64, 0x65, 0x66, 0x67,
    0x68, 0x69, 0x6a, 0x73, 0x74, 0x75, 0x76, 0x77, 0x78, 0x79, 0x7a, 0x83, 0x84, 0x85, 0x86, 0x87, 0x88, 0x89, 0x8a, 0x92, 0x93, 0x94, 0x95, 0x96, 0x97, 0x98,
    0x99, 0x9a, 0xa2, 0xa3, 0xa4, 0xa5, 0xa6, 0xa7, 0xa8, 0xa9, 0xaa, 0xb2, 0xb3, 0xb4, 0xb5, 0xb6, 0xb7, 0xb8, 0xb9, 0xba, 0xc2, 0xc3, 0xc4, 0xc5, 0xc6, 0xc7,
    0xc8, 0xc9, 0xca, 0xd2, 0xd3, 0xd4, 0xd5, 0xd6, 0xd7, 0xd8, 0xd9, 0xda, 0xe1, 0xe2, 0xe3, 0xe4, 0xe5, 0xe6, 0xe7, 0xe8, 0xe9, 0xea, 0xf1, 0xf2, 0xf3, 0xf4,
    0xf5, 0xf6, 0xf7, 0xf8, 0xf9, 0xfa,
];
const AC_CHROMA_COUNTS: [u8; 16] = [0, 2, 1, 2, 4, 4, 3, 4, 7, 5, 4, 4, 0, 1, 2, 0x77];
const AC_CHROMA_SYMBOLS: [u8; 162] = [
    0x00, 0x01, 0x02, 0x03, 0x11, 0x04, 0x05, 0x21, 0x31, 0x06, 0x12, 0x41, 0x51, 0x07, 0x61, 0x71, 0x13, 0x22, 0x32, 0x81, 0x08, 0x14, 0x42, 0x91, 0xa1, 0xb1,
    0xc1, 0x09, 0x23, 0x33, 0x52, 0xf0, 0x15, 0x62, 0x72, 0xd1, 0x0a, 0x16, 0x24, 0x34, 0xe1, 0x25, 0xf1, 0x17, 0x18, 0x19, 0x1a, 0x26, 0x27, 0x28, 0x29, 0x2a,
    0x35, 0x36, 0x37, 0x38, 0x39, 0x3a, 0x43, 0x44, 0x45, 0x46, 0x47, 0x48, 0x49, 0x4a, 0x53, 0x54, 0x55, 0x56, 0x57, 0x58, 0x59, 0x5a, 0x63, 0x64, 0x65, 0x66,
    0x67, 0x68, 0x69, 0x6a, 0x73, 0x74, 0x75, 0x76, 0x77, 0x78, 0x79, 0x7a, 0x82, 0x83, 0x84, 0x85, 0x86, 0x87, 0x88, 0x89, 0x8a, 0x92, 0x93, 0x94, 0x95, 0x96,
    0x97, 0x98, 0x99, 0x9a, 0xa2, 0xa3, 0xa4, 0xa5, 0xa6, 0xa7, 0xa8, 0xa9, 0xaa, 0xb2, 0xb3, 0xb4, 0xb5, 0xb6, 0xb7, 0xb8, 0xb9, 0xba, 0xc2, 0xc3, 0xc4, 0xc5,
    0xc6, 0xc7, 0xc8, 0xc9, 0xca, 0xd2, 0xd3, 0xd4, 0xd5, 0xd6, 0xd7, 0xd8, 0xd9, 0xda, 0xe2, 0xe3, 0xe4, 0xe5, 0xe6, 0xe7, 0xe8, 0xe9, 0xea, 0xf2, 0xf3, 0xf4,
    0xf5, 0xf6, 0xf7, 0xf8, 0xf9, 0xfa,
];

/// Encode packed pixels of `bytes_per_pixel` bytes (3: RGB; 4: RGBX, the fourth ignored) as
/// Pillow's JPEG of `quality` (clamped to 1–100, as libjpeg does).
pub fn encode(px: &[u8], size: Size, bytes_per_pixel: usize, quality: u8) -> Result<Vec<u8>, ImageError> {
    let (w, h) = (size.width as usize, size.height as usize);
    if w == 0 || h == 0 || w > 65_535 || h > 65_535 {
        return Err(ImageError(format!("{size} cannot be a JPEG (its sides must be 1–65535 pixels)")));
    }
    let expected = w * h * bytes_per_pixel;
    if px.len() != expected {
        return Err(ImageError(format!("{} bytes of pixels for a {size} image of {bytes_per_pixel} bytes a pixel ({expected} expected)", px.len())));
    }
    encode_on(pulp::Arch::new(), px, size, bytes_per_pixel, quality)
}

/// [`encode`] on the vector unit `arch` (the code compiled again for it).
fn encode_on(arch: pulp::Arch, px: &[u8], size: Size, bytes_per_pixel: usize, quality: u8) -> Result<Vec<u8>, ImageError> {
    let (w, h) = (size.width as usize, size.height as usize);
    let luma = QuantTable::new(&LUMA_QUANT, quality);
    let chroma = QuantTable::new(&CHROMA_QUANT, quality);
    let mut out = Vec::with_capacity(w * h / 3 + 1024);
    write_headers(&mut out, size, &luma, &chroma);
    let mut coder = EntropyCoder::new(out);
    let to_ycc = if matches!(arch, pulp::Arch::Scalar) { None } else { RgbxToYcc::new() };
    match bytes_per_pixel {
        3 => arch.dispatch(Scan::<3> { px, w, h, luma: &luma, chroma: &chroma, coder: &mut coder, to_ycc }),
        4 => arch.dispatch(Scan::<4> { px, w, h, luma: &luma, chroma: &chroma, coder: &mut coder, to_ycc }),
        other => return Err(ImageError(format!("{other} bytes a pixel: only RGB (3) and RGBX (4) are encoded"))),
    }
    let mut out = coder.finish();
    out.extend_from_slice(&[0xFF, 0xD9]);
    Ok(out)
}

/// [`encode_scan`] as `pulp` runs it: inlined into a function compiled for the vector unit it
/// found (`pulp::Arch::new`), so the lane loops become that unit's instructions.
struct Scan<'a, const BPP: usize> {
    px: &'a [u8],
    w: usize,
    h: usize,
    luma: &'a QuantTable,
    chroma: &'a QuantTable,
    coder: &'a mut EntropyCoder,
    to_ycc: Option<RgbxToYcc>,
}

impl<const BPP: usize> pulp::WithSimd for Scan<'_, BPP> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) {
        encode_scan::<BPP>(self.px, self.w, self.h, self.luma, self.chroma, self.coder, self.to_ycc)
    }
}

/// A quantisation table scaled to a quality, and what quantising by it takes.
struct QuantTable {
    /// The quantisers, row-major, as written in the DQT segment (after zigzag reordering).
    values: [u16; 64],
    /// Half of each divisor (the divisor is the quantiser times 8: the DCT's output scale).
    half: [i32; 64],
    /// Each divisor as a multiplier and a shift: `n / d == (n * multiplier) >> shift` for every
    /// `n < 2^15` (with `shift` 15 plus the bits of `d`, the error `multiplier * d - 2^shift`
    /// is under `d`, so `n` times it stays under `2^shift`; the product fits in 31 bits).
    multiplier: [u32; 64],
    shift: [u32; 64],
}

impl QuantTable {
    /// libjpeg's `jpeg_set_quality(cinfo, quality, force_baseline = TRUE)`.
    fn new(basic: &[u16; 64], quality: u8) -> QuantTable {
        let quality = u32::from(quality.clamp(1, 100));
        let scale = if quality < 50 { 5000 / quality } else { 200 - quality * 2 };
        let values = basic.map(|b| ((u32::from(b) * scale + 50) / 100).clamp(1, 255) as u16);
        let shift = values.map(|v| 15 + (u32::from(v) * 8).next_power_of_two().trailing_zeros());
        let mut multiplier = [0u32; 64];
        for (m, (&v, &s)) in multiplier.iter_mut().zip(values.iter().zip(shift.iter())) {
            *m = (1u32 << s).div_ceil(u32::from(v) * 8);
        }
        QuantTable { values, half: values.map(|v| i32::from(v) * 4), multiplier, shift }
    }
}

/// The marker segments before the entropy-coded data, in libjpeg's order.
fn write_headers(out: &mut Vec<u8>, size: Size, luma: &QuantTable, chroma: &QuantTable) {
    out.extend_from_slice(&[0xFF, 0xD8]);
    // JFIF 1.01, no density unit, 1:1, no thumbnail.
    out.extend_from_slice(&[0xFF, 0xE0, 0x00, 0x10, b'J', b'F', b'I', b'F', 0x00, 0x01, 0x01, 0x00, 0x00, 0x01, 0x00, 0x01, 0x00, 0x00]);
    for (id, table) in [(0u8, luma), (1, chroma)] {
        out.extend_from_slice(&[0xFF, 0xDB, 0x00, 0x43, id]);
        out.extend(ZIGZAG.iter().map(|&i| table.values[i] as u8));
    }
    let (w, h) = (size.width as u16, size.height as u16);
    out.extend_from_slice(&[0xFF, 0xC0, 0x00, 0x11, 0x08]);
    out.extend_from_slice(&h.to_be_bytes());
    out.extend_from_slice(&w.to_be_bytes());
    out.extend_from_slice(&[0x03, 0x01, 0x22, 0x00, 0x02, 0x11, 0x01, 0x03, 0x11, 0x01]);
    for (class_and_id, counts, symbols) in [
        (0x00u8, &DC_LUMA_COUNTS, &DC_SYMBOLS[..]),
        (0x10, &AC_LUMA_COUNTS, &AC_LUMA_SYMBOLS[..]),
        (0x01, &DC_CHROMA_COUNTS, &DC_SYMBOLS[..]),
        (0x11, &AC_CHROMA_COUNTS, &AC_CHROMA_SYMBOLS[..]),
    ] {
        let len = (2 + 1 + 16 + symbols.len()) as u16;
        out.extend_from_slice(&[0xFF, 0xC4]);
        out.extend_from_slice(&len.to_be_bytes());
        out.push(class_and_id);
        out.extend_from_slice(counts);
        out.extend_from_slice(symbols);
    }
    out.extend_from_slice(&[0xFF, 0xDA, 0x00, 0x0C, 0x03, 0x01, 0x00, 0x02, 0x11, 0x03, 0x11, 0x00, 0x3F, 0x00]);
}

/// A Huffman table as codes to emit: each symbol's code in the low bits, its length above them.
struct HuffmanCodes {
    codes: [u32; 256],
}

impl HuffmanCodes {
    /// The canonical codes of a table given as counts per length and symbols (Annex C).
    fn new(counts: &[u8; 16], symbols: &[u8]) -> HuffmanCodes {
        let mut codes = [0u32; 256];
        let mut code = 0u32;
        let mut next = 0;
        for (len, &count) in (1u32..).zip(counts) {
            for _ in 0..count {
                codes[usize::from(symbols[next])] = (len << 16) | code;
                code += 1;
                next += 1;
            }
            code <<= 1;
        }
        HuffmanCodes { codes }
    }

    /// The code and its length for `symbol`.
    #[inline(always)]
    fn get(&self, symbol: usize) -> (u64, u32) {
        let c = self.codes[symbol];
        (u64::from(c & 0xFFFF), c >> 16)
    }
}

/// The entropy coder: bits into a 64-bit accumulator, out 32 at a time, 0xFF bytes stuffed.
struct EntropyCoder {
    out: Vec<u8>,
    acc: u64,
    /// How many of the accumulator's low bits are still to be written (fewer than 32).
    pending: u32,
}

impl EntropyCoder {
    fn new(out: Vec<u8>) -> EntropyCoder {
        EntropyCoder { out, acc: 0, pending: 0 }
    }

    /// Append the low `len` bits of `bits` (`len` ≤ 32).
    #[inline(always)]
    fn put(&mut self, bits: u64, len: u32) {
        self.acc = (self.acc << len) | bits;
        self.pending += len;
        if self.pending >= 32 {
            self.pending -= 32;
            let word = (self.acc >> self.pending) as u32;
            // A byte of 0xFF in the word (haszero on its complement): those need a 0x00 after.
            if (!word).wrapping_sub(0x0101_0101) & word & 0x8080_8080 == 0 {
                self.out.extend_from_slice(&word.to_be_bytes());
            } else {
                for byte in word.to_be_bytes() {
                    self.push_stuffed(byte);
                }
            }
        }
    }

    /// One byte of entropy-coded data, a 0x00 after a 0xFF (so it reads as no marker).
    #[inline(always)]
    fn push_stuffed(&mut self, byte: u8) {
        self.out.push(byte);
        if byte == 0xFF {
            self.out.push(0x00);
        }
    }

    /// `dc` as its difference to `last_dc`, which it then becomes.
    #[inline(always)]
    fn dc(&mut self, dc: i16, last_dc: &mut i16, codes: &HuffmanCodes) {
        let (bits, n) = magnitude(i32::from(dc) - i32::from(*last_dc));
        *last_dc = dc;
        let (code, len) = codes.get(n as usize);
        self.put((code << n) | bits, len + n);
    }

    /// Lane `lane` of `group`: one block's quantised coefficients, the DC as a difference to
    /// `last_dc`, the zero ones skipped by the group's masks.
    #[inline(always)]
    fn block(&mut self, group: &Group, lane: usize, last_dc: &mut i16, dc: &HuffmanCodes, ac: &HuffmanCodes) {
        self.dc(group.coefficients[0][lane], last_dc, dc);
        let mut nonzero = group.nonzero[lane] & !1;
        let mut previous = 0u32;
        while nonzero != 0 {
            let k = nonzero.trailing_zeros();
            nonzero &= nonzero - 1;
            let mut run = k - previous - 1;
            while run >= 16 {
                let (code, len) = ac.get(0xF0);
                self.put(code, len);
                run -= 16;
            }
            let (bits, n) = magnitude(i32::from(group.coefficients[k as usize][lane]));
            let (code, len) = ac.get(((run << 4) | n) as usize);
            self.put((code << n) | bits, len + n);
            previous = k;
        }
        if previous != 63 {
            let (code, len) = ac.get(0x00);
            self.put(code, len);
        }
    }

    /// A block outside the image: `dc` and no other coefficient.
    #[inline(always)]
    fn dc_only(&mut self, dc: i16, last_dc: &mut i16, dcs: &HuffmanCodes, ac: &HuffmanCodes) {
        self.dc(dc, last_dc, dcs);
        let (code, len) = ac.get(0x00);
        self.put(code, len);
    }

    /// Pad the last byte with ones (libjpeg's `flush_bits`) and hand the bytes back.
    fn finish(mut self) -> Vec<u8> {
        let pad = (8 - self.pending % 8) % 8;
        self.put((1 << pad) - 1, pad);
        let bytes = self.pending / 8;
        for i in (0..bytes).rev() {
            self.push_stuffed((self.acc >> (i * 8)) as u8);
        }
        self.out
    }
}

/// A coefficient's size category and the bits that follow its code (negative values as their
/// ones' complement).
#[inline(always)]
fn magnitude(v: i32) -> (u64, u32) {
    let n = 32 - v.unsigned_abs().leading_zeros();
    let bits = if v < 0 { v - 1 } else { v };
    (u64::from(bits as u32 & ((1u32 << n) - 1)), n)
}

/// Blocks transformed at once: one vector lane each.
const LANES: usize = 8;

/// The scan: iMCU rows of 16 image rows, each converted to Y, Cb and Cr, its chroma averaged
/// over 2x2, its rows of blocks transformed eight blocks at a time, then its MCUs (four Y blocks,
/// one Cb, one Cr) coded in order.
#[inline(always)]
fn encode_scan<const BPP: usize>(px: &[u8], w: usize, h: usize, luma: &QuantTable, chroma: &QuantTable, coder: &mut EntropyCoder, to_ycc: Option<RgbxToYcc>) {
    let mcus_x = w.div_ceil(16);
    let mcus_y = h.div_ceil(16);
    let (luma_blocks_x, luma_blocks_y) = (w.div_ceil(8), h.div_ceil(8));
    let chroma_rows = h.div_ceil(2);
    // Block rows padded to whole groups of eight blocks; the blocks past the MCUs are
    // transformed and never coded.
    let c_groups = mcus_x.div_ceil(LANES);
    let y_groups = 2 * c_groups;
    let (y_stride, c_stride) = (y_groups * LANES * 8, c_groups * LANES * 8);
    let mut y_strip = vec![0u8; 16 * y_stride];
    let mut cb_strip = vec![0u8; 8 * c_stride];
    let mut cr_strip = vec![0u8; 8 * c_stride];
    // Full-resolution chroma of two rows, as wide as the luma rows.
    let mut cb_rows = [vec![0u8; y_stride], vec![0u8; y_stride]];
    let mut cr_rows = [vec![0u8; y_stride], vec![0u8; y_stride]];
    // Each row of blocks' quantised coefficients.
    let empty = Group { coefficients: [[0; LANES]; 64], nonzero: [0; LANES] };
    let mut y_groups_of = [vec![empty.clone(); y_groups], vec![empty.clone(); y_groups]];
    let mut cb_groups = vec![empty.clone(); c_groups];
    let mut cr_groups = vec![empty; c_groups];
    let dc_luma = HuffmanCodes::new(&DC_LUMA_COUNTS, &DC_SYMBOLS);
    let dc_chroma = HuffmanCodes::new(&DC_CHROMA_COUNTS, &DC_SYMBOLS);
    let ac_luma = HuffmanCodes::new(&AC_LUMA_COUNTS, &AC_LUMA_SYMBOLS);
    let ac_chroma = HuffmanCodes::new(&AC_CHROMA_COUNTS, &AC_CHROMA_SYMBOLS);
    let mut last_dc = [0i16; 3];
    for mcu_y in 0..mcus_y {
        let y0 = mcu_y * 16;
        for pair in 0..8 {
            let (r0, r1) = (2 * pair, 2 * pair + 1);
            if y0 + r0 < h {
                for (r, half) in [(r0, 0), (r1, 1)] {
                    let at = (y0 + r).min(h - 1) * w * BPP;
                    convert_row::<BPP>(&px[at..at + w * BPP], &mut y_strip[r * y_stride..(r + 1) * y_stride], &mut cb_rows[half], &mut cr_rows[half], to_ycc);
                }
                let at = pair * c_stride..(pair + 1) * c_stride;
                downsample(&cb_rows[0], &cb_rows[1], &mut cb_strip[at.clone()]);
                downsample(&cr_rows[0], &cr_rows[1], &mut cr_strip[at]);
            } else {
                // Below the image: its last row again (libjpeg pads each plane after
                // downsampling, so chroma repeats its last row rather than re-averaging).
                let last = h - 1 - y0;
                for r in [r0, r1] {
                    y_strip.copy_within(last * y_stride..(last + 1) * y_stride, r * y_stride);
                }
                let last_chroma = (chroma_rows - 1 - y0 / 2) * c_stride;
                cb_strip.copy_within(last_chroma..last_chroma + c_stride, pair * c_stride);
                cr_strip.copy_within(last_chroma..last_chroma + c_stride, pair * c_stride);
            }
        }
        for (by, groups) in y_groups_of.iter_mut().enumerate() {
            transform_row(&y_strip[by * 8 * y_stride..(by + 1) * 8 * y_stride], y_stride, luma, groups);
        }
        transform_row(&cb_strip, c_stride, chroma, &mut cb_groups);
        transform_row(&cr_strip, c_stride, chroma, &mut cr_groups);
        for mcu_x in 0..mcus_x {
            let mut dcs = [0i16; 4];
            for (i, (by, bx)) in [(0usize, 0usize), (0, 1), (1, 0), (1, 1)].into_iter().enumerate() {
                let (row, col) = (mcu_y * 2 + by, mcu_x * 2 + bx);
                let group = &y_groups_of[by][col / LANES];
                if row >= luma_blocks_y || col >= luma_blocks_x {
                    // Outside the image: zero, with the DC of the block libjpeg copies it from
                    // (the one on its left; below the image, the MCU's top right one).
                    dcs[i] = if row >= luma_blocks_y { dcs[1] } else { dcs[i - 1] };
                    coder.dc_only(dcs[i], &mut last_dc[0], &dc_luma, &ac_luma);
                } else {
                    dcs[i] = group.coefficients[0][col % LANES];
                    coder.block(group, col % LANES, &mut last_dc[0], &dc_luma, &ac_luma);
                }
            }
            let (group, lane) = (mcu_x / LANES, mcu_x % LANES);
            coder.block(&cb_groups[group], lane, &mut last_dc[1], &dc_chroma, &ac_chroma);
            coder.block(&cr_groups[group], lane, &mut last_dc[2], &dc_chroma, &ac_chroma);
        }
    }
}

/// One image row to Y (into `y`) and full-resolution Cb and Cr, libjpeg's `rgb_ycc_convert`
/// (16-bit fixed point; Cb and Cr rounded by one half less a hair so 255 cannot overflow), the
/// last pixel repeated to the ends of the buffers.
#[inline(always)]
fn convert_row<const BPP: usize>(src: &[u8], y: &mut [u8], cb: &mut [u8], cr: &mut [u8], to_ycc: Option<RgbxToYcc>) {
    let w = src.len() / BPP;
    let done = match to_ycc {
        Some(to_ycc) if BPP == 4 => to_ycc.convert_rgbx(src, y, cb, cr),
        _ => 0,
    };
    let rest = src[done * BPP..].chunks_exact(BPP).zip(y[done..].iter_mut()).zip(cb[done..].iter_mut()).zip(cr[done..].iter_mut());
    for (((p, y), cb), cr) in rest {
        let (r, g, b) = if BPP == 4 {
            // Four-byte pixels read as one word: what the compiler vectorises best.
            let word = u32::from_le_bytes([p[0], p[1], p[2], p[3]]);
            ((word & 0xFF) as i32, ((word >> 8) & 0xFF) as i32, ((word >> 16) & 0xFF) as i32)
        } else {
            (i32::from(p[0]), i32::from(p[1]), i32::from(p[2]))
        };
        *y = ((19595 * r + 38470 * g + 7471 * b + 32768) >> 16) as u8;
        *cb = ((-11059 * r - 21709 * g + 32768 * b + (128 << 16) + 32767) >> 16) as u8;
        *cr = ((32768 * r - 27439 * g - 5329 * b + (128 << 16) + 32767) >> 16) as u8;
    }
    let (ly, lcb, lcr) = (y[w - 1], cb[w - 1], cr[w - 1]);
    y[w..].fill(ly);
    cb[w..].fill(lcb);
    cr[w..].fill(lcr);
}

/// [`convert_row`] for RGBX pixels eight at a time with AVX2 byte shuffles and 16-bit
/// multiply-adds, as libjpeg-turbo's `jccolext-avx2` does: the same 16-bit constants, G's split
/// in two halves that fit 16 bits (38470 = 22086 + 16384) and B's (Cb) and R's (Cr) 32768 as
/// 16384 doubled, so every sum is the one the plain loop computes. The encoder runs 3–5 % faster
/// for it (1876x1036 at quality 95: 4.41 against 4.56 ms).
///
/// With AVX-512 the same arithmetic runs sixteen pixels at a time, and one dword permute gathers
/// each channel's sixteen bytes for one store instead of six 4-byte copies: a 1876x1036 frame's
/// rows convert in 0.32–0.38 ms against 0.68–0.96 (five rounds each, one process, the row in
/// cache). The conversion was 6 % of a 1 024-episode `perf fleet` coordinator's CPU (`perf`).
#[derive(Clone, Copy)]
struct RgbxToYcc {
    #[cfg(target_arch = "x86_64")]
    simd: pulp::x86::V3,
    #[cfg(target_arch = "x86_64")]
    wide: Option<pulp::x86::V4>,
}

impl RgbxToYcc {
    /// `None` without AVX2.
    fn new() -> Option<RgbxToYcc> {
        #[cfg(target_arch = "x86_64")]
        return pulp::x86::V3::try_new().map(|simd| RgbxToYcc { simd, wide: pulp::x86::V4::try_new() });
        #[cfg(not(target_arch = "x86_64"))]
        return None;
    }

    /// The AVX2 steps only, as on a CPU without AVX-512.
    #[cfg(all(test, target_arch = "x86_64"))]
    fn narrow(self) -> RgbxToYcc {
        RgbxToYcc { wide: None, ..self }
    }

    /// The leading pixels of `src` converted sixteen at a time; how many.
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    fn convert_rgbx_wide(simd: pulp::x86::V4, src: &[u8], y: &mut [u8], cb: &mut [u8], cr: &mut [u8]) -> usize {
        use pulp::bytemuck::cast;
        use std::arch::x86_64::__m512i;
        let (f, bw) = (simd.avx512f, simd.avx512bw);
        let pairs = |a: i16, b: i16| -> __m512i { cast([[a, b]; 16]) };
        const RG: [u8; 16] = [0, 0x80, 1, 0x80, 4, 0x80, 5, 0x80, 8, 0x80, 9, 0x80, 12, 0x80, 13, 0x80];
        const BG: [u8; 16] = [2, 0x80, 1, 0x80, 6, 0x80, 5, 0x80, 10, 0x80, 9, 0x80, 14, 0x80, 13, 0x80];
        // After the packs, lane `l` holds Y, Cb, Cr, Cr of pixels 4l..4l+4 as its four dwords:
        // gathered, each channel's sixteen bytes in pixel order.
        const GATHER: [i32; 16] = [0, 4, 8, 12, 1, 5, 9, 13, 2, 6, 10, 14, 3, 7, 11, 15];
        let (rg_of, bg_of, gather): (__m512i, __m512i, __m512i) = (cast([RG; 4]), cast([BG; 4]), cast(GATHER));
        let (y_rg, y_bg) = (pairs(19595, 22086), pairs(7471, 16384));
        let (cb_rg, half_first) = (pairs(-11059, -21709), pairs(16384, 0));
        let cr_bg = pairs(-5329, -27439);
        let y_round: __m512i = cast([32768i32; 16]);
        let c_round: __m512i = cast([(128i32 << 16) + 32767; 16]);
        let chunks = (src.len() / 64).min(y.len() / 16).min(cb.len() / 16).min(cr.len() / 16);
        for (((sixteen, y), cb), cr) in src.chunks_exact(64).zip(y.chunks_exact_mut(16)).zip(cb.chunks_exact_mut(16)).zip(cr.chunks_exact_mut(16)).take(chunks)
        {
            let Ok(sixteen) = <[u8; 64]>::try_from(sixteen) else { return 0 };
            let px: __m512i = cast(sixteen);
            let (rg, bg) = (bw._mm512_shuffle_epi8(px, rg_of), bw._mm512_shuffle_epi8(px, bg_of));
            let luma = f._mm512_add_epi32(bw._mm512_madd_epi16(rg, y_rg), bw._mm512_madd_epi16(bg, y_bg));
            let luma = f._mm512_srli_epi32::<16>(f._mm512_add_epi32(luma, y_round));
            let blue = f._mm512_slli_epi32::<1>(bw._mm512_madd_epi16(bg, half_first));
            let blue = f._mm512_add_epi32(bw._mm512_madd_epi16(rg, cb_rg), blue);
            let blue = f._mm512_srai_epi32::<16>(f._mm512_add_epi32(blue, c_round));
            let red = f._mm512_slli_epi32::<1>(bw._mm512_madd_epi16(rg, half_first));
            let red = f._mm512_add_epi32(bw._mm512_madd_epi16(bg, cr_bg), red);
            let red = f._mm512_srai_epi32::<16>(f._mm512_add_epi32(red, c_round));
            let packed = bw._mm512_packus_epi16(bw._mm512_packs_epi32(luma, blue), bw._mm512_packs_epi32(red, red));
            let bytes: [[u8; 16]; 4] = cast(f._mm512_permutexvar_epi32(gather, packed));
            y.copy_from_slice(&bytes[0]);
            cb.copy_from_slice(&bytes[1]);
            cr.copy_from_slice(&bytes[2]);
        }
        chunks * 16
    }

    /// The leading pixels of `src` converted, a multiple of eight; how many.
    #[cfg(not(target_arch = "x86_64"))]
    fn convert_rgbx(self, _src: &[u8], _y: &mut [u8], _cb: &mut [u8], _cr: &mut [u8]) -> usize {
        0
    }

    /// The leading pixels of `src` converted, a multiple of eight; how many.
    #[cfg(target_arch = "x86_64")]
    #[inline(always)]
    fn convert_rgbx(self, src: &[u8], y: &mut [u8], cb: &mut [u8], cr: &mut [u8]) -> usize {
        use pulp::bytemuck::cast;
        use std::arch::x86_64::__m256i;
        let done = match self.wide {
            Some(wide) => Self::convert_rgbx_wide(wide, src, y, cb, cr),
            None => 0,
        };
        let (src, y, cb, cr) = (&src[done * 4..], &mut y[done..], &mut cb[done..], &mut cr[done..]);
        let simd = self.simd;
        let (avx2, pairs) = (simd.avx2, |a: i16, b: i16| -> __m256i { cast([[a, b]; 8]) });
        // Per 128-bit half (four pixels): (R, G) and (B, G) as 16-bit pairs.
        const RG: [u8; 16] = [0, 0x80, 1, 0x80, 4, 0x80, 5, 0x80, 8, 0x80, 9, 0x80, 12, 0x80, 13, 0x80];
        const BG: [u8; 16] = [2, 0x80, 1, 0x80, 6, 0x80, 5, 0x80, 10, 0x80, 9, 0x80, 14, 0x80, 13, 0x80];
        let (rg_of, bg_of): (__m256i, __m256i) = (cast([RG, RG]), cast([BG, BG]));
        let (y_rg, y_bg) = (pairs(19595, 22086), pairs(7471, 16384));
        let (cb_rg, half_first) = (pairs(-11059, -21709), pairs(16384, 0));
        let cr_bg = pairs(-5329, -27439);
        let y_round: __m256i = cast([32768i32; 8]);
        let c_round: __m256i = cast([(128i32 << 16) + 32767; 8]);
        let chunks = (src.len() / 32).min(y.len() / 8).min(cb.len() / 8).min(cr.len() / 8);
        for (((eight, y), cb), cr) in src.chunks_exact(32).zip(y.chunks_exact_mut(8)).zip(cb.chunks_exact_mut(8)).zip(cr.chunks_exact_mut(8)).take(chunks) {
            let Ok(eight) = <[u8; 32]>::try_from(eight) else { return 0 };
            let px: __m256i = cast(eight);
            let (rg, bg) = (avx2._mm256_shuffle_epi8(px, rg_of), avx2._mm256_shuffle_epi8(px, bg_of));
            let luma = avx2._mm256_add_epi32(avx2._mm256_madd_epi16(rg, y_rg), avx2._mm256_madd_epi16(bg, y_bg));
            let luma = avx2._mm256_srli_epi32::<16>(avx2._mm256_add_epi32(luma, y_round));
            let blue = avx2._mm256_slli_epi32::<1>(avx2._mm256_madd_epi16(bg, half_first));
            let blue = avx2._mm256_add_epi32(avx2._mm256_madd_epi16(rg, cb_rg), blue);
            let blue = avx2._mm256_srai_epi32::<16>(avx2._mm256_add_epi32(blue, c_round));
            let red = avx2._mm256_slli_epi32::<1>(avx2._mm256_madd_epi16(rg, half_first));
            let red = avx2._mm256_add_epi32(avx2._mm256_madd_epi16(bg, cr_bg), red);
            let red = avx2._mm256_srai_epi32::<16>(avx2._mm256_add_epi32(red, c_round));
            // Per half: Y0-3, Cb0-3, Cr0-3, Cr0-3 as bytes.
            let packed = avx2._mm256_packus_epi16(avx2._mm256_packs_epi32(luma, blue), avx2._mm256_packs_epi32(red, red));
            let bytes: [u8; 32] = cast(packed);
            for (half, at) in [(0, 0), (4, 16)] {
                y[half..half + 4].copy_from_slice(&bytes[at..at + 4]);
                cb[half..half + 4].copy_from_slice(&bytes[at + 4..at + 8]);
                cr[half..half + 4].copy_from_slice(&bytes[at + 8..at + 12]);
            }
        }
        done + chunks * 8
    }
}

/// Two full-resolution rows averaged over 2x2: libjpeg's `h2v2_downsample`, whose rounding bias
/// alternates 1, 2 along the row so that it does not drift one way.
#[inline(always)]
fn downsample(a: &[u8], b: &[u8], out: &mut [u8]) {
    let n = out.len();
    let (a, b) = (&a[..2 * n], &b[..2 * n]);
    for i in 0..n {
        let sum = u16::from(a[2 * i]) + u16::from(a[2 * i + 1]) + u16::from(b[2 * i]) + u16::from(b[2 * i + 1]);
        out[i] = ((sum + 1 + (i as u16 & 1)) >> 2) as u8;
    }
}

/// Eight blocks' quantised coefficients, one block a lane, in zigzag order, with a mask of the
/// nonzero ones of each (bit `k`: coefficient `k`).
#[derive(Clone)]
struct Group {
    coefficients: [[i16; LANES]; 64],
    nonzero: [u64; LANES],
}

/// Bit `b` set where lane `b` of `q` is nonzero: four lanes to a 64-bit word, each lane's top
/// bit set if any of its bits is, the four top bits gathered by one multiplication (each lands
/// at bit 48 plus its lane; the cross terms fall below bit 36 or past bit 63).
#[inline(always)]
fn nonzero_lanes(q: &[i16; LANES]) -> u8 {
    let mut lanes = 0u8;
    for (half, four) in q.chunks_exact(4).enumerate() {
        let word = four.iter().enumerate().fold(0u64, |w, (i, &v)| w | u64::from(v as u16) << (16 * i));
        let tops = (((word & 0x7FFF_7FFF_7FFF_7FFF) + 0x7FFF_7FFF_7FFF_7FFF) | word) & 0x8000_8000_8000_8000;
        let gathered = ((tops >> 15).wrapping_mul((1 << 48) | (1 << 33) | (1 << 18) | (1 << 3)) >> 48) & 0xF;
        lanes |= (gathered as u8) << (4 * half);
    }
    lanes
}

/// The 8x8 bit matrix in `x` (bit `j` of byte `i`) transposed (to bit `i` of byte `j`).
#[inline(always)]
fn transpose_bits(mut x: u64) -> u64 {
    let t = (x ^ (x >> 7)) & 0x00AA_00AA_00AA_00AA;
    x ^= t ^ (t << 7);
    let t = (x ^ (x >> 14)) & 0x0000_CCCC_0000_CCCC;
    x ^= t ^ (t << 14);
    let t = (x ^ (x >> 28)) & 0x0000_0000_F0F0_F0F0;
    x ^ t ^ (t << 28)
}

/// One value of each of eight blocks.
type Lanes = [i32; LANES];

/// A row of 8x8 blocks (`samples`: eight rows `stride` apart) through libjpeg's accurate integer
/// DCT (`jpeg_fdct_islow`: the Loeffler–Ligtenberg–Moschytz flow graph in 13-bit fixed point,
/// two extra bits between the passes), quantised as libjpeg rounds, into `blocks` in zigzag
/// order. Eight blocks go at once, one a lane, so every step of the flow graph is one vector
/// operation and no block is transposed.
#[inline(always)]
fn transform_row(samples: &[u8], stride: usize, table: &QuantTable, groups: &mut [Group]) {
    for (index, out) in groups.iter_mut().enumerate() {
        if let Some(levels) = flat_blocks(samples, stride, index) {
            // Eight flat blocks: the transform of a constant block is exactly its DC, 64 times
            // the centred level (every other output of the flow graph is a sum of differences
            // of equal samples, rounded from 0), so the quantised DC is all there is to it.
            // Screenshots are mostly flat panels.
            let dc: Lanes = std::array::from_fn(|b| 64 * (i32::from(levels[b]) - 128));
            out.coefficients = [[0; LANES]; 64];
            out.coefficients[0] = quantise(&dc, table.half[0] as u32, table.multiplier[0], table.shift[0]);
            out.nonzero = std::array::from_fn(|b| u64::from(out.coefficients[0][b] != 0));
            continue;
        }
        let mut g = [[0i32; LANES]; 64];
        for r in 0..8 {
            let row = &samples[r * stride + index * LANES * 8..][..LANES * 8];
            // A block's eight samples of the row as one word: the lanes are eight words apart.
            let words: [u64; LANES] = std::array::from_fn(|b| u64::from_le_bytes(row[b * 8..b * 8 + 8].try_into().unwrap_or_default()));
            for c in 0..8 {
                for b in 0..LANES {
                    g[r * 8 + c][b] = ((words[b] >> (8 * c)) & 0xFF) as i32 - 128;
                }
            }
        }
        for r in 0..8 {
            dct_pass::<true>(&mut g, r * 8, 1);
        }
        for u in 0..8 {
            dct_pass::<false>(&mut g, u, 8);
        }
        // Quantised in zigzag order (whole vectors move, no block is reordered), then each
        // lane's nonzero positions gathered as bits.
        for (q, &i) in out.coefficients.iter_mut().zip(ZIGZAG.iter()) {
            *q = quantise(&g[i], table.half[i] as u32, table.multiplier[i], table.shift[i]);
        }
        let mut nonzero = [0u64; LANES];
        for (chunk, eight) in out.coefficients.chunks_exact(8).enumerate() {
            // Bit `b` of byte `k`: lane `b`'s coefficient `8 * chunk + k` is nonzero; transposed,
            // byte `b` is lane `b`'s eight.
            let mut bytes = [0u8; 8];
            for (byte, q) in bytes.iter_mut().zip(eight) {
                *byte = nonzero_lanes(q);
            }
            let by_lane = transpose_bits(u64::from_le_bytes(bytes));
            for (b, mask) in nonzero.iter_mut().enumerate() {
                *mask |= ((by_lane >> (8 * b)) & 0xFF) << (8 * chunk);
            }
        }
        out.nonzero = nonzero;
    }
}

/// The level of each of group `index`'s eight blocks if every one of them is flat (its 64
/// samples equal), else `None`.
#[inline(always)]
fn flat_blocks(samples: &[u8], stride: usize, index: usize) -> Option<[u8; LANES]> {
    let word = |r: usize, b: usize| {
        let at = r * stride + (index * LANES + b) * 8;
        samples.get(at..at + 8).and_then(|eight| <[u8; 8]>::try_from(eight).ok()).map(u64::from_le_bytes)
    };
    let mut levels = [0u8; LANES];
    for (b, level) in levels.iter_mut().enumerate() {
        let first = word(0, b)?;
        *level = first as u8;
        if first != u64::from(*level) * 0x0101_0101_0101_0101 || (1..8).any(|r| word(r, b) != Some(first)) {
            return None;
        }
    }
    Some(levels)
}

/// `x / d` rounded half away from zero, as libjpeg quantises, for `d` given as its half, a
/// multiplier and a shift ([`QuantTable`]): the DCT's outputs stay under 2^14, so `|x| + d/2`
/// stays under 2^15, where the multiplier is exact.
#[inline(always)]
fn quantise(x: &Lanes, half: u32, multiplier: u32, shift: u32) -> [i16; LANES] {
    let (half, multiplier, shift) = (half as i32, multiplier as i32, shift as i32);
    let sign: Lanes = std::array::from_fn(|b| x[b] >> 31);
    let magnitude: Lanes = std::array::from_fn(|b| (((x[b] ^ sign[b]) - sign[b] + half) * multiplier) >> shift);
    std::array::from_fn(|b| ((magnitude[b] ^ sign[b]) - sign[b]) as i16)
}

const CONST_BITS: i32 = 13;
const PASS1_BITS: i32 = 2;
const FIX_0_298631336: i32 = 2446;
const FIX_0_390180644: i32 = 3196;
const FIX_0_541196100: i32 = 4433;
const FIX_0_765366865: i32 = 6270;
const FIX_0_899976223: i32 = 7373;
const FIX_1_175875602: i32 = 9633;
const FIX_1_501321110: i32 = 12299;
const FIX_1_847759065: i32 = 15137;
const FIX_1_961570560: i32 = 16069;
const FIX_2_053119869: i32 = 16819;
const FIX_2_562915447: i32 = 20995;
const FIX_3_072711026: i32 = 25172;

/// `x` divided by 2^`n`, rounded (libjpeg's `DESCALE`).
#[inline(always)]
fn descale(x: i32, n: i32) -> i32 {
    (x + (1 << (n - 1))) >> n
}

/// One pass of the DCT over the eight vectors `g[first + k * step]`, in place; the first pass
/// keeps `PASS1_BITS` extra bits, the second takes them out.
#[inline(always)]
fn dct_pass<const FIRST: bool>(g: &mut [Lanes; 64], first: usize, step: usize) {
    let at = |k: usize| first + k * step;
    let (even_shift, odd_shift) = if FIRST { (0, CONST_BITS - PASS1_BITS) } else { (PASS1_BITS, CONST_BITS + PASS1_BITS) };
    let d: [Lanes; 8] = std::array::from_fn(|k| g[at(k)]);
    let mut out = [[0i32; LANES]; 8];
    for l in 0..LANES {
        let tmp0 = d[0][l] + d[7][l];
        let tmp7 = d[0][l] - d[7][l];
        let tmp1 = d[1][l] + d[6][l];
        let tmp6 = d[1][l] - d[6][l];
        let tmp2 = d[2][l] + d[5][l];
        let tmp5 = d[2][l] - d[5][l];
        let tmp3 = d[3][l] + d[4][l];
        let tmp4 = d[3][l] - d[4][l];

        let tmp10 = tmp0 + tmp3;
        let tmp13 = tmp0 - tmp3;
        let tmp11 = tmp1 + tmp2;
        let tmp12 = tmp1 - tmp2;
        if FIRST {
            out[0][l] = (tmp10 + tmp11) << PASS1_BITS;
            out[4][l] = (tmp10 - tmp11) << PASS1_BITS;
        } else {
            out[0][l] = descale(tmp10 + tmp11, even_shift);
            out[4][l] = descale(tmp10 - tmp11, even_shift);
        }
        let z1 = (tmp12 + tmp13) * FIX_0_541196100;
        out[2][l] = descale(z1 + tmp13 * FIX_0_765366865, odd_shift);
        out[6][l] = descale(z1 - tmp12 * FIX_1_847759065, odd_shift);

        let z1 = tmp4 + tmp7;
        let z2 = tmp5 + tmp6;
        let z3 = tmp4 + tmp6;
        let z4 = tmp5 + tmp7;
        let z5 = (z3 + z4) * FIX_1_175875602;
        let tmp4 = tmp4 * FIX_0_298631336;
        let tmp5 = tmp5 * FIX_2_053119869;
        let tmp6 = tmp6 * FIX_3_072711026;
        let tmp7 = tmp7 * FIX_1_501321110;
        let z1 = -z1 * FIX_0_899976223;
        let z2 = -z2 * FIX_2_562915447;
        let z3 = -z3 * FIX_1_961570560 + z5;
        let z4 = -z4 * FIX_0_390180644 + z5;
        out[7][l] = descale(tmp4 + z1 + z3, odd_shift);
        out[5][l] = descale(tmp5 + z2 + z4, odd_shift);
        out[3][l] = descale(tmp6 + z2 + z3, odd_shift);
        out[1][l] = descale(tmp7 + z1 + z4, odd_shift);
    }
    for (k, v) in out.into_iter().enumerate() {
        g[at(k)] = v;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_quality_formula_is_libjpegs_and_clamps_for_baseline() {
        assert_eq!(QuantTable::new(&LUMA_QUANT, 50).values, LUMA_QUANT);
        let q95 = QuantTable::new(&LUMA_QUANT, 95).values;
        assert_eq!(&q95[..8], &[2, 1, 1, 2, 2, 4, 5, 6]);
        assert!(QuantTable::new(&LUMA_QUANT, 1).values.iter().all(|&v| v == 255), "5000 % scale, clamped to 255");
        assert!(QuantTable::new(&LUMA_QUANT, 100).values.iter().all(|&v| v == 1));
        assert_eq!(QuantTable::new(&LUMA_QUANT, 0).values, QuantTable::new(&LUMA_QUANT, 1).values);
    }

    #[test]
    fn quantising_by_multiplication_is_exact_division() {
        for quality in 1..=100 {
            for table in [QuantTable::new(&LUMA_QUANT, quality), QuantTable::new(&CHROMA_QUANT, quality)] {
                for i in 0..64 {
                    let d = u32::from(table.values[i]) * 8;
                    assert!(u64::from(table.multiplier[i]) * ((1 << 15) - 1) < 1 << 32, "fits: {d}");
                    for n in (0..1u32 << 15).step_by(if cfg!(debug_assertions) { 61 } else { 1 }) {
                        assert_eq!((n * table.multiplier[i]) >> table.shift[i], n / d, "{n} by {d}");
                    }
                }
            }
        }
    }

    #[test]
    fn the_huffman_codes_are_the_canonical_ones() {
        let dc = HuffmanCodes::new(&DC_LUMA_COUNTS, &DC_SYMBOLS);
        assert_eq!(dc.get(0), (0b00, 2));
        assert_eq!(dc.get(1), (0b010, 3));
        assert_eq!(dc.get(5), (0b110, 3));
        assert_eq!(dc.get(6), (0b1110, 4));
        assert_eq!(dc.get(11), (0b1_1111_1110, 9));
        let ac = HuffmanCodes::new(&AC_LUMA_COUNTS, &AC_LUMA_SYMBOLS);
        assert_eq!(ac.get(0x00), (0b1010, 4), "EOB");
        assert_eq!(ac.get(0xF0), (0b111_1111_1001, 11), "ZRL");
        assert_eq!(ac.get(0x01), (0b00, 2));
        assert_eq!(AC_LUMA_COUNTS.iter().map(|&c| usize::from(c)).sum::<usize>(), AC_LUMA_SYMBOLS.len());
        assert_eq!(AC_CHROMA_COUNTS.iter().map(|&c| usize::from(c)).sum::<usize>(), AC_CHROMA_SYMBOLS.len());
    }

    #[test]
    fn ff_bytes_are_stuffed_and_the_last_byte_padded_with_ones() {
        let mut coder = EntropyCoder::new(Vec::new());
        coder.put(0xFF, 8);
        coder.put(0x12, 8);
        coder.put(0xFF_FF, 16);
        coder.put(0b101, 3);
        assert_eq!(coder.finish(), [0xFF, 0x00, 0x12, 0xFF, 0x00, 0xFF, 0x00, 0b1011_1111]);
    }

    #[test]
    fn bad_sizes_and_buffers_are_refused() {
        assert!(encode(&[], Size::new(0, 4), 3, 95).unwrap_err().0.contains("1–65535"));
        assert!(encode(&[0; 11], Size::new(2, 2), 3, 95).unwrap_err().0.contains("12 expected"));
        assert!(encode(&[0; 8], Size::new(2, 2), 2, 95).unwrap_err().0.contains("only RGB"));
    }

    #[test]
    fn a_flat_block_is_its_dc_alone() {
        let samples = [200u8; 8 * 64];
        let mut groups = vec![Group { coefficients: [[7; LANES]; 64], nonzero: [7; LANES] }];
        transform_row(&samples, 64, &QuantTable::new(&LUMA_QUANT, 50), &mut groups);
        // The DC of a flat block is 64 * (200 - 128) = 4608 in the DCT's scale, over 16 * 8.
        for lane in 0..LANES {
            assert_eq!(groups[0].coefficients[0][lane], ((4608 + 64) / 128) as i16);
            assert!(groups[0].coefficients[1..].iter().all(|c| c[lane] == 0));
            assert_eq!(groups[0].nonzero[lane], 1);
        }
    }

    #[test]
    fn the_code_without_wide_vectors_writes_the_same_bytes() {
        // Where pulp finds no AVX2 the same loops run compiled for the baseline: same bytes.
        let (w, h) = (203usize, 77usize);
        let px: Vec<u8> = (0..w * h * 3).map(|i| ((i * 7919) ^ (i >> 5) ^ (i / w * 31)) as u8).collect();
        let size = Size::new(w as u32, h as u32);
        let rgbx: Vec<u8> = px.chunks_exact(3).flat_map(|p| [p[0], p[1], p[2], 0]).collect();
        for quality in [1, 50, 95, 100] {
            let wide = encode_on(pulp::Arch::new(), &px, size, 3, quality).unwrap();
            let plain = encode_on(pulp::Arch::Scalar, &px, size, 3, quality).unwrap();
            assert_eq!(wide, plain, "quality {quality}");
            assert_eq!(encode_on(pulp::Arch::new(), &rgbx, size, 4, quality).unwrap(), plain, "quality {quality}, RGBX");
        }
    }

    #[test]
    fn the_shuffled_colour_conversion_is_the_plain_one_for_every_colour_pair() {
        let Some(to_ycc) = RgbxToYcc::new() else {
            eprintln!("no AVX2 here: only the plain conversion runs");
            return;
        };
        // Every (R, G) with B at its extremes and its middle, and every (G, B) with R so; a row
        // of 158 pixels (two each turn) so the sixteen-pixel steps leave eight to the AVX2 step
        // and six to the plain loop.
        for fixed in [0u8, 1, 127, 128, 254, 255] {
            for first in 0..=255u8 {
                let row: Vec<u8> = (0..79u32)
                    .flat_map(|i| {
                        let second = (i * 255 / 78) as u8;
                        [[first, second, fixed, 9], [fixed, first, second, 9]]
                    })
                    .flatten()
                    .collect();
                let n = row.len() / 4;
                let mut plain = [vec![0u8; n + 3], vec![0u8; n + 3], vec![0u8; n + 3]];
                let mut wide = plain.clone();
                let [y, cb, cr] = &mut plain;
                convert_row::<4>(&row, y, cb, cr, None);
                let [y, cb, cr] = &mut wide;
                convert_row::<4>(&row, y, cb, cr, Some(to_ycc));
                assert_eq!(wide, plain, "first {first}, fixed {fixed}");
                let mut narrow = plain.clone().map(|mut c| {
                    c.fill(0);
                    c
                });
                let [y, cb, cr] = &mut narrow;
                convert_row::<4>(&row, y, cb, cr, Some(to_ycc.narrow()));
                assert_eq!(narrow, plain, "first {first}, fixed {fixed}, AVX2 steps only");
            }
        }
    }

    #[test]
    fn nonzero_lanes_are_found_in_every_pattern() {
        for pattern in 0..=255u8 {
            for value in [1i16, -1, 0x4000, -0x8000, 0x7FFF, 0x0100, 0x8000u16 as i16] {
                let q: [i16; LANES] = std::array::from_fn(|b| if pattern >> b & 1 == 1 { value } else { 0 });
                assert_eq!(nonzero_lanes(&q), pattern, "{pattern:08b} of {value}");
            }
        }
    }

    #[test]
    fn bit_matrices_transpose() {
        let x = 0x0123_4567_89AB_CDEFu64;
        let t = transpose_bits(x);
        for i in 0..8 {
            for j in 0..8 {
                assert_eq!((x >> (8 * i + j)) & 1, (t >> (8 * j + i)) & 1, "({i}, {j})");
            }
        }
        assert_eq!(transpose_bits(t), x);
    }

    #[test]
    fn the_extreme_blocks_stay_in_the_exact_range_and_their_masks_match() {
        // Checkerboards and stripes of 0 and 255 give the largest coefficients a block can have.
        let patterns: [fn(usize, usize) -> bool; 8] = [
            |r, c| (r + c) % 2 == 0,
            |_, c| c % 2 == 0,
            |r, _| r % 2 == 0,
            |r, c| (r / 2 + c / 2) % 2 == 0,
            |_, c| c < 4,
            |r, _| r < 4,
            |r, c| r < 4 && c < 4,
            |_, _| true,
        ];
        let mut samples = [0u8; 8 * 64];
        for (b, pattern) in patterns.iter().enumerate() {
            for r in 0..8 {
                for c in 0..8 {
                    samples[r * 64 + b * 8 + c] = if pattern(r, c) { 255 } else { 0 };
                }
            }
        }
        let table = QuantTable::new(&LUMA_QUANT, 100);
        let mut groups = vec![Group { coefficients: [[0; LANES]; 64], nonzero: [0; LANES] }];
        transform_row(&samples, 64, &table, &mut groups);
        let group = &groups[0];
        for lane in 0..LANES {
            let mask: u64 = (0..64).map(|k| u64::from(group.coefficients[k][lane] != 0) << k).sum();
            assert_eq!(group.nonzero[lane], mask, "lane {lane}");
            // At quality 100 every quantiser is 1: the coefficients are the DCT's over 8.
            assert!(group.coefficients.iter().all(|c| i32::from(c[lane]).abs() * 8 + 4 < 1 << 14), "lane {lane}");
        }
        assert_eq!(group.coefficients[0][7], 127 * 64 / 8, "a white block's DC: 127 * 64 over 8");
    }
}
