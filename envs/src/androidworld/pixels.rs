//! AndroidWorld's `GET /screenshot` answer, `{"pixels": [[[r, g, b], ...], ...]}` (numpy's
//! `tolist()` of an H×W×3 array), decoded straight from the bytes: a 2400×1080 frame is 7.8 M
//! integers, about 30 MB of JSON, which a generic JSON tree would hold as 7.8 M boxed values.

/// Why a frame could not be read.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("screenshot pixels: {0}")]
pub struct PixelError(pub String);

/// An RGB frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Row-major RGB bytes.
    pub rgb: Vec<u8>,
}

/// Parse the answer body.
pub fn parse(body: &[u8]) -> Result<Frame, PixelError> {
    let mut reader = PixelReader::with_capacity(body.len() / 4);
    reader.feed(body)?;
    reader.finish()
}

/// Reads the answer as its bytes arrive ([`PixelReader::feed`] each chunk, then
/// [`PixelReader::finish`]), so that only the frame is held, never the tens of MB of text.
#[derive(Debug, Default)]
pub struct PixelReader {
    /// Bytes before the `pixels` list, held until its opening bracket is seen.
    head: Vec<u8>,
    started: bool,
    finished: bool,
    /// Bytes fed before the current chunk (for error positions).
    offset: usize,
    rgb: Vec<u8>,
    depth: usize,
    width: usize,
    height: usize,
    row_pixels: usize,
    channels: usize,
    value: Option<u32>,
}

impl PixelReader {
    /// A reader whose frame buffer starts at `bytes` (a quarter of the answer's length fits).
    pub fn with_capacity(bytes: usize) -> PixelReader {
        PixelReader { rgb: Vec::with_capacity(bytes), ..PixelReader::default() }
    }

    /// Read the next chunk of the answer.
    pub fn feed(&mut self, chunk: &[u8]) -> Result<(), PixelError> {
        if self.finished {
            return Ok(());
        }
        if self.started {
            let at = self.offset;
            self.offset += chunk.len();
            return self.scan(chunk, at);
        }
        self.head.extend_from_slice(chunk);
        let Some(key) = memchr::memmem::find(&self.head, b"\"pixels\"") else {
            self.offset += chunk.len();
            return Ok(());
        };
        let mut i = key + b"\"pixels\"".len();
        while i < self.head.len() && (self.head[i].is_ascii_whitespace() || self.head[i] == b':') {
            i += 1;
        }
        match self.head.get(i) {
            None => {
                self.offset += chunk.len();
                Ok(())
            }
            Some(b'[') => {
                self.started = true;
                let head = std::mem::take(&mut self.head);
                // `offset` counted the bytes of `head` fed before this chunk.
                let head_start = self.offset + chunk.len() - head.len();
                self.offset = head_start + head.len();
                self.scan(&head[i..], head_start + i)
            }
            Some(_) => Err(PixelError("`pixels` is not a list".into())),
        }
    }

    /// The frame, once the whole answer was fed.
    pub fn finish(self) -> Result<Frame, PixelError> {
        if self.finished {
            return Ok(Frame { width: self.width as u32, height: self.height as u32, rgb: self.rgb });
        }
        Err(PixelError(
            if self.started {
                "the pixel list is cut short"
            } else if memchr::memmem::find(&self.head, b"\"pixels\"").is_some() {
                "`pixels` is not a list"
            } else {
                "the answer has no `pixels` field"
            }
            .into(),
        ))
    }

