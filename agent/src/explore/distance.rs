//! Distance from every cell of a grid to its nearest obstacle cell, and which cell that is:
//! brushfire from all obstacles at once, passing on the obstacle's coordinates rather than a step
//! count, so distances are (near-)Euclidean. Keys are integer squared distances, so a bucketed
//! queue makes a push and a pop O(1). When cells become occupied or free, Lau, Sprunk and
//! Burgard's update (IROS 2010) visits only the cells whose distance changes: a freed obstacle
//! "raises" the cells it was nearest to, and the obstacles around them "lower" them again.
//!
//! Distances are only propagated up to a limit: beyond it a cell has no nearest obstacle. The
//! Voronoi grid needs nothing farther, and the limit bounds the work.
//!
//! A whole grid is built at once by the exact Euclidean distance transform of Felzenszwalb and
//! Huttenlocher (a pass down the columns, then the lower envelope of parabolas along each row,
//! rows in parallel), which keeps the nearest obstacle too: the state it leaves is one the
//! incremental update goes on from.

use rayon::prelude::*;

/// No obstacle within the limit.
pub const NONE: u32 = u32::MAX;
/// The squared distance of a cell with no obstacle within the limit.
pub const FAR: u32 = u32::MAX;

/// A priority queue of cells keyed by small integers, one bucket per key.
#[derive(Clone, Debug, Default)]
struct BucketQueue {
    buckets: Vec<Vec<u32>>,
    /// No bucket below this holds anything.
    lowest: usize,
    len: usize,
}

impl BucketQueue {
    fn push(&mut self, key: u32, cell: u32) {
        let key = key as usize;
        if key >= self.buckets.len() {
            self.buckets.resize_with(key + 1, Vec::new);
        }
        self.buckets[key].push(cell);
        self.lowest = self.lowest.min(key);
        self.len += 1;
    }

    fn clear(&mut self) {
        for bucket in &mut self.buckets {
            bucket.clear();
        }
        self.lowest = 0;
        self.len = 0;
    }

    fn pop(&mut self) -> Option<u32> {
        if self.len == 0 {
            self.lowest = 0;
            return None;
        }
        while self.buckets[self.lowest].is_empty() {
            self.lowest += 1;
        }
        self.len -= 1;
        self.buckets[self.lowest].pop()
    }
}

/// The distance map of a `width` × `height` grid (cells indexed row-major, `x + y·width`).
#[derive(Clone, Debug)]
pub struct DistanceMap {
    width: usize,
    height: usize,
    /// Divides cell indices by the width, for [`DistanceMap::coords`].
    rows: RowOf,
    /// Squared distance (cells²) to the nearest obstacle, [`FAR`] beyond the limit.
    squared: Vec<u32>,
    /// Index of the nearest obstacle cell, [`NONE`] beyond the limit.
    nearest: Vec<u32>,
    occupied: Vec<bool>,
    raising: Vec<bool>,
    /// Squared distances above this are not propagated.
    limit_squared: u32,
    queue: BucketQueue,
    /// Cells whose nearest obstacle changed in the last update.
    changed: Vec<u32>,
    marked: Vec<bool>,
}

/// The 8 neighbours' offsets.
const NEIGHBOURS: [(i32, i32); 8] = [
    (1, 0),
    (-1, 0),
    (0, 1),
    (0, -1),
    (1, 1),
    (1, -1),
    (-1, 1),
    (-1, -1),
];

/// The row of a cell index, by a multiplication rather than a division (a division costs some
/// tens of cycles, and planners and the classification ask for coordinates in their inner
/// loops): `i / width` is `(i · m) >> 64` with `m = ⌊2⁶⁴ / width⌋ + 1`, exact for every 32-bit
/// `i` because `width` < 2³².
#[derive(Clone, Copy, Debug)]
struct RowOf {
    multiplier: u128,
}

impl RowOf {
    fn new(width: usize) -> Self {
        Self {
            multiplier: (1u128 << 64) / width.max(1) as u128 + 1,
        }
    }

    #[inline]
    fn of(self, i: u32) -> u32 {
        ((u128::from(i) * self.multiplier) >> 64) as u32
    }
}

impl DistanceMap {
    /// An empty map (no obstacles) propagating distances up to `limit` cells.
    pub fn new(width: usize, height: usize, limit: f64) -> Self {
        let mut map = Self::unset(width, height, limit);
        map.squared.fill(FAR);
        map.nearest.fill(NONE);
        map
    }

