//! Superpixel quality metrics, with the definitions of the superpixel
//! benchmark of Stutz, Hermans and Leibe ("Superpixels: An Evaluation of the
//! State-of-the-Art", CVIU 2018; github.com/davidstutz/superpixel-benchmark,
//! `lib_eval/evaluation.cpp`).
//!
//! Both inputs are label maps of the same size; label values are arbitrary
//! `u32` (they need not be dense), and a ground-truth label is just another
//! segment (the renderer's instance map, background included). With `N` the
//! number of pixels, `S` the superpixels and `G` the ground-truth segments:
//!
//! - **Boundary pixel**: a pixel with a 4-neighbour of a different label.
//! - **Boundary recall** (higher is better): the share of ground-truth
//!   boundary pixels that have a superpixel boundary pixel within a
//!   `(2r + 1) x (2r + 1)` window around them (Chebyshev distance `<= r`,
//!   clipped at the image border). The benchmark sets `r` relative to the
//!   image diagonal; here it is given in pixels.
//! - **Undersegmentation error** (lower is better), the corrected variant of
//!   Neubert and Protzel: `(1/N) * sum_G sum_{S : S ∩ G != ∅} min(|S ∩ G|, |S \ G|)`.
//!   Every superpixel that leaks across a ground-truth boundary is charged
//!   the smaller of its two sides, so a superpixel that sits on a boundary
//!   with only a few pixels over it costs little.
//! - **Achievable segmentation accuracy** (higher is better):
//!   `(1/N) * sum_S max_G |S ∩ G|`, the accuracy of the best segmentation
//!   that could be assembled from the superpixels.
//!
//! Maps of different sizes have no meaningful score: every function returns
//! `NaN` for them, and also for empty maps.

use std::collections::HashMap;

use navigator::image::Image;

/// Pixels with a 4-neighbour of a different label.
pub fn boundary_mask(labels: &Image<u32>) -> Vec<bool> {
    let (w, h) = (labels.width() as usize, labels.height() as usize);
    let px = labels.pixels();
    let mut mask = vec![false; w * h];
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            if x + 1 < w && px[i] != px[i + 1] {
                mask[i] = true;
                mask[i + 1] = true;
            }
            if y + 1 < h && px[i] != px[i + w] {
                mask[i] = true;
                mask[i + w] = true;
            }
        }
    }
    mask
}

/// Share of ground-truth boundary pixels with a superpixel boundary pixel
/// within `tolerance_px` (Chebyshev distance). `1.0` when the ground truth
/// has no boundary at all (nothing to miss; the reference implementation
/// returns 0 there); `NaN` for maps of different or empty size.
pub fn boundary_recall(labels: &Image<u32>, ground_truth: &Image<u32>, tolerance_px: u32) -> f64 {
    if !labels.same_size(ground_truth) || labels.is_empty() {
        return f64::NAN;
    }
    let (w, h) = (labels.width() as usize, labels.height() as usize);
    let r = tolerance_px as usize;
    let sp = boundary_mask(labels);
    // Dilate the superpixel boundary by r (separable: rows, then columns).
    let mut rows = vec![false; w * h];
    for y in 0..h {
        let src = &sp[y * w..(y + 1) * w];
        let dst = &mut rows[y * w..(y + 1) * w];
        // Running count of boundary pixels in the window [x - r, x + r].
        let mut count = src[..r.min(w)].iter().filter(|b| **b).count();
        for x in 0..w {
            if x + r < w && src[x + r] {
                count += 1;
            }
            if x > r && src[x - r - 1] {
                count -= 1;
            }
            dst[x] = count > 0;
        }
    }
    let mut near = vec![false; w * h];
    for x in 0..w {
        let mut count = (0..r.min(h)).filter(|y| rows[y * w + x]).count();
        for y in 0..h {
            if y + r < h && rows[(y + r) * w + x] {
                count += 1;
            }
            if y > r && rows[(y - r - 1) * w + x] {
                count -= 1;
            }
            near[y * w + x] = count > 0;
        }
    }
    let gt = boundary_mask(ground_truth);
    let (mut hit, mut total) = (0u64, 0u64);
    for (g, n) in gt.iter().zip(&near) {
        if *g {
            total += 1;
            hit += u64::from(*n);
        }
    }
    if total == 0 { 1.0 } else { hit as f64 / total as f64 }
}

