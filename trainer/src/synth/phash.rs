//! Perceptual hashes of screenshots and the nearest-neighbour index IESR retrieves from.
//!
//! [`phash`] is `imagehash.phash` (hash_size 8, highfreq_factor 4): Pillow's `L` conversion
//! (ITU-R 601-2 luma in Pillow's fixed point, alpha ignored), Pillow's LANCZOS resize to 32x32
//! (its taps, its 8-bit rounding between the passes, Pillow 13's pass order), a 2-D DCT-II, the
//! 8x8 lowest frequencies compared with their median; bit 63 is the first coefficient, as
//! `str(imagehash)` prints it. Goldens made by `imagehash` itself are checked in
//! `trainer/tests/phash_parity.rs`.
//!
//! The reduction reads the image once, row by row as the PNG decoder produces it, and never
//! holds the full-resolution luma unless asked to ([`measure`]). Screens are mostly flat:
//! a row is a few dozen runs of one value, and two rows in three repeat the row above. Because
//! Pillow's passes are integer sums of `sample × weight`, a run of equal samples contributes
//! `sample × (sum of its weights)` — the same integer — so the reduction sums runs against prefix
//! sums of the taps, and a repeated row reuses the row above: exact, not approximate.
//!
//! [`HashIndex`] answers "every hash within Hamming distance r" exactly by multi-index hashing:
//! split the 64 bits into r + 1 chunks; two hashes within r bits agree exactly on at least one
//! chunk (pigeonhole), so only hashes sharing a chunk value are compared.

use harness::model::image::png_rows::{PngRows, Samples};
use harness::model::image::{decode_rgbx, ImageError};
use harness::resample::{clip8, taps, Kernel, PassOrder, ROUNDING};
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

/// Decode to Pillow's `L`: 8-bit palettes through a 256-entry table, RGB(A) by `l24`, grey as
/// is; alpha is ignored, as Pillow's conversion ignores it.
pub fn decode_luma(bytes: &[u8]) -> Result<(Vec<u8>, Size), ImageError> {
    let d = decode(bytes, Want { luma: true, hash: false })?;
    Ok((d.luma.unwrap_or_default(), d.size))
}

/// Decode an image and measure it.
pub fn measure(bytes: &[u8]) -> Result<Measured, ImageError> {
    let d = decode(bytes, Want { luma: true, hash: true })?;
    Ok(Measured { hash: d.hash.unwrap_or_default(), luma: d.luma.unwrap_or_default(), size: d.size })
}

/// `imagehash.phash` of an encoded image.
pub fn phash(bytes: &[u8]) -> Result<u64, ImageError> {
    Ok(decode(bytes, Want { luma: false, hash: true })?.hash.unwrap_or_default())
}

/// The pHash of a luma image (row-major, one byte a pixel).
pub fn phash_of_luma(luma: &[u8], size: Size) -> Result<u64, ImageError> {
    let (w, h) = (size.width as usize, size.height as usize);
    if w == 0 || h == 0 || luma.len() != w * h {
        return Err(ImageError(format!("{} luma bytes for a {w}x{h} image", luma.len())));
    }
    Ok(dct_hash(&reduce_luma(luma, w)))
}

/// Pillow's LANCZOS resize of a decoded luma image `width` pixels wide to 32x32.
fn reduce_luma(luma: &[u8], width: usize) -> [u8; SIDE * SIDE] {
    let mut reduction = Reduction::new(width, luma.len() / width);
    let mut rows = RowRuns::default();
    for row in luma.chunks_exact(width) {
        reduction.push_row(rows.next(row, &IDENTITY));
    }
    reduction.finish()
}

/// What one decode produces.
#[derive(Debug, Clone, Copy)]
struct Want {
    luma: bool,
    hash: bool,
}

/// What it produced: each part only if it was wanted.
struct Decoded {
    luma: Option<Vec<u8>>,
    hash: Option<u64>,
    size: Size,
}

const IDENTITY: [u8; 256] = {
    let mut t = [0u8; 256];
    let mut i = 0;
    while i < 256 {
        t[i] = i as u8;
        i += 1;
    }
    t
};