    /// The map of the obstacles of `occupied` (row-major, one flag per cell), computed at once
    /// as by [`DistanceMap::rebuild`], without first filling an empty map.
    pub fn of_mask(width: usize, height: usize, limit: f64, occupied: &[bool]) -> Self {
        let mut map = Self::unset(width, height, limit);
        map.rebuild(occupied);
        map
    }

    /// Buffers of zeros (the allocator hands them out untouched; pages are faulted in by
    /// whoever writes them first, in parallel in a rebuild), not yet a valid map.
    fn unset(width: usize, height: usize, limit: f64) -> Self {
        let n = width * height;
        assert!(
            n < NONE as usize,
            "a grid of {width} × {height} cells is too large"
        );
        let limit = limit.max(0.0).ceil();
        Self {
            width,
            height,
            rows: RowOf::new(width),
            squared: vec![0; n],
            nearest: vec![0; n],
            occupied: vec![false; n],
            raising: vec![false; n],
            limit_squared: (limit * limit).min(f64::from(u32::MAX - 1)) as u32,
            queue: BucketQueue::default(),
            changed: Vec::new(),
            marked: vec![false; n],
        }
    }

    /// Width (cells).
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height (cells).
    pub fn height(&self) -> usize {
        self.height
    }

    /// The cell index of `(x, y)`, if inside.
    pub fn index(&self, x: i32, y: i32) -> Option<u32> {
        (x >= 0 && y >= 0 && (x as usize) < self.width && (y as usize) < self.height)
            .then(|| (x as usize + y as usize * self.width) as u32)
    }

    /// The coordinates of cell `i`.
    #[inline]
    pub fn coords(&self, i: u32) -> (i32, i32) {
        let y = self.rows.of(i);
        ((i - y * self.width as u32) as i32, y as i32)
    }

    /// Squared distance (cells²) from cell `i` to its nearest obstacle; [`FAR`] beyond the limit.
    #[inline]
    pub fn squared(&self, i: u32) -> u32 {
        self.squared[i as usize]
    }

    /// Distance (cells) from cell `i` to its nearest obstacle; infinite beyond the limit.
    pub fn distance(&self, i: u32) -> f64 {
        match self.squared[i as usize] {
            FAR => f64::INFINITY,
            d => f64::from(d).sqrt(),
        }
    }

    /// The nearest obstacle cell of `i`, if one is within the limit.
    pub fn nearest(&self, i: u32) -> Option<u32> {
        Some(self.nearest[i as usize]).filter(|&n| n != NONE)
    }

    /// Whether cell `i` is an obstacle.
    pub fn is_occupied(&self, i: u32) -> bool {
        self.occupied[i as usize]
    }

    /// Cells whose nearest obstacle changed in the last [`DistanceMap::update`], each once.
    pub fn changed(&self) -> &[u32] {
        &self.changed
    }

    /// Makes cell `i` an obstacle (applied at the next update).
    pub fn occupy(&mut self, i: u32) {
        let c = i as usize;
        if self.occupied[c] {
            return;
        }
        self.occupied[c] = true;
        self.raising[c] = false;
        self.squared[c] = 0;
        self.nearest[c] = i;
        self.queue.push(0, i);
    }

    /// Makes cell `i` free (applied at the next update).
    pub fn clear(&mut self, i: u32) {
        let c = i as usize;
        if !self.occupied[c] {
            return;
        }
        self.occupied[c] = false;
        self.raising[c] = true;
        self.squared[c] = FAR;
        self.nearest[c] = NONE;
        self.queue.push(0, i);
    }

