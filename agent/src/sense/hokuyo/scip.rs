//! SCIP 2.0, the command language of Hokuyo's scanners, as bytes: requests as a host writes
//! them, replies framed and checked, and the character encodings of the data. No I/O here: the
//! driver and the emulator both speak through these functions.
//!
//! A request is one line, `CMD[params][;string]` and a line feed. Its reply echoes that line,
//! then a status line (two characters and a checksum), then data lines (each with its own
//! checksum), and ends with an empty line. A checksum character is the sum of the line's bytes
//! before it, its low six bits, plus 0x30. Numbers are written six bits to a character, plus
//! 0x30, most significant first: two characters up to 4095, three up to 262 143, four (time
//! stamps, in milliseconds) up to 2²⁴ − 1.

use std::fmt;

/// A SCIP reply or line that does not follow the protocol.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ScipError {
    /// A line's checksum character disagrees with its bytes.
    #[error("line {line} ({text:?}): checksum {found:?}, its bytes sum to {expected:?}")]
    Checksum {
        /// The line's number in its reply (the echo is 0).
        line: usize,
        /// The line (at most 70 bytes of it).
        text: String,
        /// The checksum the bytes give.
        expected: char,
        /// The one the line carries.
        found: char,
    },
    /// A byte outside the six-bit encoding (0x30..=0x6F) where a number was expected.
    #[error("byte {byte:#04x} at {position} is not a SCIP-encoded digit")]
    BadCharacter {
        /// The byte.
        byte: u8,
        /// Its offset in the encoded data.
        position: usize,
    },
    /// The reply ended before what it must hold.
    #[error("reply too short: {0}")]
    Truncated(&'static str),
    /// Encoded data whose length is not a whole number of values.
    #[error("{length} data characters are not a whole number of {per_value}-character values")]
    Ragged {
        /// Characters of data.
        length: usize,
        /// Characters per value (reading and intensity together for ME/GE).
        per_value: usize,
    },
    /// A request line that is not one the emulator knows.
    #[error("request {0:?} is not SCIP 2.0")]
    UnknownRequest(String),
    /// A request whose parameters are malformed.
    #[error("request {line:?}: {why}")]
    BadParameters {
        /// The request line.
        line: String,
        /// What is wrong with it.
        why: &'static str,
    },
}

/// The checksum character of `bytes`.
pub fn checksum(bytes: &[u8]) -> u8 {
    let sum = bytes
        .iter()
        .fold(0u32, |s, &b| s.wrapping_add(u32::from(b)));
    (sum & 0x3f) as u8 + 0x30
}

/// Appends `value` in `chars` six-bit characters (the high bits beyond them are dropped).
pub fn encode_value(value: u32, chars: usize, out: &mut Vec<u8>) {
    for k in (0..chars).rev() {
        out.push(((value >> (6 * k)) & 0x3f) as u8 + 0x30);
    }
}

/// The number written in `chars` (any length up to five), `position` being where they start
/// in the data (for the error).
pub fn decode_value(chars: &[u8], position: usize) -> Result<u32, ScipError> {
    let mut value = 0u32;
    for (k, &c) in chars.iter().enumerate() {
        let digit = c.wrapping_sub(0x30);
        if digit > 0x3f {
            return Err(ScipError::BadCharacter {
                byte: c,
                position: position + k,
            });
        }
        value = (value << 6) | u32::from(digit);
    }
    Ok(value)
}

/// Checks a data line's trailing checksum and returns the line without it; `number` names the
/// line in the error.
pub fn checked(line: &[u8], number: usize) -> Result<&[u8], ScipError> {
    let Some((&sum, data)) = line.split_last() else {
        return Err(ScipError::Truncated("an empty data line"));
    };
    verify(data, sum, line, number)?;
    Ok(data)
}

