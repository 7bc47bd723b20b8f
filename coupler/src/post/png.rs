//! Colour maps of x–y fields as PNG (the paper's Fig. 6: the bed coloured by elevation, u_bed
//! and w_bed at one instant): an 8-bit RGB image written with stored (uncompressed) deflate
//! blocks, so that no image crate is needed.

/// A field on the x–y nodes (index i + nx j), drawn as one panel.
pub struct Panel<'a> {
    pub values: &'a [f64],
    pub nx: usize,
    pub ny: usize,
}

/// CRC-32 (ISO-HDLC, the PNG chunk checksum).
fn crc32(bytes: &[u8]) -> u32 {
    let mut c = 0xFFFF_FFFFu32;
    for &b in bytes {
        c ^= b as u32;
        for _ in 0..8 {
            c = if c & 1 != 0 { 0xEDB8_8320 ^ (c >> 1) } else { c >> 1 };
        }
    }
    !c
}

fn adler32(bytes: &[u8]) -> u32 {
    let (mut a, mut b) = (1u32, 0u32);
    for &x in bytes {
        a = (a + x as u32) % 65521;
        b = (b + a) % 65521;
    }
    (b << 16) | a
}

fn chunk(out: &mut Vec<u8>, kind: &[u8; 4], data: &[u8]) {
    out.extend_from_slice(&(data.len() as u32).to_be_bytes());
    let start = out.len();
    out.extend_from_slice(kind);
    out.extend_from_slice(data);
    let crc = crc32(&out[start..]);
    out.extend_from_slice(&crc.to_be_bytes());
}

/// An RGB image (`rgb.len() = 3 w h`, rows top to bottom) as a PNG file's bytes.
pub fn encode(w: usize, h: usize, rgb: &[u8]) -> Vec<u8> {
    assert_eq!(rgb.len(), 3 * w * h, "an RGB image of {w} × {h}");
    let mut raw = Vec::with_capacity((3 * w + 1) * h);
    for row in rgb.chunks(3 * w) {
        raw.push(0); // filter: none
        raw.extend_from_slice(row);
    }
    let mut z = vec![0x78, 0x01];
    let mut blocks = raw.chunks(65535).peekable();
    while let Some(b) = blocks.next() {
        z.push(u8::from(blocks.peek().is_none()));
        z.extend_from_slice(&(b.len() as u16).to_le_bytes());
        z.extend_from_slice(&(!(b.len() as u16)).to_le_bytes());
        z.extend_from_slice(b);
    }
    z.extend_from_slice(&adler32(&raw).to_be_bytes());
    let mut out = b"\x89PNG\r\n\x1a\n".to_vec();
    let mut ihdr = Vec::new();
    ihdr.extend_from_slice(&(w as u32).to_be_bytes());
    ihdr.extend_from_slice(&(h as u32).to_be_bytes());
    ihdr.extend_from_slice(&[8, 2, 0, 0, 0]); // 8 bits, RGB, deflate, no filter, no interlace
    chunk(&mut out, b"IHDR", &ihdr);
    chunk(&mut out, b"IDAT", &z);
    chunk(&mut out, b"IEND", &[]);
    out
}

/// A diverging blue–white–red map of s ∈ [0, 1].
fn colour(s: f64) -> [u8; 3] {
    let s = s.clamp(0.0, 1.0);
    let (lo, mid, hi) = ([59.0, 76.0, 192.0], [221.0, 221.0, 221.0], [180.0, 4.0, 38.0]);
    let (a, b, t) = if s < 0.5 { (lo, mid, 2.0 * s) } else { (mid, hi, 2.0 * s - 1.0) };
    std::array::from_fn(|c| (a[c] + (b[c] - a[c]) * t).round() as u8)
}

/// Panels side by side (x to the right, y up), each scaled to its own range and drawn with
/// `scale` pixels per node, 4 white pixels between them.
pub fn panels(panels: &[Panel<'_>], scale: usize) -> Vec<u8> {
    let gap = 4;
    let h = panels.iter().map(|p| p.ny).max().unwrap_or(1) * scale;
    let w: usize = panels.iter().map(|p| p.nx * scale + gap).sum::<usize>() - gap;
    let mut rgb = vec![255u8; 3 * w * h];
    let mut x0 = 0;
    for p in panels {
        let (lo, hi) = p.values.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), v| (l.min(*v), h.max(*v)));
        let span = if hi > lo { hi - lo } else { 1.0 };
        for j in 0..p.ny {
            for i in 0..p.nx {
                let c = colour((p.values[i + p.nx * j] - lo) / span);
                for dy in 0..scale {
                    for dx in 0..scale {
                        let (x, y) = (x0 + i * scale + dx, h - 1 - (j * scale + dy));
                        rgb[3 * (x + w * y)..3 * (x + w * y) + 3].copy_from_slice(&c);
                    }
                }
            }
        }
        x0 += p.nx * scale + gap;
    }
    encode(w, h, &rgb)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn checksums_match_their_standards() {
        // the CRC-32 and Adler-32 check values of "123456789"
        assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
        assert_eq!(adler32(b"123456789"), 0x091E_01DE);
    }

    #[test]
    fn a_png_has_its_signature_header_and_size() {
        let v: Vec<f64> = (0..12).map(|k| k as f64).collect();
        let png = panels(&[Panel { values: &v, nx: 4, ny: 3 }, Panel { values: &v, nx: 4, ny: 3 }], 2);
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
        assert_eq!(&png[12..16], b"IHDR");
        // two 8 × 6 panels with a 4-pixel gap
        assert_eq!(u32::from_be_bytes(png[16..20].try_into().unwrap()), 20);
        assert_eq!(u32::from_be_bytes(png[20..24].try_into().unwrap()), 6);
        assert_eq!(&png[png.len() - 8..png.len() - 4], b"IEND");
    }
}
