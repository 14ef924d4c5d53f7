//! The one place where messages become bytes and bytes become messages.
//!
//! bincode 2 (standard configuration: little-endian, variable-length integers) with a byte limit,
//! so a hostile length inside a frame cannot make the decoder allocate more than the frame
//! itself could hold. On streams each message is a frame: a 4-byte little-endian length, then the
//! message. The length is checked against [`MAX_FRAME`] before anything is allocated for it.
//! Datagrams carry one message without a length, at most [`MAX_DATAGRAM`] bytes.

use serde::Serialize;
use serde::de::DeserializeOwned;

/// Largest frame on a stream (bytes, without its length prefix). A keyframe of 640 × 480 is about
/// 0.5 MB; this leaves room for larger cameras and is still small enough to refuse outright.
pub const MAX_FRAME: usize = 16 << 20;

/// Largest message sent as a datagram (bytes): what fits in one packet of a QUIC path whose MTU
/// is the IPv6 minimum.
pub const MAX_DATAGRAM: usize = 1100;

/// Bytes of a frame's length prefix.
pub const PREFIX: usize = 4;

/// What can go wrong between messages and bytes.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum CodecError {
    /// A frame announced more bytes than allowed.
    #[error("frame at byte {offset} announces {length} bytes, more than the {max} allowed")]
    FrameTooLarge {
        /// Offset of the frame in the stream.
        offset: u64,
        /// Announced length.
        length: usize,
        /// Largest allowed.
        max: usize,
    },
    /// A message too large to send.
    #[error("a {what} message of {length} bytes is more than the {max} allowed")]
    MessageTooLarge {
        /// What kind of message.
        what: &'static str,
        /// Its encoded length.
        length: usize,
        /// Largest allowed.
        max: usize,
    },
    /// The bytes are not a valid message.
    #[error("malformed message at byte {offset}: {reason}")]
    Malformed {
        /// Offset of the message in the stream (0 for a datagram).
        offset: u64,
        /// What the decoder found.
        reason: String,
    },
    /// A message was followed by bytes that belong to none.
    #[error("message at byte {offset} has {extra} bytes left over after it")]
    TrailingBytes {
        /// Offset of the message in the stream.
        offset: u64,
        /// Bytes left over.
        extra: usize,
    },
    /// The stream ended inside a frame.
    #[error("stream ended inside the frame at byte {offset} ({have} of {need} bytes)")]
    Truncated {
        /// Offset of the frame.
        offset: u64,
        /// Bytes present.
        have: usize,
        /// Bytes the frame needs.
        need: usize,
    },
    /// A message could not be encoded (a bug, not bad input).
    #[error("cannot encode a message: {0}")]
    Encode(String),
}

fn config() -> impl bincode::config::Config {
    bincode::config::standard().with_limit::<MAX_FRAME>()
}

/// Encodes a message without framing (a datagram's payload, or a frame's body).
pub fn encode<T: Serialize>(message: &T) -> Result<Vec<u8>, CodecError> {
    bincode::serde::encode_to_vec(message, config()).map_err(|e| CodecError::Encode(e.to_string()))
}

/// Decodes exactly one message from `bytes` (found at `offset` of its stream, for errors).
pub fn decode_at<T: DeserializeOwned>(bytes: &[u8], offset: u64) -> Result<T, CodecError> {
    let (value, used) = decode_prefix_at(bytes, offset)?;
    if used != bytes.len() {
        return Err(CodecError::TrailingBytes {
            offset,
            extra: bytes.len() - used,
        });
    }
    Ok(value)
}

/// Decodes exactly one message from `bytes`.
pub fn decode<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, CodecError> {
    decode_at(bytes, 0)
}

/// Decodes a message from the start of `bytes`, ignoring what follows; returns it and the bytes
/// it took. For reading the frozen prefix of a message of another version.
pub fn decode_prefix_at<T: DeserializeOwned>(
    bytes: &[u8],
    offset: u64,
) -> Result<(T, usize), CodecError> {
    if bytes.len() > MAX_FRAME {
        return Err(CodecError::FrameTooLarge {
            offset,
            length: bytes.len(),
            max: MAX_FRAME,
        });
    }
    bincode::serde::decode_from_slice(bytes, config()).map_err(|e| CodecError::Malformed {
        offset,
        reason: e.to_string(),
    })
}

