//! Which map tiles each station still needs. The agent's grid is packed tile by tile when a
//! tile's revision changes; a station is sent the tiles whose content hash differs from what it
//! holds (told at connection, or learnt as tiles are sent), so a reconnecting station gets only
//! what changed while it was away, and a tile that changes often is sent once per round, not once
//! per change.

use crate::control::arbiter::StationId;
use crate::slam::grid::{OccupancyGrid, TILE, Tile};
use proto::messages::Holdings;
use proto::tiles::{MapTile, TileKey, map_hash, quantise};
use std::collections::{HashMap, HashSet};
use std::sync::Arc;

/// The packed tiles and what each station holds.
#[derive(Debug, Default)]
pub struct MapSync {
    /// Packed tiles with the grid tile they were packed from. Holding that tile keeps it from
    /// being written in place (the grid copies a shared tile before writing), so "the same tile"
    /// means unchanged, even when the map is another FastSLAM particle's from one round to the
    /// next.
    packed: HashMap<TileKey, (Option<Arc<Tile>>, MapTile)>,
    holdings: HashMap<StationId, HashMap<TileKey, u64>>,
}

impl MapSync {
    /// Packs the tiles of `grid` that changed since the last call. A tile packed before that
    /// `grid` lacks (another particle's map did not reach it) is packed empty (unknown).
    pub fn refresh(&mut self, grid: &OccupancyGrid) {
        let mut present = HashSet::new();
        for ((x, y), tile) in grid.tiles() {
            let key = TileKey { x, y };
            present.insert(key);
            if self
                .packed
                .get(&key)
                .is_some_and(|(from, _)| from.as_ref().is_some_and(|f| Arc::ptr_eq(f, tile)))
            {
                continue;
            }
            let cells: Vec<i8> = tile.log_odds.iter().map(|&l| quantise(l)).collect();
            self.pack(key, Some(tile.clone()), &cells);
        }
        let gone: Vec<TileKey> = self
            .packed
            .iter()
            .filter(|(key, (from, _))| from.is_some() && !present.contains(key))
            .map(|(key, _)| *key)
            .collect();
        for key in gone {
            self.pack(key, None, &[0; TILE * TILE]);
        }
    }

    fn pack(&mut self, key: TileKey, from: Option<Arc<Tile>>, cells: &[i8]) {
        let revision = self.packed.get(&key).map_or(0, |(_, t)| t.revision) + 1;
        if let Ok(packed) = MapTile::pack(key, revision, cells) {
            self.packed.insert(key, (from, packed));
        }
    }

    /// Hash of the whole map as packed.
    pub fn map_hash(&self) -> u64 {
        map_hash(self.packed.iter().map(|(k, (_, t))| (*k, t.hash)))
    }

    /// Tiles packed.
    pub fn tiles(&self) -> usize {
        self.packed.len()
    }

    /// A station joined holding `holdings` (empty on its first connection).
    pub fn joined(&mut self, station: StationId, holdings: &Holdings) {
        self.holdings
            .insert(station, holdings.tiles.iter().copied().collect());
    }

    /// A station left.
    pub fn left(&mut self, station: StationId) {
        self.holdings.remove(&station);
    }

    /// The tiles `station` lacks or holds in another version, in key order.
    pub fn due(&self, station: StationId) -> Vec<&MapTile> {
        let Some(held) = self.holdings.get(&station) else {
            return Vec::new();
        };
        let mut due: Vec<&MapTile> = self
            .packed
            .values()
            .map(|(_, t)| t)
            .filter(|t| held.get(&t.key) != Some(&t.hash))
            .collect();
        due.sort_by_key(|t| t.key);
        due
    }

    /// The tile `key` with content `hash` is on its way to `station`.
    pub fn sent(&mut self, station: StationId, key: TileKey, hash: u64) {
        if let Some(held) = self.holdings.get_mut(&station) {
            held.insert(key, hash);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::slam::grid::LogOdds;
    use glam::DVec2;

    #[test]
    fn a_station_gets_only_the_tiles_it_lacks_or_holds_in_another_version() {
        let model = LogOdds::default();
        let mut grid = OccupancyGrid::new(0.05);
        grid.integrate_beam(DVec2::ZERO, DVec2::new(6.0, 0.5), true, &model);
        let mut sync = MapSync::default();
        sync.refresh(&grid);
        let all = sync.tiles();
        assert!(all >= 2, "{all}");
        sync.joined(1, &Holdings::default());
        let due: Vec<MapTile> = sync.due(1).into_iter().cloned().collect();
        assert_eq!(due.len(), all);
        for t in &due {
            sync.sent(1, t.key, t.hash);
        }
        assert!(sync.due(1).is_empty());
        // One more beam near the origin changes one tile: only it is due.
        grid.integrate_beam(DVec2::ZERO, DVec2::new(0.5, 1.0), true, &model);
        sync.refresh(&grid);
        let again = sync.due(1);
        assert_eq!(
            again.len(),
            1,
            "{:?}",
            again.iter().map(|t| t.key).collect::<Vec<_>>()
        );
        // A station that reconnects saying what it holds gets just the difference too.
        let holdings = Holdings {
            tiles: due.iter().map(|t| (t.key, t.hash)).collect(),
            ..Holdings::default()
        };
        sync.joined(2, &holdings);
        assert_eq!(sync.due(2).len(), 1);
        let before = sync.map_hash();
        grid.integrate_beam(DVec2::ZERO, DVec2::new(0.5, 1.0), true, &model);
        sync.refresh(&grid);
        assert_ne!(sync.map_hash(), before);
    }

    #[test]
    fn another_particles_map_is_sent_where_it_differs_even_at_equal_revisions() {
        let mut a = OccupancyGrid::new(0.05);
        a.add((5, 5), 1.0, 10.0);
        let mut b = OccupancyGrid::new(0.05);
        b.add((6, 6), 1.0, 10.0);
        let mut sync = MapSync::default();
        sync.joined(1, &Holdings::default());
        sync.refresh(&a);
        let first: Vec<(TileKey, u64)> = sync.due(1).iter().map(|t| (t.key, t.hash)).collect();
        for (key, hash) in &first {
            sync.sent(1, *key, *hash);
        }
        // The best particle changes: same tile, same revision, other content.
        sync.refresh(&b);
        let due: Vec<(TileKey, u64)> = sync.due(1).iter().map(|t| (t.key, t.hash)).collect();
        assert_eq!(due.len(), 1);
        assert_eq!(due[0].0, first[0].0);
        assert_ne!(due[0].1, first[0].1);
        let mut fresh = MapSync::default();
        fresh.refresh(&b);
        assert_eq!(sync.map_hash(), fresh.map_hash());
        // A tile the new best map lacks is sent as unknown.
        let mut c = b.clone();
        c.add((500, 500), 1.0, 10.0);
        sync.refresh(&c);
        assert_eq!(sync.tiles(), 2);
        sync.refresh(&b);
        let emptied = sync
            .packed
            .values()
            .find(|(from, _)| from.is_none())
            .expect("the lacking tile is packed empty");
        assert!(emptied.1.unpack().unwrap().iter().all(|&c| c == 0));
    }
}
