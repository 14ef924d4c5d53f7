//! Plain CDR (XCDR1), the encoding ROS 2's rmw_fastrtps and rmw_cyclonedds put in bags.
//!
//! A message is a 4-byte encapsulation header (`00 01` little-endian or `00 00` big-endian,
//! then 2 option bytes), then the fields in order. Each primitive is aligned to its own size,
//! counted from the first byte *after* the header, so an `f64` after a 1-byte string sits at
//! body offset 8, i.e. byte 12 of the message. Offsets in errors count from byte 0 of the
//! whole message (header included), because that is what a hex dump of the payload shows.

use thiserror::Error;

/// Length of the encapsulation header that precedes the CDR body.
const HEADER_LEN: usize = 4;

/// Why a CDR message could not be read.
#[derive(Debug, Error, PartialEq)]
pub enum CdrError {
    /// The payload cannot even hold the encapsulation header.
    #[error("message is {len} bytes, too short for the 4-byte CDR encapsulation header")]
    NoHeader {
        /// Payload length in bytes.
        len: usize,
    },
    /// The header names a representation other than plain CDR (e.g. XCDR2 or PL_CDR).
    #[error(
        "unsupported CDR encapsulation {id:#06x}: only plain CDR (0x0000 big-endian, 0x0001 little-endian) is read"
    )]
    Encapsulation {
        /// The 16-bit representation identifier from the header.
        id: u16,
    },
    /// A field (or its alignment padding) runs past the end of the payload.
    #[error("{field}: {what} at byte {offset} runs past the message's {len} bytes")]
    Truncated {
        /// Dotted field path, e.g. `LaserScan.ranges`.
        field: String,
        /// What was being read, e.g. `float32` or `sequence of 12 float32`.
        what: String,
        /// Byte offset in the whole message where the value starts.
        offset: usize,
        /// Whole message length in bytes.
        len: usize,
    },
    /// A string is missing its NUL terminator or is not UTF-8.
    #[error("{field}: string at byte {offset} {problem}")]
    BadString {
        /// Dotted field path.
        field: String,
        /// Byte offset of the string's length prefix in the whole message.
        offset: usize,
        /// What is wrong with it.
        problem: &'static str,
    },
}

impl CdrError {
    /// Prefixes the field path with the message type, so shared sub-decoders (e.g. `header`)
    /// can use short static names and only the error path pays for the formatting.
    pub fn in_type(mut self, type_name: &str) -> Self {
        if let CdrError::Truncated { field, .. } | CdrError::BadString { field, .. } = &mut self {
            *field = format!("{type_name}.{field}");
        }
        self
    }
}

/// A fixed-size primitive that CDR aligns to its own size.
trait Primitive: Sized + Copy {
    const NAME: &'static str;
    const SIZE: usize;
    fn from_bytes(b: &[u8], little: bool) -> Self;
    fn to_le(self) -> Vec<u8>;
}

// One line per CDR primitive: the trait impl plus the reader's and writer's method for it.
macro_rules! primitive {
    ($t:ident, $name:literal) => {
        impl Primitive for $t {
            const NAME: &'static str = $name;
            const SIZE: usize = std::mem::size_of::<$t>();
            fn from_bytes(b: &[u8], little: bool) -> Self {
                let a = b.try_into().expect("slice length checked by take()");
                if little {
                    <$t>::from_le_bytes(a)
                } else {
                    <$t>::from_be_bytes(a)
                }
            }
            fn to_le(self) -> Vec<u8> {
                self.to_le_bytes().to_vec()
            }
        }
        impl CdrReader<'_> {
            #[doc = concat!("Reads a `", $name, "`, after padding to its size.")]
            pub fn $t(&mut self, field: &str) -> Result<$t, CdrError> {
                self.prim(field)
            }
        }
        impl CdrWriter {
            #[doc = concat!("Writes a `", $name, "`, after padding to its size.")]
            pub fn $t(&mut self, v: $t) {
                self.prim(v)
            }
        }
    };
}
primitive!(u8, "uint8");
primitive!(i32, "int32");
primitive!(u32, "uint32");
primitive!(f32, "float32");
primitive!(f64, "float64");

/// Reads one CDR message field by field; every method takes the field's name for errors.
#[derive(Debug)]
pub struct CdrReader<'a> {
    /// The whole message, header included.
    data: &'a [u8],
    /// Read position in `data` (always >= `HEADER_LEN`).
    pos: usize,
    little: bool,
}

