//! Any bytes, as a stream of frames or as one datagram, to every decoder: errors are fine,
//! panics, hangs and runaway allocations are bugs.
#![no_main]

use libfuzzer_sys::fuzz_target;
use proto::codec::{self, FrameReader};
use proto::handshake::{Hello, HelloPrefix, HelloReply};
use proto::messages::{AgentMessage, StationMessage};

fuzz_target!(|data: &[u8]| {
    if let Ok(AgentMessage::MapTile(tile)) = codec::decode::<AgentMessage>(data) {
        let _ = tile.unpack();
    }
    if let Ok(AgentMessage::Keyframe(k)) = codec::decode::<AgentMessage>(data) {
        let _ = k.depth();
        let _ = k.colour();
    }
    let _ = codec::decode::<StationMessage>(data);
    let _ = codec::decode::<Hello>(data);
    let _ = codec::decode::<HelloReply>(data);
    let _ = codec::decode_prefix_at::<HelloPrefix>(data, 0);
    for split in [1usize, 7, 4096] {
        let mut reader = FrameReader::new();
        for chunk in data.chunks(split) {
            reader.push(chunk);
            while let Ok(Some(_)) = reader.next_message::<StationMessage>() {}
        }
        let _ = reader.finish();
    }
});