/// Checks that `sum` is the checksum of `data`, the error naming `line` (number `number`).
fn verify(data: &[u8], sum: u8, line: &[u8], number: usize) -> Result<(), ScipError> {
    let expected = checksum(data);
    if sum == expected {
        return Ok(());
    }
    Err(ScipError::Checksum {
        line: number,
        text: String::from_utf8_lossy(&line[..line.len().min(70)]).into_owned(),
        expected: char::from(expected),
        found: char::from(sum),
    })
}

/// A reply's two-character status, kept as sent.
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct Status(pub [u8; 2]);

impl Status {
    /// `00`: done.
    pub const OK: Status = Status(*b"00");
    /// `99`: a scan of a continuous measurement follows.
    pub const SCAN: Status = Status(*b"99");

    /// The status as its two characters.
    pub fn code(&self) -> String {
        String::from_utf8_lossy(&self.0).into_owned()
    }

    /// What the status means, in words, as the SCIP 2.0 specification words it for `command`
    /// (the request's two letters).
    pub fn describe(&self, command: &str) -> String {
        let code = &self.0;
        let words: &str = match (command, code) {
            (_, b"00") => "done",
            (_, b"99") => "scan data follows",
            (_, b"0A") => "the reply could not be produced (internal error)",
            (_, b"0B") => "the reply buffer overflowed",
            (_, b"0C") => "a parameter is invalid",
            (_, b"0D") => "the command is too long",
            (_, b"0E") => "the command is not defined",
            (_, b"0F") => "the command is not supported",
            (_, b"0G") => "the user string is too long",
            (_, b"0H") => "the user string holds an invalid character",
            (_, b"0L") => "the sensor is in an abnormal state",
            (_, b"0M") => "the sensor is unstable (motor speed not settled)",
            ("BM", b"01") => "the laser cannot be lit: the sensor has a fault",
            ("BM", b"02") => "the laser is already lit",
            ("TM", b"01") => "invalid time control code",
            ("TM", b"02") => "already in time adjustment mode",
            ("TM", b"03") => "not in time adjustment mode (TM2)",
            ("TM", b"04") => "not in time adjustment mode (TM1)",
            ("MD" | "MS" | "ME" | "GD" | "GS" | "GE", b"01") => "the start step is not a number",
            ("MD" | "MS" | "ME" | "GD" | "GS" | "GE", b"02") => "the end step is not a number",
            ("MD" | "MS" | "ME" | "GD" | "GS" | "GE", b"03") => "the cluster count is not a number",
            ("MD" | "MS" | "ME" | "GD" | "GS" | "GE", b"04") => "the end step is out of range",
            ("MD" | "MS" | "ME" | "GD" | "GS" | "GE", b"05") => {
                "the end step is smaller than the start step"
            }
            ("MD" | "MS" | "ME", b"06") => "the scan interval is not a number",
            ("MD" | "MS" | "ME", b"07") => "the number of scans is not a number",
            ("GD" | "GS" | "GE", b"10") => "the laser is off (send BM first)",
            ("MD" | "MS" | "ME", b"98") => "measurement resumed after the laser recovered",
            _ => match code[0] {
                b'2'..=b'4' => "measurement stopped to protect the sensor (hardware fault)",
                b'5'..=b'9' => "hardware fault",
                _ => "a status the specification does not list",
            },
        };
        format!("status {}: {words}", self.code())
    }
}

impl fmt::Debug for Status {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "Status({})", self.code())
    }
}

/// What to ask of a measurement.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Span {
    /// First step.
    pub start: u32,
    /// Last step.
    pub end: u32,
    /// Neighbouring steps merged into one reading (0 and 1: none).
    pub cluster: u32,
}

/// How a measurement's readings are written.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Encoding {
    /// `MS`/`GS`: two characters a reading (up to 4 095 mm).
    Two,
    /// `MD`/`GD`: three characters a reading.
    Three,
    /// `ME`/`GE`: three characters a reading, then three its intensity.
    ThreeWithIntensity,
}

