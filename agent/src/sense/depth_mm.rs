//! Depth held to the millimetre, as RGB-D cameras give it (16-bit millimetres, ROS's `16UC1`):
//! the robot loop rounds every frame's depth so on entry, and recordings keep it as 16-bit
//! millimetres, half the bytes of 32-bit metres, read back to the same values bit for bit (so
//! replay perceives what the robot perceived).

use serde::{Deserialize, Deserializer, Serializer};

/// The farthest depth held (m); beyond is taken as no measurement (no RGB-D camera ranges
/// that far).
pub const MAX_DEPTH: f32 = 65.535;

/// A depth (m) in whole millimetres; 0 (no measurement) for none, a negative, a non-finite or
/// one beyond [`MAX_DEPTH`].
pub fn to_mm(depth: f32) -> u16 {
    if depth.is_finite() && depth > 0.0 && depth <= MAX_DEPTH {
        (depth * 1000.0).round() as u16
    } else {
        0
    }
}

/// Millimetres as metres: the one way a depth is made from millimetres, so that rounding twice
/// gives what rounding once did.
pub fn from_mm(mm: u16) -> f32 {
    f32::from(mm) / 1000.0
}

/// A depth (m) rounded to the millimetre.
pub fn round(depth: f32) -> f32 {
    from_mm(to_mm(depth))
}

/// Writes depths (m) as little-endian 16-bit millimetres in one byte string.
pub fn serialize<S: Serializer>(depth: &[f32], serializer: S) -> Result<S::Ok, S::Error> {
    let bytes: Vec<u8> = depth.iter().flat_map(|d| to_mm(*d).to_le_bytes()).collect();
    serializer.serialize_bytes(&bytes)
}

/// Reads what [`serialize`] wrote.
pub fn deserialize<'de, D: Deserializer<'de>>(deserializer: D) -> Result<Vec<f32>, D::Error> {
    let bytes: serde_bytes_buf::Bytes = Deserialize::deserialize(deserializer)?;
    if !bytes.0.len().is_multiple_of(2) {
        return Err(serde::de::Error::custom(format!(
            "depth of {} bytes: 16-bit millimetres come in pairs",
            bytes.0.len()
        )));
    }
    Ok(bytes
        .0
        .chunks_exact(2)
        .map(|b| from_mm(u16::from_le_bytes([b[0], b[1]])))
        .collect())
}

/// A byte string read whole (serde reads `Vec<u8>` as a sequence, byte by byte).
mod serde_bytes_buf {
    use serde::de::{Deserialize, Deserializer, Error, SeqAccess, Visitor};
    use std::fmt;

    pub struct Bytes(pub Vec<u8>);

    impl<'de> Deserialize<'de> for Bytes {
        fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
            struct BytesVisitor;
            impl<'de> Visitor<'de> for BytesVisitor {
                type Value = Bytes;
                fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                    f.write_str("a byte string")
                }
                fn visit_bytes<E: Error>(self, v: &[u8]) -> Result<Bytes, E> {
                    Ok(Bytes(v.to_vec()))
                }
                fn visit_byte_buf<E: Error>(self, v: Vec<u8>) -> Result<Bytes, E> {
                    Ok(Bytes(v))
                }
                fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Bytes, A::Error> {
                    let mut v = Vec::with_capacity(seq.size_hint().unwrap_or(0).min(1 << 20));
                    while let Some(b) = seq.next_element()? {
                        v.push(b);
                    }
                    Ok(Bytes(v))
                }
            }
            deserializer.deserialize_byte_buf(BytesVisitor)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rounding_twice_is_rounding_once_and_odd_depths_are_no_measurement() {
        for d in [0.1f32, 0.4567, 1.0, 2.0004, 3.2718, 9.9995, 65.5] {
            let once = round(d);
            assert_eq!(round(once).to_bits(), once.to_bits(), "{d}");
            assert!((once - d).abs() <= 0.0005 + 1e-6, "{d} → {once}");
        }
        for d in [0.0f32, -1.0, f32::NAN, f32::INFINITY, 70.0] {
            assert_eq!(to_mm(d), 0, "{d}");
        }
    }

    #[derive(serde::Serialize, serde::Deserialize, PartialEq, Debug)]
    struct Frame {
        #[serde(with = "super")]
        depth: Vec<f32>,
    }

    #[test]
    fn a_rounded_depth_reads_back_bit_for_bit_in_two_bytes_a_pixel() {
        let depth: Vec<f32> = (0..1000).map(|i| round(i as f32 * 0.0137)).collect();
        let frame = Frame {
            depth: depth.clone(),
        };
        let bytes = proto::codec::encode(&frame).unwrap();
        assert!(bytes.len() <= 2 * depth.len() + 4, "{} bytes", bytes.len());
        let back: Frame = proto::codec::decode(&bytes).unwrap();
        assert!(
            back.depth
                .iter()
                .zip(&depth)
                .all(|(a, b)| a.to_bits() == b.to_bits())
        );
    }

    #[test]
    fn an_odd_byte_count_is_refused_saying_why() {
        #[derive(serde::Serialize)]
        struct Raw {
            #[serde(with = "serde_bytes_raw")]
            depth: Vec<u8>,
        }
        mod serde_bytes_raw {
            pub fn serialize<S: serde::Serializer>(b: &[u8], s: S) -> Result<S::Ok, S::Error> {
                s.serialize_bytes(b)
            }
        }
        let bytes = proto::codec::encode(&Raw {
            depth: vec![1, 2, 3],
        })
        .unwrap();
        let err = proto::codec::decode::<Frame>(&bytes)
            .unwrap_err()
            .to_string();
        assert!(err.contains("pairs"), "{err}");
    }
}
