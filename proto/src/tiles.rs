//! Map tiles on the wire: fixed squares of the occupancy grid, each with a revision and a hash
//! of its content, compressed.
//!
//! A cell travels as its log-odds quantised to a signed byte ([`LOG_ODDS_STEP`] per unit), 0
//! meaning never observed. The hash is of those bytes, so the agent and a station agree on it
//! exactly, and a station that holds a tile with the same hash needs nothing more for it.

use serde::{Deserialize, Serialize};

/// Cells per tile side.
pub const TILE_SIDE: usize = 64;

/// Cells per tile.
pub const TILE_CELLS: usize = TILE_SIDE * TILE_SIDE;

/// Log-odds per unit of a quantised cell: ±127 covers ±12.7, beyond any clamp of the map.
pub const LOG_ODDS_STEP: f32 = 0.1;

/// zstd level: tiles are small and sent often; level 3 is zstd's own default balance.
const ZSTD_LEVEL: i32 = 3;

/// Which tile: cell (i, j) of the map lies in tile (⌊i / 64⌋, ⌊j / 64⌋).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub struct TileKey {
    /// Tile column (x).
    pub x: i32,
    /// Tile row (y).
    pub y: i32,
}

/// One tile as sent.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MapTile {
    /// Which tile.
    pub key: TileKey,
    /// Increases every time the agent's tile changes.
    pub revision: u64,
    /// Hash of the quantised cells ([`content_hash`]).
    pub hash: u64,
    /// The quantised cells, row-major from the tile's lowest x and y, zstd-compressed.
    pub compressed: Vec<u8>,
}

/// What is wrong with a received tile.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum TileError {
    /// A tile must have exactly [`TILE_CELLS`] cells.
    #[error("tile {key:?} has {cells} cells, not {TILE_CELLS}")]
    WrongSize {
        /// Which tile.
        key: TileKey,
        /// Cells found.
        cells: usize,
    },
    /// The compressed bytes do not decompress.
    #[error("tile {key:?} does not decompress: {reason}")]
    Corrupt {
        /// Which tile.
        key: TileKey,
        /// What zstd said.
        reason: String,
    },
    /// The cells do not match the hash sent with them.
    #[error("tile {key:?} fails its content hash ({found:016x}, expected {expected:016x})")]
    HashMismatch {
        /// Which tile.
        key: TileKey,
        /// Hash of the cells received.
        found: u64,
        /// Hash sent.
        expected: u64,
    },
}

/// Quantises a log-odds value for the wire.
pub fn quantise(log_odds: f32) -> i8 {
    if log_odds.is_nan() {
        return 0;
    }
    (log_odds / LOG_ODDS_STEP).round().clamp(-127.0, 127.0) as i8
}

/// The log-odds a quantised cell stands for.
pub fn dequantise(cell: i8) -> f32 {
    f32::from(cell) * LOG_ODDS_STEP
}

/// FNV-1a (64 bit) over the cells: stable across platforms and versions, cheap, and a tile that
/// differs in any cell gets another hash with overwhelming odds.
pub fn content_hash(cells: &[i8]) -> u64 {
    let mut hash: u64 = 0xcbf2_9ce4_8422_2325;
    for &c in cells {
        hash ^= u64::from(c as u8);
        hash = hash.wrapping_mul(0x0000_0100_0000_01b3);
    }
    hash
}