impl Encoding {
    /// Characters per reading.
    pub fn chars(self) -> usize {
        match self {
            Encoding::Two => 2,
            Encoding::Three | Encoding::ThreeWithIntensity => 3,
        }
    }

    fn continuous(self) -> &'static str {
        match self {
            Encoding::Two => "MS",
            Encoding::Three => "MD",
            Encoding::ThreeWithIntensity => "ME",
        }
    }

    fn single(self) -> &'static str {
        match self {
            Encoding::Two => "GS",
            Encoding::Three => "GD",
            Encoding::ThreeWithIntensity => "GE",
        }
    }
}

/// Time adjustment (`TM`) control codes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TimeControl {
    /// `TM0`: enter time adjustment mode.
    Enter,
    /// `TM1`: read the sensor's clock.
    Read,
    /// `TM2`: leave time adjustment mode.
    Leave,
}

/// A request, as the host sends it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Request {
    /// `SCIP2.0`: switch a SCIP 1.1 sensor to 2.0.
    Scip2,
    /// `VV`: vendor, product, firmware, protocol, serial number.
    Version,
    /// `PP`: the model's parameters (steps, ranges, scan rate).
    Parameters,
    /// `II`: the sensor's state.
    State,
    /// `BM`: light the laser.
    LaserOn,
    /// `QT`: stop measuring, laser off.
    LaserOff,
    /// `RS`: reset to the state after power-on.
    Reset,
    /// `TM0`/`TM1`/`TM2`.
    Time(TimeControl),
    /// `%ST`: the sensor's state code (a Hokuyo extension `hokuyolx` uses).
    StateCode,
    /// `MD`/`MS`/`ME`: scans streamed without asking again.
    Continuous {
        /// How readings are written.
        encoding: Encoding,
        /// Steps asked.
        span: Span,
        /// Scans skipped between those sent (0: none).
        interval: u32,
        /// Scans to send (0: until told to stop).
        scans: u32,
    },
    /// `GD`/`GS`/`GE`: one scan, now.
    Single {
        /// How readings are written.
        encoding: Encoding,
        /// Steps asked.
        span: Span,
    },
}

impl Request {
    /// The request's line, without its line feed (and so the echo its reply begins with).
    pub fn line(&self) -> String {
        match self {
            Request::Scip2 => "SCIP2.0".into(),
            Request::Version => "VV".into(),
            Request::Parameters => "PP".into(),
            Request::State => "II".into(),
            Request::LaserOn => "BM".into(),
            Request::LaserOff => "QT".into(),
            Request::Reset => "RS".into(),
            Request::StateCode => "%ST".into(),
            Request::Time(c) => format!(
                "TM{}",
                match c {
                    TimeControl::Enter => 0,
                    TimeControl::Read => 1,
                    TimeControl::Leave => 2,
                }
            ),
            Request::Continuous {
                encoding,
                span,
                interval,
                scans,
            } => format!(
                "{}{:04}{:04}{:02}{:01}{:02}",
                encoding.continuous(),
                span.start,
                span.end,
                span.cluster,
                interval,
                scans
            ),
            Request::Single { encoding, span } => format!(
                "{}{:04}{:04}{:02}",
                encoding.single(),
                span.start,
                span.end,
                span.cluster
            ),
        }
    }

    /// The request as bytes on the wire.
    pub fn bytes(&self) -> Vec<u8> {
        let mut line = self.line().into_bytes();
        line.push(b'\n');
        line
    }