/// Encodes a message for a datagram, refusing one that would not fit.
pub fn encode_datagram<T: Serialize>(message: &T) -> Result<Vec<u8>, CodecError> {
    let bytes = encode(message)?;
    if bytes.len() > MAX_DATAGRAM {
        return Err(CodecError::MessageTooLarge {
            what: "datagram",
            length: bytes.len(),
            max: MAX_DATAGRAM,
        });
    }
    Ok(bytes)
}

/// Encodes a message as a frame: length prefix, then the message.
pub fn encode_frame<T: Serialize>(message: &T) -> Result<Vec<u8>, CodecError> {
    let body = encode(message)?;
    if body.len() > MAX_FRAME {
        return Err(CodecError::MessageTooLarge {
            what: "framed",
            length: body.len(),
            max: MAX_FRAME,
        });
    }
    let mut frame = Vec::with_capacity(PREFIX + body.len());
    frame.extend_from_slice(&(body.len() as u32).to_le_bytes());
    frame.extend_from_slice(&body);
    Ok(frame)
}

/// Reads a frame's length prefix, refusing one beyond `max` (so the caller never allocates for
/// it).
pub fn frame_length(prefix: [u8; PREFIX], offset: u64, max: usize) -> Result<usize, CodecError> {
    let length = u32::from_le_bytes(prefix) as usize;
    if length > max {
        return Err(CodecError::FrameTooLarge {
            offset,
            length,
            max,
        });
    }
    Ok(length)
}

/// Splits a byte stream into messages, however its bytes arrive. Bytes of a frame still arriving
/// are kept; a frame that announces too much is refused as soon as its prefix is in.
#[derive(Debug, Default)]
pub struct FrameReader {
    buffer: Vec<u8>,
    /// Stream offset of `buffer[0]`.
    offset: u64,
    max: usize,
}

impl FrameReader {
    /// A reader allowing frames up to [`MAX_FRAME`].
    pub fn new() -> Self {
        Self::with_max(MAX_FRAME)
    }

    /// A reader allowing frames up to `max` bytes (at most [`MAX_FRAME`]).
    pub fn with_max(max: usize) -> Self {
        Self {
            buffer: Vec::new(),
            offset: 0,
            max: max.min(MAX_FRAME),
        }
    }

    /// Appends bytes received.
    pub fn push(&mut self, bytes: &[u8]) {
        self.buffer.extend_from_slice(bytes);
    }

    /// Bytes held that belong to no complete frame yet.
    pub fn pending(&self) -> usize {
        self.buffer.len()
    }

    /// The next complete message, `None` if it has not all arrived. After an error the stream
    /// is out of step and must be dropped.
    pub fn next_message<T: DeserializeOwned>(&mut self) -> Result<Option<T>, CodecError> {
        let Some(prefix) = self.buffer.first_chunk::<PREFIX>() else {
            return Ok(None);
        };
        let length = frame_length(*prefix, self.offset, self.max)?;
        if self.buffer.len() < PREFIX + length {
            return Ok(None);
        }
        let message = decode_at(
            &self.buffer[PREFIX..PREFIX + length],
            self.offset + PREFIX as u64,
        )?;
        self.buffer.drain(..PREFIX + length);
        self.offset += (PREFIX + length) as u64;
        Ok(Some(message))
    }

    /// Call when the stream has ended: an error if it ended inside a frame.
    pub fn finish(&self) -> Result<(), CodecError> {
        if self.buffer.is_empty() {
            return Ok(());
        }
        let need = self
            .buffer
            .first_chunk::<PREFIX>()
            .map_or(PREFIX, |p| PREFIX + u32::from_le_bytes(*p) as usize);
        Err(CodecError::Truncated {
            offset: self.offset,
            have: self.buffer.len(),
            need,
        })
    }
}

/// Reads one frame's bytes from an async byte stream (a QUIC stream): `None` if the stream ended
/// cleanly between frames. `offset` is the stream position, advanced past the frame.
pub async fn read_frame_bytes<R>(
    reader: &mut R,
    offset: &mut u64,
) -> Result<Option<Vec<u8>>, StreamError>
where
    R: tokio::io::AsyncRead + Unpin,
{
    use tokio::io::AsyncReadExt;
    let mut prefix = [0u8; PREFIX];
    let mut have = 0;
    while have < PREFIX {
        let n = reader.read(&mut prefix[have..]).await?;
        if n == 0 {
            if have == 0 {
                return Ok(None);
            }
            return Err(CodecError::Truncated {
                offset: *offset,
                have,
                need: PREFIX,
            }
            .into());
        }
        have += n;
    }
    let length = frame_length(prefix, *offset, MAX_FRAME)?;
    let mut body = vec![0u8; length];
    reader.read_exact(&mut body).await.map_err(|e| {
        if e.kind() == std::io::ErrorKind::UnexpectedEof {
            StreamError::Codec(CodecError::Truncated {
                offset: *offset,
                have: PREFIX,
                need: PREFIX + length,
            })
        } else {
            StreamError::Io(e)
        }
    })?;
    *offset += (PREFIX + length) as u64;
    Ok(Some(body))
}

