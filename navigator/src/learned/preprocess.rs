//! Image preparation for the networks and mapping their outputs back.

use crate::image::{DepthImage, Image, RgbImage, luminance};

/// Area-averaging resample of a single-channel plane (`src` is `sw x sh`)
/// to `dw x dh`. Exact for integer factors; fractional coverage otherwise.
pub fn resample_area(src: &[f32], sw: usize, sh: usize, dw: usize, dh: usize, out: &mut Vec<f32>) {
    out.clear();
    out.resize(dw * dh, 0.0);
    if sw == dw && sh == dh {
        out.copy_from_slice(src);
        return;
    }
    if dw > 0 && dh > 0 && sw.is_multiple_of(dw) && sh.is_multiple_of(dh) {
        box_average(src, sw, sh, dw, dh, out);
    } else {
        fractional_area(src, sw, sh, dw, dh, out);
    }
}

/// The general case of [`resample_area`]: fractional pixel coverage.
fn fractional_area(src: &[f32], sw: usize, sh: usize, dw: usize, dh: usize, out: &mut [f32]) {
    let fx = sw as f32 / dw as f32;
    let fy = sh as f32 / dh as f32;
    // Horizontal pass into a temporary `dw x sh` plane.
    let mut tmp = vec![0.0f32; dw * sh];
    for y in 0..sh {
        let row = &src[y * sw..(y + 1) * sw];
        for x in 0..dw {
            let (a, b) = (x as f32 * fx, (x + 1) as f32 * fx);
            let (mut acc, mut wsum) = (0.0, 0.0);
            let mut i = a.floor() as usize;
            while (i as f32) < b && i < sw {
                let w = (b.min(i as f32 + 1.0) - a.max(i as f32)).max(0.0);
                acc += w * row[i];
                wsum += w;
                i += 1;
            }
            tmp[y * dw + x] = if wsum > 0.0 { acc / wsum } else { 0.0 };
        }
    }
    for x in 0..dw {
        for y in 0..dh {
            let (a, b) = (y as f32 * fy, (y + 1) as f32 * fy);
            let (mut acc, mut wsum) = (0.0, 0.0);
            let mut i = a.floor() as usize;
            while (i as f32) < b && i < sh {
                let w = (b.min(i as f32 + 1.0) - a.max(i as f32)).max(0.0);
                acc += w * tmp[i * dw + x];
                wsum += w;
                i += 1;
            }
            out[y * dw + x] = if wsum > 0.0 { acc / wsum } else { 0.0 };
        }
    }
}

/// [`resample_area`] for integer factors, row by row: the same sums in the
/// same order (so bit-identical results), without the fractional weights
/// and with cache-friendly access.
fn box_average(src: &[f32], sw: usize, sh: usize, dw: usize, dh: usize, out: &mut [f32]) {
    let (kx, ky) = (sw / dw, sh / dh);
    let mut row_sums = vec![0.0f32; dw];
    for y in 0..dh {
        let dst = &mut out[y * dw..(y + 1) * dw];
        for i in 0..ky {
            let row = &src[(y * ky + i) * sw..(y * ky + i + 1) * sw];
            for (r, chunk) in row_sums.iter_mut().zip(row.chunks_exact(kx)) {
                let mut acc = 0.0f32;
                for &v in chunk {
                    acc += v;
                }
                *r = acc / kx as f32;
            }
            for (d, &r) in dst.iter_mut().zip(&row_sums) {
                *d += r;
            }
        }
        for d in dst.iter_mut() {
            *d /= ky as f32;
        }
    }
}

