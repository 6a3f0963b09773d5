//! Perceptual hashes of screenshots and the nearest-neighbour index IESR retrieves from.
//!
//! [`phash`] is `imagehash.phash` (hash_size 8, highfreq_factor 4): Pillow's `L` conversion
//! (ITU-R 601-2 luma in Pillow's fixed point, alpha ignored), a Lanczos resize to 32x32 (Pillow's scheme, the
//! resampler screenshots already use), a 2-D DCT-II, the 8x8 lowest frequencies compared with
//! their median; bit 63 is the first coefficient, as `str(imagehash)` prints it. Goldens made by
//! `imagehash` itself are checked in `trainer/tests/phash_parity.rs`.
//!
//! [`HashIndex`] answers "every hash within Hamming distance r" exactly by multi-index hashing:
//! split the 64 bits into r + 1 chunks; two hashes within r bits agree exactly on at least one
//! chunk (pigeonhole), so only hashes sharing a chunk value are compared.

use harness::model::image::{decode_rgbx, resize_gray, ImageError};
use harness::Size;

/// A screenshot reduced to what synthesis measures on it: its perceptual hash and its luma.
#[derive(Debug, Clone)]
pub struct Measured {
    /// `imagehash.phash`.
    pub hash: u64,
    /// Full-resolution luma (Pillow's `L`), for change measurements between consecutive screens.
    pub luma: Vec<u8>,
    /// Its size.
    pub size: Size,
}

/// Pillow's RGB → L: `(R*19595 + G*38470 + B*7471 + 0x8000) >> 16`.
fn l24(r: u8, g: u8, b: u8) -> u8 {
    ((u32::from(r) * 19595 + u32::from(g) * 38470 + u32::from(b) * 7471 + 0x8000) >> 16) as u8
}

/// Decode straight to Pillow's `L`: 8-bit palettes through a 256-entry table, RGB(A) by `l24`,
/// grey as is; alpha is ignored, as Pillow's conversion ignores it. Other layouts (and other
/// formats) go through the RGB decoder.
pub fn decode_luma(bytes: &[u8]) -> Result<(Vec<u8>, Size), ImageError> {
    if bytes.starts_with(b"\x89PNG") {
        let mut d = png::Decoder::new(std::io::Cursor::new(bytes));
        d.set_transformations(png::Transformations::STRIP_16);
        let mut reader = d.read_info().map_err(|e| ImageError(e.to_string()))?;
        let (color, depth) = reader.output_color_type();
        if depth == png::BitDepth::Eight {
            let lut: Option<Vec<u8>> = reader.info().palette.as_ref().map(|p| {
                let mut lut = vec![0u8; 256];
                for (i, c) in p.chunks_exact(3).take(256).enumerate() {
                    lut[i] = l24(c[0], c[1], c[2]);
                }
                lut
            });
            let len = reader.output_buffer_size().ok_or_else(|| ImageError("a PNG too large to decode".into()))?;
            let mut buf = vec![0u8; len];
            let info = reader.next_frame(&mut buf).map_err(|e| ImageError(e.to_string()))?;
            buf.truncate(info.buffer_size());
            let size = Size::new(info.width, info.height);
            let luma = match (color, lut) {
                (png::ColorType::Indexed, Some(lut)) => buf.iter().map(|&i| lut[usize::from(i)]).collect(),
                (png::ColorType::Rgb, _) => buf.chunks_exact(3).map(|p| l24(p[0], p[1], p[2])).collect(),
                (png::ColorType::Rgba, _) => buf.chunks_exact(4).map(|p| l24(p[0], p[1], p[2])).collect(),
                (png::ColorType::Grayscale, _) => buf,
                (png::ColorType::GrayscaleAlpha, _) => buf.chunks_exact(2).map(|p| p[0]).collect(),
                (png::ColorType::Indexed, None) => return Err(ImageError("a palette PNG without a palette".into())),
            };
            return Ok((luma, size));
        }
    }
    let (rgbx, size) = decode_rgbx(bytes)?;
    Ok((rgbx.chunks_exact(4).map(|p| l24(p[0], p[1], p[2])).collect(), size))
}

/// Decode an image and measure it.
pub fn measure(bytes: &[u8]) -> Result<Measured, ImageError> {
    let (luma, size) = decode_luma(bytes)?;
    let hash = phash_of_luma(&luma, size)?;
    Ok(Measured { hash, luma, size })
}

