//! The occupancy grid: log-odds per cell, cut into fixed tiles held by `Arc`. A particle's map
//! shares every tile with its relatives and copies one (`Arc::make_mut`) only when it writes to
//! it, so the memory of many particles grows with what differs between their maps, not with
//! particles × map.

use crate::geom::floor_i32;
use glam::DVec2;
use std::sync::Arc;

/// Cells per tile side (a 5 m scan touches a few tiles at 0.05 m).
pub const TILE: usize = 64;

/// One tile of log-odds.
#[derive(Clone, Debug, PartialEq)]
pub struct Tile {
    /// Row-major log-odds, `TILE` × `TILE`.
    pub log_odds: Vec<f32>,
    /// Revision: bumped on every write (for map deltas).
    pub revision: u64,
}

impl Tile {
    fn new() -> Self {
        Self {
            log_odds: vec![0.0; TILE * TILE],
            revision: 0,
        }
    }
}

/// Log-odds update constants (p_occ / p_free of a hit and a miss) and clamping.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LogOdds {
    /// Added to a cell a beam ends in.
    pub hit: f32,
    /// Added to a cell a beam passes through.
    pub miss: f32,
    /// Log-odds are clamped to ±this, so the map can still change.
    pub clamp: f32,
}

impl Default for LogOdds {
    fn default() -> Self {
        // p = 0.7 for a hit, 0.4 for a miss.
        Self {
            hit: (0.7f32 / 0.3).ln(),
            miss: (0.4f32 / 0.6).ln(),
            clamp: 8.0,
        }
    }
}

/// A tiled occupancy grid growing as needed.
#[derive(Clone, Debug)]
pub struct OccupancyGrid {
    resolution: f64,
    /// Tile index of the first tile column/row.
    origin: (i32, i32),
    width: usize,
    height: usize,
    tiles: Vec<Option<Arc<Tile>>>,
}

/// Log-odds beyond which a cell counts as occupied (or, negated, as free) in every map handed
/// out: map_server files, the GeoTIFF, Foxglove.
pub const DECIDED: f32 = 0.5;

/// A cell index (x, y) at the grid's resolution; cell (0, 0) has its corner at the origin.
pub type Cell = (i32, i32);

/// The cell of side `resolution` (m) containing `p`: every grid over the map (occupancy,
/// Voronoi, searched, height) shares these cells.
pub fn cell_at(p: DVec2, resolution: f64) -> Cell {
    (floor_i32(p.x / resolution), floor_i32(p.y / resolution))
}

/// The centre of cell `c` of side `resolution` (m).
pub fn cell_center(c: Cell, resolution: f64) -> DVec2 {
    DVec2::new(
        (f64::from(c.0) + 0.5) * resolution,
        (f64::from(c.1) + 0.5) * resolution,
    )
}

impl OccupancyGrid {
    /// An empty grid of `resolution` metres per cell.
    pub fn new(resolution: f64) -> Self {
        Self {
            resolution,
            origin: (0, 0),
            width: 0,
            height: 0,
            tiles: Vec::new(),
        }
    }

    /// Metres per cell.
    pub fn resolution(&self) -> f64 {
        self.resolution
    }

    /// The cell containing `p`.
    pub fn cell_of(&self, p: DVec2) -> Cell {
        cell_at(p, self.resolution)
    }

    /// Centre of a cell (m).
    pub fn center_of(&self, c: Cell) -> DVec2 {
        cell_center(c, self.resolution)
    }

    fn tile_of(c: Cell) -> ((i32, i32), usize) {
        let t = TILE as i32;
        let tile = (c.0.div_euclid(t), c.1.div_euclid(t));
        let within = (c.1.rem_euclid(t) * t + c.0.rem_euclid(t)) as usize;
        (tile, within)
    }

    fn slot(&self, tile: (i32, i32)) -> Option<usize> {
        let x = tile.0 - self.origin.0;
        let y = tile.1 - self.origin.1;
        (x >= 0 && y >= 0 && (x as usize) < self.width && (y as usize) < self.height)
            .then(|| y as usize * self.width + x as usize)
    }

    /// Log-odds of a cell (0 = unknown).
    #[inline]
    pub fn log_odds(&self, c: Cell) -> f32 {
        let (tile, within) = Self::tile_of(c);
        match self.slot(tile).and_then(|s| self.tiles[s].as_ref()) {
            Some(t) => t.log_odds[within],
            None => 0.0,
        }
    }

