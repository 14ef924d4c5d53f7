//! The 2D map's tiles as egui textures: a tile is uploaded when its content hash changes, and
//! only then.

use egui::{Color32, ColorImage, TextureHandle, TextureOptions};
use proto::tiles::{TILE_SIDE, TileKey, dequantise};
use std::collections::HashMap;
use std::sync::Arc;

/// Colour of a never-observed cell.
pub const UNKNOWN: Color32 = Color32::from_rgb(92, 100, 112);
const FREE: [f32; 3] = [236.0, 236.0, 228.0];
const OCCUPIED: [f32; 3] = [22.0, 22.0, 28.0];

/// A cell's colour: unknown, or blended from free to occupied by its probability.
pub fn cell_colour(cell: i8) -> Color32 {
    if cell == 0 {
        return UNKNOWN;
    }
    let p = 1.0 / (1.0 + (-dequantise(cell)).exp());
    let mix = |i: usize| (FREE[i] + (OCCUPIED[i] - FREE[i]) * p) as u8;
    Color32::from_rgb(mix(0), mix(1), mix(2))
}

/// A tile's picture: image row 0 is the tile's highest y, so north is up on screen.
pub fn tile_image(cells: &[i8]) -> ColorImage {
    let mut pixels = Vec::with_capacity(TILE_SIDE * TILE_SIDE);
    for row in (0..TILE_SIDE).rev() {
        pixels.extend(
            cells[row * TILE_SIDE..(row + 1) * TILE_SIDE]
                .iter()
                .map(|&c| cell_colour(c)),
        );
    }
    ColorImage::new([TILE_SIDE, TILE_SIDE], pixels)
}

/// The textures of one robot's map.
#[derive(Default)]
pub struct TileTextures {
    textures: HashMap<TileKey, (u64, TextureHandle)>,
    /// Tile uploads so far (a tile uploaded again when it changed counts again).
    pub uploads: u64,
    /// The map revision last synced: the tiles are looked at again only when it changes.
    synced: Option<u64>,
}

impl TileTextures {
    /// Uploads the tiles whose hash differs from the one uploaded, drops those gone; nothing to
    /// do while the map's `revision` ([`crate::state::Mirror::map_revision`]) stays the same.
    pub fn sync(
        &mut self,
        ctx: &egui::Context,
        tiles: &HashMap<TileKey, (u64, Arc<[i8]>)>,
        revision: u64,
    ) {
        if self.synced == Some(revision) {
            return;
        }
        self.synced = Some(revision);
        self.textures.retain(|k, _| tiles.contains_key(k));
        for (key, (hash, cells)) in tiles {
            match self.textures.get_mut(key) {
                Some((held, _)) if held == hash => {}
                Some((held, texture)) => {
                    texture.set(tile_image(cells), TextureOptions::NEAREST);
                    *held = *hash;
                    self.uploads += 1;
                }
                None => {
                    let name = format!("tile {} {}", key.x, key.y);
                    let texture =
                        ctx.load_texture(name, tile_image(cells), TextureOptions::NEAREST);
                    self.textures.insert(*key, (*hash, texture));
                    self.uploads += 1;
                }
            }
        }
    }

    /// The textures with their tiles.
    pub fn iter(&self) -> impl Iterator<Item = (&TileKey, &TextureHandle)> {
        self.textures.iter().map(|(k, (_, t))| (k, t))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unknown_free_and_occupied_cells_look_different_and_north_is_up() {
        assert_eq!(cell_colour(0), UNKNOWN);
        let free = cell_colour(-40);
        let wall = cell_colour(40);
        assert!(free.r() > 200 && wall.r() < 50, "{free:?} {wall:?}");
        let mut cells = vec![0i8; TILE_SIDE * TILE_SIDE];
        cells[(TILE_SIDE - 1) * TILE_SIDE] = 40;
        let image = tile_image(&cells);
        assert_eq!(image.pixels[0], wall);
    }

    #[test]
    fn only_changed_tiles_are_uploaded_again() {
        let ctx = egui::Context::default();
        let mut textures = TileTextures::default();
        let cells = vec![-20i8; TILE_SIDE * TILE_SIDE];
        let mut tiles = HashMap::new();
        for x in 0..3 {
            tiles.insert(TileKey { x, y: 0 }, (x as u64, cells.clone().into()));
        }
        textures.sync(&ctx, &tiles, 1);
        assert_eq!(textures.uploads, 3);
        // Looked at again (a new revision), nothing changed: nothing uploaded.
        textures.sync(&ctx, &tiles, 2);
        assert_eq!(textures.uploads, 3);
        tiles.get_mut(&TileKey { x: 1, y: 0 }).unwrap().0 = 99;
        textures.sync(&ctx, &tiles, 3);
        assert_eq!(textures.uploads, 4);
        tiles.remove(&TileKey { x: 2, y: 0 });
        textures.sync(&ctx, &tiles, 4);
        assert_eq!(textures.iter().count(), 2);
    }
}
