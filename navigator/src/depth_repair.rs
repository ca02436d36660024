//! Depth-hole repair by anisotropic (Perona-Malik) diffusion, as the sweeping
//! paper applied to its Kinect data. Measured pixels stay fixed; holes (`0.0`)
//! are filled by diffusion whose conductance falls off across depth edges, so
//! a hole next to a depth discontinuity takes the value of the side it
//! belongs to instead of a blur of both. Only holes up to `max_hole_share`
//! of the image are filled: a large region without returns (beyond the
//! sensor's range, a window, an opening) is unknown, not something to invent.

use serde::{Deserialize, Serialize};

use crate::image::DepthImage;

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct DiffusionParams {
    /// Edge scale of the conductance `g = 1 / (1 + (|grad| / kappa)^2)`, metres.
    pub kappa_m: f32,
    /// Upper bound on diffusion sweeps.
    pub max_iterations: u32,
    /// Connected holes larger than this share of the image (and than 64 px) stay holes.
    pub max_hole_share: f32,
}

impl Default for DiffusionParams {
    fn default() -> Self {
        Self {
            kappa_m: 0.05,
            max_iterations: 64,
            max_hole_share: 0.01,
        }
    }
}

/// Fills holes in place. Holes larger than the diffusion can reach within
/// `max_iterations` sweeps stay `0.0`. Returns the number of pixels filled.
pub fn fill_holes(depth: &mut DepthImage, params: &DiffusionParams) -> usize {
    let (w, h) = (depth.width() as usize, depth.height() as usize);
    if w == 0 || h == 0 {
        return 0;
    }
    let px = depth.pixels_mut();
    let is_hole: Vec<bool> = px.iter().map(|d| !d.is_finite() || *d <= 0.0).collect();
    if !is_hole.iter().any(|h| *h) {
        return 0;
    }
    // Keep only small connected holes (4-connectivity).
    let limit = ((params.max_hole_share * (w * h) as f32) as usize).max(64);
    let mut holes: Vec<usize> = Vec::new();
    let mut seen = vec![false; w * h];
    let mut component = Vec::new();
    let mut stack = Vec::new();
    for start in 0..w * h {
        if !is_hole[start] || seen[start] {
            continue;
        }
        component.clear();
        stack.push(start);
        seen[start] = true;
        while let Some(i) = stack.pop() {
            component.push(i);
            let (x, y) = (i % w, i / w);
            let mut visit = |j: usize| {
                if is_hole[j] && !seen[j] {
                    seen[j] = true;
                    stack.push(j);
                }
            };
            if x > 0 {
                visit(i - 1);
            }
            if x + 1 < w {
                visit(i + 1);
            }
            if y > 0 {
                visit(i - w);
            }
            if y + 1 < h {
                visit(i + w);
            }
        }
        if component.len() <= limit {
            holes.extend_from_slice(&component);
        } else {
            for &i in &component {
                px[i] = 0.0;
            }
        }
    }
    if holes.is_empty() {
        return 0;
    }
    for &i in &holes {
        px[i] = 0.0;
    }
    let inv_k2 = 1.0 / (params.kappa_m * params.kappa_m).max(1e-12);
    // Seed: nearest-known propagation so diffusion starts from plausible values.
    let mut known: Vec<bool> = px.iter().map(|d| *d > 0.0).collect();
    let mut frontier_pass = 0;
    let mut remaining = holes.clone();
    while !remaining.is_empty() && frontier_pass < params.max_iterations {
        frontier_pass += 1;
        let mut next = Vec::with_capacity(remaining.len());
        let mut updates = Vec::new();
        for &i in &remaining {
            let (x, y) = (i % w, i / w);
            // Take the smallest known neighbour: the occluding (near) side is
            // the safe choice for obstacle avoidance.
            let mut best = f32::INFINITY;
            let mut visit = |j: usize| {
                if known[j] && px[j] < best {
                    best = px[j];
                }
            };
            if x > 0 {
                visit(i - 1);
            }
            if x + 1 < w {
                visit(i + 1);
            }
            if y > 0 {
                visit(i - w);
            }
            if y + 1 < h {
                visit(i + w);
            }
            if best.is_finite() {
                updates.push((i, best));
            } else {
                next.push(i);
            }
        }
        if updates.is_empty() {
            break;
        }
        for (i, d) in updates {
            px[i] = d;
            known[i] = true;
        }
        remaining = next;
    }
    let fillable: Vec<usize> = holes.iter().copied().filter(|&i| known[i]).collect();
    // Perona-Malik sweeps over the filled holes only (measured pixels are fixed).
    for _ in 0..params.max_iterations.min(16) {
        let mut max_change = 0.0f32;
        for &i in &fillable {
            let (x, y) = (i % w, i / w);
            let c = px[i];
            let mut num = 0.0f32;
            let mut den = 0.0f32;
            let mut acc = |j: usize| {
                let n = px[j];
                if n > 0.0 {
                    let g = 1.0 / (1.0 + (n - c) * (n - c) * inv_k2);
                    num += g * n;
                    den += g;
                }
            };
            if x > 0 {
                acc(i - 1);
            }
            if x + 1 < w {
                acc(i + 1);
            }
            if y > 0 {
                acc(i - w);
            }
            if y + 1 < h {
                acc(i + w);
            }
            if den > 0.0 {
                let v = num / den;
                max_change = max_change.max((v - c).abs());
                px[i] = v;
            }
        }
        if max_change < 1e-4 {
            break;
        }
    }
    fillable.len()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fills_hole_inside_a_plane() {
        let mut d = DepthImage::filled(20, 10, 2.0);
        for v in 3..6 {
            for u in 5..9 {
                d.pixels_mut()[v * 20 + u] = 0.0;
            }
        }
        assert_eq!(fill_holes(&mut d, &DiffusionParams::default()), 12);
        assert!(d.pixels().iter().all(|x| (x - 2.0).abs() < 1e-5));
    }

    #[test]
    fn leaves_large_holes_alone() {
        let mut d = DepthImage::filled(40, 40, 2.0);
        for i in 0..400 {
            d.pixels_mut()[i] = 0.0; // ten full rows: 25 % of the image
        }
        d.pixels_mut()[1000] = 0.0; // one small hole
        assert_eq!(fill_holes(&mut d, &DiffusionParams::default()), 1);
        assert!(d.pixels()[..400].iter().all(|x| *x == 0.0));
        assert!((d.pixels()[1000] - 2.0).abs() < 1e-6);
    }

    #[test]
    fn keeps_an_edge_sharp() {
        // Left half 1 m, right half 3 m, a hole column on the boundary.
        let mut d = DepthImage::filled(20, 10, 1.0);
        for v in 0..10 {
            for u in 10..20 {
                d.pixels_mut()[v * 20 + u] = 3.0;
            }
            d.pixels_mut()[v * 20 + 10] = 0.0;
        }
        fill_holes(&mut d, &DiffusionParams::default());
        for v in 0..10 {
            let x = d.pixels()[v * 20 + 10];
            assert!((x - 1.0).abs() < 0.05 || (x - 3.0).abs() < 0.05, "blurred to {x}");
        }
    }
}