/// The frame's R, G and B planes (values 0..255) resized to `w x h` by
/// [`resample_area`]. Integer factors are averaged straight from the pixels,
/// with the same sums in the same order as the plane-by-plane path (so the
/// same bits), without building full-size float planes.
pub fn rgb_planes(rgb: &RgbImage, w: usize, h: usize, out: &mut [Vec<f32>; 3]) {
    let (sw, sh) = (rgb.width() as usize, rgb.height() as usize);
    let px = rgb.pixels();
    if w == 0 || h == 0 || sw < w || sh < h || !sw.is_multiple_of(w) || !sh.is_multiple_of(h) {
        let mut plane = Vec::with_capacity(sw * sh);
        for (c, p) in out.iter_mut().enumerate() {
            plane.clear();
            plane.extend(px.iter().map(|q| f32::from(q[c])));
            resample_area(&plane, sw, sh, w, h, p);
        }
        return;
    }
    for p in out.iter_mut() {
        p.clear();
        p.resize(w * h, 0.0);
    }
    let (kx, ky) = (sw / w, sh / h);
    if kx == 1 && ky == 1 {
        for (c, p) in out.iter_mut().enumerate() {
            for (d, q) in p.iter_mut().zip(px) {
                *d = f32::from(q[c]);
            }
        }
        return;
    }
    // As `box_average`: per source row, each block's mean along x; those
    // means summed over the block's rows, then divided by its height.
    let (kxf, kyf) = (kx as f32, ky as f32);
    let [pr, pg, pb] = out;
    for y in 0..h {
        let (r_row, g_row, b_row) = (
            &mut pr[y * w..(y + 1) * w],
            &mut pg[y * w..(y + 1) * w],
            &mut pb[y * w..(y + 1) * w],
        );
        for i in 0..ky {
            let row = &px[(y * ky + i) * sw..(y * ky + i + 1) * sw];
            let outs = r_row.iter_mut().zip(g_row.iter_mut()).zip(b_row.iter_mut());
            for (chunk, ((r, g), b)) in row.chunks_exact(kx).zip(outs) {
                let mut acc = [0.0f32; 3];
                for q in chunk {
                    acc[0] += f32::from(q[0]);
                    acc[1] += f32::from(q[1]);
                    acc[2] += f32::from(q[2]);
                }
                *r += acc[0] / kxf;
                *g += acc[1] / kxf;
                *b += acc[2] / kxf;
            }
        }
        for d in r_row.iter_mut().chain(g_row.iter_mut()).chain(b_row.iter_mut()) {
            *d /= kyf;
        }
    }
}

/// The network input: the frame resized to `w x h`, planar RGB in 0..1
/// (NCHW with N = 1), plus the RGB-Delta channel when `previous` is given:
/// `|Y(previous) - Y(frame)| / 255` on the resized images. `planes` keeps
/// the resized frame (and its buffers) between calls.
pub fn image_tensor(
    rgb: &RgbImage,
    previous: Option<&RgbImage>,
    w: usize,
    h: usize,
    planes: &mut [Vec<f32>; 3],
    out: &mut Vec<f32>,
) {
    rgb_planes(rgb, w, h, planes);
    let prev = previous.map(|p| {
        let mut prev_planes: [Vec<f32>; 3] = Default::default();
        rgb_planes(p, w, h, &mut prev_planes);
        prev_planes
    });
    tensor_from_planes(planes, prev.as_ref(), out);
}

/// [`image_tensor`] from planes already resized by [`rgb_planes`].
pub fn tensor_from_planes(planes: &[Vec<f32>; 3], previous: Option<&[Vec<f32>; 3]>, out: &mut Vec<f32>) {
    out.clear();
    for p in planes {
        out.extend(p.iter().map(|v| v / 255.0));
    }
    if let Some(prev) = previous {
        for i in 0..planes[0].len() {
            let y_cur = 0.299 * planes[0][i] + 0.587 * planes[1][i] + 0.114 * planes[2][i];
            let y_prev = 0.299 * prev[0][i] + 0.587 * prev[1][i] + 0.114 * prev[2][i];
            out.push((y_prev - y_cur).abs() / 255.0);
        }
    }
}

/// Luminance difference of two same-size frames (for overlays and tests).
pub fn delta(prev: &RgbImage, cur: &RgbImage) -> Image<f32> {
    let px = prev
        .pixels()
        .iter()
        .zip(cur.pixels())
        .map(|(a, b)| (luminance(*a) - luminance(*b)).abs() / 255.0)
        .collect();
    Image::from_vec(cur.width(), cur.height(), px).unwrap_or_default()
}