    fn grow_to(&mut self, tile: (i32, i32)) {
        if self.slot(tile).is_some() {
            return;
        }
        let (x0, y0) = if self.width == 0 {
            tile
        } else {
            (self.origin.0.min(tile.0), self.origin.1.min(tile.1))
        };
        let (x1, y1) = if self.width == 0 {
            tile
        } else {
            (
                (self.origin.0 + self.width as i32 - 1).max(tile.0),
                (self.origin.1 + self.height as i32 - 1).max(tile.1),
            )
        };
        // Grow by a margin so that a robot driving on does not regrow at every tile.
        let (x0, y0, x1, y1) = (x0 - 2, y0 - 2, x1 + 2, y1 + 2);
        let (w, h) = ((x1 - x0 + 1) as usize, (y1 - y0 + 1) as usize);
        let mut tiles = vec![None; w * h];
        for y in 0..self.height {
            for x in 0..self.width {
                let nx = (self.origin.0 + x as i32 - x0) as usize;
                let ny = (self.origin.1 + y as i32 - y0) as usize;
                tiles[ny * w + nx] = self.tiles[y * self.width + x].take();
            }
        }
        self.origin = (x0, y0);
        self.width = w;
        self.height = h;
        self.tiles = tiles;
    }

    /// Adds `delta` to a cell's log-odds, clamped; copies the tile first if it is shared.
    #[inline]
    pub fn add(&mut self, c: Cell, delta: f32, clamp: f32) {
        let (tile, within) = Self::tile_of(c);
        if self.slot(tile).is_none() {
            self.grow_to(tile);
        }
        let slot = self.slot(tile).expect("grown to hold the tile");
        let tile = self.tiles[slot].get_or_insert_with(|| Arc::new(Tile::new()));
        let tile = Arc::make_mut(tile);
        let v = &mut tile.log_odds[within];
        *v = (*v + delta).clamp(-clamp, clamp);
        tile.revision += 1;
    }

    /// Integrates one beam from `from` to `to`: a miss in every cell crossed, a hit in the last
    /// if `hit`.
    pub fn integrate_beam(&mut self, from: DVec2, to: DVec2, hit: bool, model: &LogOdds) {
        let a = self.cell_of(from);
        let b = self.cell_of(to);
        let (dx, dy) = ((b.0 - a.0).abs(), -(b.1 - a.1).abs());
        let (sx, sy) = (
            if a.0 < b.0 { 1 } else { -1 },
            if a.1 < b.1 { 1 } else { -1 },
        );
        let (mut x, mut y, mut err) = (a.0, a.1, dx + dy);
        // Bresenham's line over the cells.
        while (x, y) != b {
            self.add((x, y), model.miss, model.clamp);
            let e2 = 2 * err;
            if e2 >= dy {
                err += dy;
                x += sx;
            }
            if e2 <= dx {
                err += dx;
                y += sy;
            }
        }
        if hit {
            self.add(b, model.hit, model.clamp);
        } else {
            self.add(b, model.miss, model.clamp);
        }
    }

    /// Tiles allocated (including shared ones).
    pub fn tile_count(&self) -> usize {
        self.tiles.iter().flatten().count()
    }

    /// The allocated tiles with their tile index.
    pub fn tiles(&self) -> impl Iterator<Item = ((i32, i32), &Arc<Tile>)> {
        self.tiles.iter().enumerate().filter_map(|(i, t)| {
            t.as_ref().map(|t| {
                (
                    (
                        self.origin.0 + (i % self.width.max(1)) as i32,
                        self.origin.1 + (i / self.width.max(1)) as i32,
                    ),
                    t,
                )
            })
        })
    }

    /// The matching field of the occupied cells, walls blurred by `sigma` (m); None when
    /// nothing is occupied.
    pub fn likelihood_field(
        &self,
        sigma: f64,
    ) -> Option<crate::track::correlative::LikelihoodField> {
        crate::track::correlative::LikelihoodField::from_cells(
            &self.occupied_cells(),
            self.resolution,
            sigma,
        )
    }

    /// The cells more likely occupied than not.
    pub fn occupied_cells(&self) -> Vec<Cell> {
        let t = TILE as i32;
        let mut cells = Vec::new();
        for ((tx, ty), tile) in self.tiles() {
            for (k, &l) in tile.log_odds.iter().enumerate() {
                if l > 0.0 {
                    cells.push((tx * t + k as i32 % t, ty * t + k as i32 / t));
                }
            }
        }
        cells
    }