/// Hash of a whole map from its tiles' hashes: what an agent and a station compare to know they
/// hold the same map (order-independent: the tiles are sorted by key first).
pub fn map_hash(tiles: impl IntoIterator<Item = (TileKey, u64)>) -> u64 {
    let mut sorted: Vec<(TileKey, u64)> = tiles.into_iter().collect();
    sorted.sort_unstable();
    let mut hash: u64 = 0xcbf2_9ce4_8422_2325;
    for (key, h) in sorted {
        for byte in key
            .x
            .to_le_bytes()
            .into_iter()
            .chain(key.y.to_le_bytes())
            .chain(h.to_le_bytes())
        {
            hash ^= u64::from(byte);
            hash = hash.wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
    hash
}

impl MapTile {
    /// Packs a tile's quantised cells.
    pub fn pack(key: TileKey, revision: u64, cells: &[i8]) -> Result<Self, TileError> {
        if cells.len() != TILE_CELLS {
            return Err(TileError::WrongSize {
                key,
                cells: cells.len(),
            });
        }
        let bytes: Vec<u8> = cells.iter().map(|&c| c as u8).collect();
        let compressed =
            zstd::bulk::compress(&bytes, ZSTD_LEVEL).map_err(|e| TileError::Corrupt {
                key,
                reason: e.to_string(),
            })?;
        Ok(Self {
            key,
            revision,
            hash: content_hash(cells),
            compressed,
        })
    }

    /// Unpacks the cells, checking their number and hash. Decompression never produces more
    /// than one tile's worth, whatever the bytes claim.
    pub fn unpack(&self) -> Result<Vec<i8>, TileError> {
        let key = self.key;
        let bytes = zstd::bulk::decompress(&self.compressed, TILE_CELLS).map_err(|e| {
            TileError::Corrupt {
                key,
                reason: e.to_string(),
            }
        })?;
        if bytes.len() != TILE_CELLS {
            return Err(TileError::WrongSize {
                key,
                cells: bytes.len(),
            });
        }
        let cells: Vec<i8> = bytes.into_iter().map(|b| b as i8).collect();
        let found = content_hash(&cells);
        if found != self.hash {
            return Err(TileError::HashMismatch {
                key,
                found,
                expected: self.hash,
            });
        }
        Ok(cells)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn corridor() -> Vec<i8> {
        // Unknown everywhere but a free corridor with walls along it.
        let mut cells = vec![0i8; TILE_CELLS];
        for x in 0..TILE_SIDE {
            for y in 20..30 {
                cells[y * TILE_SIDE + x] = quantise(-2.0);
            }
            cells[19 * TILE_SIDE + x] = quantise(3.5);
            cells[30 * TILE_SIDE + x] = quantise(3.5);
        }
        cells
    }

    #[test]
    fn a_tile_round_trips_compressed_and_checks_its_hash() {
        let cells = corridor();
        let key = TileKey { x: -3, y: 2 };
        let tile = MapTile::pack(key, 5, &cells).unwrap();
        assert!(
            tile.compressed.len() < TILE_CELLS / 20,
            "{}",
            tile.compressed.len()
        );
        assert_eq!(tile.unpack().unwrap(), cells);
        let mut other = cells.clone();
        other[100] = 1;
        assert_ne!(content_hash(&other), tile.hash);
        let forged = MapTile {
            hash: tile.hash ^ 1,
            ..tile.clone()
        };
        assert!(matches!(
            forged.unpack(),
            Err(TileError::HashMismatch { .. })
        ));
        let broken = MapTile {
            compressed: tile.compressed[..tile.compressed.len() / 2].to_vec(),
            ..tile
        };
        assert!(matches!(broken.unpack(), Err(TileError::Corrupt { .. })));
        assert!(matches!(
            MapTile::pack(key, 0, &cells[1..]),
            Err(TileError::WrongSize { cells: 4095, .. })
        ));
    }

    #[test]
    fn a_decompression_bomb_is_refused() {
        let big = vec![0u8; 64 * TILE_CELLS];
        let tile = MapTile {
            key: TileKey { x: 0, y: 0 },
            revision: 0,
            hash: 0,
            compressed: zstd::bulk::compress(&big, 3).unwrap(),
        };
        assert!(matches!(tile.unpack(), Err(TileError::Corrupt { .. })));
    }

    #[test]
    fn quantisation_keeps_sign_and_clamps() {
        assert_eq!(quantise(0.0), 0);
        assert_eq!(quantise(0.26), 3);
        assert_eq!(quantise(-100.0), -127);
        assert_eq!(quantise(f32::NAN), 0);
        assert!((dequantise(quantise(1.23)) - 1.2).abs() < 1e-6);
    }
}