/// One row of samples mapped through a table, as maximal runs of one mapped value.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Run {
    start: usize,
    end: usize,
    value: u8,
}

/// The runs of `row` (raw bytes: palette indices or grey levels) after mapping through `lut`.
fn runs_of(row: &[u8], lut: &[u8; 256], runs: &mut Vec<Run>) {
    runs.clear();
    let mut start = 0;
    while start < row.len() {
        let raw = row[start];
        let end = same_bytes_end(row, start, raw);
        let value = lut[usize::from(raw)];
        match runs.last_mut() {
            // Two indices with one luma make one run.
            Some(last) if last.value == value => last.end = end,
            _ => runs.push(Run { start, end, value }),
        }
        start = end;
    }
}

/// The end of the run of `byte` that starts at `from`, eight bytes at a time.
fn same_bytes_end(row: &[u8], from: usize, byte: u8) -> usize {
    let splat = u64::from_ne_bytes([byte; 8]);
    let mut x = from + 1;
    while x + 8 <= row.len() {
        let mut chunk = [0u8; 8];
        chunk.copy_from_slice(&row[x..x + 8]);
        let differs = u64::from_le_bytes(chunk) ^ splat;
        if differs != 0 {
            return x + (differs.trailing_zeros() / 8) as usize;
        }
        x += 8;
    }
    while x < row.len() && row[x] == byte {
        x += 1;
    }
    x
}

/// Rows read one after another, each as its runs unless it repeats the row above.
#[derive(Debug, Default)]
struct RowRuns {
    previous: Vec<u8>,
    runs: Vec<Run>,
    seen: usize,
}

impl RowRuns {
    /// The runs of `raw` mapped through `lut` (the same table for every row of an image), or
    /// `None` when `raw` repeats the row before it.
    fn next(&mut self, raw: &[u8], lut: &[u8; 256]) -> Option<&[Run]> {
        let repeats = self.seen > 0 && raw == self.previous.as_slice();
        self.seen += 1;
        if repeats {
            return None;
        }
        self.previous.clear();
        self.previous.extend_from_slice(raw);
        runs_of(raw, lut, &mut self.runs);
        Some(&self.runs)
    }
}

/// Pillow's taps from one axis to [`SIDE`] samples, as a table of cumulative weights.
#[derive(Debug)]
struct Axis {
    /// `cumulative[x * SIDE + o]`: output o's summed weight over inputs `0..x`, for x in
    /// `0..=in_size` (wrapping: only differences are used, and the sums they make fit in an
    /// `i32`, as Pillow's do). A run of inputs `a..b` weighs `cumulative[b] - cumulative[a]` in
    /// all 32 outputs at once.
    cumulative: Vec<i32>,
    /// Per input, the outputs `first_reader[x]..reader_end[x]` whose taps cover it.
    first_reader: Vec<usize>,
    reader_end: Vec<usize>,
}

impl Axis {
    fn new(in_size: usize) -> Axis {
        let t = taps(in_size, SIDE, Kernel::Lanczos);
        let mut cumulative = vec![0i32; (in_size + 1) * SIDE];
        for (o, tap) in t.iter().enumerate() {
            let mut sum = 0i32;
            for x in 0..in_size {
                if let Some(&w) = x.checked_sub(tap.start).and_then(|i| tap.weights.get(i)) {
                    sum = sum.wrapping_add(w);
                }
                cumulative[(x + 1) * SIDE + o] = sum;
            }
        }
        let starts: Vec<usize> = t.iter().map(|t| t.start).collect();
        let ends: Vec<usize> = t.iter().map(|t| t.start + t.weights.len()).collect();
        // Taps move monotonically with the output, so the readers of an input are contiguous.
        let first_reader = (0..in_size).map(|x| ends.partition_point(|&e| e <= x)).collect();
        let reader_end = (0..in_size).map(|x| starts.partition_point(|&s| s <= x)).collect();
        Axis { cumulative, first_reader, reader_end }
    }

