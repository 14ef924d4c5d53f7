//! GeoTIFF export of map rasters, plus a tiny drawing kit to style them.
//!
//! The writer emits a little-endian baseline TIFF 6.0 file (uncompressed
//! 8-bit RGB, strips of about 64 KiB) carrying GeoTIFF 1.0 tags that place
//! the image in a user-defined local metric frame. Only `std` is used so the
//! agent needs no imaging dependency.
//!
//! Axes: image rows go *down* while map y goes *up*. The tie point is the
//! top-left corner of the top-left pixel and, by the GeoTIFF convention, the
//! pixel scale's y is positive; a reader such as GDAL therefore reports a
//! negative y pixel size in its geotransform (see [`geotransform`]).

use std::fmt;

/// An RGB raster with where it lies in a local metric frame.
#[derive(Debug, Clone, PartialEq)]
pub struct GeoRaster {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Row-major RGB, 3 bytes per pixel, top row first.
    pub rgb: Vec<u8>,
    /// Size of a pixel on the ground (m); square pixels.
    pub pixel_size: f64,
    /// Map-frame coordinates (m, x east/forward, y north/left) of the
    /// top-left corner of the top-left pixel.
    pub top_left: [f64; 2],
    /// Name of the local frame, written as the GeoTIFF citation. Characters
    /// outside printable ASCII, and `|` (the GeoTIFF string terminator), are
    /// written as `_`.
    pub citation: String,
}

/// Why a raster could not be encoded.
#[derive(Debug, Clone, PartialEq)]
pub enum GeoTiffError {
    /// `rgb.len()` is not `width * height * 3`.
    BufferLength {
        /// The length the dimensions call for.
        expected: u64,
        /// The length given.
        actual: usize,
    },
    /// Width or height is zero; TIFF cannot hold an empty image.
    EmptyRaster,
    /// The pixel size is not a finite positive number.
    BadPixelSize(f64),
    /// A top-left coordinate is NaN or infinite.
    BadOrigin([f64; 2]),
    /// The file would not fit the 32-bit offsets of classic TIFF (4 GiB).
    TooLarge {
        /// Size the file would have needed, in bytes (at least this much).
        bytes: u64,
    },
}

impl fmt::Display for GeoTiffError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::BufferLength { expected, actual } => {
                write!(f, "RGB buffer has {actual} bytes, expected {expected}")
            }
            Self::EmptyRaster => write!(f, "raster has zero width or height"),
            Self::BadPixelSize(s) => write!(f, "pixel size {s} is not finite and positive"),
            Self::BadOrigin(o) => write!(f, "top-left corner {o:?} is not finite"),
            Self::TooLarge { bytes } => write!(f, "GeoTIFF of {bytes} bytes exceeds 4 GiB"),
        }
    }
}

impl std::error::Error for GeoTiffError {}

/// The GDAL geotransform a reader should derive from the file:
/// `[x0, pixel_size, 0, y0, 0, -pixel_size]`, so that map
/// `x = gt[0] + col * gt[1]` and `y = gt[3] + row * gt[5]` for pixel edges.
pub fn geotransform(raster: &GeoRaster) -> [f64; 6] {
    let [x0, y0] = raster.top_left;
    let s = raster.pixel_size;
    [x0, s, 0.0, y0, 0.0, -s]
}

// TIFF field types as (code, bytes per value).
const ASCII: (u16, u32) = (2, 1);
const SHORT: (u16, u32) = (3, 2);
const LONG: (u16, u32) = (4, 4);
const RATIONAL: (u16, u32) = (5, 8);
const DOUBLE: (u16, u32) = (12, 8);

/// Target strip size: the TIFF 6.0 recommendation (about 8 KiB) is dated;
/// 64 KiB keeps the strip table short while letting readers stream.
const STRIP_BYTES: u64 = 64 * 1024;

