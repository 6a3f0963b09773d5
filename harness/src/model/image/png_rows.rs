//! A non-interlaced 8-bit PNG's rows, one at a time, as their raw samples (palette indices for a
//! palette image): chunks read here, the zlib stream inflated by `fdeflate` (the inflater the
//! `png` crate itself uses), the filters undone here.
//!
//! Why not the `png` crate's `read_row`: on screenshots its row-by-row unfiltering is most of a
//! decode (the serial Paeth and Sub loops over rows that are long runs of one value), and a
//! perceptual hash reads every row of thousands of them. Here, eight filtered zeros over an
//! unchanging row above are their left neighbour eight times (what Paeth and Sub predict there),
//! written at once; the rest is the specification's arithmetic. Rows are inflated into a window
//! that stays in cache, not into a whole-image buffer. Layouts this does not take (interlaced,
//! other bit depths) are `None`, for a general decoder.
//!
//! Used by the synthesis pHash, whose inputs are palette screenshots (one byte a pixel:
//! 0.63–0.75 against the `png` crate's 0.94–1.09 ms a screen on the shipped ones). Not by [`super::decode_rgbx`]:
//! on 1920x1080 RGB frames the `png` crate's SIMD unfiltering of three-byte pixels is faster
//! (3.1 against 4.0 ms, one command).

use super::ImageError;

/// The fixed PNG signature.
const SIGNATURE: &[u8; 8] = b"\x89PNG\r\n\x1a\n";
/// Deflate's back-reference window: what the inflater must still see behind its output.
const WINDOW: usize = 32 * 1024;
/// The inflater's output buffer, the window included: a few screen rows past it.
const BUFFER: usize = 256 * 1024;
/// The longest side taken, in pixels.
const MAX_SIDE: usize = 65_535;

/// What a PNG's header says about its samples.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Samples {
    /// One grey sample a pixel.
    Grey,
    /// Grey and alpha.
    GreyAlpha,
    /// Red, green, blue.
    Rgb,
    /// Red, green, blue, alpha.
    Rgba,
    /// One palette index a pixel.
    Indexed,
}

impl Samples {
    /// Bytes a pixel.
    pub fn bytes(self) -> usize {
        match self {
            Samples::Grey | Samples::Indexed => 1,
            Samples::GreyAlpha => 2,
            Samples::Rgb => 3,
            Samples::Rgba => 4,
        }
    }
}

/// An opened PNG: its header, its palette, its compressed pixels.
#[derive(Debug)]
pub struct PngRows<'a> {
    /// Pixels a row.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// How a pixel is stored.
    pub samples: Samples,
    /// RGB triples of a palette image (`PLTE`), empty otherwise.
    pub palette: Vec<[u8; 3]>,
    /// The concatenated `IDAT` data.
    zlib: std::borrow::Cow<'a, [u8]>,
}

fn be32(b: &[u8]) -> u32 {
    u32::from_be_bytes([b[0], b[1], b[2], b[3]])
}