    /// The axis from `in_size` samples to [`SIDE`], made once per size: its taps cost more
    /// (some 20 000 sines for a 1920-pixel side) than reducing a flat screen does.
    fn to_side(in_size: usize) -> std::sync::Arc<Axis> {
        type Made = std::collections::HashMap<usize, std::sync::Arc<Axis>>;
        static MADE: std::sync::OnceLock<std::sync::Mutex<Made>> = std::sync::OnceLock::new();
        let mut made = MADE.get_or_init(Default::default).lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        if made.len() >= 64 && !made.contains_key(&in_size) {
            made.clear();
        }
        made.entry(in_size).or_insert_with(|| std::sync::Arc::new(Axis::new(in_size))).clone()
    }

    fn at(&self, x: usize) -> &[i32] {
        &self.cumulative[x * SIDE..(x + 1) * SIDE]
    }

    /// The outputs that read any input in `a..b`.
    fn readers(&self, a: usize, b: usize) -> std::ops::Range<usize> {
        self.first_reader[a]..self.reader_end[b - 1].max(self.first_reader[a])
    }

    /// One resampling of a row given as runs: the 32 outputs, rounded and clipped.
    fn reduce_runs(&self, runs: &[Run]) -> [u8; SIDE] {
        let mut acc = [ROUNDING; SIDE];
        for run in runs {
            let v = i32::from(run.value);
            let (hi, lo) = (self.at(run.end), self.at(run.start));
            // Only the outputs that read the run (a handful) get a non-zero weight from it.
            for o in self.readers(run.start, run.end) {
                acc[o] = acc[o].wrapping_add(v.wrapping_mul(hi[o].wrapping_sub(lo[o])));
            }
        }
        acc.map(|s| clip8(i64::from(s)))
    }
}

const SIDE: usize = 32;
const LOW: usize = 8;

/// Pillow's LANCZOS resize of a one-channel image to 32x32, fed one row at a time.
#[derive(Debug)]
struct Reduction {
    width: usize,
    columns: std::sync::Arc<Axis>,
    rows: std::sync::Arc<Axis>,
    vertical_first: bool,
    y: usize,
    /// Horizontal pass first: blocks of equal input rows (`start..end`), each reduced to 32
    /// samples.
    narrowed: Vec<(usize, usize, [u8; SIDE])>,
    /// Vertical pass first: per output row, difference arrays over x (`32 x (width + 1)`).
    diffs: Vec<i32>,
    /// Vertical pass first: the row where the block of repeated rows now pending began, and its
    /// runs.
    pending_from: Option<usize>,
    pending: Vec<Run>,
}

impl Reduction {
    fn new(width: usize, height: usize) -> Reduction {
        let vertical_first = PassOrder::Pillow13.vertical_first(width, height, SIDE, SIDE);
        Reduction {
            width,
            columns: Axis::to_side(width),
            rows: Axis::to_side(height),
            vertical_first,
            y: 0,
            narrowed: Vec::new(),
            diffs: if vertical_first { vec![0; SIDE * (width + 1)] } else { Vec::new() },
            pending_from: None,
            pending: Vec::new(),
        }
    }

    /// The next row: its runs, or `None` when it repeats the row above ([`RowRuns::next`]).
    fn push_row(&mut self, runs: Option<&[Run]>) {
        match (runs, self.vertical_first) {
            (Some(runs), true) => {
                self.flush_pending();
                self.pending_from = Some(self.y);
                self.pending.clear();
                self.pending.extend_from_slice(runs);
            }
            (Some(runs), false) => self.narrowed.push((self.y, self.y + 1, self.columns.reduce_runs(runs))),
            // A repeat lengthens the block above: the narrowed one, or the pending one (whose end
            // is `self.y` when it is flushed).
            (None, false) => {
                if let Some(block) = self.narrowed.last_mut() {
                    block.1 = self.y + 1;
                }
            }
            (None, true) => {}
        }
        self.y += 1;
    }

