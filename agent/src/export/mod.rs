//! The files a team hands in after a run, and the formats others read: a GeoTIFF of the map
//! in RoboCup styling, the victim report, a Foxglove-ready MCAP, and a ROS 2 bag of a run's laser. Each takes what the run
//! ended with ([`crate::mission::Mission`]) and writes one format.

pub mod foxglove;
pub mod geotiff;
pub mod map_picture;
pub mod ros2_bag;
pub mod victims;

/// Seconds as minutes and seconds, to the tenth (`02:05.2`): the report's times, and the
/// station's timeline.
pub fn clock(seconds: f64) -> String {
    // Rounded before splitting, so 59.97 s is 01:00.0, never 00:60.0.
    let tenths = (seconds.max(0.0) * 10.0).round_ties_even() as u64;
    format!(
        "{:02}:{:02}.{}",
        tenths / 600,
        tenths % 600 / 10,
        tenths % 10
    )
}

/// Standard base64 (RFC 4648, with padding): how JSON carries bytes in Foxglove's schemas.
pub fn base64(bytes: &[u8]) -> String {
    const ALPHABET: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::with_capacity(bytes.len().div_ceil(3) * 4);
    for chunk in bytes.chunks(3) {
        let b = [
            chunk[0],
            chunk.get(1).copied().unwrap_or(0),
            chunk.get(2).copied().unwrap_or(0),
        ];
        let n = (u32::from(b[0]) << 16) | (u32::from(b[1]) << 8) | u32::from(b[2]);
        for k in 0..4 {
            if k <= chunk.len() {
                out.push(ALPHABET[(n >> (18 - 6 * k) & 63) as usize] as char);
            } else {
                out.push('=');
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_clock_never_reads_sixty_seconds() {
        assert_eq!(super::clock(59.97), "01:00.0");
        assert_eq!(super::clock(3725.04), "62:05.0");
    }

    #[test]
    fn base64_matches_the_rfc_4648_test_vectors() {
        let vectors = [
            ("", ""),
            ("f", "Zg=="),
            ("fo", "Zm8="),
            ("foo", "Zm9v"),
            ("foob", "Zm9vYg=="),
            ("fooba", "Zm9vYmE="),
            ("foobar", "Zm9vYmFy"),
        ];
        for (plain, coded) in vectors {
            assert_eq!(super::base64(plain.as_bytes()), coded, "{plain}");
        }
    }
}