fn le16(v: &[u16]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}
fn le32(v: &[u32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}
fn le64(v: &[f64]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}
/// ASCII values carry the NUL terminator TIFF requires.
fn asciz(text: &str) -> Vec<u8> {
    [text.as_bytes(), &[0]].concat()
}

/// Rounds up to a word boundary, as TIFF wants for every offset.
fn even(n: u64) -> u64 {
    n + (n & 1)
}

/// Encodes `raster` as an uncompressed RGB GeoTIFF.
///
/// Layout: header, pixel strips, out-of-line tag values, then the single
/// IFD (like libtiff), so every offset is known before anything is written.
pub fn encode(raster: &GeoRaster) -> Result<Vec<u8>, GeoTiffError> {
    let (w, h) = (u64::from(raster.width), u64::from(raster.height));
    if w == 0 || h == 0 {
        return Err(GeoTiffError::EmptyRaster);
    }
    let s = raster.pixel_size;
    if !(s.is_finite() && s > 0.0) {
        return Err(GeoTiffError::BadPixelSize(s));
    }
    if !raster.top_left.iter().all(|v| v.is_finite()) {
        return Err(GeoTiffError::BadOrigin(raster.top_left));
    }
    // Checked before the buffer so a huge size is reported as such.
    // w * h < 2^64 but the factor 3 can overflow; saturating still says "too large".
    let image_len = (w * h).saturating_mul(3);
    if image_len > u64::from(u32::MAX) {
        return Err(GeoTiffError::TooLarge { bytes: image_len });
    }
    if raster.rgb.len() as u64 != image_len {
        return Err(GeoTiffError::BufferLength {
            expected: image_len,
            actual: raster.rgb.len(),
        });
    }

    let row_len = w * 3;
    let rows_per_strip = (STRIP_BYTES / row_len).clamp(1, h);
    let strips = h.div_ceil(rows_per_strip);
    let strip_len = rows_per_strip * row_len;
    // Pixel data starts right after the 8-byte header; strips are contiguous.
    let offsets: Vec<u32> = (0..strips).map(|i| (8 + i * strip_len) as u32).collect();
    let counts: Vec<u32> = (0..strips)
        .map(|i| (image_len - i * strip_len).min(strip_len) as u32)
        .collect();

    let citation = raster
        .citation
        .replace(|c: char| !(' '..='~').contains(&c) || c == '|', "_");
    let geo_ascii = format!("{citation}|");
    if geo_ascii.len() > usize::from(u16::MAX) {
        let bytes = geo_ascii.len() as u64; // a GeoKey count is 16-bit
        return Err(GeoTiffError::TooLarge { bytes });
    }
    // GeoKeyDirectory: header (version 1, revision 1.0, key count), then
    // (id, location, count, value) per key, sorted by id.
    #[rustfmt::skip]
    let geo_keys: [u16; 20] = [
        1, 1, 0, 4,
        // GTModelTypeGeoKey = user-defined. GDAL 3.6 turns any model that is
        // neither projected, geographic nor geocentric into a LOCAL_CS
        // (ENGCRS in WKT2) named by GTCitation, with its unit taken from
        // ProjLinearUnits; verified with gdalinfo in the tests.
        1024, 0, 1, 32767,
        // GTRasterTypeGeoKey = PixelIsArea: the tie point is a pixel corner.
        1025, 0, 1, 1,
        // GTCitationGeoKey: the frame name, stored in GeoAsciiParams.
        1026, 34737, geo_ascii.len() as u16, 0,
        // ProjLinearUnitsGeoKey = EPSG 9001 metre.
        3076, 0, 1, 9001,
    ];
    // (tag, type, little-endian value bytes), in the ascending tag order
    // TIFF 6.0 requires.
    let [x0, y0] = raster.top_left;
    let entries: [(u16, (u16, u32), Vec<u8>); 18] = [
        (256, LONG, le32(&[raster.width])),
        (257, LONG, le32(&[raster.height])),
        (258, SHORT, le16(&[8, 8, 8])), // BitsPerSample
        (259, SHORT, le16(&[1])),       // no compression
        (262, SHORT, le16(&[2])),       // RGB
        (273, LONG, le32(&offsets)),
        (277, SHORT, le16(&[3])), // SamplesPerPixel
        (278, LONG, le32(&[rows_per_strip as u32])),
        (279, LONG, le32(&counts)),
        // Print resolution means nothing for a map (the ground scale is in
        // the GeoTIFF tags); 72 dpi is what viewers assume anyway.
        (282, RATIONAL, le32(&[72, 1])),
        (283, RATIONAL, le32(&[72, 1])),
        (284, SHORT, le16(&[1])), // chunky RGBRGB...
        (296, SHORT, le16(&[2])), // inch
        (305, ASCII, asciz("rescue-agent")),
        (33550, DOUBLE, le64(&[s, s, 0.0])),
        (33922, DOUBLE, le64(&[0.0, 0.0, 0.0, x0, y0, 0.0])),
        (34735, SHORT, le16(&geo_keys)),
        (34737, ASCII, asciz(&geo_ascii)),
    ];

    // Values of at most 4 bytes live in the entry itself, not out of line.
    let out_of_line = |d: &Vec<u8>| if d.len() > 4 { even(d.len() as u64) } else { 0 };
    let values_start = 8 + even(image_len);
    let ifd_start = values_start + entries.iter().map(|e| out_of_line(&e.2)).sum::<u64>();
    let total = ifd_start + 2 + 12 * entries.len() as u64 + 4;
    if total > u64::from(u32::MAX) {
        return Err(GeoTiffError::TooLarge { bytes: total });
    }

    let mut out = Vec::with_capacity(total as usize);
    out.extend_from_slice(b"II*\0");
    out.extend_from_slice(&(ifd_start as u32).to_le_bytes());
    out.extend_from_slice(&raster.rgb);
    out.resize(values_start as usize, 0);
    let mut fields = Vec::with_capacity(entries.len());
    for (_, _, data) in &entries {
        if data.len() > 4 {
            fields.push((out.len() as u32).to_le_bytes());
            out.extend_from_slice(data);
            out.resize(even(out.len() as u64) as usize, 0);
        } else {
            // Inline values are left-justified in the 4-byte field.
            let mut field = [0u8; 4];
            field[..data.len()].copy_from_slice(data);
            fields.push(field);
        }
    }
    out.extend_from_slice(&(entries.len() as u16).to_le_bytes());
    for ((tag, (kind, size), data), field) in entries.iter().zip(fields) {
        out.extend_from_slice(&tag.to_le_bytes());
        out.extend_from_slice(&kind.to_le_bytes());
        out.extend_from_slice(&(data.len() as u32 / size).to_le_bytes());
        out.extend_from_slice(&field);
    }
    out.extend_from_slice(&0u32.to_le_bytes()); // no further IFD
    debug_assert_eq!(out.len() as u64, total);
    Ok(out)
}

/// An RGB image to draw map symbols on, in the same layout as
/// [`GeoRaster::rgb`].
///
/// Drawing coordinates are in pixels with pixel `(i, j)` covering the square
/// `[i, i+1) x [j, j+1)`, the same convention as the GeoTIFF (PixelIsArea),
/// so map coordinates convert with `((x - x0) / s, (y0 - y) / s)`. A shape
/// paints the pixels whose centres it covers.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Canvas {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Row-major RGB, 3 bytes per pixel, top row first.
    pub rgb: Vec<u8>,
}