    /// Vertical pass first: add the pending block of equal rows to every output row it reaches.
    fn flush_pending(&mut self) {
        let Some(first) = self.pending_from.take() else { return };
        let stride = self.width + 1;
        let (top, bottom) = (self.rows.at(first), self.rows.at(self.y));
        for o in self.rows.readers(first, self.y) {
            let w = bottom[o].wrapping_sub(top[o]);
            let d = &mut self.diffs[o * stride..(o + 1) * stride];
            for run in &self.pending {
                let add = i32::from(run.value).wrapping_mul(w);
                d[run.start] = d[run.start].wrapping_add(add);
                d[run.end] = d[run.end].wrapping_sub(add);
            }
        }
    }

    /// The 32x32 result, row-major.
    fn finish(mut self) -> [u8; SIDE * SIDE] {
        let mut out = [0u8; SIDE * SIDE];
        if self.vertical_first {
            self.flush_pending();
            let stride = self.width + 1;
            let mut tall = vec![0u8; self.width];
            let mut runs = Vec::new();
            for (o, row) in out.chunks_exact_mut(SIDE).enumerate() {
                let mut sum = ROUNDING;
                for (t, d) in tall.iter_mut().zip(&self.diffs[o * stride..o * stride + self.width]) {
                    sum = sum.wrapping_add(*d);
                    *t = clip8(i64::from(sum));
                }
                runs_of(&tall, &IDENTITY, &mut runs);
                row.copy_from_slice(&self.columns.reduce_runs(&runs));
            }
        } else {
            let rows = &self.rows;
            let mut acc = [[ROUNDING; SIDE]; SIDE];
            // A block of equal narrowed rows a..b adds (cumulative[b] - cumulative[a]) of its row
            // to each output row.
            for (start, end, line) in &self.narrowed {
                let (lo, hi) = (rows.at(*start), rows.at(*end));
                for o in rows.readers(*start, *end) {
                    let w = hi[o].wrapping_sub(lo[o]);
                    for (a, &v) in acc[o].iter_mut().zip(line) {
                        *a = a.wrapping_add(w.wrapping_mul(i32::from(v)));
                    }
                }
            }
            for (row, a) in out.chunks_exact_mut(SIDE).zip(&acc) {
                for (cell, &s) in row.iter_mut().zip(a) {
                    *cell = clip8(i64::from(s));
                }
            }
        }
        out
    }
}

/// Decode `bytes` once, producing what `want` asks for: the full-resolution luma, the hash.
fn decode(bytes: &[u8], want: Want) -> Result<Decoded, ImageError> {
    if let Some(done) = decode_png_rows(bytes, want)? {
        return Ok(done);
    }
    let (rgbx, size) = decode_rgbx(bytes)?;
    let luma: Vec<u8> = rgbx.chunks_exact(4).map(|p| l24(p[0], p[1], p[2])).collect();
    let hash = if want.hash { Some(phash_of_luma(&luma, size)?) } else { None };
    Ok(Decoded { luma: want.luma.then_some(luma), hash, size })
}