    /// Scan `body`, whose first byte is byte `offset` of the answer.
    fn scan(&mut self, body: &[u8], offset: usize) -> Result<(), PixelError> {
        let err = |at: usize, what: &str| PixelError(format!("byte {}: {what}", offset + at));
        let mut i = 0;
        while i < body.len() {
            // Nearly every byte is inside a pixel written compactly (`[r,g,b]`, as FastAPI writes
            // numpy's lists): read those whole; anything else (a pixel cut between two chunks
            // included) goes through the general scan below.
            if self.depth == 2 && body[i] == b'[' {
                if let Some((pixel, next)) = compact_pixel(body, i) {
                    self.rgb.extend_from_slice(&pixel);
                    self.row_pixels += 1;
                    i = next;
                    continue;
                }
            }
            let b = body[i];
            match b {
                b'0'..=b'9' => {
                    let v = self.value.unwrap_or(0) * 10 + u32::from(b - b'0');
                    if v > 255 {
                        return Err(err(i, "a channel value above 255"));
                    }
                    self.value = Some(v);
                }
                b',' | b']' | b' ' | b'\n' | b'\r' | b'\t' => {
                    if let Some(v) = self.value.take() {
                        if self.depth != 3 {
                            return Err(err(i, "a number outside a pixel"));
                        }
                        self.rgb.push(v as u8);
                        self.channels += 1;
                    }
                    if b == b']' {
                        match self.depth {
                            3 => {
                                if self.channels != 3 {
                                    return Err(err(i, &format!("a pixel with {} channels (expected r, g, b)", self.channels)));
                                }
                                self.channels = 0;
                                self.row_pixels += 1;
                            }
                            2 => {
                                if self.height == 0 {
                                    self.width = self.row_pixels;
                                } else if self.row_pixels != self.width {
                                    return Err(err(i, &format!("row {} has {} pixels, row 0 has {}", self.height, self.row_pixels, self.width)));
                                }
                                self.height += 1;
                                self.row_pixels = 0;
                            }
                            1 => {
                                if self.width == 0 || self.height == 0 {
                                    return Err(PixelError("an empty frame".into()));
                                }
                                self.finished = true;
                                return Ok(());
                            }
                            _ => return Err(err(i, "unbalanced brackets")),
                        }
                        self.depth -= 1;
                    }
                }
                b'[' => {
                    self.depth += 1;
                    if self.depth > 3 {
                        return Err(err(i, "lists nested deeper than rows × pixels × channels"));
                    }
                }
                _ => return Err(err(i, &format!("unexpected {:?}", char::from(b)))),
            }
            i += 1;
        }
        Ok(())
    }
}

impl crate::remote::BodySink for PixelReader {
    fn restart(&mut self) {
        let mut rgb = std::mem::take(&mut self.rgb);
        rgb.clear();
        *self = PixelReader { rgb, ..PixelReader::default() };
    }

    fn chunk(&mut self, bytes: &[u8]) -> Result<(), String> {
        harness::cpu_stages::measure(harness::cpu_stages::Stage::ScreenshotDecode, || self.feed(bytes)).map_err(|e| e.to_string())
    }
}

/// The pixel `[r,g,b]` starting at `at` (three values of one to three digits, no spaces), and the
/// index after its `]`; `None` for anything else, which the general scan then reads or rejects.
#[inline]
fn compact_pixel(body: &[u8], at: usize) -> Option<([u8; 3], usize)> {
    let mut i = at + 1;
    let mut pixel = [0u8; 3];
    for (channel, slot) in pixel.iter_mut().enumerate() {
        let start = i;
        let mut value = 0u32;
        while i - start < 3 {
            let digit = body.get(i)?.wrapping_sub(b'0');
            if digit > 9 {
                break;
            }
            value = value * 10 + u32::from(digit);
            i += 1;
        }
        let end = if channel < 2 { b',' } else { b']' };
        if i == start || value > 255 || *body.get(i)? != end {
            return None;
        }
        *slot = value as u8;
        i += 1;
    }
    Some((pixel, i))
}