/// Reads one frame's message from an async byte stream; `None` if the stream ended cleanly
/// between frames.
pub async fn read_frame<T, R>(reader: &mut R, offset: &mut u64) -> Result<Option<T>, StreamError>
where
    T: DeserializeOwned,
    R: tokio::io::AsyncRead + Unpin,
{
    let start = *offset;
    match read_frame_bytes(reader, offset).await? {
        Some(body) => Ok(Some(decode_at(&body, start + PREFIX as u64)?)),
        None => Ok(None),
    }
}

/// Writes one message as a frame to an async byte stream.
pub async fn write_frame<T, W>(writer: &mut W, message: &T) -> Result<(), StreamError>
where
    T: Serialize,
    W: tokio::io::AsyncWrite + Unpin,
{
    use tokio::io::AsyncWriteExt;
    let frame = encode_frame(message)?;
    writer.write_all(&frame).await?;
    Ok(())
}

/// Writes every message `queue` yields as a frame, until the queue closes or the stream fails.
pub async fn write_frames<T, W>(
    queue: &mut tokio::sync::mpsc::Receiver<T>,
    writer: &mut W,
) -> Result<(), StreamError>
where
    T: Serialize,
    W: tokio::io::AsyncWrite + Unpin,
{
    while let Some(message) = queue.recv().await {
        write_frame(writer, &message).await?;
    }
    Ok(())
}

/// What can go wrong reading or writing frames on a stream.
#[derive(Debug, thiserror::Error)]
pub enum StreamError {
    /// The bytes are wrong.
    #[error(transparent)]
    Codec(#[from] CodecError),
    /// The stream failed.
    #[error("stream: {0}")]
    Io(#[from] std::io::Error),
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::messages::{Command, CommandBody, StationMessage, Teleop};

    fn teleop(seq: u64) -> StationMessage {
        StationMessage::Command(Command {
            seq,
            body: CommandBody::Teleop(Teleop {
                linear: 0.3,
                angular: -0.1,
            }),
        })
    }

    #[test]
    fn frames_are_split_however_the_bytes_arrive() {
        let mut stream = Vec::new();
        for seq in 0..3 {
            stream.extend(encode_frame(&teleop(seq)).unwrap());
        }
        let mut reader = FrameReader::new();
        let mut got = Vec::new();
        for byte in &stream {
            reader.push(std::slice::from_ref(byte));
            while let Some(m) = reader.next_message::<StationMessage>().unwrap() {
                got.push(m);
            }
        }
        assert_eq!(got, (0..3).map(teleop).collect::<Vec<_>>());
        assert_eq!(reader.finish(), Ok(()));
    }

    #[test]
    fn an_oversize_frame_is_refused_from_its_prefix_alone() {
        let mut reader = FrameReader::new();
        reader.push(&(MAX_FRAME as u32 + 1).to_le_bytes());
        assert!(matches!(
            reader.next_message::<StationMessage>(),
            Err(CodecError::FrameTooLarge { offset: 0, .. })
        ));
    }

    #[test]
    fn a_cut_stream_says_where_and_trailing_bytes_are_refused() {
        let frame = encode_frame(&teleop(7)).unwrap();
        let mut reader = FrameReader::new();
        reader.push(&frame[..frame.len() - 2]);
        assert_eq!(reader.next_message::<StationMessage>(), Ok(None));
        let err = reader.finish().unwrap_err();
        assert_eq!(
            err,
            CodecError::Truncated {
                offset: 0,
                have: frame.len() - 2,
                need: frame.len()
            }
        );
        let mut body = encode(&teleop(7)).unwrap();
        body.push(0);
        assert!(matches!(
            decode::<StationMessage>(&body),
            Err(CodecError::TrailingBytes { extra: 1, .. })
        ));
    }
}