    /// Bounds of the known area in cells: (min, max) inclusive, or None if empty.
    pub fn cell_bounds(&self) -> Option<(Cell, Cell)> {
        let t = TILE as i32;
        let mut bounds: Option<(Cell, Cell)> = None;
        for (tile, _) in self.tiles() {
            let lo = (tile.0 * t, tile.1 * t);
            let hi = (lo.0 + t - 1, lo.1 + t - 1);
            bounds = Some(match bounds {
                None => (lo, hi),
                Some((a, b)) => (
                    (a.0.min(lo.0), a.1.min(lo.1)),
                    (b.0.max(hi.0), b.1.max(hi.1)),
                ),
            });
        }
        bounds
    }

    /// A grid from a ROS map_server map (occupied cells strongly occupied, free strongly free,
    /// unknown left at 0), for localisation on a saved map. The map must be axis-aligned.
    pub fn from_map_server(map: &crate::slam::map_server::MapServerMap, strength: f32) -> Self {
        let mut grid = Self::new(map.resolution);
        let offset = (
            (map.origin.x / map.resolution).round() as i32,
            (map.origin.y / map.resolution).round() as i32,
        );
        for row in 0..map.height {
            for col in 0..map.width {
                let delta = match map.cell(col, row) {
                    Some(true) => strength,
                    Some(false) => -strength,
                    None => continue,
                };
                grid.add(
                    (offset.0 + col as i32, offset.1 + row as i32),
                    delta,
                    strength,
                );
            }
        }
        grid
    }

    /// Writes the map as a ROS map_server PGM + YAML pair (`stem.pgm`, `stem.yaml`).
    pub fn write_map_server(&self, yaml: &std::path::Path) -> std::io::Result<()> {
        let ((x0, y0), (x1, y1)) = self.cell_bounds().unwrap_or(((0, 0), (0, 0)));
        let (w, h) = ((x1 - x0 + 1) as usize, (y1 - y0 + 1) as usize);
        let mut pgm = format!("P5\n{w} {h}\n255\n").into_bytes();
        for row in 0..h {
            let y = y1 - row as i32;
            for col in 0..w {
                let l = self.log_odds((x0 + col as i32, y));
                pgm.push(if l > DECIDED {
                    0
                } else if l < -DECIDED {
                    254
                } else {
                    205
                });
            }
        }
        let pgm_path = yaml.with_extension("pgm");
        crate::files::write(&pgm_path, pgm)?;
        let name = pgm_path
            .file_name()
            .and_then(|n| n.to_str())
            .unwrap_or("map.pgm");
        crate::files::write(
            yaml,
            format!(
                "image: {name}\nresolution: {}\norigin: [{}, {}, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n",
                self.resolution,
                f64::from(x0) * self.resolution,
                f64::from(y0) * self.resolution
            ),
        )?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_beam_frees_its_path_and_occupies_its_end() {
        let mut grid = OccupancyGrid::new(0.05);
        let model = LogOdds::default();
        grid.integrate_beam(DVec2::new(0.02, 0.02), DVec2::new(1.02, 0.02), true, &model);
        assert!(grid.log_odds(grid.cell_of(DVec2::new(0.5, 0.02))) < 0.0);
        assert!(grid.log_odds(grid.cell_of(DVec2::new(1.02, 0.02))) > 0.0);
        assert_eq!(grid.log_odds(grid.cell_of(DVec2::new(0.5, 1.0))), 0.0);
        // Negative coordinates land in their own tiles.
        grid.integrate_beam(DVec2::new(0.0, 0.0), DVec2::new(-4.0, -4.0), true, &model);
        assert!(grid.log_odds(grid.cell_of(DVec2::new(-4.0, -4.0))) > 0.0);
    }

    #[test]
    fn copies_share_tiles_until_written() {
        let mut grid = OccupancyGrid::new(0.05);
        let model = LogOdds::default();
        for i in 0..50 {
            let a = i as f64 * 0.1;
            grid.integrate_beam(
                DVec2::ZERO,
                DVec2::new(6.0 * a.cos(), 6.0 * a.sin()),
                true,
                &model,
            );
        }
        let copy = grid.clone();
        let shared = grid
            .tiles()
            .zip(copy.tiles())
            .filter(|((_, a), (_, b))| Arc::ptr_eq(a, b))
            .count();
        assert_eq!(shared, grid.tile_count());
        let mut written = copy.clone();
        written.add((0, 0), 1.0, 8.0);
        let still_shared = grid
            .tiles()
            .zip(written.tiles())
            .filter(|((_, a), (_, b))| Arc::ptr_eq(a, b))
            .count();
        assert_eq!(
            still_shared,
            grid.tile_count() - 1,
            "only the written tile is copied"
        );
    }
}