/// 5x7 digit glyphs, one byte per row, top row first, bit 4 = left column.
const FONT: [[u8; 7]; 10] = [
    [0x0E, 0x11, 0x13, 0x15, 0x19, 0x11, 0x0E], // 0
    [0x04, 0x0C, 0x04, 0x04, 0x04, 0x04, 0x0E], // 1
    [0x0E, 0x11, 0x01, 0x02, 0x04, 0x08, 0x1F], // 2
    [0x1F, 0x02, 0x04, 0x02, 0x01, 0x11, 0x0E], // 3
    [0x02, 0x06, 0x0A, 0x12, 0x1F, 0x02, 0x02], // 4
    [0x1F, 0x10, 0x1E, 0x01, 0x01, 0x11, 0x0E], // 5
    [0x06, 0x08, 0x10, 0x1E, 0x11, 0x11, 0x0E], // 6
    [0x1F, 0x01, 0x02, 0x04, 0x08, 0x08, 0x08], // 7
    [0x0E, 0x11, 0x11, 0x0E, 0x11, 0x11, 0x0E], // 8
    [0x0E, 0x11, 0x11, 0x0F, 0x01, 0x02, 0x0C], // 9
];
const GLYPH_W: u32 = 5;
const GLYPH_H: u32 = 7;