/// Nearest-neighbour upsampling of a label plane to the frame size.
pub fn upsample_labels<T: Copy + Default>(src: &[T], sw: usize, sh: usize, dw: u32, dh: u32, out: &mut Image<T>) {
    out.reset(dw, dh, T::default());
    let (dw, dh) = (dw as usize, dh as usize);
    let dst = out.pixels_mut();
    for y in 0..dh {
        let sy = (y * sh / dh).min(sh - 1);
        for x in 0..dw {
            let sx = (x * sw / dw).min(sw - 1);
            dst[y * dw + x] = src[sy * sw + sx];
        }
    }
}

/// Per-pixel argmax of `k` class planes (`logits`, CHW, `sw x sh`) after
/// bilinear upsampling of the logits to `dw x dh` (pixel centres aligned), as
/// FCNs upsample their scores: class boundaries land between the network's
/// pixels instead of on its grid. `label(c)` maps a class index to a label;
/// `scratch` keeps its buffer between calls.
pub fn upsample_logits_argmax<T: Copy + Default>(
    logits: &[f32],
    k: usize,
    sw: usize,
    sh: usize,
    dw: u32,
    dh: u32,
    label: impl Fn(usize) -> T,
    out: &mut Image<T>,
    scratch: &mut Vec<f32>,
) {
    out.reset(dw, dh, T::default());
    let plane = sw * sh;
    if k == 0 || plane == 0 || logits.len() < k * plane {
        return;
    }
    let (dwu, dhu) = (dw as usize, dh as usize);
    let sx = sw as f32 / dwu as f32;
    let sy = sh as f32 / dhu as f32;
    // Horizontal taps per output column, computed once.
    let cols: Vec<(usize, usize, f32)> = (0..dwu)
        .map(|x| {
            let fx = ((x as f32 + 0.5) * sx - 0.5).clamp(0.0, (sw - 1) as f32);
            let x0 = fx.floor() as usize;
            (x0, (x0 + 1).min(sw - 1), fx - x0 as f32)
        })
        .collect();
    // Each class plane's source rows interpolated horizontally once
    // (`rows[(c * sh + y) * dw + x]`), the same products as per pixel, so
    // every output pixel costs one vertical blend per class.
    let rows = scratch;
    rows.clear();
    rows.resize(k * sh * dwu, 0.0);
    for c in 0..k {
        let p = &logits[c * plane..(c + 1) * plane];
        for y in 0..sh {
            let src = &p[y * sw..(y + 1) * sw];
            let dst = &mut rows[(c * sh + y) * dwu..(c * sh + y + 1) * dwu];
            for (d, &(x0, x1, tx)) in dst.iter_mut().zip(&cols) {
                *d = src[x0] * (1.0 - tx) + src[x1] * tx;
            }
        }
    }
    let dst = out.pixels_mut();
    for (y, out_row) in dst.chunks_exact_mut(dwu).enumerate() {
        let fy = ((y as f32 + 0.5) * sy - 0.5).clamp(0.0, (sh - 1) as f32);
        let y0 = fy.floor() as usize;
        let (y1, ty) = ((y0 + 1).min(sh - 1), fy - y0 as f32);
        for (x, o) in out_row.iter_mut().enumerate() {
            let (mut best, mut best_v) = (0, f32::NEG_INFINITY);
            for c in 0..k {
                let top = rows[(c * sh + y0) * dwu + x];
                let bottom = rows[(c * sh + y1) * dwu + x];
                let v = top * (1.0 - ty) + bottom * ty;
                if v > best_v {
                    (best, best_v) = (c, v);
                }
            }
            *o = label(best);
        }
    }
}