    /// Reads a request line (without its line feed; a `;string` tag is split off and returned).
    pub fn parse(line: &str) -> Result<(Request, Option<String>), ScipError> {
        let (body, tag) = match line.split_once(';') {
            Some((b, t)) => (b, Some(t.to_string())),
            None => (line, None),
        };
        let bad = |why| ScipError::BadParameters {
            line: line.to_string(),
            why,
        };
        let number = |s: &str, why| s.parse::<u32>().map_err(|_| bad(why));
        let request = match body {
            "SCIP2.0" => Request::Scip2,
            "VV" => Request::Version,
            "PP" => Request::Parameters,
            "II" => Request::State,
            "BM" => Request::LaserOn,
            "QT" => Request::LaserOff,
            "RS" => Request::Reset,
            "%ST" => Request::StateCode,
            "TM0" => Request::Time(TimeControl::Enter),
            "TM1" => Request::Time(TimeControl::Read),
            "TM2" => Request::Time(TimeControl::Leave),
            _ if body.len() >= 2 && body.is_char_boundary(2) => {
                let (cmd, params) = body.split_at(2);
                let encoding = match cmd {
                    "MS" | "GS" => Encoding::Two,
                    "MD" | "GD" => Encoding::Three,
                    "ME" | "GE" => Encoding::ThreeWithIntensity,
                    _ => return Err(ScipError::UnknownRequest(line.to_string())),
                };
                let continuous = cmd.starts_with('M');
                let want = if continuous { 13 } else { 10 };
                if params.len() != want || !params.is_ascii() {
                    return Err(bad(if continuous {
                        "MD/MS/ME take 13 digits: start(4) end(4) cluster(2) interval(1) scans(2)"
                    } else {
                        "GD/GS/GE take 10 digits: start(4) end(4) cluster(2)"
                    }));
                }
                let span = Span {
                    start: number(&params[0..4], "the start step is not a number")?,
                    end: number(&params[4..8], "the end step is not a number")?,
                    cluster: number(&params[8..10], "the cluster count is not a number")?,
                };
                if continuous {
                    Request::Continuous {
                        encoding,
                        span,
                        interval: number(&params[10..11], "the scan interval is not a number")?,
                        scans: number(&params[11..13], "the number of scans is not a number")?,
                    }
                } else {
                    Request::Single { encoding, span }
                }
            }
            _ => return Err(ScipError::UnknownRequest(line.to_string())),
        };
        Ok((request, tag))
    }
}

/// Where the first whole reply in `buffer` ends (just past its empty line), if one is there.
pub fn frame_end(buffer: &[u8]) -> Option<usize> {
    buffer.windows(2).position(|w| w == b"\n\n").map(|i| i + 2)
}

/// One reply, split into its lines (the bytes are borrowed from the frame).
#[derive(Clone, Debug, PartialEq)]
pub struct Reply<'a> {
    /// The echoed request line.
    pub echo: &'a [u8],
    /// Its status.
    pub status: Status,
    /// The data lines, each still with its checksum.
    pub lines: Vec<&'a [u8]>,
}