    /// Makes the obstacles exactly those of `occupied` (row-major, one flag per cell) and
    /// computes every distance afresh; changes not yet propagated are dropped (the mask is the
    /// truth). [`DistanceMap::changed`] is left empty: every cell may have changed.
    pub fn rebuild(&mut self, occupied: &[bool]) {
        assert_eq!(occupied.len(), self.occupied.len(), "mask of another size");
        let (w, h) = (self.width, self.height);
        // Only queued cells can be raising; a fresh map's buffers stay untouched.
        for bucket in &self.queue.buckets {
            for &c in bucket {
                self.raising[c as usize] = false;
            }
        }
        self.queue.clear();
        for &c in &self.changed {
            self.marked[c as usize] = false;
        }
        self.changed.clear();
        self.occupied.copy_from_slice(occupied);
        if w == 0 || h == 0 {
            return;
        }
        let limit = (f64::from(self.limit_squared).sqrt().floor() as usize).min(h);
        // Down the columns: the row of the nearest obstacle in the same column within the limit
        // (stored as row + 1, 0 for none, so the buffer starts as the allocator's zeros), by a
        // sweep up and a sweep down, row by row so memory is read in order. Bands of rows go in
        // parallel, each sweep starting `limit` rows before its band.
        let mut column_row = vec![0u32; w * h];
        let band = h
            .div_ceil(2 * rayon::current_num_threads())
            .max(limit)
            .max(1);
        column_row
            .par_chunks_mut(band * w)
            .enumerate()
            .for_each(|(b, out)| {
                let (top, bottom) = (b * band, (b * band + out.len() / w).min(h));
                nearest_in_columns(occupied, w, limit, top, bottom, out);
            });
        // Along the rows: the lower envelope of the parabolas (x − q)² + dy(q)².
        let limit_squared = i64::from(self.limit_squared);
        self.squared
            .par_chunks_mut(w)
            .zip(self.nearest.par_chunks_mut(w))
            .enumerate()
            .for_each_init(
                || Envelope::with_capacity(w),
                |envelope, (y, (squared, nearest))| {
                    let rows = &column_row[y * w..(y + 1) * w];
                    envelope.build(rows, y as i32);
                    envelope.read(|x, q, d| {
                        if d <= limit_squared {
                            squared[x] = d as u32;
                            let row = rows[q as usize] as usize - 1;
                            nearest[x] = (q as usize + row * w) as u32;
                        } else {
                            squared[x] = FAR;
                            nearest[x] = NONE;
                        }
                    });
                },
            );
    }

    /// Propagates the changes since the last update.
    pub fn update(&mut self) {
        for &c in &self.changed {
            self.marked[c as usize] = false;
        }
        self.changed.clear();
        while let Some(s) = self.queue.pop() {
            let c = s as usize;
            self.note_change(s);
            if self.raising[c] {
                self.raise(s);
            } else if self.nearest[c] != NONE && self.occupied[self.nearest[c] as usize] {
                self.lower(s);
            }
        }
    }

    fn note_change(&mut self, s: u32) {
        if !self.marked[s as usize] {
            self.marked[s as usize] = true;
            self.changed.push(s);
        }
    }

    /// `s` lost its obstacle: so do the neighbours that had the same one (they are raised in
    /// turn); the others become sources that lower the raised region again.
    fn raise(&mut self, s: u32) {
        let (x, y) = self.coords(s);
        for (dx, dy) in NEIGHBOURS {
            let Some(n) = self.index(x + dx, y + dy) else {
                continue;
            };
            let nc = n as usize;
            let obstacle = self.nearest[nc];
            if obstacle == NONE || self.raising[nc] {
                continue;
            }
            if self.occupied[obstacle as usize] {
                self.queue.push(self.squared[nc], n);
            } else {
                let key = self.squared[nc];
                self.squared[nc] = FAR;
                self.nearest[nc] = NONE;
                self.raising[nc] = true;
                self.queue.push(key, n);
            }
        }
        self.raising[s as usize] = false;
    }

    /// Offers `s`'s obstacle to its neighbours.
    fn lower(&mut self, s: u32) {
        let (x, y) = self.coords(s);
        let obstacle = self.nearest[s as usize];
        let (ox, oy) = self.coords(obstacle);
        for (dx, dy) in NEIGHBOURS {
            let (nx, ny) = (x + dx, y + dy);
            let Some(n) = self.index(nx, ny) else {
                continue;
            };
            let nc = n as usize;
            if self.raising[nc] {
                continue;
            }
            let (ex, ey) = ((nx - ox) as i64, (ny - oy) as i64);
            let d = (ex * ex + ey * ey) as u64;
            if d > u64::from(self.limit_squared) {
                continue;
            }
            let d = d as u32;
            let theirs = self.nearest[nc];
            let stale = theirs == NONE || !self.occupied[theirs as usize];
            if d < self.squared[nc] || (d == self.squared[nc] && stale && theirs != obstacle) {
                self.squared[nc] = d;
                self.nearest[nc] = obstacle;
                self.queue.push(d, n);
            }
        }
    }
}

