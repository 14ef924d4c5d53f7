//! Distance from every cell of a grid to its nearest obstacle cell, and which cell that is:
//! brushfire from all obstacles at once, passing on the obstacle's coordinates rather than a step
//! count, so distances are (near-)Euclidean. Keys are integer squared distances, so a bucketed
//! queue makes a push and a pop O(1). When cells become occupied or free, Lau, Sprunk and
//! Burgard's update (IROS 2010) visits only the cells whose distance changes: a freed obstacle
//! "raises" the cells it was nearest to, and the obstacles around them "lower" them again.
//!
//! Distances are only propagated up to a limit: beyond it a cell has no nearest obstacle. The
//! Voronoi grid needs nothing farther, and the limit bounds the work.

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

impl DistanceMap {
    /// An empty map (no obstacles) propagating distances up to `limit` cells.
    pub fn new(width: usize, height: usize, limit: f64) -> Self {
        let n = width * height;
        assert!(
            n < NONE as usize,
            "a grid of {width} × {height} cells is too large"
        );
        let limit = limit.max(0.0).ceil();
        Self {
            width,
            height,
            squared: vec![FAR; n],
            nearest: vec![NONE; n],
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
    pub fn coords(&self, i: u32) -> (i32, i32) {
        let i = i as usize;
        ((i % self.width) as i32, (i / self.width) as i32)
    }

    /// Squared distance (cells²) from cell `i` to its nearest obstacle; [`FAR`] beyond the limit.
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