impl<'a> Reply<'a> {
    /// Splits a frame (as [`frame_end`] cuts it; the trailing empty line optional) and checks
    /// the status line's checksum. A status line of two characters and no checksum, as SCIP 1.1
    /// sensors answer `SCIP2.0` with, is taken as it is.
    pub fn parse(frame: &'a [u8]) -> Result<Reply<'a>, ScipError> {
        let frame = frame.strip_suffix(b"\n\n").unwrap_or(frame);
        let frame = frame.strip_suffix(b"\n").unwrap_or(frame);
        let mut lines = frame.split(|&b| b == b'\n');
        let echo = lines.next().ok_or(ScipError::Truncated("no echo line"))?;
        let status_line = lines.next().ok_or(ScipError::Truncated("no status line"))?;
        let status = match status_line.len() {
            1 | 2 => {
                let mut code = [b'0'; 2];
                code[2 - status_line.len()..].copy_from_slice(status_line);
                Status(code)
            }
            3 => {
                let data = checked(status_line, 1)?;
                Status([data[0], data[1]])
            }
            _ => return Err(ScipError::Truncated("a status line of 1 to 3 characters")),
        };
        Ok(Reply {
            echo,
            status,
            lines: lines.collect(),
        })
    }

    /// The echo as text.
    pub fn echo_text(&self) -> String {
        String::from_utf8_lossy(self.echo).into_owned()
    }

    /// The `KEY:value;sum` lines of a VV, PP or II reply, checked, as (key, value) pairs.
    pub fn fields(&self) -> Result<Vec<(String, String)>, ScipError> {
        let mut out = Vec::with_capacity(self.lines.len());
        for (k, line) in self.lines.iter().enumerate() {
            // The checksum covers the line up to (not including) the semicolon before it.
            let number = k + 2;
            let Some((&sum, rest)) = line.split_last() else {
                continue;
            };
            let body = rest.strip_suffix(b";").ok_or(ScipError::Truncated(
                "an information line ending in ';' and a checksum",
            ))?;
            verify(body, sum, line, number)?;
            let text = String::from_utf8_lossy(body);
            let (key, value) = text
                .split_once(':')
                .ok_or(ScipError::Truncated("an information line KEY:value"))?;
            out.push((key.to_string(), value.to_string()));
        }
        Ok(out)
    }
}

/// A scan as the sensor wrote it: its clock's time stamp and a reading per (cluster of) step.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct RawScan {
    /// The sensor's clock when the scan was taken (ms, 24 bits: it wraps every 4.66 h).
    pub timestamp: u32,
    /// Readings (mm; values under 20 are error codes, not distances).
    pub ranges: Vec<u32>,
    /// Intensities (ME/GE only; empty otherwise).
    pub intensities: Vec<u32>,
}

/// Decodes a scan's data lines (time stamp first, then the readings' blocks, each with its
/// checksum) into `out`, reusing its buffers.
pub fn decode_scan(
    lines: &[&[u8]],
    encoding: Encoding,
    out: &mut RawScan,
) -> Result<(), ScipError> {
    let (stamp, blocks) = lines
        .split_first()
        .ok_or(ScipError::Truncated("no time stamp line"))?;
    let stamp = checked(stamp, 2)?;
    if stamp.len() != 4 {
        return Err(ScipError::Truncated("a time stamp of 4 characters"));
    }
    out.timestamp = decode_value(stamp, 0)?;
    out.ranges.clear();
    out.intensities.clear();
    let per_value = match encoding {
        Encoding::ThreeWithIntensity => 6,
        e => e.chars(),
    };
    // A value may straddle two blocks: decode across them with a carry of at most 5 bytes.
    let mut carry = [0u8; 6];
    let mut carried = 0usize;
    let mut position = 0usize;
    for (k, block) in blocks.iter().enumerate() {
        if block.is_empty() {
            continue;
        }
        let data = checked(block, k + 3)?;
        let mut data = data;
        if carried > 0 {
            let need = (per_value - carried).min(data.len());
            carry[carried..carried + need].copy_from_slice(&data[..need]);
            carried += need;
            data = &data[need..];
            if carried < per_value {
                // A block shorter than the rest of the value: it goes on in the next.
                continue;
            }
            push_value(&carry[..per_value], encoding, position, out)?;
            position += per_value;
        }
        let whole = data.len() / per_value * per_value;
        for value in data[..whole].chunks_exact(per_value) {
            push_value(value, encoding, position, out)?;
            position += per_value;
        }
        let rest = &data[whole..];
        carry[..rest.len()].copy_from_slice(rest);
        carried = rest.len();
    }
    if carried > 0 {
        return Err(ScipError::Ragged {
            length: position + carried,
            per_value,
        });
    }
    Ok(())
}

fn push_value(
    chars: &[u8],
    encoding: Encoding,
    position: usize,
    out: &mut RawScan,
) -> Result<(), ScipError> {
    match encoding {
        Encoding::ThreeWithIntensity => {
            out.ranges.push(decode_value(&chars[..3], position)?);
            out.intensities
                .push(decode_value(&chars[3..6], position + 3)?);
        }
        _ => out.ranges.push(decode_value(chars, position)?),
    }
    Ok(())
}