/// `imagehash.phash` of an encoded image.
pub fn phash(bytes: &[u8]) -> Result<u64, ImageError> {
    Ok(measure(bytes)?.hash)
}

const SIDE: usize = 32;
const LOW: usize = 8;

/// DCT-II basis, `cos(pi * k * (2n + 1) / 2N)` for the 8 lowest k (scipy's unnormalised DCT
/// differs by a factor 2 that the median comparison does not see), computed once.
fn basis() -> &'static [[f64; SIDE]; LOW] {
    static BASIS: std::sync::OnceLock<[[f64; SIDE]; LOW]> = std::sync::OnceLock::new();
    BASIS.get_or_init(make_basis)
}

fn make_basis() -> [[f64; SIDE]; LOW] {
    let mut b = [[0.0; SIDE]; LOW];
    for (k, row) in b.iter_mut().enumerate() {
        for (n, v) in row.iter_mut().enumerate() {
            *v = (std::f64::consts::PI * k as f64 * (2 * n + 1) as f64 / (2 * SIDE) as f64).cos();
        }
    }
    b
}

/// The pHash of a luma image.
pub fn phash_of_luma(luma: &[u8], size: Size) -> Result<u64, ImageError> {
    let small = resize_gray(luma.to_vec(), size, Size::new(SIDE as u32, SIDE as u32))?;
    let b = basis();
    // Along axis 0 (down the columns), then axis 1, keeping only the low frequencies.
    let mut cols = [[0.0f64; SIDE]; LOW];
    for (k, out) in cols.iter_mut().enumerate() {
        for (x, o) in out.iter_mut().enumerate() {
            *o = (0..SIDE).map(|y| b[k][y] * f64::from(small[y * SIDE + x])).sum();
        }
    }
    let mut low = [0.0f64; LOW * LOW];
    for k in 0..LOW {
        for l in 0..LOW {
            low[k * LOW + l] = (0..SIDE).map(|x| b[l][x] * cols[k][x]).sum();
        }
    }
    let mut sorted = low;
    sorted.sort_by(f64::total_cmp);
    let median = (sorted[31] + sorted[32]) / 2.0;
    Ok(low.iter().fold(0u64, |h, &v| (h << 1) | u64::from(v > median)))
}

/// The share of pixels whose luma differs by more than 16 levels; 1 when the sizes differ.
pub fn changed_fraction(a: &Measured, b: &Measured) -> f64 {
    if a.size != b.size || a.luma.is_empty() {
        return 1.0;
    }
    let changed = a.luma.iter().zip(&b.luma).filter(|(x, y)| x.abs_diff(**y) > 16).count();
    changed as f64 / a.luma.len() as f64
}

/// Hamming distance.
pub fn distance(a: u64, b: u64) -> u32 {
    (a ^ b).count_ones()
}

/// Exact radius search over many hashes (multi-index hashing, Norouzi et al.).
///
/// The 64 bits are cut into four 16-bit chunks. If two hashes are within r bits, one of their
/// chunks differs by at most ⌊r/4⌋ bits (pigeonhole), so a query probes, in each chunk's table,
/// every value within ⌊r/4⌋ bits of its own chunk (137 values for r = 8) and verifies the few
/// hashes found there. Tables are flat (offsets + indices), so 300k hashes take about 6 MB.
#[derive(Debug, Clone)]
pub struct HashIndex {
    hashes: Vec<u64>,
    radius: u32,
    /// Per chunk: `starts[v]..starts[v + 1]` indexes `members` for chunk value v.
    starts: Vec<Vec<u32>>,
    members: Vec<Vec<u32>>,
    /// XOR masks of up to ⌊r/4⌋ bits within 16.
    probes: Vec<u16>,
}

const CHUNKS: u32 = 4;