/// Intersection sizes `|S ∩ G|` keyed by `(superpixel, ground truth)`, and
/// the superpixel sizes.
fn intersections(labels: &Image<u32>, ground_truth: &Image<u32>) -> (HashMap<(u32, u32), u64>, HashMap<u32, u64>) {
    let mut inter: HashMap<(u32, u32), u64> = HashMap::new();
    let mut sizes: HashMap<u32, u64> = HashMap::new();
    // Runs of equal pairs are common; count them before touching the maps.
    let mut run: Option<((u32, u32), u64)> = None;
    for (&s, &g) in labels.pixels().iter().zip(ground_truth.pixels()) {
        match &mut run {
            Some((key, n)) if *key == (s, g) => *n += 1,
            _ => {
                if let Some((key, n)) = run.take() {
                    *inter.entry(key).or_default() += n;
                    *sizes.entry(key.0).or_default() += n;
                }
                run = Some(((s, g), 1));
            }
        }
    }
    if let Some((key, n)) = run {
        *inter.entry(key).or_default() += n;
        *sizes.entry(key.0).or_default() += n;
    }
    (inter, sizes)
}

/// Corrected undersegmentation error of Neubert and Protzel:
/// `(1/N) sum_G sum_{S ∩ G != ∅} min(|S ∩ G|, |S \ G|)`. `NaN` for maps of
/// different or empty size.
pub fn undersegmentation_error(labels: &Image<u32>, ground_truth: &Image<u32>) -> f64 {
    if !labels.same_size(ground_truth) || labels.is_empty() {
        return f64::NAN;
    }
    let (inter, sizes) = intersections(labels, ground_truth);
    let mut error = 0u64;
    for (&(s, _), &n) in &inter {
        let size = sizes.get(&s).copied().unwrap_or(n);
        error += n.min(size - n);
    }
    error as f64 / labels.pixels().len() as f64
}