/// Writes a reply: the echo, the status, data lines (each given without its checksum) and the
/// closing empty line.
pub fn write_reply(echo: &str, status: Status, lines: &[Vec<u8>], out: &mut Vec<u8>) {
    write_head(echo, status, out);
    for line in lines {
        out.extend_from_slice(line);
        out.push(checksum(line));
        out.push(b'\n');
    }
    out.push(b'\n');
}

/// The data lines of a scan: its four-character time stamp, then its readings (and
/// intensities, for ME/GE) cut into blocks of 64 characters, none with its checksum yet.
pub fn scan_lines(
    timestamp: u32,
    ranges: &[u32],
    intensities: &[u32],
    encoding: Encoding,
) -> Vec<Vec<u8>> {
    let mut stamp = Vec::with_capacity(4);
    encode_value(timestamp, 4, &mut stamp);
    let mut data = Vec::with_capacity(ranges.len() * 6);
    for (k, &r) in ranges.iter().enumerate() {
        encode_value(r, encoding.chars(), &mut data);
        if encoding == Encoding::ThreeWithIntensity {
            encode_value(intensities.get(k).copied().unwrap_or(0), 3, &mut data);
        }
    }
    let mut lines = vec![stamp];
    lines.extend(data.chunks(64).map(<[u8]>::to_vec));
    lines
}

/// A `KEY:value;` information line as VV, PP and II write it (without its checksum, which
/// [`write_reply`] would put after the `;` over the wrong bytes: use [`info_line`]).
pub fn info_line(key: &str, value: &str) -> Vec<u8> {
    let mut line = format!("{key}:{value}").into_bytes();
    let sum = checksum(&line);
    line.push(b';');
    line.push(sum);
    line
}

/// Writes a VV/PP/II reply from lines made by [`info_line`] (which carry their own checksums).
pub fn write_info_reply(echo: &str, status: Status, lines: &[Vec<u8>], out: &mut Vec<u8>) {
    write_head(echo, status, out);
    for line in lines {
        out.extend_from_slice(line);
        out.push(b'\n');
    }
    out.push(b'\n');
}

/// A reply's echo and status lines.
fn write_head(echo: &str, status: Status, out: &mut Vec<u8>) {
    out.extend_from_slice(echo.as_bytes());
    out.push(b'\n');
    out.extend_from_slice(&status.0);
    out.push(checksum(&status.0));
    out.push(b'\n');
}

#[cfg(test)]
mod tests {
    use super::*;

    // Byte strings laid out by hand from the SCIP 2.0 specification's examples: the checksum
    // of "00" is 'P' (0x30 + 0x30 = 0x60, low six bits 0x20, plus 0x30), and of "99" 'b'.
    #[test]
    fn checksums_are_those_of_the_specification() {
        assert_eq!(checksum(b"00"), b'P');
        assert_eq!(checksum(b"99"), b'b');
        assert_eq!(checksum(b"0E"), b'e');
        // The specification's VV example line "VEND:Hokuyo Automatic Co.,Ltd.;[".
        assert_eq!(checksum(b"VEND:Hokuyo Automatic Co.,Ltd."), b'[');
    }

    #[test]
    fn two_three_and_four_character_numbers_decode_as_the_specification_says() {
        // The specification's worked examples: "CB" is 1234, "1Dh" is 5432, and "m2@0" is
        // 16 000 000 (a time stamp).
        assert_eq!(decode_value(b"CB", 0), Ok(1234));
        assert_eq!(decode_value(b"1Dh", 0), Ok(5432));
        assert_eq!(decode_value(b"m2@0", 0), Ok(16_000_000));
        let mut out = Vec::new();
        encode_value(5432, 3, &mut out);
        assert_eq!(out, b"1Dh");
        assert_eq!(
            decode_value(b"0~", 7),
            Err(ScipError::BadCharacter {
                byte: b'~',
                position: 8
            })
        );
    }