/// Encode a frame as PNG (fast compression: frames are stored once and read rarely).
pub fn to_png(frame: &Frame) -> Result<Vec<u8>, PixelError> {
    let mut out = Vec::with_capacity(frame.rgb.len() / 4);
    {
        let mut enc = png::Encoder::new(&mut out, frame.width, frame.height);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        enc.set_compression(png::Compression::Fast);
        let mut w = enc.write_header().map_err(|e| PixelError(e.to_string()))?;
        w.write_image_data(&frame.rgb).map_err(|e| PixelError(e.to_string()))?;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_nested_lists() {
        let body = br#"{"pixels": [[[255, 0, 0], [0, 255, 0]], [[0, 0, 255], [10, 20, 30]]]}"#;
        let f = parse(body).unwrap();
        assert_eq!((f.width, f.height), (2, 2));
        assert_eq!(f.rgb, vec![255, 0, 0, 0, 255, 0, 0, 0, 255, 10, 20, 30]);
        let png = to_png(&f).unwrap();
        assert_eq!(crate::remote::png_size(&png), Some(harness::Size { width: 2, height: 2 }));
        // Compact separators, as numpy's tolist through FastAPI writes them.
        assert_eq!(parse(br#"{"pixels":[[[1,2,3]]]}"#).unwrap().rgb, vec![1, 2, 3]);
    }

    #[test]
    fn compact_and_spaced_lists_read_alike() {
        // Every value width, with and without spaces, and pixels the compact reader hands on to the
        // general scan (spaces inside one pixel only, a leading zero) in the same rows.
        let mut state = 7u32;
        let mut next = || {
            state = state.wrapping_mul(1_103_515_245).wrapping_add(12_345);
            (state >> 16) as u8
        };
        let (w, h) = (37, 5);
        let values: Vec<u8> = (0..w * h * 3).map(|_| next()).collect();
        let write = |sep: &str, odd: bool| {
            let rows: Vec<String> = values
                .chunks(w * 3)
                .map(|row| {
                    let pixels: Vec<String> = row
                        .chunks(3)
                        .enumerate()
                        .map(|(i, p)| {
                            if odd && i % 5 == 1 {
                                format!("[ {}, {} ,{}]", p[0], p[1], p[2])
                            } else if odd && i % 7 == 3 {
                                format!("[0{},{},{}]", p[0] % 100, p[1], p[2])
                            } else {
                                format!("[{}{sep}{}{sep}{}]", p[0], p[1], p[2])
                            }
                        })
                        .collect();
                    format!("[{}]", pixels.join(sep))
                })
                .collect();
            format!("{{\"pixels\":[{}]}}", rows.join(sep))
        };
        let compact = parse(write(",", false).as_bytes()).unwrap();
        assert_eq!((compact.width, compact.height), (w as u32, h as u32));
        assert_eq!(compact.rgb, values);
        assert_eq!(parse(write(", ", false).as_bytes()).unwrap(), compact);
        let mixed = parse(write(",", true).as_bytes()).unwrap();
        let expected: Vec<u8> = values
            .chunks(3)
            .enumerate()
            .flat_map(|(i, p)| {
                let i = i % w;
                if i % 5 != 1 && i % 7 == 3 {
                    vec![p[0] % 100, p[1], p[2]]
                } else {
                    p.to_vec()
                }
            })
            .collect();
        assert_eq!(mixed.rgb, expected);
    }

    #[test]
    fn an_answer_fed_in_pieces_reads_as_a_whole() {
        let body = br#"{"pixels":[[[1,2,3],[40,50,60],[255,0,7]],[[9,8,7],[100,200,255],[0,0,0]]]}"#;
        let whole = parse(body).unwrap();
        // Every split point, including inside the key, a number and a pixel.
        for cut in 0..=body.len() {
            let mut reader = PixelReader::default();
            reader.feed(&body[..cut]).unwrap();
            reader.feed(&body[cut..]).unwrap();
            assert_eq!(reader.finish().unwrap(), whole, "cut at {cut}");
        }
        // Byte by byte, and a fault's position counted from the answer's start.
        let mut reader = PixelReader::default();
        for b in body.iter() {
            reader.feed(std::slice::from_ref(b)).unwrap();
        }
        assert_eq!(reader.finish().unwrap(), whole);
        let bad = br#"{"pixels":[[[1,2,3],[4,5,6,7]]]}"#;
        let direct = parse(bad).unwrap_err().to_string();
        for cut in 0..=bad.len() {
            let mut reader = PixelReader::default();
            let e = reader.feed(&bad[..cut]).and_then(|()| reader.feed(&bad[cut..])).and_then(|()| reader.finish().map(|_| ())).unwrap_err();
            assert_eq!(e.to_string(), direct, "cut at {cut}");
        }
        let mut cut_short = PixelReader::default();
        cut_short.feed(&body[..body.len() - 3]).unwrap();
        assert!(cut_short.finish().unwrap_err().to_string().contains("cut short"));
    }

    #[test]
    fn rejects_malformed_frames() {
        for (body, want) in [
            (&br#"{"pixels": [[[1, 2]]]}"#[..], "2 channels"),
            (br#"{"pixels": [[[1, 2, 3]], [[1, 2, 3], [4, 5, 6]]]}"#, "row 1 has 2 pixels"),
            (br#"{"pixels": [[[1, 2, 300]]]}"#, "above 255"),
            (br#"{"pixels": [[[1, 2, 3]]"#, "cut short"),
            (br#"{"other": 1}"#, "no `pixels`"),
            (br#"{"pixels": [[[1, -2, 3]]]}"#, "unexpected"),
            // The same faults written compactly, where the compact reader sees them first.
            (br#"{"pixels":[[[1,2],[1,2,3]]]}"#, "2 channels"),
            (br#"{"pixels":[[[1,2,3,4]]]}"#, "4 channels"),
            (br#"{"pixels":[[[1,2,1000]]]}"#, "above 255"),
            (br#"{"pixels":[[[1,2,3]],[[1,2,3],[4,5,6]]]}"#, "row 1 has 2 pixels"),
            (br#"{"pixels":[[[1,2,3]"#, "cut short"),
        ] {
            let e = parse(body).unwrap_err().to_string();
            assert!(e.contains(want), "{e} (wanted {want})");
        }
    }
}