impl HashIndex {
    /// Index `hashes` for searches within `radius` bits (at most 15).
    pub fn new(hashes: Vec<u64>, radius: u32) -> HashIndex {
        let radius = radius.min(15);
        let per_chunk = radius / CHUNKS;
        let probes: Vec<u16> = (0..=u16::MAX).filter(|m| m.count_ones() <= per_chunk).collect();
        let mut starts = Vec::with_capacity(CHUNKS as usize);
        let mut members = Vec::with_capacity(CHUNKS as usize);
        for c in 0..CHUNKS {
            let mut counts = vec![0u32; (1 << 16) + 1];
            for &h in &hashes {
                counts[chunk(h, c) + 1] += 1;
            }
            for v in 0..(1 << 16) {
                counts[v + 1] += counts[v];
            }
            let mut fill = counts.clone();
            let mut m = vec![0u32; hashes.len()];
            for (i, &h) in hashes.iter().enumerate() {
                let slot = &mut fill[chunk(h, c)];
                m[*slot as usize] = i as u32;
                *slot += 1;
            }
            starts.push(counts);
            members.push(m);
        }
        HashIndex { hashes, radius, starts, members, probes }
    }

    /// How many hashes it holds.
    pub fn len(&self) -> usize {
        self.hashes.len()
    }

    /// Whether it holds none.
    pub fn is_empty(&self) -> bool {
        self.hashes.is_empty()
    }

    /// The hash at `i`.
    pub fn hash(&self, i: usize) -> u64 {
        self.hashes[i]
    }

    /// Every (index, distance) within the index's radius of `query`, nearest first (ties by index).
    pub fn within(&self, query: u64) -> Vec<(u32, u32)> {
        let mut out = Vec::new();
        for c in 0..CHUNKS as usize {
            let q = chunk(query, c as u32);
            for &mask in &self.probes {
                let v = q ^ usize::from(mask);
                let (a, b) = (self.starts[c][v] as usize, self.starts[c][v + 1] as usize);
                for &i in &self.members[c][a..b] {
                    let d = distance(query, self.hashes[i as usize]);
                    if d <= self.radius {
                        out.push((i, d));
                    }
                }
            }
        }
        out.sort_unstable_by_key(|&(i, d)| (d, i));
        out.dedup();
        out
    }

    /// The same answer by comparing against every hash (the baseline the benchmark measures).
    pub fn within_brute_force(&self, query: u64) -> Vec<(u32, u32)> {
        let mut out: Vec<(u32, u32)> =
            self.hashes.iter().enumerate().filter_map(|(i, &h)| Some((i as u32, distance(query, h))).filter(|&(_, d)| d <= self.radius)).collect();
        out.sort_unstable_by_key(|&(i, d)| (d, i));
        out
    }
}

fn chunk(h: u64, c: u32) -> usize {
    ((h >> (16 * c)) & 0xffff) as usize
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_index_finds_exactly_what_brute_force_finds() {
        let mut rng = harness::rng::Rng::new(7);
        let mut hashes: Vec<u64> = (0..5000).map(|_| rng.next_u64()).collect();
        // Near neighbours of a few hashes, at every distance up to and past the radius.
        for d in 0..12u32 {
            let mut h = hashes[d as usize];
            for bit in 0..d {
                h ^= 1 << (bit * 5 % 64);
            }
            hashes.push(h);
        }
        let index = HashIndex::new(hashes.clone(), 8);
        for q in hashes.iter().take(40).chain(hashes.iter().rev().take(12)) {
            assert_eq!(index.within(*q), index.within_brute_force(*q));
        }
        let near = index.within(hashes[3]);
        assert!(near.iter().any(|&(i, d)| i as usize == 5000 + 3 && d == 3), "{near:?}");
        assert!(index.within(hashes[11]).iter().all(|&(_, d)| d <= 8));
    }

    #[test]
    fn the_hash_sees_structure_not_noise() {
        let img = |f: &dyn Fn(u32, u32) -> u8| {
            let size = Size::new(200, 120);
            let luma: Vec<u8> = (0..size.height).flat_map(|y| (0..size.width).map(move |x| (x, y))).map(|(x, y)| f(x, y)).collect();
            phash_of_luma(&luma, size).unwrap()
        };
        let bars = img(&|x, _| if (x / 50) % 2 == 0 { 30 } else { 220 });
        let bars_noisy = img(&|x, y| if (x / 50) % 2 == 0 { 30 + ((x * 7 + y * 13) % 5) as u8 } else { 220 });
        let rows = img(&|_, y| if (y / 30) % 2 == 0 { 30 } else { 220 });
        assert!(distance(bars, bars_noisy) <= 2, "{}", distance(bars, bars_noisy));
        assert!(distance(bars, rows) >= 16, "{}", distance(bars, rows));
    }
}
