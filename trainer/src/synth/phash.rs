//! Perceptual hashes of screenshots and the nearest-neighbour index IESR retrieves from.
//!
//! [`phash`] is `imagehash.phash` (hash_size 8, highfreq_factor 4): Pillow's `L` conversion
//! (ITU-R 601-2 luma in Pillow's fixed point), a Lanczos resize to 32x32 (Pillow's scheme, the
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
fn luma_of(rgbx: &[u8]) -> Vec<u8> {
    rgbx.chunks_exact(4).map(|p| ((u32::from(p[0]) * 19595 + u32::from(p[1]) * 38470 + u32::from(p[2]) * 7471 + 0x8000) >> 16) as u8).collect()
}

/// Decode an image and measure it.
pub fn measure(bytes: &[u8]) -> Result<Measured, ImageError> {
    let (rgbx, size) = decode_rgbx(bytes)?;
    let luma = luma_of(&rgbx);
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
/// differs by a factor 2 that the median comparison does not see).
fn basis() -> [[f64; SIDE]; LOW] {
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

/// Exact radius search over many hashes (multi-index hashing).
#[derive(Debug, Clone)]
pub struct HashIndex {
    hashes: Vec<u64>,
    radius: u32,
    /// (shift, bits) of each chunk.
    chunks: Vec<(u32, u32)>,
    /// Per chunk: for each chunk value, the hashes having it.
    tables: Vec<Vec<Vec<u32>>>,
}

impl HashIndex {
    /// Index `hashes` for searches within `radius` bits (at most 15, where chunks stay ≥ 4 bits).
    pub fn new(hashes: Vec<u64>, radius: u32) -> HashIndex {
        let radius = radius.min(15);
        let m = radius + 1;
        let mut chunks = Vec::with_capacity(m as usize);
        let mut shift = 0;
        for i in 0..m {
            let bits = 64 / m + u32::from(i < 64 % m);
            chunks.push((shift, bits));
            shift += bits;
        }
        let mut tables: Vec<Vec<Vec<u32>>> = chunks.iter().map(|&(_, bits)| vec![Vec::new(); 1usize << bits]).collect();
        for (i, &h) in hashes.iter().enumerate() {
            for (t, &(shift, bits)) in tables.iter_mut().zip(&chunks) {
                t[chunk(h, shift, bits)].push(i as u32);
            }
        }
        HashIndex { hashes, radius, chunks, tables }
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
        for (t, &(shift, bits)) in self.tables.iter().zip(&self.chunks) {
            for &i in &t[chunk(query, shift, bits)] {
                let d = distance(query, self.hashes[i as usize]);
                if d <= self.radius {
                    out.push((i, d));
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

fn chunk(h: u64, shift: u32, bits: u32) -> usize {
    ((h >> shift) & ((1u64 << bits) - 1)) as usize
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