impl<'a> CdrReader<'a> {
    /// Checks the encapsulation header and positions the reader at the start of the body.
    pub fn new(data: &'a [u8]) -> Result<Self, CdrError> {
        if data.len() < HEADER_LEN {
            return Err(CdrError::NoHeader { len: data.len() });
        }
        let little = match u16::from_be_bytes([data[0], data[1]]) {
            0x0000 => false,
            0x0001 => true,
            id => return Err(CdrError::Encapsulation { id }),
        };
        Ok(Self {
            data,
            pos: HEADER_LEN,
            little,
        })
    }

    /// Whether the message is little-endian (`CDR_LE`).
    pub fn is_little_endian(&self) -> bool {
        self.little
    }

    /// Bytes left after the current position (trailing padding counts too).
    pub fn remaining(&self) -> usize {
        self.data.len() - self.pos
    }

    fn truncated(&self, field: &str, what: String, offset: usize) -> CdrError {
        let len = self.data.len();
        CdrError::Truncated {
            field: field.to_owned(),
            what,
            offset,
            len,
        }
    }

    /// Skips padding to `align` (relative to the body), then takes `size` bytes.
    fn take(
        &mut self,
        field: &str,
        what: &str,
        align: usize,
        size: usize,
    ) -> Result<&'a [u8], CdrError> {
        let body = self.pos - HEADER_LEN;
        let start = self.pos + (align - body % align) % align;
        match start.checked_add(size) {
            Some(end) if end <= self.data.len() => {
                self.pos = end;
                Ok(&self.data[start..end])
            }
            _ => Err(self.truncated(field, what.to_owned(), start.min(self.data.len()))),
        }
    }

    fn prim<T: Primitive>(&mut self, field: &str) -> Result<T, CdrError> {
        let b = self.take(field, T::NAME, T::SIZE, T::SIZE)?;
        Ok(T::from_bytes(b, self.little))
    }

    /// Reads a string: `uint32` length including the NUL, the bytes, the NUL.
    /// A length of 0 is taken as the empty string, as some writers emit it.
    pub fn string(&mut self, field: &str) -> Result<String, CdrError> {
        let len = self.u32(field)? as usize;
        let offset = self.pos - 4;
        if len == 0 {
            return Ok(String::new());
        }
        if len > self.remaining() {
            return Err(self.truncated(field, format!("string of {len} bytes"), offset));
        }
        let bytes = self.take(field, "string", 1, len)?;
        let bad = |problem| CdrError::BadString {
            field: field.to_owned(),
            offset,
            problem,
        };
        let (text, nul) = bytes.split_at(len - 1);
        if nul != [0] {
            return Err(bad("is not NUL-terminated"));
        }
        String::from_utf8(text.to_vec()).map_err(|_| bad("is not UTF-8"))
    }

    /// Reads a sequence's `uint32` element count and checks that `count` elements of at least
    /// `min_elem_size` bytes fit in what is left, so a corrupt count fails here instead of
    /// driving a huge allocation. `elem` names the element type for the error.
    pub fn sequence_len(
        &mut self,
        field: &str,
        elem: &str,
        min_elem_size: usize,
    ) -> Result<usize, CdrError> {
        let count = self.u32(field)? as usize;
        if count.saturating_mul(min_elem_size) > self.remaining() {
            let what = format!("sequence of {count} {elem}");
            return Err(self.truncated(field, what, self.pos - 4));
        }
        Ok(count)
    }

    fn prims<T: Primitive>(&mut self, field: &str, count: usize) -> Result<Vec<T>, CdrError> {
        // Elements of one primitive type are contiguous once the first is aligned.
        let what = format!("{count} {}", T::NAME);
        let bytes = self.take(field, &what, T::SIZE, count * T::SIZE)?;
        Ok(bytes
            .chunks_exact(T::SIZE)
            .map(|b| T::from_bytes(b, self.little))
            .collect())
    }

    /// Reads a `float32[]` sequence (count, then elements).
    pub fn f32_sequence(&mut self, field: &str) -> Result<Vec<f32>, CdrError> {
        let count = self.sequence_len(field, "float32", 4)?;
        self.prims(field, count)
    }

    /// Reads a fixed-size `float64[N]` array (no count on the wire).
    pub fn f64_array<const N: usize>(&mut self, field: &str) -> Result<[f64; N], CdrError> {
        let v = self.prims::<f64>(field, N)?;
        Ok(v.try_into().expect("prims returned N elements"))
    }
}