/// Decimal digits of `n`, most significant first.
fn digits(n: u32) -> Vec<usize> {
    n.to_string()
        .bytes()
        .map(|b| usize::from(b - b'0'))
        .collect()
}

/// Size in pixels `[width, height]` of `n` as drawn by [`Canvas::number`].
pub fn number_size(n: u32, scale: u32) -> [u32; 2] {
    let k = digits(n).len() as u32;
    let scale = scale.max(1);
    [(k * GLYPH_W + (k - 1)) * scale, GLYPH_H * scale]
}

/// Distance from `p` to the segment `a`-`b` (a point when `a == b`).
fn dist_to_segment(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let d = [b[0] - a[0], b[1] - a[1]];
    let len2 = d[0] * d[0] + d[1] * d[1];
    let t = if len2 > 0.0 {
        (((p[0] - a[0]) * d[0] + (p[1] - a[1]) * d[1]) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (p[0] - a[0] - t * d[0]).hypot(p[1] - a[1] - t * d[1])
}

impl Canvas {
    /// A canvas filled with one colour. Panics if its buffer would not fit
    /// in memory addresses.
    pub fn new(width: u32, height: u32, fill: [u8; 3]) -> Self {
        let n = (width as usize)
            .checked_mul(height as usize)
            .expect("canvas too large");
        Self {
            width,
            height,
            rgb: fill.repeat(n),
        }
    }

    /// Paints one pixel; pixels outside the canvas are ignored so shapes may
    /// run off the edge.
    pub fn set(&mut self, x: i64, y: i64, colour: [u8; 3]) {
        if (0..i64::from(self.width)).contains(&x) && (0..i64::from(self.height)).contains(&y) {
            let i = (y as usize * self.width as usize + x as usize) * 3;
            self.rgb[i..i + 3].copy_from_slice(&colour);
        }
    }

    /// The colour of one pixel. Panics if `(x, y)` is outside the canvas.
    pub fn get(&self, x: u32, y: u32) -> [u8; 3] {
        assert!(
            x < self.width && y < self.height,
            "pixel ({x}, {y}) outside canvas"
        );
        let i = (y as usize * self.width as usize + x as usize) * 3;
        [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]]
    }

    /// Paints every pixel in the box `lo`..`hi` whose centre satisfies
    /// `inside`; the box is clipped to the canvas first so off-canvas or
    /// non-finite shapes cost nothing.
    fn fill_where(
        &mut self,
        lo: [f64; 2],
        hi: [f64; 2],
        colour: [u8; 3],
        inside: impl Fn([f64; 2]) -> bool,
    ) {
        let x0 = lo[0].floor().max(0.0) as i64;
        let y0 = lo[1].floor().max(0.0) as i64;
        let x1 = (hi[0].ceil() as i64).min(i64::from(self.width));
        let y1 = (hi[1].ceil() as i64).min(i64::from(self.height));
        for y in y0..y1 {
            for x in x0..x1 {
                if inside([x as f64 + 0.5, y as f64 + 0.5]) {
                    self.set(x, y, colour);
                }
            }
        }
    }

    /// Paints the `size` x `size` square with top-left pixel `(x, y)`.
    fn fill_rect(&mut self, x: i64, y: i64, size: i64, colour: [u8; 3]) {
        for (dx, dy) in (0..size).flat_map(|dx| (0..size).map(move |dy| (dx, dy))) {
            self.set(x + dx, y + dy, colour);
        }
    }

    /// A thick line with round caps between two points (pixel coordinates).
    /// Widths under 1 px are drawn 1 px wide so the line stays unbroken, and
    /// the pixels holding both endpoints are always painted.
    pub fn line(&mut self, from: [f64; 2], to: [f64; 2], width_px: f64, colour: [u8; 3]) {
        let half = (width_px / 2.0).max(0.5);
        let lo = [from[0].min(to[0]) - half, from[1].min(to[1]) - half];
        let hi = [from[0].max(to[0]) + half, from[1].max(to[1]) + half];
        self.fill_where(lo, hi, colour, |p| dist_to_segment(p, from, to) <= half);
        for p in [from, to] {
            if p[0].is_finite() && p[1].is_finite() {
                self.set(p[0].floor() as i64, p[1].floor() as i64, colour);
            }
        }
    }

    /// A filled disc: pixels whose centre is within `radius_px` of `centre`.
    pub fn disc(&mut self, centre: [f64; 2], radius_px: f64, colour: [u8; 3]) {
        let (lo, hi) = (centre.map(|c| c - radius_px), centre.map(|c| c + radius_px));
        self.fill_where(lo, hi, colour, |p| {
            dist_to_segment(p, centre, centre) <= radius_px
        });
    }

    /// A circle outline whose stroke, `thickness_px` wide (at least 1 px so
    /// it has no gaps), is centred on `radius_px`, like an SVG stroke.
    pub fn ring(&mut self, centre: [f64; 2], radius_px: f64, thickness_px: f64, colour: [u8; 3]) {
        let half = (thickness_px / 2.0).max(0.5);
        let reach = radius_px + half;
        let (lo, hi) = (centre.map(|c| c - reach), centre.map(|c| c + reach));
        self.fill_where(lo, hi, colour, |p| {
            (dist_to_segment(p, centre, centre) - radius_px).abs() <= half
        });
    }

    /// Draws the decimal digits of `n` centred on `centre` with the built-in
    /// 5x7 font, each font pixel a `scale` x `scale` block (`scale` 0 counts
    /// as 1), one font pixel between digits. The text occupies
    /// [`number_size`] pixels from the top-left corner `round(centre - size / 2)`.
    pub fn number(&mut self, centre: [f64; 2], n: u32, scale: u32, colour: [u8; 3]) {
        let scale = scale.max(1);
        let [w, h] = number_size(n, scale);
        let x0 = (centre[0] - f64::from(w) / 2.0).round() as i64;
        let y0 = (centre[1] - f64::from(h) / 2.0).round() as i64;
        let (s, pitch) = (i64::from(scale), i64::from((GLYPH_W + 1) * scale));
        for (k, d) in digits(n).into_iter().enumerate() {
            let gx = x0 + k as i64 * pitch;
            for (row, bits) in FONT[d].iter().enumerate() {
                for col in 0..GLYPH_W as i64 {
                    if bits & (0x10 >> col) != 0 {
                        self.fill_rect(gx + col * s, y0 + row as i64 * s, s, colour);
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tiff::{ColorType, decoder::Decoder, decoder::DecodingResult, tags::Tag};

    /// A raster whose neighbouring pixels differ in some channel.
    fn gradient(width: u32, height: u32) -> GeoRaster {
        let px = |i: u32| [i % width * 7 + i / width, i / width * 5, i / 3].map(|v| v as u8);
        GeoRaster {
            width,
            height,
            rgb: (0..width * height).flat_map(px).collect(),
            pixel_size: 0.25,
            top_left: [12.5, -3.75],
            citation: "rescue map frame".into(),
        }
    }

    /// Decodes with the `tiff` crate, checks pixels and every GeoTIFF tag,
    /// and returns the number of strips.
    fn roundtrip(r: &GeoRaster) -> usize {
        let mut dec = Decoder::new(std::io::Cursor::new(encode(r).unwrap())).unwrap();
        assert_eq!(dec.dimensions().unwrap(), (r.width, r.height));
        assert_eq!(dec.colortype().unwrap(), ColorType::RGB(8));
        let software = dec.get_tag_ascii_string(Tag::Software).unwrap();
        assert_eq!(software, "rescue-agent");
        let (s, [x0, y0]) = (r.pixel_size, r.top_left);
        let scale = dec.get_tag_f64_vec(Tag::Unknown(33550)).unwrap();
        assert_eq!(scale, [s, s, 0.0]);
        let tie = dec.get_tag_f64_vec(Tag::Unknown(33922)).unwrap();
        assert_eq!(tie, [0.0, 0.0, 0.0, x0, y0, 0.0]);
        let n = r.citation.len() as u16 + 1;
        #[rustfmt::skip]
        let keys = [1, 1, 0, 4, 1024, 0, 1, 32767, 1025, 0, 1, 1, 1026, 34737, n, 0, 3076, 0, 1, 9001];
        assert_eq!(dec.get_tag_u16_vec(Tag::Unknown(34735)).unwrap(), keys);
        let ascii = dec.get_tag_ascii_string(Tag::Unknown(34737)).unwrap();
        assert_eq!(ascii, format!("{}|", r.citation));
        let strips = dec.get_tag_u32_vec(Tag::StripOffsets).unwrap().len();
        let image = dec.read_image().unwrap();
        assert!(
            matches!(image, DecodingResult::U8(px) if px == r.rgb),
            "pixels differ"
        );
        strips
    }

    #[test]
    fn roundtrip_single_and_many_strips() {
        assert_eq!(roundtrip(&gradient(173, 91)), 1);
        // 3633 bytes a row -> 18 rows a strip -> 17 strips, the last short.
        assert_eq!(roundtrip(&gradient(1211, 301)), 17);
        // A row longer than the strip target still gets one row per strip.
        assert_eq!(roundtrip(&gradient(23_000, 3)), 3);
    }

    #[test]
    fn rejects_bad_rasters() {
        let with = |edit: &dyn Fn(&mut GeoRaster)| {
            let mut r = gradient(10, 10);
            edit(&mut r);
            encode(&r).unwrap_err()
        };
        let short = with(&|r| r.rgb.truncate(299));
        assert!(matches!(
            short,
            GeoTiffError::BufferLength {
                expected: 300,
                actual: 299
            }
        ));
        assert_eq!(with(&|r| r.width = 0), GeoTiffError::EmptyRaster);
        assert_eq!(with(&|r| r.height = 0), GeoTiffError::EmptyRaster);
        for s in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            let err = with(&|r| r.pixel_size = s);
            assert!(matches!(err, GeoTiffError::BadPixelSize(_)));
        }
        let err = with(&|r| r.top_left[1] = f64::NAN);
        assert!(matches!(err, GeoTiffError::BadOrigin(_)));
        // No 4.8 GB buffer needed: the size is checked before the buffer.
        let err = with(&|r| (r.width, r.height) = (40_000, 40_000));
        assert!(matches!(err, GeoTiffError::TooLarge { .. }));
    }

    #[test]
    fn header_and_ifd_order() {
        let mut r = gradient(5, 3);
        r.citation = "bad|name é".into();
        let b = encode(&r).unwrap();
        let u16_at = |at: usize| u16::from_le_bytes([b[at], b[at + 1]]) as usize;
        let u32_at = |at: usize| u32::from_le_bytes(b[at..at + 4].try_into().unwrap()) as usize;
        assert_eq!(&b[..4], b"II*\0");
        let (ifd, n) = (u32_at(4), u16_at(u32_at(4)));
        assert_eq!(ifd % 2, 0, "IFD not word-aligned");
        assert_eq!(ifd + 2 + 12 * n + 4, b.len(), "IFD should end the file");
        assert_eq!(u32_at(ifd + 2 + 12 * n), 0, "expected a single IFD");
        let mut tags = Vec::new();
        for e in (0..n).map(|i| ifd + 2 + 12 * i) {
            tags.push(u16_at(e));
            let size = [0, 1, 1, 2, 4, 8, 0, 0, 0, 0, 0, 0, 8][u16_at(e + 2)];
            let (len, at) = (size * u32_at(e + 4), u32_at(e + 8));
            assert!(len > 0, "tag {} has a bad type or count", u16_at(e));
            let aligned = len <= 4 || (at % 2 == 0 && at + len <= ifd);
            assert!(aligned, "tag {} value misplaced", u16_at(e));
        }
        assert!(
            tags.is_sorted_by(|a, b| a < b),
            "tags out of order: {tags:?}"
        );
        let geo = [33550, 33922, 34735, 34737];
        assert!(geo.iter().all(|t| tags.contains(t)));
        // Pixels start right after the header; the citation was sanitised.
        assert_eq!(&b[8..11], &r.rgb[..3]);
        assert!(b.windows(12).any(|w| w == b"bad_name _|\0"));
    }

    #[test]
    fn geotransform_flips_y() {
        let gt = geotransform(&gradient(2, 2));
        assert_eq!(gt, [12.5, 0.25, 0.0, -3.75, 0.0, -0.25]);
    }

    /// Coordinates of the pixels that differ from the black background.
    fn ink(c: &Canvas) -> Vec<(u32, u32)> {
        let all = (0..c.height).flat_map(|y| (0..c.width).map(move |x| (x, y)));
        all.filter(|&(x, y)| c.get(x, y) != [0; 3]).collect()
    }

    #[test]
    fn number_stays_in_its_box_and_numbers_differ() {
        let mut c = Canvas::new(100, 40, [0; 3]);
        c.number([50.0, 20.0], 8018, 2, [255; 3]);
        assert_eq!(number_size(8018, 2), [46, 14]);
        // Box is x 27..73, y 13..27; the outer 8s reach all four edges.
        let px = ink(&c);
        let in_box = |&(x, y): &(u32, u32)| (27..73).contains(&x) && (13..27).contains(&y);
        assert!(px.iter().all(in_box));
        assert!(px.iter().any(|p| p.0 == 27) && px.iter().any(|p| p.0 == 72));
        assert!(px.iter().any(|p| p.1 == 13) && px.iter().any(|p| p.1 == 26));
        let mut seen = std::collections::HashSet::new();
        for n in (0..=120).chain([u32::MAX]) {
            let mut c = Canvas::new(80, 12, [0; 3]);
            c.number([40.0, 6.0], n, 1, [9; 3]);
            assert!(seen.insert(c.rgb), "{n} looks like another number");
        }
    }

    #[test]
    fn line_touches_endpoints_and_has_width() {
        let mut c = Canvas::new(50, 30, [0; 3]);
        c.line([3.2, 4.7], [40.9, 25.1], 1.0, [1, 2, 3]);
        assert_eq!((c.get(3, 4), c.get(40, 25)), ([1, 2, 3], [1, 2, 3]));
        assert_eq!((c.get(3, 25), c.get(45, 4)), ([0; 3], [0; 3]));
        // Every column between the ends is painted somewhere: no gaps.
        assert!((3..=40).all(|x| (0..30).any(|y| c.get(x, y) != [0; 3])));
        let mut c = Canvas::new(30, 30, [0; 3]);
        c.line([5.0, 10.5], [25.0, 10.5], 5.0, [7; 3]);
        let rows: Vec<u32> = (0..30).filter(|&y| c.get(15, y) != [0; 3]).collect();
        assert_eq!(rows, [8, 9, 10, 11, 12]);
    }

    #[test]
    fn disc_and_ring_respect_radius() {
        let dist =
            |x: u32, y: u32, c: [f64; 2]| dist_to_segment([x, y].map(|v| v as f64 + 0.5), c, c);
        let (centre, r) = ([20.3, 18.6], 6.0);
        let mut c = Canvas::new(40, 40, [0; 3]);
        c.disc(centre, r, [5; 3]);
        // A pixel square lies within 0.71 px of its centre.
        let px = ink(&c);
        assert!(px.iter().all(|&(x, y)| dist(x, y, centre) <= r + 0.71));
        let inner = (0..40).flat_map(|y| (0..40).map(move |x| (x, y)));
        let mut inner = inner.filter(|&(x, y)| dist(x, y, centre) < r - 0.71);
        assert!(inner.all(|p| px.contains(&p)));
        let area = std::f64::consts::PI * r * r;
        assert!((px.len() as f64 - area).abs() < 0.1 * area);

        let mut c = Canvas::new(40, 40, [0; 3]);
        c.ring([20.0, 20.0], 10.0, 2.0, [5; 3]);
        let on_ring = |&(x, y): &(u32, u32)| (dist(x, y, [20.0; 2]) - 10.0).abs() <= 1.0;
        assert!(ink(&c).iter().all(on_ring));
        assert_eq!((c.get(20, 20), c.get(29, 19)), ([0; 3], [5; 3]));
        c.set(-1, 5, [1; 3]); // off-canvas: ignored, no panic
        c.set(5, 40, [1; 3]);
    }

    #[test]
    fn gdalinfo_reads_local_frame() {
        let path = std::env::temp_dir().join(format!("geotiff-{}.tif", std::process::id()));
        std::fs::write(&path, encode(&gradient(173, 91)).unwrap()).unwrap();
        let run = |wkt: &str| {
            let args = [
                std::ffi::OsStr::new("-wkt_format"),
                wkt.as_ref(),
                path.as_ref(),
            ];
            let out = std::process::Command::new("gdalinfo").args(args).output()?;
            // Any warning (e.g. an unknown or malformed tag) counts as failure.
            let stderr = String::from_utf8_lossy(&out.stderr);
            assert!(out.status.success() && stderr.is_empty(), "{stderr}");
            Ok::<_, std::io::Error>(String::from_utf8_lossy(&out.stdout).into_owned())
        };
        let (wkt2, wkt1) = (run("WKT2"), run("WKT1"));
        let _ = std::fs::remove_file(&path);
        let (Ok(wkt2), Ok(wkt1)) = (wkt2, wkt1) else {
            // Straight to stderr: libtest captures eprintln! in passing tests.
            let loud = "\n*** gdalinfo not found: install gdal-bin ***\n";
            let _ = std::io::Write::write_all(&mut std::io::stderr(), loud.as_bytes());
            let required = std::env::var("REQUIRE_GDAL").is_ok_and(|v| v == "1");
            assert!(!required, "REQUIRE_GDAL=1 but gdalinfo could not run");
            return;
        };
        eprintln!("{wkt2}\n{wkt1}");
        assert!(wkt2.contains("Size is 173, 91"));
        assert!(wkt2.contains("Origin = (12.500000000000000,-3.750000000000000)"));
        assert!(wkt2.contains("Pixel Size = (0.250000000000000,-0.250000000000000)"));
        assert!(wkt2.contains("ENGCRS[\"rescue map frame\""));
        assert!(wkt2.contains("AREA_OR_POINT=Area"));
        // WKT1 is pretty-printed; join its lines to match one clause.
        let wkt1: String = wkt1.lines().map(str::trim).collect();
        let local = r#"LOCAL_CS["rescue map frame",UNIT["metre",1,AUTHORITY["EPSG","9001"]]"#;
        assert!(wkt1.contains(local), "not a LOCAL_CS in metres");
    }
}