/// Bilinear upsampling of a depth plane (pixel centres aligned) to the frame size.
pub fn upsample_depth(src: &[f32], sw: usize, sh: usize, dw: u32, dh: u32, out: &mut DepthImage) {
    out.reset(dw, dh, 0.0);
    let (dwu, dhu) = (dw as usize, dh as usize);
    if sw == dwu && sh == dhu {
        out.pixels_mut().copy_from_slice(src);
        return;
    }
    let sx = sw as f32 / dwu as f32;
    let sy = sh as f32 / dhu as f32;
    // Horizontal taps per output column, computed once (the same values as per pixel).
    let cols: Vec<(usize, usize, f32)> = (0..dwu)
        .map(|x| {
            let fx = ((x as f32 + 0.5) * sx - 0.5).clamp(0.0, (sw - 1) as f32);
            let x0 = fx.floor() as usize;
            (x0, (x0 + 1).min(sw - 1), fx.fract())
        })
        .collect();
    for (y, dst) in out.pixels_mut().chunks_exact_mut(dwu).enumerate() {
        let fy = ((y as f32 + 0.5) * sy - 0.5).clamp(0.0, (sh - 1) as f32);
        let (y0, ty) = (fy.floor() as usize, fy.fract());
        let y1 = (y0 + 1).min(sh - 1);
        let (r0, r1) = (&src[y0 * sw..(y0 + 1) * sw], &src[y1 * sw..(y1 + 1) * sw]);
        for (d, &(x0, x1, tx)) in dst.iter_mut().zip(&cols) {
            let a = r0[x0] * (1.0 - tx) + r0[x1] * tx;
            let b = r1[x0] * (1.0 - tx) + r1[x1] * tx;
            *d = a * (1.0 - ty) + b * ty;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn integer_factor_resampling_is_bit_identical_to_the_general_path() {
        let (sw, sh) = (12, 8);
        // Deterministic, irregular values.
        let src: Vec<f32> = (0..sw * sh).map(|i| ((i * 7919) % 255) as f32 * 0.731 + 0.1).collect();
        for (dw, dh) in [(6, 4), (4, 8), (12, 2), (3, 2), (1, 1)] {
            let mut fast = vec![0.0; dw * dh];
            box_average(&src, sw, sh, dw, dh, &mut fast);
            let mut general = vec![0.0; dw * dh];
            fractional_area(&src, sw, sh, dw, dh, &mut general);
            let same = fast.iter().zip(&general).all(|(a, b)| a.to_bits() == b.to_bits());
            assert!(same, "{dw}x{dh}: {fast:?} vs {general:?}");
        }
        // Non-integer factors take the general path and keep the mean.
        let mut out = Vec::new();
        resample_area(&src, sw, sh, 5, 3, &mut out);
        let mean = |v: &[f32]| v.iter().sum::<f32>() / v.len() as f32;
        assert!((mean(&out) - mean(&src)).abs() < 1e-3);
    }

    #[test]
    fn logit_upsampling_puts_boundaries_between_network_pixels() {
        // 4x1 logits, class 1 wins from the third pixel on; the crossing of
        // the two scores lies half-way between pixel centres 1 and 2.
        let (sw, sh) = (4usize, 1usize);
        let c0 = [1.0, 1.0, -1.0, -1.0];
        let c1 = [-1.0, -1.0, 1.0, 1.0];
        let logits: Vec<f32> = c0.iter().chain(c1.iter()).copied().collect();
        let mut out = Image::<u8>::default();
        upsample_logits_argmax(&logits, 2, sw, sh, 16, 2, |c| c as u8, &mut out, &mut Vec::new());
        let row = out.row(0).to_vec();
        // Source coordinate of output pixel x: (x + 0.5) / 4 - 0.5; the
        // scores cross at 1.5, i.e. between output pixels 7 and 8.
        assert_eq!(row, [0, 0, 0, 0, 0, 0, 0, 0, 1, 1, 1, 1, 1, 1, 1, 1]);
        assert_eq!(out.get(3, 1), Some(&0));
        // Same size: a plain argmax.
        upsample_logits_argmax(&logits, 2, sw, sh, 4, 1, |c| c as u8, &mut out, &mut Vec::new());
        assert_eq!(out.row(0), [0, 0, 1, 1]);
    }

    /// Argmax of the bilinear logits at each output pixel, computed per
    /// pixel straight from the formula.
    fn argmax_reference(logits: &[f32], k: usize, sw: usize, sh: usize, dw: usize, dh: usize) -> Vec<u8> {
        let (sx, sy) = (sw as f32 / dw as f32, sh as f32 / dh as f32);
        let mut out = Vec::new();
        for y in 0..dh {
            let fy = ((y as f32 + 0.5) * sy - 0.5).clamp(0.0, (sh - 1) as f32);
            let y0 = fy.floor() as usize;
            let (y1, ty) = ((y0 + 1).min(sh - 1), fy - y0 as f32);
            for x in 0..dw {
                let fx = ((x as f32 + 0.5) * sx - 0.5).clamp(0.0, (sw - 1) as f32);
                let x0 = fx.floor() as usize;
                let (x1, tx) = ((x0 + 1).min(sw - 1), fx - x0 as f32);
                let (mut best, mut best_v) = (0u8, f32::NEG_INFINITY);
                for c in 0..k {
                    let p = &logits[c * sw * sh..(c + 1) * sw * sh];
                    let top = p[y0 * sw + x0] * (1.0 - tx) + p[y0 * sw + x1] * tx;
                    let bottom = p[y1 * sw + x0] * (1.0 - tx) + p[y1 * sw + x1] * tx;
                    let v = top * (1.0 - ty) + bottom * ty;
                    if v > best_v {
                        (best, best_v) = (c as u8, v);
                    }
                }
                out.push(best);
            }
        }
        out
    }

    #[test]
    fn logit_upsampling_matches_the_per_pixel_formula() {
        let (k, sw, sh) = (3, 20, 15);
        // Irregular, close scores, so rounding would show.
        let logits: Vec<f32> = (0..k * sw * sh)
            .map(|i| (((i * 7919) % 1000) as f32 * 0.001 - 0.5) * 1.3)
            .collect();
        let mut out = Image::<u8>::default();
        for (dw, dh) in [(20, 15), (40, 30), (64, 48), (33, 17), (7, 5)] {
            upsample_logits_argmax(
                &logits,
                k,
                sw,
                sh,
                dw as u32,
                dh as u32,
                |c| c as u8,
                &mut out,
                &mut Vec::new(),
            );
            assert_eq!(
                out.pixels(),
                argmax_reference(&logits, k, sw, sh, dw, dh).as_slice(),
                "{dw}x{dh}"
            );
        }
    }

    #[test]
    fn area_resample_averages_blocks_and_keeps_identity() {
        let src: Vec<f32> = (0..16).map(|i| i as f32).collect();
        let mut out = Vec::new();
        resample_area(&src, 4, 4, 2, 2, &mut out);
        assert_eq!(out, vec![2.5, 4.5, 10.5, 12.5]);
        resample_area(&src, 4, 4, 4, 4, &mut out);
        assert_eq!(out, src);
        // Non-integer factor keeps the mean of a constant.
        let c = vec![3.0f32; 7 * 5];
        resample_area(&c, 7, 5, 3, 2, &mut out);
        assert!(out.iter().all(|v| (v - 3.0).abs() < 1e-5));
    }

    /// The plane-by-plane path `rgb_planes` must reproduce bit for bit.
    fn planes_reference(rgb: &RgbImage, w: usize, h: usize) -> [Vec<f32>; 3] {
        let (sw, sh) = (rgb.width() as usize, rgb.height() as usize);
        let mut out: [Vec<f32>; 3] = Default::default();
        for (c, p) in out.iter_mut().enumerate() {
            let plane: Vec<f32> = rgb.pixels().iter().map(|q| f32::from(q[c])).collect();
            resample_area(&plane, sw, sh, w, h, p);
        }
        out
    }

    #[test]
    fn rgb_planes_match_the_plane_by_plane_resample_bit_for_bit() {
        for (sw, sh, w, h) in [
            (320, 240, 160, 120),
            (640, 480, 160, 120),
            (160, 120, 160, 120),
            (300, 200, 160, 120),
            (12, 9, 4, 3),
        ] {
            let px: Vec<[u8; 3]> = (0..sw * sh)
                .map(|i: usize| {
                    let v = i.wrapping_mul(2654435761) >> 7;
                    [(v & 255) as u8, ((v >> 8) & 255) as u8, ((v >> 16) & 255) as u8]
                })
                .collect();
            let rgb = RgbImage::from_vec(sw as u32, sh as u32, px).expect("size");
            let mut fast: [Vec<f32>; 3] = Default::default();
            rgb_planes(&rgb, w, h, &mut fast);
            let reference = planes_reference(&rgb, w, h);
            for c in 0..3 {
                assert_eq!(fast[c].len(), w * h);
                let same = fast[c]
                    .iter()
                    .zip(&reference[c])
                    .all(|(a, b)| a.to_bits() == b.to_bits());
                assert!(same, "{sw}x{sh} -> {w}x{h}, channel {c}");
            }
        }
    }

    #[test]
    fn image_tensor_layout_and_delta_channel() {
        let cur = RgbImage::filled(4, 2, [255, 0, 0]);
        let prev = RgbImage::filled(4, 2, [0, 0, 0]);
        let mut t = Vec::new();
        image_tensor(&cur, Some(&prev), 2, 1, &mut Default::default(), &mut t);
        assert_eq!(t.len(), 4 * 2);
        assert_eq!(&t[0..2], &[1.0, 1.0]); // R plane
        assert_eq!(&t[2..6], &[0.0; 4]); // G, B planes
        assert!((t[6] - 0.299).abs() < 1e-6, "delta = |Y(prev) - Y(cur)| / 255");
    }

    #[test]
    fn depth_upsampling_matches_the_per_pixel_bilinear_formula_bit_for_bit() {
        let (sw, sh) = (16usize, 12usize);
        let src: Vec<f32> = (0..sw * sh).map(|i| ((i * 7919) % 97) as f32 * 0.05 + 0.2).collect();
        for (dw, dh) in [(32u32, 24u32), (40, 30), (16, 12), (7, 5)] {
            let mut out = DepthImage::default();
            upsample_depth(&src, sw, sh, dw, dh, &mut out);
            let (sx, sy) = (sw as f32 / dw as f32, sh as f32 / dh as f32);
            for y in 0..dh as usize {
                let fy = ((y as f32 + 0.5) * sy - 0.5).clamp(0.0, (sh - 1) as f32);
                let (y0, ty) = (fy.floor() as usize, fy.fract());
                let y1 = (y0 + 1).min(sh - 1);
                for x in 0..dw as usize {
                    let fx = ((x as f32 + 0.5) * sx - 0.5).clamp(0.0, (sw - 1) as f32);
                    let (x0, tx) = (fx.floor() as usize, fx.fract());
                    let x1 = (x0 + 1).min(sw - 1);
                    let a = src[y0 * sw + x0] * (1.0 - tx) + src[y0 * sw + x1] * tx;
                    let b = src[y1 * sw + x0] * (1.0 - tx) + src[y1 * sw + x1] * tx;
                    let want = a * (1.0 - ty) + b * ty;
                    let got = *out.get(x as u32, y as u32).expect("px");
                    assert_eq!(got.to_bits(), want.to_bits(), "{dw}x{dh} at {x},{y}");
                }
            }
        }
    }

    #[test]
    fn upsampling_maps_back_to_the_frame() {
        let mut labels = Image::default();
        upsample_labels(&[1u8, 2, 3, 4], 2, 2, 4, 4, &mut labels);
        assert_eq!(labels.get(0, 0), Some(&1));
        assert_eq!(labels.get(3, 0), Some(&2));
        assert_eq!(labels.get(0, 3), Some(&3));
        let mut d = DepthImage::default();
        upsample_depth(&[1.0, 3.0], 2, 1, 4, 1, &mut d);
        assert_eq!(d.pixels(), &[1.0, 1.5, 2.5, 3.0]);
    }
}
