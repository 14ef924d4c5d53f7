//! Procedural surface patterns, evaluated at a point of a face (deterministic, no image files).

use super::world::{Surface, Texture};

/// floor() by an integer cast: without SSE4.1 the float rounding functions are library calls,
/// and textures take several per pixel.
#[inline]
fn floor(x: f64) -> f64 {
    let t = x as i64 as f64;
    if t > x { t - 1.0 } else { t }
}

#[inline]
fn fract(x: f64) -> f64 {
    x - floor(x)
}

fn hash(ix: i64, iy: i64) -> f64 {
    // A cheap integer hash of the lattice point (32-bit mixing is plenty for a texture).
    let mut h = (ix as u32).wrapping_mul(0x9E37_79B1) ^ (iy as u32).wrapping_mul(0x85EB_CA77);
    h ^= h >> 15;
    h = h.wrapping_mul(0x2C1B_3C6D);
    h ^= h >> 12;
    f64::from(h) / f64::from(u32::MAX)
}

/// Smooth value noise in [0, 1] with features of unit size.
fn value_noise(u: f64, v: f64) -> f64 {
    let (fu, fv) = (floor(u), floor(v));
    let (ix, iy) = (fu as i64, fv as i64);
    let (tu, tv) = (u - fu, v - fv);
    let (su, sv) = (tu * tu * (3.0 - 2.0 * tu), tv * tv * (3.0 - 2.0 * tv));
    let a = hash(ix, iy) + (hash(ix + 1, iy) - hash(ix, iy)) * su;
    let b = hash(ix, iy + 1) + (hash(ix + 1, iy + 1) - hash(ix, iy + 1)) * su;
    a + (b - a) * sv
}

fn mix(a: [u8; 3], b: [u8; 3], t: f64) -> [f32; 3] {
    let t = t.clamp(0.0, 1.0) as f32;
    [0, 1, 2].map(|i| f32::from(a[i]) * (1.0 - t) + f32::from(b[i]) * t)
}

/// The colour (0–255 per channel) of `surface` at face coordinates (u, v) in metres.
pub fn sample(surface: &Surface, u: f64, v: f64) -> [f32; 3] {
    let s = surface.scale;
    match surface.texture {
        Texture::Plain => mix(surface.color, surface.color, 0.0),
        Texture::Checker => {
            let odd = (floor(u / s) as i64 + floor(v / s) as i64).rem_euclid(2) == 1;
            mix(surface.color, surface.color2, if odd { 1.0 } else { 0.0 })
        }
        Texture::Stripes => {
            let odd = (floor(v / s) as i64).rem_euclid(2) == 1;
            mix(surface.color, surface.color2, if odd { 1.0 } else { 0.0 })
        }
        Texture::Bricks => {
            let brick_h = s / 2.0;
            let row = floor(v / brick_h);
            let shifted = u + if (row as i64).rem_euclid(2) == 1 {
                s / 2.0
            } else {
                0.0
            };
            let (fu, fv) = (fract(shifted / s), fract(v / brick_h));
            let mortar = 0.06;
            if fu < mortar || fv < mortar * 2.0 {
                mix(surface.color2, surface.color2, 0.0)
            } else {
                let shade = hash(floor(shifted / s) as i64, row as i64) * 0.35;
                mix(surface.color, [40, 30, 25], shade)
            }
        }
        Texture::Noise => {
            let (nu, nv) = (u / s, v / s);
            let n = 0.65 * value_noise(nu, nv) + 0.35 * value_noise(nu * 3.1, nv * 3.1);
            mix(surface.color, surface.color2, n)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn textures_vary_across_the_surface() {
        for texture in [
            Texture::Checker,
            Texture::Bricks,
            Texture::Noise,
            Texture::Stripes,
        ] {
            let surface = Surface {
                texture,
                color: [200, 50, 50],
                color2: [20, 20, 200],
                scale: 0.2,
            };
            let samples: Vec<[f32; 3]> = (0..50)
                .map(|i| sample(&surface, i as f64 * 0.037, i as f64 * 0.061))
                .collect();
            let distinct = samples.windows(2).filter(|w| w[0] != w[1]).count();
            assert!(distinct > 5, "{texture:?} shows no pattern");
        }
        let plain = Surface::plain([1, 2, 3]);
        assert_eq!(sample(&plain, 0.3, 0.9), [1.0, 2.0, 3.0]);
    }
}
