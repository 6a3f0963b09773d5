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
    let key = memchr::memmem::find(body, b"\"pixels\"").ok_or_else(|| PixelError("the answer has no `pixels` field".into()))?;
    let mut i = key + b"\"pixels\"".len();
    while i < body.len() && (body[i].is_ascii_whitespace() || body[i] == b':') {
        i += 1;
    }
    if body.get(i) != Some(&b'[') {
        return Err(PixelError("`pixels` is not a list".into()));
    }
    let mut rgb: Vec<u8> = Vec::with_capacity(body.len() / 4);
    let mut depth = 0usize;
    let (mut width, mut height) = (0usize, 0usize);
    let mut row_pixels = 0usize;
    let mut channels = 0usize;
    let mut value: Option<u32> = None;
    let err = |at: usize, what: &str| PixelError(format!("byte {at}: {what}"));
    while i < body.len() {
        // Nearly every byte is inside a pixel written compactly (`[r,g,b]`, as FastAPI writes
        // numpy's lists): read those whole; anything else goes through the general scan below.
        if depth == 2 && body[i] == b'[' {
            if let Some((pixel, next)) = compact_pixel(body, i) {
                rgb.extend_from_slice(&pixel);
                row_pixels += 1;
                i = next;
                continue;
            }
        }
        let b = body[i];
        match b {
            b'0'..=b'9' => {
                let v = value.unwrap_or(0) * 10 + u32::from(b - b'0');
                if v > 255 {
                    return Err(err(i, "a channel value above 255"));
                }
                value = Some(v);
            }
            b',' | b']' | b' ' | b'\n' | b'\r' | b'\t' => {
                if let Some(v) = value.take() {
                    if depth != 3 {
                        return Err(err(i, "a number outside a pixel"));
                    }
                    rgb.push(v as u8);
                    channels += 1;
                }
                if b == b']' {
                    match depth {
                        3 => {
                            if channels != 3 {
                                return Err(err(i, &format!("a pixel with {channels} channels (expected r, g, b)")));
                            }
                            channels = 0;
                            row_pixels += 1;
                        }
                        2 => {
                            if height == 0 {
                                width = row_pixels;
                            } else if row_pixels != width {
                                return Err(err(i, &format!("row {height} has {row_pixels} pixels, row 0 has {width}")));
                            }
                            height += 1;
                            row_pixels = 0;
                        }
                        1 => {
                            if width == 0 || height == 0 {
                                return Err(PixelError("an empty frame".into()));
                            }
                            return Ok(Frame { width: width as u32, height: height as u32, rgb });
                        }
                        _ => return Err(err(i, "unbalanced brackets")),
                    }
                    depth -= 1;
                }
            }
            b'[' => {
                depth += 1;
                if depth > 3 {
                    return Err(err(i, "lists nested deeper than rows × pixels × channels"));
                }
            }
            _ => return Err(err(i, &format!("unexpected {:?}", char::from(b)))),
        }
        i += 1;
    }
    Err(PixelError("the pixel list is cut short".into()))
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