/// The column pass for rows `top..bottom` into `out` (those rows of the row-major buffer): in
/// each column, the row of the nearest obstacle within `limit` rows, plus one (0: none).
fn nearest_in_columns(
    occupied: &[bool],
    w: usize,
    limit: usize,
    top: usize,
    bottom: usize,
    out: &mut [u32],
) {
    let h = occupied.len() / w;
    // Rows start at 1 here, so 0 is "none seen".
    let mut last = vec![0usize; w];
    for y in top.saturating_sub(limit)..bottom {
        let row = &occupied[y * w..(y + 1) * w];
        for (x, &wall) in row.iter().enumerate() {
            if wall {
                last[x] = y + 1;
            }
        }
        if y >= top {
            let out = &mut out[(y - top) * w..(y - top + 1) * w];
            for x in 0..w {
                if last[x] != 0 && y + 1 - last[x] <= limit {
                    out[x] = last[x] as u32;
                }
            }
        }
    }
    last.fill(0);
    for y in (top..(bottom + limit).min(h)).rev() {
        let row = &occupied[y * w..(y + 1) * w];
        for (x, &wall) in row.iter().enumerate() {
            if wall {
                last[x] = y + 1;
            }
        }
        if y < bottom {
            let out = &mut out[(y - top) * w..(y - top + 1) * w];
            for x in 0..w {
                let below = out[x];
                // Above (or on) y within the limit, and nearer than the one found below.
                if last[x] != 0
                    && last[x] - (y + 1) <= limit
                    && (below == 0 || last[x] - (y + 1) < y + 1 - below as usize)
                {
                    out[x] = last[x] as u32;
                }
            }
        }
    }
}

/// The lower envelope of one row's parabolas, scratch reused from row to row.
struct Envelope {
    /// Columns whose parabolas make the envelope, left to right.
    columns: Vec<i32>,
    /// Their heights dy² at their vertex.
    heights: Vec<i64>,
    /// Where each begins to be the lowest (the first is −∞).
    starts: Vec<f64>,
    width: usize,
}

impl Envelope {
    fn with_capacity(width: usize) -> Self {
        Self {
            columns: Vec::with_capacity(width),
            heights: Vec::with_capacity(width),
            starts: Vec::with_capacity(width),
            width,
        }
    }

    /// From each column's nearest obstacle row plus one (0: none), for row `y`.
    fn build(&mut self, rows: &[u32], y: i32) {
        self.columns.clear();
        self.heights.clear();
        self.starts.clear();
        for (q, &row) in rows.iter().enumerate() {
            if row == 0 {
                continue;
            }
            let q = q as i32;
            let f = i64::from(row as i32 - 1 - y).pow(2);
            // Where parabola q overtakes the last one kept; drop those it hides entirely.
            loop {
                let Some(&p) = self.columns.last() else {
                    self.starts.push(f64::NEG_INFINITY);
                    break;
                };
                let fp = *self.heights.last().expect("kept with columns");
                let s = ((f + i64::from(q).pow(2)) - (fp + i64::from(p).pow(2))) as f64
                    / f64::from(2 * (q - p));
                if s <= *self.starts.last().expect("kept with columns") {
                    self.columns.pop();
                    self.heights.pop();
                    self.starts.pop();
                } else {
                    self.starts.push(s);
                    break;
                }
            }
            self.columns.push(q);
            self.heights.push(f);
        }
    }