impl<'a> PngRows<'a> {
    /// Read `bytes`' chunks (checking their CRCs). `Ok(None)`: not a PNG, or a layout this reader
    /// does not take.
    pub fn open(bytes: &'a [u8]) -> Result<Option<PngRows<'a>>, ImageError> {
        if !bytes.starts_with(SIGNATURE) {
            return Ok(None);
        }
        let mut at = SIGNATURE.len();
        let mut header: Option<(usize, usize, Samples)> = None;
        let mut palette = Vec::new();
        let mut idat: Vec<&'a [u8]> = Vec::new();
        loop {
            let Some(head) = bytes.get(at..at + 8) else {
                return Err(ImageError(format!("the PNG ends inside a chunk header at byte {at}")));
            };
            let len = be32(head) as usize;
            let kind: [u8; 4] = [head[4], head[5], head[6], head[7]];
            let name = String::from_utf8_lossy(&kind).into_owned();
            let Some(data) = bytes.get(at + 8..at + 8 + len) else {
                return Err(ImageError(format!("the PNG's {name} chunk at byte {at} runs past the end of the file")));
            };
            let Some(crc) = bytes.get(at + 8 + len..at + 12 + len) else {
                return Err(ImageError(format!("the PNG's {name} chunk at byte {at} has no CRC")));
            };
            let mut hasher = crc32fast::Hasher::new();
            hasher.update(&kind);
            hasher.update(data);
            if hasher.finalize() != be32(crc) {
                return Err(ImageError(format!("the PNG's {name} chunk at byte {at} fails its CRC")));
            }
            match &kind {
                b"IHDR" => {
                    if data.len() != 13 {
                        return Err(ImageError(format!("the PNG's IHDR is {} bytes, not 13", data.len())));
                    }
                    let (width, height) = (be32(&data[0..4]) as usize, be32(&data[4..8]) as usize);
                    let (depth, color, interlace) = (data[8], data[9], data[12]);
                    if width == 0 || height == 0 {
                        return Err(ImageError(format!("the PNG is {width}x{height}")));
                    }
                    let samples = match color {
                        0 => Samples::Grey,
                        2 => Samples::Rgb,
                        3 => Samples::Indexed,
                        4 => Samples::GreyAlpha,
                        6 => Samples::Rgba,
                        other => return Err(ImageError(format!("the PNG's colour type {other} is not one PNG defines"))),
                    };
                    // Sides past any screen's are left to a general decoder and its limits.
                    if depth != 8 || interlace != 0 || width > MAX_SIDE || height > MAX_SIDE {
                        return Ok(None);
                    }
                    header = Some((width, height, samples));
                }
                b"PLTE" => palette = data.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
                b"IDAT" => idat.push(data),
                b"IEND" => break,
                _ => {}
            }
            at += 12 + len;
        }
        let Some((width, height, samples)) = header else {
            return Err(ImageError("the PNG has no IHDR chunk".into()));
        };
        if samples == Samples::Indexed && palette.is_empty() {
            return Err(ImageError("a palette PNG without a palette".into()));
        }
        let zlib = match idat.as_slice() {
            [] => return Err(ImageError("the PNG has no IDAT chunk".into())),
            [one] => std::borrow::Cow::Borrowed(*one),
            many => std::borrow::Cow::Owned(many.concat()),
        };
        Ok(Some(PngRows { width, height, samples, palette, zlib }))
    }

    /// Bytes a row, without its filter byte.
    pub fn row_bytes(&self) -> usize {
        self.width * self.samples.bytes()
    }

    /// Call `each` with every row's samples, top to bottom.
    pub fn for_each_row(&self, mut each: impl FnMut(&[u8])) -> Result<(), ImageError> {
        let line = self.row_bytes();
        let stride = line + 1;
        let bpp = self.samples.bytes();
        // Written before it is read (the inflater reads back only what it wrote).
        let mut out = super::scratch::take(BUFFER.max(WINDOW + 2 * stride));
        let mut inflater = fdeflate::Decompressor::new();
        // As the `png` crate: the CRCs vouch for the data; Adler-32 would check it twice.
        inflater.ignore_adler32();
        let (mut filled, mut row_at, mut consumed) = (0usize, 0usize, 0usize);
        let mut current = vec![0u8; line];
        let mut above = vec![0u8; line];
        let mut rows = 0;
        while rows < self.height {
            if filled == out.len() {
                let keep_from = row_at.min(filled - WINDOW);
                out.copy_within(keep_from..filled, 0);
                filled -= keep_from;
                row_at -= keep_from;
            }
            let (used, written) =
                inflater.read(&self.zlib[consumed..], &mut out, filled, true).map_err(|e| ImageError(format!("the PNG's pixels do not inflate: {e:?}")))?;
            consumed += used;
            filled += written;
            while row_at + stride <= filled && rows < self.height {
                current.copy_from_slice(&out[row_at + 1..row_at + stride]);
                unfilter(out[row_at], &mut current, (rows > 0).then_some(above.as_slice()), bpp).map_err(|e| ImageError(format!("row {rows}: {e}")))?;
                each(&current);
                std::mem::swap(&mut current, &mut above);
                row_at += stride;
                rows += 1;
            }
            if used == 0 && written == 0 && rows < self.height {
                return Err(ImageError(format!("the PNG ended after {rows} of its {} rows", self.height)));
            }
        }
        super::scratch::give(out);
        Ok(())
    }
}

/// The eight bytes at `i` as one word.
fn word(s: &[u8], i: usize) -> u64 {
    let mut b = [0u8; 8];
    b.copy_from_slice(&s[i..i + 8]);
    u64::from_ne_bytes(b)
}

/// Undo filter `kind` on `row` given the row `above` (`None` for the first row: zeros).
fn unfilter(kind: u8, row: &mut [u8], above: Option<&[u8]>, bpp: usize) -> Result<(), String> {
    match (kind, above) {
        (0, _) | (2, None) => {}
        (2, Some(up)) => row.iter_mut().zip(up).for_each(|(x, &b)| *x = x.wrapping_add(b)),
        (3, None) => {
            for i in bpp..row.len() {
                row[i] = row[i].wrapping_add(row[i - bpp] >> 1);
            }
        }
        (3, Some(up)) => {
            for i in 0..bpp.min(row.len()) {
                row[i] = row[i].wrapping_add(up[i] >> 1);
            }
            for i in bpp..row.len() {
                row[i] = row[i].wrapping_add(((u16::from(row[i - bpp]) + u16::from(up[i])) >> 1) as u8);
            }
        }
        // Sub, and Paeth (over a first row of zeros, Paeth predicts the left neighbour: Sub).
        (1 | 4, up) => {
            let up = if kind == 1 { None } else { up };
            match bpp {
                1 => predict_left::<1>(row, up),
                2 => predict_left::<2>(row, up),
                3 => predict_left::<3>(row, up),
                4 => predict_left::<4>(row, up),
                other => return Err(format!("{other} bytes a pixel at 8 bits a sample")),
            }
        }
        (other, _) => return Err(format!("filter type {other} is not one PNG defines")),
    }
    Ok(())
}

/// Sub (`above` `None`) or Paeth: each byte plus its prediction from the byte `BPP` to its left
/// (`a`), above (`b`) and above-left (`c`). Where the row above does not change (`b == c`),
/// Paeth predicts `a`, as Sub does; eight zeros there repeat the pixel to their left.
fn predict_left<const BPP: usize>(row: &mut [u8], above: Option<&[u8]>) {
    let len = row.len();
    // The first pixel has no left neighbour: its prediction is the byte above (Paeth), or none.
    if let Some(up) = above {
        for i in 0..BPP.min(len) {
            row[i] = row[i].wrapping_add(up[i]);
        }
    }
    let mut i = BPP;
    while i < len {
        let flat = |i: usize, row: &[u8]| i + 8 <= len && word(row, i) == 0 && above.is_none_or(|up| word(up, i) == word(up, i - BPP));
        if flat(i, row) {
            let start = i;
            while flat(i, row) {
                i += 8;
            }
            if BPP == 1 {
                let a = row[start - 1];
                row[start..i].fill(a);
            } else {
                // Built from the final pixel before them, not byte after byte from its own output.
                let mut repeated = [0u8; 8];
                for chunk in (start..i).step_by(8) {
                    for (j, byte) in repeated.iter_mut().enumerate() {
                        *byte = row[start - BPP + (chunk - start + j) % BPP];
                    }
                    row[chunk..chunk + 8].copy_from_slice(&repeated);
                }
            }
            continue;
        }
        let a = row[i - BPP];
        let prediction = match above {
            None => a,
            Some(up) => paeth(a, up[i], up[i - BPP]),
        };
        row[i] = row[i].wrapping_add(prediction);
        i += 1;
    }
}

/// The PNG specification's Paeth predictor.
fn paeth(a: u8, b: u8, c: u8) -> u8 {
    if b == c {
        return a;
    }
    let (ia, ib, ic) = (i16::from(a), i16::from(b), i16::from(c));
    let p = ia + ib - ic;
    let (pa, pb, pc) = ((p - ia).abs(), (p - ib).abs(), (p - ic).abs());
    if pa <= pb && pa <= pc {
        a
    } else if pb <= pc {
        b
    } else {
        c
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A screen-like image: flat runs, edges, a noisy band, so that every filter the encoder
    /// tries has zeros and non-zeros to undo.
    fn pixels(w: usize, h: usize, bpp: usize, seed: u32) -> Vec<u8> {
        let mut s = seed.wrapping_mul(2_654_435_761).max(1);
        let mut out = Vec::with_capacity(w * h * bpp);
        for y in 0..h {
            for x in 0..w {
                for c in 0..bpp {
                    s ^= s << 13;
                    s ^= s >> 17;
                    s ^= s << 5;
                    let v = if y % 9 < 2 {
                        (s >> 24) as u8
                    } else if x > w / 3 && x < 2 * w / 3 {
                        (200 + c * 7) as u8
                    } else {
                        ((x / 5 + y / 3 + c * 40) % 256) as u8
                    };
                    out.push(v);
                }
            }
        }
        out
    }

    fn encode(w: usize, h: usize, color: png::ColorType, filter: png::Filter, px: &[u8], palette: Option<Vec<u8>>) -> Vec<u8> {
        let mut out = Vec::new();
        let mut e = png::Encoder::new(&mut out, w as u32, h as u32);
        e.set_color(color);
        e.set_depth(png::BitDepth::Eight);
        e.set_filter(filter);
        if let Some(p) = palette {
            e.set_palette(p);
        }
        let mut writer = e.write_header().unwrap();
        writer.write_image_data(px).unwrap();
        writer.finish().unwrap();
        out
    }

    /// `bytes` with IHDR's field at `offset` (from the chunk's data) set to `value`, its CRC kept
    /// right.
    fn with_ihdr_field(bytes: &[u8], offset: usize, value: u32) -> Vec<u8> {
        let mut out = bytes.to_vec();
        out[16 + offset..20 + offset].copy_from_slice(&value.to_be_bytes());
        let mut hasher = crc32fast::Hasher::new();
        hasher.update(&out[12..29]);
        out[29..33].copy_from_slice(&hasher.finalize().to_be_bytes());
        out
    }

    fn rows_of(bytes: &[u8]) -> Vec<Vec<u8>> {
        let reader = PngRows::open(bytes).unwrap().unwrap();
        let mut rows = Vec::new();
        reader.for_each_row(|r| rows.push(r.to_vec())).unwrap();
        rows
    }

    #[test]
    fn every_filter_and_layout_gives_the_encoders_rows() {
        use png::ColorType::*;
        let palette: Vec<u8> = (0..=255u8).flat_map(|i| [i, 255 - i, i / 2]).collect();
        // Widths around the eight-byte step and one past the window's worth of rows.
        for (w, h) in [(1, 1), (7, 3), (9, 5), (61, 40), (300, 140)] {
            for (color, bpp) in [(Grayscale, 1), (GrayscaleAlpha, 2), (Rgb, 3), (Rgba, 4), (Indexed, 1)] {
                for filter in [png::Filter::NoFilter, png::Filter::Sub, png::Filter::Up, png::Filter::Avg, png::Filter::Paeth, png::Filter::Adaptive] {
                    let px = pixels(w, h, bpp, (w * h) as u32);
                    let bytes = encode(w, h, color, filter, &px, (color == Indexed).then(|| palette.clone()));
                    let rows = rows_of(&bytes);
                    let want: Vec<Vec<u8>> = px.chunks_exact(w * bpp).map(<[u8]>::to_vec).collect();
                    assert_eq!(rows, want, "{w}x{h} {color:?} {filter:?}");
                }
            }
        }
    }

    #[test]
    fn tall_and_wide_images_stream_through_the_window() {
        // 2 000 rows of 1 200 RGB pixels: 7 MB of rows through a 256 kB buffer, compacted often;
        // then rows wider than deflate's window (36 kB), whose unread part must survive compaction.
        for (w, h, color, bpp) in [(1200, 2000, png::ColorType::Rgb, 3), (9000, 120, png::ColorType::Rgba, 4)] {
            let px = pixels(w, h, bpp, 7);
            let bytes = encode(w, h, color, png::Filter::Adaptive, &px, None);
            let rows = rows_of(&bytes);
            assert_eq!(rows.len(), h);
            assert!(rows.iter().zip(px.chunks_exact(w * bpp)).all(|(a, b)| a == b), "{w}x{h}");
        }
    }

    #[test]
    fn bad_files_are_errors_that_say_where() {
        let px = pixels(20, 10, 3, 1);
        let good = encode(20, 10, png::ColorType::Rgb, png::Filter::Paeth, &px, None);
        // A flipped byte inside IDAT's data fails that chunk's CRC.
        let idat = good.windows(4).position(|w| w == b"IDAT").unwrap();
        let mut flipped = good.clone();
        flipped[idat + 6] ^= 0x40;
        let e = PngRows::open(&flipped).unwrap_err().0;
        assert!(e.contains("IDAT") && e.contains("CRC"), "{e}");
        // Cut inside IDAT.
        let e = PngRows::open(&good[..idat + 10]).unwrap_err().0;
        assert!(e.contains("IDAT") && e.contains("past the end"), "{e}");
        // Not a PNG, and layouts left to a general decoder.
        assert!(PngRows::open(b"GIF89a....").unwrap().is_none());
        let mut sixteen = Vec::new();
        {
            let mut e = png::Encoder::new(&mut sixteen, 2, 2);
            e.set_color(png::ColorType::Grayscale);
            e.set_depth(png::BitDepth::Sixteen);
            e.write_header().unwrap().write_image_data(&[0u8; 8]).unwrap();
        }
        assert!(PngRows::open(&sixteen).unwrap().is_none());
        // A header claiming a side past any screen's (CRC kept right) is left to a general decoder.
        assert!(PngRows::open(&with_ihdr_field(&good, 0, 1_000_000)).unwrap().is_none());
    }

    #[test]
    fn a_stream_that_stops_early_says_how_many_rows_it_gave() {
        // A valid zlib stream of fewer rows than the header promises, under a correct CRC.
        let (w, h) = (16, 8);
        let px = pixels(w, h, 1, 3);
        let short = encode(w, h / 2, png::ColorType::Grayscale, png::Filter::Sub, &px[..w * h / 2], None);
        let bytes = with_ihdr_field(&short, 4, h as u32);
        let reader = PngRows::open(&bytes).unwrap().unwrap();
        let e = reader.for_each_row(|_| {}).unwrap_err().0;
        assert!(e.contains("after 4 of its 8 rows"), "{e}");
    }
}
