//! A picture of the relation errors along a log: translational error (top) and rotational
//! error (bottom) of each relation at its first scan's time, with the mean as a line.

use image::{Rgb, RgbImage};

const WIDTH: u32 = 1200;
const PANEL: u32 = 300;
const MARGIN: u32 = 10;

/// Draws `(t1, translation m, rotation °)` per relation. Each panel's vertical scale runs to the
/// 99th percentile (outliers sit on the top edge) so the bulk stays readable.
pub fn error_plot(per_relation: &[(f64, f64, f64)]) -> RgbImage {
    let height = 2 * PANEL + 3 * MARGIN;
    let mut image = RgbImage::from_pixel(WIDTH, height, Rgb([255, 255, 255]));
    if per_relation.is_empty() {
        return image;
    }
    let t0 = per_relation
        .iter()
        .map(|r| r.0)
        .fold(f64::INFINITY, f64::min);
    let t1 = per_relation
        .iter()
        .map(|r| r.0)
        .fold(f64::NEG_INFINITY, f64::max);
    let span = (t1 - t0).max(1e-9);
    let panels: [(u32, Vec<f64>, Rgb<u8>); 2] = [
        (
            MARGIN,
            per_relation.iter().map(|r| r.1).collect(),
            Rgb([200, 40, 40]),
        ),
        (
            2 * MARGIN + PANEL,
            per_relation.iter().map(|r| r.2).collect(),
            Rgb([40, 80, 200]),
        ),
    ];
    for (top, values, colour) in panels {
        let mut sorted = values.clone();
        sorted.sort_by(f64::total_cmp);
        let scale = sorted[((sorted.len() - 1) as f64 * 0.99).ceil() as usize].max(1e-9);
        let mean = values.iter().sum::<f64>() / values.len() as f64;
        let row =
            |v: f64| top + PANEL - 1 - ((v / scale).clamp(0.0, 1.0) * f64::from(PANEL - 1)) as u32;
        // Frame and mean line.
        for x in MARGIN..WIDTH - MARGIN {
            image.put_pixel(x, top, Rgb([180, 180, 180]));
            image.put_pixel(x, top + PANEL - 1, Rgb([120, 120, 120]));
            image.put_pixel(x, row(mean), Rgb([60, 160, 60]));
        }
        for (r, v) in per_relation.iter().zip(&values) {
            let x = MARGIN + (((r.0 - t0) / span) * f64::from(WIDTH - 2 * MARGIN - 1)) as u32;
            let y = row(*v);
            for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                if x + dx < WIDTH && y + dy < top + PANEL {
                    image.put_pixel(x + dx, y + dy, colour);
                }
            }
        }
    }
    image
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_large_error_is_drawn_high_and_a_small_one_low() {
        let image = error_plot(&[(0.0, 0.01, 0.1), (10.0, 1.0, 5.0), (5.0, 0.02, 0.2)]);
        let red = |x: u32, y: u32| image.get_pixel(x, y) == &Rgb([200, 40, 40]);
        // The 1 m error at the right edge sits at the top of the first panel.
        let right = WIDTH - MARGIN - 1;
        assert!((MARGIN..MARGIN + 5).any(|y| red(right, y) || red(right - 1, y)));
        // The 0.01 m error at the left edge sits near the bottom.
        let bottom = MARGIN + PANEL - 1;
        assert!((bottom - 10..=bottom).any(|y| red(MARGIN, y)));
    }
}