    /// Calls `out(x, q, d)` for every column `x`: its nearest parabola `q` and the squared
    /// distance `d` (`i64::MAX` where the row has none).
    fn read(&self, mut out: impl FnMut(usize, i32, i64)) {
        if self.columns.is_empty() {
            for x in 0..self.width {
                out(x, 0, i64::MAX);
            }
            return;
        }
        let mut k = 0;
        for x in 0..self.width {
            let xf = x as f64;
            while k + 1 < self.columns.len() && self.starts[k + 1] < xf {
                k += 1;
            }
            let q = self.columns[k];
            let dx = i64::from(x as i32 - q);
            out(x, q, dx * dx + self.heights[k]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    /// The exact answer by brute force: squared distance to the nearest obstacle within the limit.
    fn brute(map: &DistanceMap, obstacles: &[u32]) -> Vec<u32> {
        (0..(map.width * map.height) as u32)
            .map(|i| {
                let (x, y) = map.coords(i);
                obstacles
                    .iter()
                    .map(|&o| {
                        let (ox, oy) = map.coords(o);
                        ((x - ox).pow(2) + (y - oy).pow(2)) as u32
                    })
                    .filter(|&d| d <= map.limit_squared)
                    .min()
                    .unwrap_or(FAR)
            })
            .collect()
    }

    /// Brushfire over an 8-grid is exact but for rare cells where the true nearest obstacle's
    /// region does not reach them along neighbours; those are off by well under a cell.
    fn assert_close(map: &DistanceMap, obstacles: &[u32]) {
        let truth = brute(map, obstacles);
        let mut wrong = 0;
        for (i, &t) in truth.iter().enumerate() {
            let got = map.squared(i as u32);
            if got != t {
                wrong += 1;
                assert!(
                    t != FAR && got != FAR && (f64::from(got).sqrt() - f64::from(t).sqrt()) < 0.5,
                    "cell {:?}: {got} against {t}",
                    map.coords(i as u32)
                );
            }
            if let Some(o) = map.nearest(i as u32) {
                assert!(map.is_occupied(o));
            }
        }
        assert!(wrong * 100 <= truth.len(), "{wrong} cells off");
    }

    #[test]
    fn distances_match_brute_force_built_at_once_and_changed_cell_by_cell() {
        let mut rng = Rng::new(5, "distance map");
        let mut map = DistanceMap::new(60, 40, 12.0);
        let mut obstacles: Vec<u32> = Vec::new();
        let add = |map: &mut DistanceMap, obstacles: &mut Vec<u32>, rng: &mut Rng| {
            let i = (rng.uniform() * 2400.0) as u32;
            if !obstacles.contains(&i) {
                obstacles.push(i);
                map.occupy(i);
            }
        };
        for _ in 0..40 {
            add(&mut map, &mut obstacles, &mut rng);
        }
        map.update();
        assert_close(&map, &obstacles);
        // Obstacles come and go: the incremental update lands where a rebuild would.
        for round in 0..20 {
            if round % 2 == 0 {
                let k = (rng.uniform() * obstacles.len() as f64) as usize % obstacles.len();
                map.clear(obstacles.swap_remove(k));
            } else {
                add(&mut map, &mut obstacles, &mut rng);
            }
            map.update();
            assert_close(&map, &obstacles);
        }
    }

    #[test]
    fn a_rebuild_is_exact_and_the_updates_go_on_from_it() {
        let mut rng = Rng::new(9, "distance rebuild");
        let (w, h) = (70usize, 50usize);
        let mut mask = vec![false; w * h];
        for _ in 0..60 {
            mask[(rng.uniform() * (w * h) as f64) as usize % (w * h)] = true;
        }
        let mut map = DistanceMap::new(w, h, 9.0);
        map.rebuild(&mask);
        let obstacles: Vec<u32> = (0..(w * h) as u32).filter(|&i| mask[i as usize]).collect();
        assert_eq!(map.squared, brute(&map, &obstacles));
        for i in 0..(w * h) as u32 {
            if let Some(o) = map.nearest(i) {
                let ((x, y), (ox, oy)) = (map.coords(i), map.coords(o));
                assert!(mask[o as usize]);
                assert_eq!(((x - ox).pow(2) + (y - oy).pow(2)) as u32, map.squared(i));
            }
        }
        // An obstacle taken away and one put down afterwards are propagated from that state.
        let mut obstacles = obstacles;
        map.clear(obstacles.swap_remove(7));
        let fresh = (rng.uniform() * (w * h) as f64) as u32 % (w * h) as u32;
        if !obstacles.contains(&fresh) {
            obstacles.push(fresh);
            map.occupy(fresh);
        }
        map.update();
        assert_close(&map, &obstacles);
    }

    #[test]
    fn rows_by_multiplication_are_rows_by_division() {
        for width in [1usize, 2, 3, 7, 640, 1000, 1024, 4097, 65_535, 1 << 20] {
            let rows = RowOf::new(width);
            let w = width as u32;
            let samples = (0..5000u32).chain((0..64).map(|k| u32::MAX - k)).chain(
                (1..2000)
                    .flat_map(|k| [k * w - 1, k * w, k * w + 1])
                    .filter(|&i| i < u32::MAX),
            );
            for i in samples {
                assert_eq!(rows.of(i), i / w, "{i} / {w}");
            }
        }
    }

    #[test]
    fn an_update_visits_only_what_changed() {
        let mut map = DistanceMap::new(200, 200, 10.0);
        for y in 0..200 {
            map.occupy(map.index(20, y).unwrap());
        }
        map.update();
        let first = map.changed().len();
        assert!(first > 200 * 15, "{first}");
        map.occupy(map.index(150, 150).unwrap());
        map.update();
        // One new obstacle changes at most the disc of the limit around it.
        let again = map.changed().len();
        assert!(again <= 21 * 21, "{again}");
        assert_eq!(map.squared(map.index(153, 154).unwrap()), 25);
        map.clear(map.index(150, 150).unwrap());
        map.update();
        assert_eq!(map.squared(map.index(153, 154).unwrap()), FAR);
        assert_eq!(map.squared(map.index(25, 10).unwrap()), 25);
    }
}