/// Achievable segmentation accuracy: `(1/N) sum_S max_G |S ∩ G|`. `NaN` for
/// maps of different or empty size.
pub fn achievable_segmentation_accuracy(labels: &Image<u32>, ground_truth: &Image<u32>) -> f64 {
    if !labels.same_size(ground_truth) || labels.is_empty() {
        return f64::NAN;
    }
    let (inter, _) = intersections(labels, ground_truth);
    let mut best: HashMap<u32, u64> = HashMap::new();
    for (&(s, _), &n) in &inter {
        let b = best.entry(s).or_default();
        *b = (*b).max(n);
    }
    best.values().sum::<u64>() as f64 / labels.pixels().len() as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    fn img(w: u32, h: u32, px: &[u32]) -> Image<u32> {
        Image::from_vec(w, h, px.to_vec()).expect("size")
    }

    /// Ground truth for the 4x4 cases: left half 0, right half 1.
    fn halves() -> Image<u32> {
        img(4, 4, &[0, 0, 1, 1, 0, 0, 1, 1, 0, 0, 1, 1, 0, 0, 1, 1])
    }

    #[test]
    fn boundary_mask_marks_both_sides() {
        let m = boundary_mask(&halves());
        let expect: Vec<bool> = (0..16).map(|i| i % 4 == 1 || i % 4 == 2).collect();
        assert_eq!(m, expect);
        assert!(boundary_mask(&img(3, 1, &[7, 7, 7])).iter().all(|b| !b));
    }

    #[test]
    fn perfect_superpixels() {
        let gt = halves();
        // Different label values, same partition.
        let sp = img(4, 4, &[5, 5, 9, 9, 5, 5, 9, 9, 5, 5, 9, 9, 5, 5, 9, 9]);
        assert_eq!(boundary_recall(&sp, &gt, 0), 1.0);
        assert_eq!(undersegmentation_error(&sp, &gt), 0.0);
        assert_eq!(achievable_segmentation_accuracy(&sp, &gt), 1.0);
    }

    #[test]
    fn shifted_boundary() {
        // Superpixel boundary one column to the right of the true one:
        //   sp: 0 0 0 1     gt: 0 0 1 1
        let gt = halves();
        let sp = img(4, 4, &[0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 1]);
        // GT boundary pixels are columns 1 and 2 (8 pixels); SP boundary
        // pixels are columns 2 and 3. With r = 0 only column 2 is hit.
        assert_eq!(boundary_recall(&sp, &gt, 0), 0.5);
        assert_eq!(boundary_recall(&sp, &gt, 1), 1.0);
        // S0 = columns 0-2 (12 px) overlaps G0 by 8 and G1 by 4; S1 lies in G1.
        // Error: min(8, 4) + min(4, 8) + min(4, 0) = 8; 8 / 16 = 0.5.
        assert_eq!(undersegmentation_error(&sp, &gt), 0.5);
        // ASA: S0 best overlap 8, S1 4 -> 12 / 16.
        assert_eq!(achievable_segmentation_accuracy(&sp, &gt), 0.75);
    }

    #[test]
    fn single_superpixel_and_oversegmentation() {
        let gt = halves();
        let one = img(4, 4, &[3; 16]);
        assert_eq!(boundary_recall(&one, &gt, 3), 0.0);
        // One superpixel over both halves: min(8, 8) + min(8, 8) = 16 -> 1.0.
        assert_eq!(undersegmentation_error(&one, &gt), 1.0);
        assert_eq!(achievable_segmentation_accuracy(&one, &gt), 0.5);
        // Every pixel its own superpixel: no error, full recall.
        let each = img(4, 4, &(0..16).collect::<Vec<_>>());
        assert_eq!(boundary_recall(&each, &gt, 0), 1.0);
        assert_eq!(undersegmentation_error(&each, &gt), 0.0);
        assert_eq!(achievable_segmentation_accuracy(&each, &gt), 1.0);
    }

    #[test]
    fn small_leak_costs_its_size() {
        // GT: a 2x2 square (label 1) in the top-left corner of a 4x4 image.
        let gt = img(4, 4, &[1, 1, 0, 0, 1, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]);
        // SP: the square plus pixel (2, 0) is one superpixel; the rest another.
        let sp = img(4, 4, &[1, 1, 1, 0, 1, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]);
        // S1 ∩ G1 = 4, S1 \ G1 = 1 -> 1; S1 ∩ G0 = 1, S1 \ G0 = 4 -> 1;
        // S0 lies in G0 -> 0. Error 2 / 16.
        assert_eq!(undersegmentation_error(&sp, &gt), 0.125);
        // ASA: S1 -> 4, S0 -> 11: 15 / 16.
        assert_eq!(achievable_segmentation_accuracy(&sp, &gt), 0.9375);
        // GT boundary (4-connectivity; the corner (0, 0) is interior):
        // (1,0) (0,1) (1,1) (2,0) (2,1) (0,2) (1,2). SP boundary: (2,0) (0,1)
        // (1,1) (3,0) (2,1) (0,2) (1,2). Only (1,0) is missed at r = 0.
        assert_eq!(boundary_recall(&sp, &gt, 0), 6.0 / 7.0);
        assert_eq!(boundary_recall(&sp, &gt, 1), 1.0);
    }

    #[test]
    fn tolerance_window_is_chebyshev_and_clipped() {
        // 7x7, GT boundary at a single vertical line between columns 0 and 1;
        // the superpixel boundary is between columns 4 and 5 (SP boundary
        // pixels in columns 4 and 5). GT boundary pixels: columns 0 and 1.
        let gt = img(7, 7, &(0..49).map(|i| u32::from(i % 7 >= 1)).collect::<Vec<_>>());
        let sp = img(7, 7, &(0..49).map(|i| u32::from(i % 7 >= 5)).collect::<Vec<_>>());
        assert_eq!(boundary_recall(&sp, &gt, 2), 0.0);
        // r = 3 reaches column 4 from column 1 only.
        assert_eq!(boundary_recall(&sp, &gt, 3), 0.5);
        assert_eq!(boundary_recall(&sp, &gt, 4), 1.0);
        assert_eq!(boundary_recall(&sp, &gt, 100), 1.0);
        // A lone boundary pixel diagonal to a GT boundary pixel counts at r = 1.
        let gt = img(3, 3, &[0, 0, 0, 0, 1, 0, 0, 0, 0]);
        let sp = img(3, 3, &[2, 0, 0, 0, 0, 0, 0, 0, 0]);
        // GT boundary: the centre and its 4 neighbours; SP boundary: (0,0),
        // (1,0), (0,1). At r = 0 two of five are hit; at r = 1 all are, e.g.
        // (2,1) is at Chebyshev distance 1 from (1,0).
        assert_eq!(boundary_recall(&sp, &gt, 1), 1.0);
        assert_eq!(boundary_recall(&sp, &gt, 0), 0.4);
    }

    #[test]
    fn no_ground_truth_boundary_and_mismatched_sizes() {
        let gt = img(2, 2, &[0; 4]);
        let sp = img(2, 2, &[0, 1, 2, 3]);
        assert_eq!(boundary_recall(&sp, &gt, 1), 1.0);
        assert_eq!(undersegmentation_error(&sp, &gt), 0.0);
        let other = img(4, 1, &[0; 4]);
        assert!(boundary_recall(&sp, &other, 1).is_nan());
        assert!(undersegmentation_error(&sp, &other).is_nan());
        assert!(achievable_segmentation_accuracy(&sp, &other).is_nan());
        let empty = Image::<u32>::default();
        assert!(boundary_recall(&empty, &empty, 1).is_nan());
    }
}