    #[test]
    fn a_gd_reply_laid_out_by_hand_decodes() {
        // GD for steps 44..=46: 3 readings of 1234, 5432 and 5 (an error code), time 1000 ms.
        let mut stamp = Vec::new();
        encode_value(1000, 4, &mut stamp);
        let data: Vec<u8> = [b"0CB".as_slice(), b"1Dh", b"005"].concat();
        let mut frame = b"GD0044004601\n00P\n".to_vec();
        frame.extend_from_slice(&stamp);
        frame.push(checksum(&stamp));
        frame.push(b'\n');
        frame.extend_from_slice(&data);
        frame.push(checksum(&data));
        frame.extend_from_slice(b"\n\n");
        assert_eq!(frame_end(&frame), Some(frame.len()));
        let reply = Reply::parse(&frame).unwrap();
        assert_eq!(reply.echo, b"GD0044004601");
        assert_eq!(reply.status, Status::OK);
        let mut scan = RawScan::default();
        decode_scan(&reply.lines, Encoding::Three, &mut scan).unwrap();
        assert_eq!(scan.timestamp, 1000);
        assert_eq!(scan.ranges, vec![1234, 5432, 5]);
    }

    #[test]
    fn a_value_split_across_blocks_decodes_whole() {
        // 30 readings of three characters: 90 characters, so the 22nd reading straddles the
        // first block's end at 64.
        let ranges: Vec<u32> = (0..30).map(|k| 1000 + 37 * k).collect();
        let lines = scan_lines(77, &ranges, &[], Encoding::Three);
        assert_eq!(lines.len(), 3, "stamp and two blocks");
        let mut frame = Vec::new();
        write_reply("MD0000002900000", Status::SCAN, &lines, &mut frame);
        let reply = Reply::parse(&frame).unwrap();
        let mut scan = RawScan::default();
        decode_scan(&reply.lines, Encoding::Three, &mut scan).unwrap();
        assert_eq!(scan.ranges, ranges);
        assert_eq!(scan.timestamp, 77);
    }

    #[test]
    fn intensities_and_two_character_readings_decode() {
        let ranges = vec![100, 4095, 20, 3000];
        let intensities = vec![5000, 0, 262_143, 77];
        let lines = scan_lines(5, &ranges, &intensities, Encoding::ThreeWithIntensity);
        let refs: Vec<&[u8]> = lines_with_sums(&lines);
        let mut scan = RawScan::default();
        decode_scan(&refs, Encoding::ThreeWithIntensity, &mut scan).unwrap();
        assert_eq!(
            (scan.ranges.clone(), scan.intensities.clone()),
            (ranges.clone(), intensities)
        );
        let lines = scan_lines(5, &ranges, &[], Encoding::Two);
        let refs: Vec<&[u8]> = lines_with_sums(&lines);
        decode_scan(&refs, Encoding::Two, &mut scan).unwrap();
        assert_eq!(scan.ranges, ranges);
        assert!(scan.intensities.is_empty());
    }