/// The streaming path: a non-interlaced 8-bit PNG read row by row by
/// [`harness::model::image::png_rows`], a 16-bit one by the `png` crate (stripped to 8 bits).
/// `None` for layouts neither takes (interlaced, fewer than 8 bits a sample), which go through
/// the RGB decoder.
fn decode_png_rows(bytes: &[u8], want: Want) -> Result<Option<Decoded>, ImageError> {
    if let Some(png) = PngRows::open(bytes)? {
        let lut = luma_table(png.palette.iter().copied());
        let mut luma = LumaRows::new(png.width, png.height, png.samples, lut, want);
        png.for_each_row(|raw| luma.push(raw))?;
        return luma.finish().map(Some);
    }
    if !bytes.starts_with(b"\x89PNG") {
        return Ok(None);
    }
    let mut d = png::Decoder::new(std::io::Cursor::new(bytes));
    d.set_transformations(png::Transformations::STRIP_16);
    let mut reader = d.read_info().map_err(|e| ImageError(e.to_string()))?;
    let (color, depth) = reader.output_color_type();
    if depth != png::BitDepth::Eight || reader.info().interlaced {
        return Ok(None);
    }
    let (w, h) = (reader.info().width as usize, reader.info().height as usize);
    let samples = match color {
        png::ColorType::Indexed => Samples::Indexed,
        png::ColorType::Grayscale => Samples::Grey,
        png::ColorType::GrayscaleAlpha => Samples::GreyAlpha,
        png::ColorType::Rgb => Samples::Rgb,
        png::ColorType::Rgba => Samples::Rgba,
    };
    let palette = reader.info().palette.as_deref().unwrap_or_default();
    let lut = luma_table(palette.chunks_exact(3).map(|c| [c[0], c[1], c[2]]));
    let line = reader.output_line_size(reader.info().width).ok_or_else(|| ImageError("a PNG too large to decode".into()))?;
    let mut raw = vec![0u8; line];
    let mut luma = LumaRows::new(w, h, samples, lut, want);
    while reader.read_row(&mut raw).map_err(|e| ImageError(e.to_string()))?.is_some() {
        luma.push(&raw);
    }
    luma.finish().map(Some)
}

/// A palette's entries as Pillow's `L`, indexed as the palette (identity past its end).
fn luma_table(palette: impl Iterator<Item = [u8; 3]>) -> [u8; 256] {
    let mut lut = IDENTITY;
    for (slot, c) in lut.iter_mut().zip(palette) {
        *slot = l24(c[0], c[1], c[2]);
    }
    lut
}

/// Rows of one image turned into what `want` asks for, one at a time.
struct LumaRows {
    width: usize,
    height: usize,
    samples: Samples,
    lut: [u8; 256],
    want: Want,
    grey: Vec<u8>,
    luma: Vec<u8>,
    reduction: Option<Reduction>,
    runs: RowRuns,
    rows: usize,
}

impl LumaRows {
    fn new(width: usize, height: usize, samples: Samples, lut: [u8; 256], want: Want) -> LumaRows {
        let converted = !matches!(samples, Samples::Indexed | Samples::Grey);
        LumaRows {
            width,
            height,
            samples,
            lut,
            want,
            grey: vec![0u8; if converted { width } else { 0 }],
            luma: if want.luma { Vec::with_capacity(width * height) } else { Vec::new() },
            reduction: want.hash.then(|| Reduction::new(width, height)),
            runs: RowRuns::default(),
            rows: 0,
        }
    }

    /// One row's raw samples.
    fn push(&mut self, raw: &[u8]) {
        let w = self.width;
        let row: &[u8] = match self.samples {
            Samples::Indexed | Samples::Grey => &raw[..w],
            Samples::GreyAlpha => {
                self.grey.iter_mut().zip(raw.chunks_exact(2)).for_each(|(g, p)| *g = p[0]);
                &self.grey
            }
            Samples::Rgb | Samples::Rgba => {
                let n = self.samples.bytes();
                self.grey.iter_mut().zip(raw.chunks_exact(n)).for_each(|(g, p)| *g = l24(p[0], p[1], p[2]));
                &self.grey
            }
        };
        let table = if self.samples == Samples::Indexed { &self.lut } else { &IDENTITY };
        let row_runs = self.runs.next(row, table);
        if self.want.luma {
            match row_runs {
                None => self.luma.extend_from_within(self.luma.len() - w..),
                Some(row_runs) => row_runs.iter().for_each(|run| self.luma.resize(self.luma.len() + (run.end - run.start), run.value)),
            }
        }
        if let Some(r) = self.reduction.as_mut() {
            r.push_row(row_runs);
        }
        self.rows += 1;
    }

    fn finish(self) -> Result<Decoded, ImageError> {
        if self.rows != self.height {
            return Err(ImageError(format!("the PNG ended after {} of its {} rows", self.rows, self.height)));
        }
        let hash = self.reduction.map(|r| dct_hash(&r.finish()));
        Ok(Decoded { luma: self.want.luma.then_some(self.luma), hash, size: Size::new(self.width as u32, self.height as u32) })
    }
}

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