/// Builds a little-endian CDR message with the same alignment rules as [`CdrReader`].
#[derive(Debug, Clone)]
pub struct CdrWriter {
    buf: Vec<u8>,
}

impl Default for CdrWriter {
    fn default() -> Self {
        Self::new()
    }
}

impl CdrWriter {
    /// Starts a message with the `CDR_LE` header (`00 01 00 00`).
    pub fn new() -> Self {
        Self {
            buf: vec![0x00, 0x01, 0x00, 0x00],
        }
    }

    fn prim<T: Primitive>(&mut self, v: T) {
        while !(self.buf.len() - HEADER_LEN).is_multiple_of(T::SIZE) {
            self.buf.push(0);
        }
        self.buf.extend(v.to_le());
    }

    /// Writes a string with its NUL-inclusive length prefix.
    pub fn string(&mut self, s: &str) {
        self.u32(u32::try_from(s.len() + 1).expect("string over 4 GiB"));
        self.buf.extend(s.as_bytes());
        self.buf.push(0);
    }
    /// Writes a sequence's element count.
    pub fn sequence_len(&mut self, n: usize) {
        self.u32(u32::try_from(n).expect("sequence over u32::MAX elements"));
    }
    /// Writes a `float32[]` sequence.
    pub fn f32_sequence(&mut self, v: &[f32]) {
        self.sequence_len(v.len());
        v.iter().for_each(|&x| self.f32(x));
    }
    /// Writes a fixed-size `float64[N]` array.
    pub fn f64_array(&mut self, v: &[f64]) {
        v.iter().for_each(|&x| self.f64(x));
    }
    /// The finished message, header included.
    pub fn into_bytes(self) -> Vec<u8> {
        self.buf
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn f64_aligns_to_the_body_not_the_header() {
        // Big-endian: header, u8 at byte 4, 7 padding bytes (body offsets 1..8), f64 at byte 12.
        // Aligning from byte 0 instead would read the f64 at byte 8 and get garbage.
        let mut m = vec![0x00, 0x00, 0x00, 0x00, 0x07, 0, 0, 0, 0, 0, 0, 0];
        m.extend(2.5f64.to_be_bytes());
        let mut r = CdrReader::new(&m).unwrap();
        assert!(!r.is_little_endian());
        assert_eq!(r.u8("a").unwrap(), 7);
        assert_eq!(r.f64("b").unwrap(), 2.5);
        assert_eq!(r.remaining(), 0);

        let mut w = CdrWriter::new();
        w.u8(7);
        w.f64(2.5);
        let mut le = m.clone();
        le[1] = 0x01;
        le[12..].copy_from_slice(&2.5f64.to_le_bytes());
        assert_eq!(w.into_bytes(), le);
    }

    #[test]
    fn header_and_string_errors() {
        assert_eq!(
            CdrReader::new(&[0, 1]).unwrap_err(),
            CdrError::NoHeader { len: 2 }
        );
        let e = CdrReader::new(&[0, 7, 0, 0]).unwrap_err();
        assert_eq!(
            e.to_string(),
            "unsupported CDR encapsulation 0x0007: only plain CDR (0x0000 big-endian, 0x0001 little-endian) is read"
        );
        // Length 2 but the second byte is not NUL.
        let m = [0, 1, 0, 0, 2, 0, 0, 0, b'a', b'b'];
        let e = CdrReader::new(&m).unwrap().string("T.s").unwrap_err();
        assert_eq!(e.to_string(), "T.s: string at byte 4 is not NUL-terminated");
        let m = [0, 1, 0, 0, 9, 0, 0, 0, b'a', 0];
        let e = CdrReader::new(&m).unwrap().string("T.s").unwrap_err();
        assert_eq!(
            e.to_string(),
            "T.s: string of 9 bytes at byte 4 runs past the message's 10 bytes"
        );
    }

    #[test]
    fn hostile_count_is_refused_before_allocating() {
        let mut m = vec![0, 1, 0, 0];
        m.extend(u32::MAX.to_le_bytes());
        let e = CdrReader::new(&m).unwrap().f32_sequence("T.v").unwrap_err();
        assert_eq!(
            e.to_string(),
            "T.v: sequence of 4294967295 float32 at byte 4 runs past the message's 8 bytes"
        );
    }
}