    fn lines_with_sums(lines: &[Vec<u8>]) -> Vec<&'static [u8]> {
        lines
            .iter()
            .map(|l| {
                let mut v = l.clone();
                v.push(checksum(l));
                &*Box::leak(v.into_boxed_slice())
            })
            .collect()
    }

    #[test]
    fn a_damaged_line_is_an_error_naming_it() {
        let ranges: Vec<u32> = (0..30).map(|k| 1000 + k).collect();
        let mut frame = Vec::new();
        write_reply(
            "GD0000002900",
            Status::OK,
            &scan_lines(9, &ranges, &[], Encoding::Three),
            &mut frame,
        );
        // Flip a byte in the second data block (line 4: echo 0, status 1, stamp 2, blocks 3 on).
        let at = frame.len() - 20;
        frame[at] ^= 0x01;
        let reply = Reply::parse(&frame).unwrap();
        let mut scan = RawScan::default();
        match decode_scan(&reply.lines, Encoding::Three, &mut scan) {
            Err(ScipError::Checksum { line, .. }) => assert_eq!(line, 4),
            other => panic!("a damaged block must fail its checksum, got {other:?}"),
        }
        let mut damaged = b"BM\n0\x30P\n\n".to_vec();
        damaged[4] = b'1';
        assert!(matches!(
            Reply::parse(&damaged),
            Err(ScipError::Checksum { line: 1, .. })
        ));
        assert!(matches!(
            decode_scan(&[], Encoding::Three, &mut scan),
            Err(ScipError::Truncated(_))
        ));
        // Readings cut short mid-value.
        let mut short = scan_lines(9, &ranges, &[], Encoding::Three);
        short[1].pop();
        let refs = lines_with_sums(&short);
        assert!(matches!(
            decode_scan(&refs, Encoding::Three, &mut scan),
            Err(ScipError::Ragged { .. })
        ));
    }

    #[test]
    fn information_lines_carry_their_checksum_after_the_semicolon() {
        // The specification's VV example line "PROT:SCIP 2.0;N": the sum of "PROT:SCIP 2.0".
        assert_eq!(info_line("PROT", "SCIP 2.0"), b"PROT:SCIP 2.0;N");
        let mut frame = Vec::new();
        write_info_reply(
            "PP",
            Status::OK,
            &[info_line("AMIN", "44"), info_line("AMAX", "725")],
            &mut frame,
        );
        let reply = Reply::parse(&frame).unwrap();
        assert_eq!(
            reply.fields().unwrap(),
            vec![("AMIN".into(), "44".into()), ("AMAX".into(), "725".into())]
        );
    }

    #[test]
    fn requests_round_trip_through_their_lines() {
        let requests = [
            Request::Scip2,
            Request::Version,
            Request::Parameters,
            Request::State,
            Request::LaserOn,
            Request::LaserOff,
            Request::Reset,
            Request::StateCode,
            Request::Time(TimeControl::Enter),
            Request::Time(TimeControl::Read),
            Request::Time(TimeControl::Leave),
            Request::Continuous {
                encoding: Encoding::ThreeWithIntensity,
                span: Span {
                    start: 0,
                    end: 1080,
                    cluster: 1,
                },
                interval: 0,
                scans: 0,
            },
            Request::Single {
                encoding: Encoding::Two,
                span: Span {
                    start: 44,
                    end: 725,
                    cluster: 0,
                },
            },
        ];
        for r in requests {
            assert_eq!(Request::parse(&r.line()), Ok((r.clone(), None)));
        }
        assert_eq!(
            Request::Continuous {
                encoding: Encoding::Three,
                span: Span {
                    start: 44,
                    end: 725,
                    cluster: 1
                },
                interval: 0,
                scans: 0
            }
            .line(),
            "MD0044072501000"
        );
        assert_eq!(
            Request::parse("GD0044072501;tag"),
            Ok((
                Request::Single {
                    encoding: Encoding::Three,
                    span: Span {
                        start: 44,
                        end: 725,
                        cluster: 1
                    }
                },
                Some("tag".into())
            ))
        );
        assert!(matches!(
            Request::parse("MD00440725"),
            Err(ScipError::BadParameters { .. })
        ));
        assert!(matches!(
            Request::parse("XX"),
            Err(ScipError::UnknownRequest(_))
        ));
        assert!(matches!(
            Request::parse("GDabcd072501"),
            Err(ScipError::BadParameters { .. })
        ));
    }

    #[test]
    fn statuses_are_worded() {
        assert_eq!(Status::OK.describe("BM"), "status 00: done");
        assert!(Status(*b"10").describe("GD").contains("laser is off"));
        assert!(Status(*b"02").describe("BM").contains("already lit"));
        assert!(Status(*b"55").describe("MD").contains("hardware fault"));
    }
}