/// The hash of a 32x32 reduction: low frequencies against their median.
fn dct_hash(small: &[u8; SIDE * SIDE]) -> u64 {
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
    low.iter().fold(0u64, |h, &v| (h << 1) | u64::from(v > median))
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

    /// Pillow's two passes done the plain way: every tap of every output, through an 8-bit
    /// intermediate, in Pillow 13's order.
    fn resized_directly(luma: &[u8], w: usize, h: usize) -> Vec<u8> {
        let pass = |src: &[u8], sw: usize, sh: usize, horizontal: bool| -> (Vec<u8>, usize, usize) {
            let (n, m) = if horizontal { (sw, SIDE) } else { (sh, SIDE) };
            let t = taps(n, m, Kernel::Lanczos);
            let (ow, oh) = if horizontal { (SIDE, sh) } else { (sw, SIDE) };
            let mut out = vec![0u8; ow * oh];
            for y in 0..oh {
                for x in 0..ow {
                    let tap = if horizontal { &t[x] } else { &t[y] };
                    let mut sum = i64::from(ROUNDING);
                    for (i, &wgt) in tap.weights.iter().enumerate() {
                        let v = if horizontal { src[y * sw + tap.start + i] } else { src[(tap.start + i) * sw + x] };
                        sum += i64::from(v) * i64::from(wgt);
                    }
                    out[y * ow + x] = clip8(sum);
                }
            }
            (out, ow, oh)
        };
        if PassOrder::Pillow13.vertical_first(w, h, SIDE, SIDE) {
            let (v, vw, vh) = pass(luma, w, h, false);
            pass(&v, vw, vh, true).0
        } else {
            let (v, vw, vh) = pass(luma, w, h, true);
            pass(&v, vw, vh, false).0
        }
    }

    /// A screen-like picture: flat panels, repeated rows, and rows of text-like noise.
    fn screen(w: usize, h: usize, seed: u64) -> Vec<u8> {
        let mut rng = harness::rng::Rng::new(seed);
        let mut out = Vec::with_capacity(w * h);
        let mut row = vec![0u8; w];
        for y in 0..h {
            match rng.below(6) {
                0 => row.iter_mut().for_each(|v| *v = rng.below(256) as u8),
                1 | 2 => {
                    let (a, b) = (rng.below(w), rng.below(w));
                    let value = rng.below(256) as u8;
                    row[a.min(b)..a.max(b)].iter_mut().for_each(|v| *v = value);
                }
                _ if y % 7 == 3 => row.iter_mut().for_each(|v| *v = 255),
                _ => {}
            }
            out.extend_from_slice(&row);
        }
        out
    }

    #[test]
    fn the_reduction_by_runs_equals_every_tap_summed() {
        // Wide and tall (the vertical pass first), smaller than 32 (upsampling), 1-pixel sides.
        for (i, (w, h)) in [(200, 120), (120, 400), (333, 97), (20, 10), (1, 50), (64, 1), (1080, 2400)].into_iter().enumerate() {
            let luma = screen(w, h, i as u64);
            let got = reduce_luma(&luma, w);
            let want = resized_directly(&luma, w, h);
            let differ = got.iter().zip(&want).filter(|(a, b)| a != b).count();
            assert_eq!(differ, 0, "{w}x{h}: {differ} of 1024 samples differ");
        }
    }

    #[test]
    fn runs_merge_indices_of_one_luma_and_end_where_bytes_change() {
        let mut lut = IDENTITY;
        lut[7] = 3;
        let row: Vec<u8> = [vec![3u8; 9], vec![7; 2], vec![5; 17], vec![1]].concat();
        let mut runs = Vec::new();
        runs_of(&row, &lut, &mut runs);
        let want = [Run { start: 0, end: 11, value: 3 }, Run { start: 11, end: 28, value: 5 }, Run { start: 28, end: 29, value: 1 }];
        assert_eq!(runs, want);
        for from in 0..row.len() {
            let slow = from + row[from..].iter().take_while(|&&b| b == row[from]).count();
            assert_eq!(same_bytes_end(&row, from, row[from]), slow, "from {from}");
        }
    }

    #[test]
    fn every_png_layout_hashes_as_its_luma() {
        let (w, h) = (96usize, 64usize);
        let grey = screen(w, h, 9);
        // Colours whose luma is the grey level's (a palette of 256 distinct colours).
        let colour = |g: u8| [g, g.wrapping_mul(3), 255 - g];
        let luma: Vec<u8> = grey
            .iter()
            .map(|&g| {
                let c = colour(g);
                l24(c[0], c[1], c[2])
            })
            .collect();
        let want = phash_of_luma(&luma, Size::new(w as u32, h as u32)).unwrap();
        let encode = |color: png::ColorType, depth: png::BitDepth, data: Vec<u8>, palette: Option<Vec<u8>>| {
            let mut out = Vec::new();
            let mut e = png::Encoder::new(&mut out, w as u32, h as u32);
            e.set_color(color);
            e.set_depth(depth);
            if let Some(p) = palette {
                e.set_palette(p);
            }
            let mut writer = e.write_header().unwrap();
            writer.write_image_data(&data).unwrap();
            writer.finish().unwrap();
            out
        };
        let rgb: Vec<u8> = grey.iter().flat_map(|&g| colour(g)).collect();
        let rgba: Vec<u8> = grey
            .iter()
            .flat_map(|&g| {
                let c = colour(g);
                [c[0], c[1], c[2], 128]
            })
            .collect();
        let rgb16: Vec<u8> = rgb.iter().flat_map(|&c| [c, 0x5a]).collect();
        let palette: Vec<u8> = (0..=255u8).flat_map(colour).collect();
        let cases = [
            ("palette", encode(png::ColorType::Indexed, png::BitDepth::Eight, grey.clone(), Some(palette))),
            ("rgb", encode(png::ColorType::Rgb, png::BitDepth::Eight, rgb, None)),
            ("rgba", encode(png::ColorType::Rgba, png::BitDepth::Eight, rgba, None)),
            ("rgb16", encode(png::ColorType::Rgb, png::BitDepth::Sixteen, rgb16, None)),
        ];
        for (name, bytes) in &cases {
            assert_eq!(phash(bytes).unwrap(), want, "{name}");
            let m = measure(bytes).unwrap();
            assert_eq!((m.hash, m.luma.len()), (want, w * h), "{name}");
            assert!(m.luma == luma, "{name}: the luma differs");
        }
        // Grey stays grey; grey+alpha ignores the alpha.
        let want_grey = phash_of_luma(&grey, Size::new(w as u32, h as u32)).unwrap();
        let grey_alpha: Vec<u8> = grey.iter().flat_map(|&g| [g, 9]).collect();
        assert_eq!(phash(&encode(png::ColorType::Grayscale, png::BitDepth::Eight, grey.clone(), None)).unwrap(), want_grey);
        assert_eq!(phash(&encode(png::ColorType::GrayscaleAlpha, png::BitDepth::Eight, grey_alpha, None)).unwrap(), want_grey);
        // Four-bit palettes take the RGB decoder's path, and hash the same as their luma.
        let nibbles: Vec<u8> = grey.chunks_exact(2).map(|p| (p[0] >> 4) << 4 | p[1] >> 4).collect();
        let small_palette: Vec<u8> = (0..16u8).flat_map(|i| colour(i * 17)).collect();
        let small_luma: Vec<u8> = grey
            .iter()
            .map(|&g| {
                let c = colour((g >> 4) * 17);
                l24(c[0], c[1], c[2])
            })
            .collect();
        let four_bit = encode(png::ColorType::Indexed, png::BitDepth::Four, nibbles, Some(small_palette));
        assert_eq!(phash(&four_bit).unwrap(), phash_of_luma(&small_luma, Size::new(w as u32, h as u32)).unwrap());
        // A PNG cut short is an error, not a hash of half a screen.
        let whole = &cases[1].1;
        assert!(phash(&whole[..whole.len() / 2]).is_err());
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
