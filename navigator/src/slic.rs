//! SLIC superpixels (Achanta et al., "SLIC Superpixels Compared to
//! State-of-the-art Superpixel Methods", TPAMI 2012) on depth, optionally
//! with colour.
//!
//! The planner runs this on every camera frame, so the implementation is
//! built for speed on one core: the features live in contiguous `f32` planes,
//! the assignment step runs row by row over contiguous slices that LLVM
//! vectorises, and all buffers are kept in [`Slic`] and reused, so that a
//! steady-state call at a fixed resolution does not allocate.
//!
//! # Algorithm
//!
//! 1. **Features.** Each pixel gets the feature `depth_m / depth_scale_m`
//!    (about `[0, 1]` indoors). Pixels without a measurement (depth `0.0`,
//!    negative or not finite) get [`INVALID_DEPTH_FEATURE`] (`0.0`, what a
//!    depth of 0 m would give): holes cluster with each other and with very
//!    near surfaces, never with far ones, so they cannot inflate the mean
//!    depth of a far superpixel. With `color_weight > 0` and an RGB image,
//!    three more planes `color_weight * channel / 255` are added.
//! 2. **Seeding.** `S = sqrt(N / K)` for `N` pixels and `K` requested
//!    superpixels. The image is cut into a grid of `nx x ny` cells with
//!    `nx` in `{floor, ceil}(W / S)` and `ny` in `{floor, ceil}(H / S)`,
//!    choosing the pair whose product is closest to `K`; one seed sits at the
//!    centre of each cell and is moved to the lowest-gradient position of its
//!    3x3 neighbourhood (gradient: squared central differences summed over all
//!    feature planes).
//! 3. **Assignment.** Each centre scans the pixels within `±S` of it (the
//!    paper's `2S x 2S` window) and claims those for which the distance
//!    `D = |f - f_c|^2 + (d_xy / S)^2 * m^2` is smaller than the best so far.
//!    This is the distance of scikit-image's `slic` (which scales the image by
//!    `1 / m` and divides the squared spatial distance by the squared grid
//!    step), so `compactness` means the same for a feature already in
//!    `[0, 1]`. A pixel no centre reaches keeps its previous label. The
//!    distance and the label are packed into one `f32` (the label replaces the
//!    lowest mantissa bits of the distance, which keeps the order of
//!    distances up to a relative 2^-(23 - label bits)), so the inner loop is
//!    one compare-and-select per pixel. Spans are widened to a multiple of
//!    four columns (one SSE vector) inside the image; the added columns get
//!    an infinite spatial term and can never be claimed.
//! 4. **Update.** Centres move to the mean position and mean feature of their
//!    pixels; a centre that lost all its pixels stays where it was.
//! 5. Steps 3-4 repeat `iterations` times. The loop stops early at an exact
//!    fixed point, or — with `convergence > 0` — once the residual error of
//!    the original SLIC paper (here: the mean L1 shift of the centres)
//!    falls below `convergence` grid steps `S`.
//! 6. **Connectivity.** The label map is cut into maximal 4-connected
//!    regions (union-find over horizontal runs). A region smaller than
//!    `min_size_factor * N / (number of seeds)` pixels is merged into the
//!    4-adjacent region whose mean feature is closest (repeated until no small
//!    region has a neighbour left to join). Labels are then renumbered densely
//!    in raster order of each region's first pixel.
//!
//! Differences from scikit-image's `slic` worth knowing when comparing: it
//! rescales the image to `[0, 1]` by its own minimum and maximum (this module
//! uses the fixed `depth_scale_m`, so `compactness` does not change with the
//! frame), searches `±2S` instead of `±S`, does not move seeds off edges,
//! merges a small fragment into the last-visited neighbour rather than the most
//! similar one, and splits regions larger than `3 N / K`.

use serde::{Deserialize, Serialize};

use crate::image::{DepthImage, Image, RgbImage};

/// Feature value given to pixels without a depth measurement.
pub const INVALID_DEPTH_FEATURE: f32 = 0.0;

/// Most superpixel seeds one call may use (the label must fit in the low
/// mantissa bits of the packed distance).
pub const MAX_SUPERPIXELS: usize = 1 << 16;

/// Feature planes: depth, and optionally red, green, blue.
const MAX_PLANES: usize = 4;

/// Assignment spans are widened to a multiple of this many columns (one SSE
/// vector of `f32`), so the vectorised loop has no scalar tail.
const LANES: usize = 4;

/// Parameters of [`Slic`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SlicParams {
    /// Requested number of superpixels `K` (the grid gives roughly this many
    /// seeds; connectivity enforcement may change the final count).
    pub num_superpixels: usize,
    /// Compactness `m`: weight of the spatial distance, with the meaning it
    /// has in scikit-image for a feature scaled to `[0, 1]`. Larger values
    /// give more regular, less boundary-adherent superpixels. The default 0.1
    /// weighs a feature step of 0.1 (0.5 m of depth at the default scale) as
    /// much as one grid step `S`.
    pub compactness: f32,
    /// Largest number of assignment/update iterations.
    pub iterations: u32,
    /// Stop when the centres moved less than this many grid steps `S` on
    /// average (L1); `0` iterates to `iterations` (or an exact fixed point).
    pub convergence: f32,
    /// Regions smaller than `min_size_factor * N / K'` pixels (`K'` the number
    /// of seeds actually placed) are merged into a neighbour, as with
    /// scikit-image's `min_size_factor` (whose default is 0.5).
    pub min_size_factor: f32,
    /// `0` clusters on depth alone; `> 0` adds RGB (scaled to `[0, 1]`) times
    /// this weight to the feature, when an RGB image is given.
    pub color_weight: f32,
    /// Depth is divided by this to make the feature about `[0, 1]`, metres.
    pub depth_scale_m: f32,
}

impl Default for SlicParams {
    fn default() -> Self {
        Self {
            num_superpixels: 100,
            compactness: 0.1,
            iterations: 10,
            convergence: 0.035,
            min_size_factor: 0.25,
            color_weight: 0.0,
            depth_scale_m: 5.0,
        }
    }
}

/// Why [`Slic::segment`] refused a frame.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum SlicError {
    #[error("depth image is empty ({width_px}x{height_px})")]
    EmptyImage { width_px: u32, height_px: u32 },
    #[error("depth image has {pixels} pixels; at most {max} are supported")]
    ImageTooLarge { pixels: usize, max: usize },
    #[error("RGB image is {rgb_width_px}x{rgb_height_px} but the depth image is {depth_width_px}x{depth_height_px}")]
    SizeMismatch {
        depth_width_px: u32,
        depth_height_px: u32,
        rgb_width_px: u32,
        rgb_height_px: u32,
    },
    #[error("invalid SLIC parameter `{name}`: {reason}")]
    InvalidParameter { name: &'static str, reason: String },
}

/// Summary of one superpixel.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SuperpixelStats {
    pub pixel_count: u32,
    /// Pixels with a valid (positive, finite) depth.
    pub valid_depth_count: u32,
    /// Mean over the valid depth pixels, metres; `0.0` if there are none.
    pub mean_depth_m: f32,
    /// Centroid in continuous pixel coordinates (pixel `(u, v)` has its centre
    /// at `(u + 0.5, v + 0.5)`, as in [`crate::geometry::CameraIntrinsics`]).
    pub centroid_x_px: f32,
    pub centroid_y_px: f32,
    /// Inclusive bounding box, pixel indices.
    pub x_min: u32,
    pub y_min: u32,
    pub x_max: u32,
    pub y_max: u32,
    /// Mean colour in 8-bit levels (`0..=255`); zero when no RGB was given.
    pub mean_rgb: [f32; 3],
}

/// Output of [`Slic::segment`]; reuse one across frames to avoid allocation.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Superpixels {
    /// Label of every pixel; labels are dense, `0..stats.len()`.
    pub labels: Image<u32>,
    /// Per-label summary, indexed by label.
    pub stats: Vec<SuperpixelStats>,
}

impl Superpixels {
    /// Number of superpixels.
    pub fn len(&self) -> usize {
        self.stats.len()
    }

    pub fn is_empty(&self) -> bool {
        self.stats.is_empty()
    }

    /// Label of the superpixel with the largest mean depth among those with at
    /// least one valid depth pixel (ties: the lower label).
    pub fn deepest(&self) -> Option<u32> {
        let mut best: Option<(u32, f32)> = None;
        for (i, s) in self.stats.iter().enumerate() {
            if s.valid_depth_count > 0 && best.is_none_or(|(_, d)| s.mean_depth_m > d) {
                best = Some((i as u32, s.mean_depth_m));
            }
        }
        best.map(|(i, _)| i)
    }
}

/// A cluster centre: position (pixel indices) and feature.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct Centre {
    x: f32,
    y: f32,
    f: [f32; MAX_PLANES],
}

/// Sums for the centre update.
#[derive(Clone, Copy, Debug, Default)]
struct CentreSums {
    count: u64,
    sum_x: u64,
    sum_y: u64,
    sum_f: [f64; MAX_PLANES],
}

/// A maximal horizontal run of one SLIC label.
#[derive(Clone, Copy, Debug, Default)]
struct Run {
    x0: u32,
    /// Exclusive.
    x1: u32,
    label: u32,
}

/// Size and feature sums of a connected region (or a merged set of them).
#[derive(Clone, Copy, Debug, Default)]
struct RegionSums {
    count: u64,
    sum_f: [f64; MAX_PLANES],
}

/// Accumulator for the output statistics.
#[derive(Clone, Copy, Debug)]
struct StatsAcc {
    count: u64,
    valid: u64,
    sum_depth_m: f64,
    sum_x: u64,
    sum_y: u64,
    sum_rgb: [u64; 3],
    x_min: u32,
    y_min: u32,
    x_max: u32,
    y_max: u32,
}

impl Default for StatsAcc {
    fn default() -> Self {
        Self {
            count: 0,
            valid: 0,
            sum_depth_m: 0.0,
            sum_x: 0,
            sum_y: 0,
            sum_rgb: [0; 3],
            x_min: u32::MAX,
            y_min: u32::MAX,
            x_max: 0,
            y_max: 0,
        }
    }
}

/// SLIC segmenter with reusable scratch buffers.
pub struct Slic {
    params: SlicParams,
    /// Feature planes, plane-major: plane `p` is `planes[p * n..(p + 1) * n]`.
    planes: Vec<f32>,
    /// Row prefix sums of the planes: plane `p`, row `y`, entry `x` (of
    /// `w + 1`) holds the sum of the first `x` features of that row.
    prefix: Vec<f32>,
    /// The depth where valid, else `0.0`.
    valid_depth: Vec<f32>,
    /// Packed distance-and-label of every pixel.
    keys: Vec<f32>,
    /// Squared, weighted horizontal distances of one window.
    dx2: Vec<f32>,
    centres: Vec<Centre>,
    sums: Vec<CentreSums>,
    runs: Vec<Run>,
    row_start: Vec<u32>,
    run_parent: Vec<u32>,
    run_region: Vec<u32>,
    /// Adjacent run pairs with different SLIC labels.
    edges: Vec<(u32, u32)>,
    region_parent: Vec<u32>,
    region_sums: Vec<RegionSums>,
    best: Vec<(u32, f32)>,
    dense: Vec<u32>,
    acc: Vec<StatsAcc>,
}

impl std::fmt::Debug for Slic {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Slic")
            .field("params", &self.params)
            .field("scratch_pixels", &self.keys.capacity())
            .finish_non_exhaustive()
    }
}

impl Slic {
    pub fn new(params: SlicParams) -> Self {
        Self {
            params,
            planes: Vec::new(),
            prefix: Vec::new(),
            valid_depth: Vec::new(),
            keys: Vec::new(),
            dx2: Vec::new(),
            centres: Vec::new(),
            sums: Vec::new(),
            runs: Vec::new(),
            row_start: Vec::new(),
            run_parent: Vec::new(),
            run_region: Vec::new(),
            edges: Vec::new(),
            region_parent: Vec::new(),
            region_sums: Vec::new(),
            best: Vec::new(),
            dense: Vec::new(),
            acc: Vec::new(),
        }
    }

    pub fn params(&self) -> &SlicParams {
        &self.params
    }

    /// Segments one frame into `out` (whose buffers are reused).
    ///
    /// `rgb` is used only when `color_weight > 0`; when given it must have the
    /// size of `depth`. Its mean colour is reported in the stats either way.
    pub fn segment(
        &mut self,
        depth: &DepthImage,
        rgb: Option<&RgbImage>,
        out: &mut Superpixels,
    ) -> Result<(), SlicError> {
        self.validate(depth, rgb)?;
        let (w, h) = (depth.width() as usize, depth.height() as usize);
        let n = w * h;
        let colour = rgb.filter(|_| self.params.color_weight > 0.0);
        let num_planes = if colour.is_some() { MAX_PLANES } else { 1 };
        self.build_planes(depth, colour, num_planes);
        let (nx, ny, step_px) = self.seed(w, h, num_planes);
        let num_centres = self.centres.len();
        let label_bits = usize::BITS - (num_centres.max(2) - 1).leading_zeros();
        let low = (1u32 << label_bits) - 1;
        let high = !low;

        // Initial labels: the grid cell of each pixel.
        self.keys.clear();
        self.keys.resize(n, 0.0);
        let far = f32::MAX.to_bits() & high;
        for y in 0..h {
            let cell_row = (y * ny / h) * nx;
            let row = &mut self.keys[y * w..(y + 1) * w];
            for i in 0..nx {
                let key = f32::from_bits(far | (cell_row + i) as u32);
                // Columns x with x * nx / w == i.
                row[(i * w).div_ceil(nx)..((i + 1) * w).div_ceil(nx)].fill(key);
            }
        }

        let spatial_weight = (self.params.compactness / step_px).powi(2);
        let iterations = self.params.iterations;
        for it in 0..iterations {
            match num_planes {
                1 => self.assign::<1>(w, h, step_px, spatial_weight, high),
                _ => self.assign::<MAX_PLANES>(w, h, step_px, spatial_weight, high),
            }
            if it + 1 == iterations {
                break;
            }
            let shift = self.update(w, h, num_planes, low, far);
            if shift == 0.0 || shift < f64::from(self.params.convergence * step_px) {
                break;
            }
        }

        let min_size = (f64::from(self.params.min_size_factor) * n as f64 / num_centres as f64) as u64;
        self.connect(w, h, num_planes, low, min_size, out);
        self.write_stats(depth, rgb, out);
        Ok(())
    }

    fn validate(&self, depth: &DepthImage, rgb: Option<&RgbImage>) -> Result<(), SlicError> {
        let p = &self.params;
        let bad = |name: &'static str, reason: String| Err(SlicError::InvalidParameter { name, reason });
        if p.num_superpixels == 0 || p.num_superpixels > MAX_SUPERPIXELS {
            return bad(
                "num_superpixels",
                format!("must lie in 1..={MAX_SUPERPIXELS}, got {}", p.num_superpixels),
            );
        }
        if !(p.compactness.is_finite() && p.compactness >= 0.0) {
            return bad("compactness", format!("must be finite and >= 0, got {}", p.compactness));
        }
        if !(p.min_size_factor.is_finite() && p.min_size_factor >= 0.0) {
            return bad(
                "min_size_factor",
                format!("must be finite and >= 0, got {}", p.min_size_factor),
            );
        }
        if !(p.color_weight.is_finite() && p.color_weight >= 0.0) {
            return bad(
                "color_weight",
                format!("must be finite and >= 0, got {}", p.color_weight),
            );
        }
        if !(p.depth_scale_m.is_finite() && p.depth_scale_m > 0.0) {
            return bad(
                "depth_scale_m",
                format!("must be finite and > 0, got {}", p.depth_scale_m),
            );
        }
        let (w, h) = depth.dimensions();
        if depth.is_empty() {
            return Err(SlicError::EmptyImage {
                width_px: w,
                height_px: h,
            });
        }
        let pixels = depth.pixels().len();
        // Region and run indices are u32; keep well clear of the limit.
        let max = (u32::MAX / 2) as usize;
        if pixels > max {
            return Err(SlicError::ImageTooLarge { pixels, max });
        }
        if let Some(rgb) = rgb
            && !rgb.same_size(depth)
        {
            return Err(SlicError::SizeMismatch {
                depth_width_px: w,
                depth_height_px: h,
                rgb_width_px: rgb.width(),
                rgb_height_px: rgb.height(),
            });
        }
        Ok(())
    }

    // The phases are kept out of line (`inline(never)`): each profiles
    // separately, and inlining them all into `segment` measured slower.
    #[inline(never)]
    fn build_planes(&mut self, depth: &DepthImage, rgb: Option<&RgbImage>, num_planes: usize) {
        let n = depth.pixels().len();
        self.planes.clear();
        self.planes.resize(n * num_planes, 0.0);
        self.valid_depth.clear();
        self.valid_depth.resize(n, 0.0);
        let inv_scale = 1.0 / self.params.depth_scale_m;
        for ((f, v), &d) in self.planes[..n]
            .iter_mut()
            .zip(self.valid_depth.iter_mut())
            .zip(depth.pixels())
        {
            let ok = d > 0.0 && d.is_finite();
            *f = if ok { d * inv_scale } else { INVALID_DEPTH_FEATURE };
            *v = if ok { d } else { 0.0 };
        }
        if let Some(rgb) = rgb {
            let s = self.params.color_weight / 255.0;
            let (_, colour) = self.planes.split_at_mut(n);
            let (r, rest) = colour.split_at_mut(n);
            let (g, b) = rest.split_at_mut(n);
            for (i, px) in rgb.pixels().iter().enumerate() {
                r[i] = f32::from(px[0]) * s;
                g[i] = f32::from(px[1]) * s;
                b[i] = f32::from(px[2]) * s;
            }
        }
        let (w, h) = (depth.width() as usize, depth.height() as usize);
        self.prefix.clear();
        self.prefix.resize(num_planes * h * (w + 1), 0.0);
        for (plane, prefix) in self
            .planes
            .chunks_exact(n)
            .zip(self.prefix.chunks_exact_mut(h * (w + 1)))
        {
            // Accumulate in f64 so that long rows keep full f32 precision, four
            // rows at a time so that the additions do not wait on each other.
            for (rows, out) in plane.chunks(4 * w).zip(prefix.chunks_mut(4 * (w + 1))) {
                let k = rows.len() / w;
                if k == 4 {
                    let (r0, rest) = rows.split_at(w);
                    let (r1, rest) = rest.split_at(w);
                    let (r2, r3) = rest.split_at(w);
                    let (o0, rest) = out.split_at_mut(w + 1);
                    let (o1, rest) = rest.split_at_mut(w + 1);
                    let (o2, o3) = rest.split_at_mut(w + 1);
                    let mut acc = [0.0f64; 4];
                    for x in 0..w {
                        acc[0] += f64::from(r0[x]);
                        acc[1] += f64::from(r1[x]);
                        acc[2] += f64::from(r2[x]);
                        acc[3] += f64::from(r3[x]);
                        o0[x + 1] = acc[0] as f32;
                        o1[x + 1] = acc[1] as f32;
                        o2[x + 1] = acc[2] as f32;
                        o3[x + 1] = acc[3] as f32;
                    }
                } else {
                    for (row, out) in rows.chunks_exact(w).zip(out.chunks_exact_mut(w + 1)) {
                        let mut acc = 0.0f64;
                        for (o, &f) in out[1..].iter_mut().zip(row) {
                            acc += f64::from(f);
                            *o = acc as f32;
                        }
                    }
                }
            }
        }
    }

    /// Places the seeds; returns the grid `(nx, ny)` and the step `S`, pixels.
    fn seed(&mut self, w: usize, h: usize, num_planes: usize) -> (usize, usize, f32) {
        let n = w * h;
        let k = self.params.num_superpixels.min(n);
        let step = (n as f64 / k as f64).sqrt();
        let candidates = |len: usize| {
            let r = len as f64 / step;
            [(r.floor() as usize).clamp(1, len), (r.ceil() as usize).clamp(1, len)]
        };
        let mut grid = (1, 1);
        let mut best = (usize::MAX, f64::INFINITY);
        for nx in candidates(w) {
            for ny in candidates(h) {
                let count = nx.saturating_mul(ny);
                if count > MAX_SUPERPIXELS {
                    continue;
                }
                let miss = count.abs_diff(k);
                // Tie: the squarest cells.
                let aspect = ((w as f64 / nx as f64) / (h as f64 / ny as f64)).ln().abs();
                if (miss, aspect) < best {
                    best = (miss, aspect);
                    grid = (nx, ny);
                }
            }
        }
        let (nx, ny) = grid;
        let gradient = |planes: &[f32], x: usize, y: usize| {
            let (xl, xr) = (x.saturating_sub(1), (x + 1).min(w - 1));
            let (yu, yd) = (y.saturating_sub(1), (y + 1).min(h - 1));
            let mut g = 0.0f32;
            for p in 0..num_planes {
                let plane = &planes[p * n..(p + 1) * n];
                let gx = plane[y * w + xr] - plane[y * w + xl];
                let gy = plane[yd * w + x] - plane[yu * w + x];
                g += gx * gx + gy * gy;
            }
            g
        };
        self.centres.clear();
        for j in 0..ny {
            let sy = (2 * j + 1) * h / (2 * ny);
            for i in 0..nx {
                let sx = (2 * i + 1) * w / (2 * nx);
                let mut best = (f32::INFINITY, sx, sy);
                for y in sy.saturating_sub(1)..(sy + 2).min(h) {
                    for x in sx.saturating_sub(1)..(sx + 2).min(w) {
                        let g = gradient(&self.planes, x, y);
                        if g < best.0 {
                            best = (g, x, y);
                        }
                    }
                }
                let (_, x, y) = best;
                let mut f = [0.0; MAX_PLANES];
                for (p, v) in f.iter_mut().enumerate().take(num_planes) {
                    *v = self.planes[p * n + y * w + x];
                }
                self.centres.push(Centre {
                    x: x as f32,
                    y: y as f32,
                    f,
                });
            }
        }
        (nx, ny, step as f32)
    }

    /// One assignment step over `C` feature planes.
    #[inline(never)]
    fn assign<const C: usize>(&mut self, w: usize, h: usize, step_px: f32, spatial_weight: f32, high: u32) {
        let n = w * h;
        let planes = &self.planes;
        let keys = &mut self.keys;
        for (k, c) in self.centres.iter().enumerate() {
            // Pixels with |x - cx| <= S and |y - cy| <= S.
            let x0 = (c.x - step_px).ceil().max(0.0) as usize;
            let x1 = (((c.x + step_px).floor() + 1.0).max(0.0) as usize).min(w);
            let y0 = (c.y - step_px).ceil().max(0.0) as usize;
            let y1 = (((c.y + step_px).floor() + 1.0).max(0.0) as usize).min(h);
            if x0 >= x1 || y0 >= y1 {
                continue;
            }
            // Widen the scanned span to a multiple of LANES (inside the row) so
            // the inner loop has no scalar tail; the extra columns get an
            // infinite spatial term, which packs into a NaN key that never
            // wins, so the window stays exactly |dx| <= S.
            let (x0, x1, len) = {
                let len = x1 - x0;
                let padded = len.next_multiple_of(LANES);
                if padded <= w {
                    let start = x0.min(w - padded);
                    (start, start + padded, padded)
                } else {
                    (x0, x1, len)
                }
            };
            let (wx0, wx1) = (
                (c.x - step_px).ceil().max(0.0) as usize,
                ((c.x + step_px).floor() + 1.0).max(0.0) as usize,
            );
            self.dx2.clear();
            self.dx2.extend((x0..x1).map(|x| {
                if (wx0..wx1).contains(&x) {
                    let dx = x as u32 as f32 - c.x;
                    dx * dx * spatial_weight
                } else {
                    f32::INFINITY
                }
            }));
            let dx2 = &self.dx2[..len];
            let label = k as u32;
            for y in y0..y1 {
                let dy = y as u32 as f32 - c.y;
                let dy2 = dy * dy * spatial_weight;
                let start = y * w + x0;
                let row = &mut keys[start..start + len];
                if C == 1 {
                    let f0 = &planes[start..start + len];
                    scan_row_1(row, f0, dx2, c.f[0], dy2, high, label);
                } else {
                    let f0 = &planes[start..start + len];
                    let f1 = &planes[n + start..n + start + len];
                    let f2 = &planes[2 * n + start..2 * n + start + len];
                    let f3 = &planes[3 * n + start..3 * n + start + len];
                    scan_row_4(row, [f0, f1, f2, f3], dx2, c.f, dy2, high, label);
                }
            }
        }
    }

    /// Moves the centres to the means of their pixels; returns the mean L1
    /// shift of the centres in pixels (`0.0` exactly when none moved).
    ///
    /// Also resets the packed distances for the next assignment (keeping the
    /// labels), row by row while the row is in cache.
    #[inline(never)]
    fn update(&mut self, w: usize, h: usize, num_planes: usize, low: u32, far: u32) -> f64 {
        self.sums.clear();
        self.sums.resize(self.centres.len(), CentreSums::default());
        for y in 0..h {
            let row = &self.keys[y * w..(y + 1) * w];
            let mut x0 = 0;
            while x0 < w {
                let label = row[x0].to_bits() & low;
                let x1 = run_end(row, x0, low, label);
                let Some(s) = self.sums.get_mut(label as usize) else {
                    x0 = x1;
                    continue;
                };
                let len = (x1 - x0) as u64;
                s.count += len;
                s.sum_x += (x0 + x1 - 1) as u64 * len / 2;
                s.sum_y += y as u64 * len;
                for p in 0..num_planes {
                    let start = (p * h + y) * (w + 1);
                    s.sum_f[p] += f64::from(self.prefix[start + x1] - self.prefix[start + x0]);
                }
                x0 = x1;
            }
            for k in &mut self.keys[y * w..(y + 1) * w] {
                *k = f32::from_bits(far | (k.to_bits() & low));
            }
        }
        let mut moved = false;
        let mut shift = 0.0f64;
        for (c, s) in self.centres.iter_mut().zip(&self.sums) {
            if s.count == 0 {
                continue;
            }
            let inv = 1.0 / s.count as f64;
            let mut next = Centre {
                x: (s.sum_x as f64 * inv) as f32,
                y: (s.sum_y as f64 * inv) as f32,
                f: [0.0; MAX_PLANES],
            };
            for p in 0..num_planes {
                next.f[p] = (s.sum_f[p] * inv) as f32;
            }
            moved |= next != *c;
            shift += f64::from((next.x - c.x).abs() + (next.y - c.y).abs());
            *c = next;
        }
        if !moved {
            return 0.0;
        }
        (shift / self.centres.len().max(1) as f64).max(f64::MIN_POSITIVE)
    }

    /// Connectivity enforcement: rewrites `out.labels` with dense labels of
    /// 4-connected regions, small regions merged into a similar neighbour.
    #[inline(never)]
    fn connect(&mut self, w: usize, h: usize, num_planes: usize, low: u32, min_size: u64, out: &mut Superpixels) {
        // Runs of each row, straight from the packed keys.
        self.runs.clear();
        self.row_start.clear();
        for y in 0..h {
            self.row_start.push(self.runs.len() as u32);
            let row = &self.keys[y * w..(y + 1) * w];
            let mut x0 = 0;
            while x0 < w {
                let label = row[x0].to_bits() & low;
                let x1 = run_end(row, x0, low, label);
                self.runs.push(Run {
                    x0: x0 as u32,
                    x1: x1 as u32,
                    label,
                });
                x0 = x1;
            }
        }
        self.row_start.push(self.runs.len() as u32);
        let num_runs = self.runs.len();

        // Union-find over runs: vertically overlapping runs of one label join.
        self.run_parent.clear();
        self.run_parent.extend(0..num_runs as u32);
        self.edges.clear();
        for y in 0..h {
            let (a0, a1) = (self.row_start[y] as usize, self.row_start[y + 1] as usize);
            for r in a0..a1.saturating_sub(1) {
                self.edges.push((r as u32, r as u32 + 1));
            }
            if y == 0 {
                continue;
            }
            let (mut i, mut j) = (self.row_start[y - 1] as usize, a0);
            let i1 = a0;
            while i < i1 && j < a1 {
                let (a, b) = (self.runs[i], self.runs[j]);
                if a.x0 < b.x1 && b.x0 < a.x1 {
                    if a.label == b.label {
                        union(&mut self.run_parent, i as u32, j as u32);
                    } else {
                        self.edges.push((i as u32, j as u32));
                    }
                }
                match a.x1.cmp(&b.x1) {
                    std::cmp::Ordering::Less => i += 1,
                    std::cmp::Ordering::Greater => j += 1,
                    std::cmp::Ordering::Equal => {
                        i += 1;
                        j += 1;
                    }
                }
            }
        }

        // Regions, numbered in raster order of their first run.
        self.run_region.clear();
        self.run_region.resize(num_runs, 0);
        self.region_sums.clear();
        for r in 0..num_runs {
            let root = find(&mut self.run_parent, r as u32) as usize;
            let region = if root == r {
                self.region_sums.push(RegionSums::default());
                (self.region_sums.len() - 1) as u32
            } else {
                self.run_region[root]
            };
            self.run_region[r] = region;
        }
        let num_regions = self.region_sums.len();
        self.region_parent.clear();
        self.region_parent.extend(0..num_regions as u32);

        // Region sizes and feature sums.
        for y in 0..h {
            for r in self.row_start[y] as usize..self.row_start[y + 1] as usize {
                let run = self.runs[r];
                let s = &mut self.region_sums[self.run_region[r] as usize];
                s.count += u64::from(run.x1 - run.x0);
                if min_size > 0 {
                    for p in 0..num_planes {
                        let start = (p * h + y) * (w + 1);
                        s.sum_f[p] +=
                            f64::from(self.prefix[start + run.x1 as usize] - self.prefix[start + run.x0 as usize]);
                    }
                }
            }
        }

        // Merge small regions into their most similar neighbour until none is left
        // that has a neighbour. Every pass joins each small set with another
        // set, so the loop ends.
        if min_size > 0 && num_regions > 1 && self.region_sums.iter().any(|s| s.count < min_size) {
            loop {
                self.best.clear();
                self.best.resize(num_regions, (u32::MAX, f32::INFINITY));
                for &(ra, rb) in &self.edges {
                    let a = find(&mut self.region_parent, self.run_region[ra as usize]);
                    let b = find(&mut self.region_parent, self.run_region[rb as usize]);
                    if a == b {
                        continue;
                    }
                    let (sa, sb) = (self.region_sums[a as usize], self.region_sums[b as usize]);
                    if sa.count >= min_size && sb.count >= min_size {
                        continue;
                    }
                    let d = feature_distance(&sa, &sb, num_planes);
                    for (me, mine, other) in [(a, sa, b), (b, sb, a)] {
                        let slot = &mut self.best[me as usize];
                        if mine.count < min_size && (d < slot.1 || (d == slot.1 && other < slot.0)) {
                            *slot = (other, d);
                        }
                    }
                }
                let mut merged = false;
                for r in 0..num_regions {
                    let (other, _) = self.best[r];
                    if other == u32::MAX {
                        continue;
                    }
                    let a = find(&mut self.region_parent, r as u32);
                    let b = find(&mut self.region_parent, other);
                    if a == b {
                        continue;
                    }
                    let (keep, gone) = if a < b { (a, b) } else { (b, a) };
                    self.region_parent[gone as usize] = keep;
                    let g = self.region_sums[gone as usize];
                    let k = &mut self.region_sums[keep as usize];
                    k.count += g.count;
                    for p in 0..num_planes {
                        k.sum_f[p] += g.sum_f[p];
                    }
                    merged = true;
                }
                if !merged {
                    break;
                }
            }
        }

        // Dense labels in raster order; write them back.
        self.dense.clear();
        self.dense.resize(num_regions, u32::MAX);
        let mut next = 0u32;
        out.labels.reset(w as u32, h as u32, 0);
        let labels = out.labels.pixels_mut();
        for y in 0..h {
            for r in self.row_start[y] as usize..self.row_start[y + 1] as usize {
                let run = self.runs[r];
                let root = find(&mut self.region_parent, self.run_region[r]) as usize;
                let mut label = self.dense[root];
                if label == u32::MAX {
                    label = next;
                    self.dense[root] = label;
                    next += 1;
                }
                labels[y * w + run.x0 as usize..y * w + run.x1 as usize].fill(label);
                // Reuse the run's label field for the statistics pass.
                self.runs[r].label = label;
            }
        }
    }

    /// Per-superpixel statistics from the final runs.
    #[inline(never)]
    fn write_stats(&mut self, depth: &DepthImage, rgb: Option<&RgbImage>, out: &mut Superpixels) {
        let w = depth.width() as usize;
        let h = depth.height() as usize;
        self.acc.clear();
        for y in 0..h {
            let crow = rgb.map(|c| c.row(y as u32));
            for r in self.row_start[y] as usize..self.row_start[y + 1] as usize {
                let run = self.runs[r];
                let label = run.label as usize;
                if label >= self.acc.len() {
                    self.acc.resize(label + 1, StatsAcc::default());
                }
                let a = &mut self.acc[label];
                let (x0, x1) = (run.x0 as usize, run.x1 as usize);
                let len = (x1 - x0) as u64;
                a.count += len;
                a.sum_x += (x0 + x1 - 1) as u64 * len / 2;
                a.sum_y += y as u64 * len;
                a.x_min = a.x_min.min(run.x0);
                a.x_max = a.x_max.max(run.x1 - 1);
                a.y_min = a.y_min.min(y as u32);
                a.y_max = a.y_max.max(y as u32);
                let (sum, valid) = sum_valid_depth(&self.valid_depth[y * w + x0..y * w + x1]);
                a.sum_depth_m += f64::from(sum);
                a.valid += u64::from(valid);
                if let Some(crow) = crow {
                    for px in &crow[x0..x1] {
                        a.sum_rgb[0] += u64::from(px[0]);
                        a.sum_rgb[1] += u64::from(px[1]);
                        a.sum_rgb[2] += u64::from(px[2]);
                    }
                }
            }
        }
        debug_assert_eq!(self.acc.iter().map(|a| a.count).sum::<u64>(), (w * h) as u64);
        out.stats.clear();
        out.stats.extend(self.acc.iter().map(|a| {
            let inv = if a.count > 0 { 1.0 / a.count as f64 } else { 0.0 };
            SuperpixelStats {
                pixel_count: a.count as u32,
                valid_depth_count: a.valid as u32,
                mean_depth_m: if a.valid > 0 {
                    (a.sum_depth_m / a.valid as f64) as f32
                } else {
                    0.0
                },
                centroid_x_px: (a.sum_x as f64 * inv + 0.5) as f32,
                centroid_y_px: (a.sum_y as f64 * inv + 0.5) as f32,
                x_min: a.x_min,
                y_min: a.y_min,
                x_max: a.x_max,
                y_max: a.y_max,
                mean_rgb: a.sum_rgb.map(|s| (s as f64 * inv) as f32),
            }
        }));
    }
}

/// Assignment of one window row, depth feature only.
#[inline]
fn scan_row_1(keys: &mut [f32], f0: &[f32], dx2: &[f32], cf0: f32, dy2: f32, high: u32, label: u32) {
    // A plain zipped loop: LLVM vectorises it (and the padded spans leave
    // no scalar tail).
    for ((key, &f), &dx) in keys.iter_mut().zip(f0).zip(dx2) {
        let df = f - cf0;
        let d = df * df + (dx + dy2);
        let cand = f32::from_bits((d.to_bits() & high) | label);
        *key = if cand < *key { cand } else { *key };
    }
}

/// Assignment of one window row, depth and colour.
#[inline]
fn scan_row_4(keys: &mut [f32], f: [&[f32]; 4], dx2: &[f32], cf: [f32; 4], dy2: f32, high: u32, label: u32) {
    let len = keys
        .len()
        .min(dx2.len())
        .min(f[0].len())
        .min(f[1].len())
        .min(f[2].len())
        .min(f[3].len());
    let (keys, dx2) = (&mut keys[..len], &dx2[..len]);
    let (f0, f1, f2, f3) = (&f[0][..len], &f[1][..len], &f[2][..len], &f[3][..len]);
    for i in 0..len {
        let d0 = f0[i] - cf[0];
        let d1 = f1[i] - cf[1];
        let d2 = f2[i] - cf[2];
        let d3 = f3[i] - cf[3];
        let d = (d0 * d0 + d1 * d1) + (d2 * d2 + d3 * d3) + (dx2[i] + dy2);
        let cand = f32::from_bits((d.to_bits() & high) | label);
        keys[i] = if cand < keys[i] { cand } else { keys[i] };
    }
}

/// End (exclusive) of the run of `label` starting at `x0` in a row of packed keys.
#[inline]
fn run_end(row: &[f32], x0: usize, low: u32, label: u32) -> usize {
    let mut x = x0 + 1;
    // Eight at a time while the whole chunk matches (vectorises), then one by one.
    while x + 8 <= row.len() {
        let chunk = &row[x..x + 8];
        if chunk.iter().fold(true, |all, k| all & ((k.to_bits() & low) == label)) {
            x += 8;
        } else {
            break;
        }
    }
    while x < row.len() && (row[x].to_bits() & low) == label {
        x += 1;
    }
    x
}

/// Sum and count of the valid (positive, finite) depths of a slice.
#[inline]
fn sum_valid_depth(s: &[f32]) -> (f32, u32) {
    let mut sums = [0.0f32; 8];
    // Counts as f32 so that the loop vectorises; exact up to 2^24 per lane.
    let mut counts = [0.0f32; 8];
    let mut chunks = s.chunks_exact(8);
    for c in &mut chunks {
        for i in 0..8 {
            sums[i] += c[i];
            counts[i] += if c[i] > 0.0 { 1.0 } else { 0.0 };
        }
    }
    let (mut sum, mut count) = (0.0f32, 0u32);
    for &d in chunks.remainder() {
        sum += d;
        count += u32::from(d > 0.0);
    }
    (
        sum + sums.iter().sum::<f32>(),
        count + counts.iter().sum::<f32>() as u32,
    )
}

/// Squared distance between the mean features of two regions.
fn feature_distance(a: &RegionSums, b: &RegionSums, num_planes: usize) -> f32 {
    let (ia, ib) = (1.0 / a.count.max(1) as f64, 1.0 / b.count.max(1) as f64);
    let mut d = 0.0;
    for p in 0..num_planes {
        let diff = a.sum_f[p] * ia - b.sum_f[p] * ib;
        d += diff * diff;
    }
    d as f32
}

fn find(parent: &mut [u32], mut i: u32) -> u32 {
    while parent[i as usize] != i {
        let grandparent = parent[parent[i as usize] as usize];
        parent[i as usize] = grandparent;
        i = grandparent;
    }
    i
}

/// Joins two sets; the smaller index becomes the root.
fn union(parent: &mut [u32], a: u32, b: u32) {
    let (ra, rb) = (find(parent, a), find(parent, b));
    if ra < rb {
        parent[rb as usize] = ra;
    } else if rb < ra {
        parent[ra as usize] = rb;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn depth_from(w: u32, h: u32, f: impl Fn(u32, u32) -> f32) -> DepthImage {
        let px = (0..h)
            .flat_map(|y| (0..w).map(move |x| (x, y)))
            .map(|(x, y)| f(x, y))
            .collect();
        DepthImage::from_vec(w, h, px).expect("size")
    }

    fn segment(depth: &DepthImage, params: SlicParams) -> Superpixels {
        let mut out = Superpixels::default();
        Slic::new(params).segment(depth, None, &mut out).expect("segment");
        out
    }

    /// Boundary pixels (a 4-neighbour with another label).
    fn boundary(labels: &Image<u32>) -> Vec<bool> {
        let (w, h) = labels.dimensions();
        let l = |x: u32, y: u32| labels.pixels()[(y * w + x) as usize];
        let mut b = vec![false; (w * h) as usize];
        for y in 0..h {
            for x in 0..w {
                let me = l(x, y);
                b[(y * w + x) as usize] = (x > 0 && l(x - 1, y) != me)
                    || (x + 1 < w && l(x + 1, y) != me)
                    || (y > 0 && l(x, y - 1) != me)
                    || (y + 1 < h && l(x, y + 1) != me);
            }
        }
        b
    }

    fn boundary_recall(labels: &Image<u32>, truth: &Image<u32>, tol: i64) -> f64 {
        let (w, h) = labels.dimensions();
        let (bl, bt) = (boundary(labels), boundary(truth));
        let (mut hit, mut total) = (0, 0);
        for y in 0..h as i64 {
            for x in 0..w as i64 {
                if !bt[(y * w as i64 + x) as usize] {
                    continue;
                }
                total += 1;
                let found = (-tol..=tol).any(|dy| {
                    (-tol..=tol).any(|dx| {
                        let (u, v) = (x + dx, y + dy);
                        u >= 0 && v >= 0 && u < w as i64 && v < h as i64 && bl[(v * w as i64 + u) as usize]
                    })
                });
                hit += i32::from(found);
            }
        }
        f64::from(hit) / f64::from(total.max(1))
    }

    fn assert_consistent(sp: &Superpixels, depth: &DepthImage) {
        let (w, h) = sp.labels.dimensions();
        assert_eq!((w, h), depth.dimensions());
        let n = sp.stats.len();
        assert!(n >= 1);
        let mut count = vec![0u32; n];
        let mut seen_first = Vec::new();
        for &l in sp.labels.pixels() {
            assert!((l as usize) < n, "label {l} out of 0..{n}");
            if count[l as usize] == 0 {
                seen_first.push(l);
            }
            count[l as usize] += 1;
        }
        // Dense, numbered in raster order of first appearance.
        assert_eq!(seen_first, (0..n as u32).collect::<Vec<_>>());
        assert_eq!(count.iter().sum::<u32>(), w * h);
        for (l, s) in sp.stats.iter().enumerate() {
            assert_eq!(s.pixel_count, count[l]);
            assert!(s.x_min <= s.x_max && s.y_min <= s.y_max && s.x_max < w && s.y_max < h);
            assert!(s.centroid_x_px >= s.x_min as f32 && s.centroid_x_px <= s.x_max as f32 + 1.0);
            assert!(s.centroid_y_px >= s.y_min as f32 && s.centroid_y_px <= s.y_max as f32 + 1.0);
        }
        assert_connected(&sp.labels, n);
    }

    /// Every label is one 4-connected region.
    fn assert_connected(labels: &Image<u32>, n: usize) {
        let (w, h) = (labels.width() as usize, labels.height() as usize);
        let px = labels.pixels();
        let mut seen = vec![false; w * h];
        let mut components = vec![0; n];
        for start in 0..w * h {
            if seen[start] {
                continue;
            }
            let l = px[start];
            components[l as usize] += 1;
            let mut stack = vec![start];
            seen[start] = true;
            while let Some(i) = stack.pop() {
                let (x, y) = (i % w, i / w);
                let mut push = |j: usize| {
                    if !seen[j] && px[j] == l {
                        seen[j] = true;
                        stack.push(j);
                    }
                };
                if x > 0 {
                    push(i - 1);
                }
                if x + 1 < w {
                    push(i + 1);
                }
                if y > 0 {
                    push(i - w);
                }
                if y + 1 < h {
                    push(i + w);
                }
            }
        }
        for (l, c) in components.iter().enumerate() {
            assert_eq!(*c, 1, "label {l} has {c} components");
        }
    }

    /// A room-like depth map: floor gradient, two boxes, a hole.
    fn room(w: u32, h: u32) -> DepthImage {
        depth_from(w, h, |x, y| {
            let (u, v) = (x as f32 / w as f32, y as f32 / h as f32);
            if (0.2..0.35).contains(&u) && (0.4..0.8).contains(&v) {
                1.2
            } else if (0.6..0.9).contains(&u) && (0.3..0.6).contains(&v) {
                2.4 + 0.3 * u
            } else if (0.45..0.5).contains(&u) && (0.1..0.15).contains(&v) {
                0.0
            } else if v > 0.6 {
                0.6 / (v - 0.45)
            } else {
                4.5
            }
        })
    }

    #[test]
    fn two_planes_boundary_is_found() {
        for (w, h, split) in [(320u32, 240u32, 137u32), (160, 120, 71), (97, 61, 40)] {
            let depth = depth_from(w, h, |x, _| if x < split { 1.0 } else { 3.0 });
            let truth = Image::from_vec(w, h, (0..w * h).map(|i| u32::from(i % w >= split)).collect()).expect("size");
            let sp = segment(&depth, SlicParams::default());
            assert_consistent(&sp, &depth);
            let br = boundary_recall(&sp.labels, &truth, 1);
            assert_eq!(br, 1.0, "{w}x{h}: boundary recall {br}");
            // No superpixel straddles the split.
            for s in &sp.stats {
                assert!(s.x_max < split || s.x_min >= split, "{s:?} straddles x = {split}");
            }
        }
    }

    #[test]
    fn diagonal_split_is_found() {
        let (w, h) = (160u32, 120u32);
        let depth = depth_from(w, h, |x, y| if 3 * x + 2 * y < 330 { 1.5 } else { 2.5 });
        let truth = Image::from_vec(
            w,
            h,
            (0..w * h)
                .map(|i| u32::from(3 * (i % w) + 2 * (i / w) >= 330))
                .collect(),
        )
        .expect("size");
        let sp = segment(&depth, SlicParams::default());
        assert_consistent(&sp, &depth);
        assert_eq!(boundary_recall(&sp.labels, &truth, 1), 1.0);
    }

    #[test]
    fn labels_dense_connected_and_stats_consistent() {
        let depth = room(320, 240);
        let sp = segment(&depth, SlicParams::default());
        assert_consistent(&sp, &depth);
        assert!((60..=140).contains(&sp.len()), "{} superpixels", sp.len());
        // Mean depths equal the per-label means of the valid pixels.
        let mut sum = vec![0.0f64; sp.len()];
        let mut valid = vec![0u32; sp.len()];
        for (&l, &d) in sp.labels.pixels().iter().zip(depth.pixels()) {
            if d > 0.0 {
                sum[l as usize] += f64::from(d);
                valid[l as usize] += 1;
            }
        }
        for (l, s) in sp.stats.iter().enumerate() {
            assert_eq!(s.valid_depth_count, valid[l]);
            let mean = if valid[l] > 0 {
                sum[l] / f64::from(valid[l])
            } else {
                0.0
            };
            assert!(
                (f64::from(s.mean_depth_m) - mean).abs() < 1e-4,
                "label {l}: {} vs {mean}",
                s.mean_depth_m
            );
        }
        let deepest = sp.deepest().expect("some depth");
        assert!((sp.stats[deepest as usize].mean_depth_m - 4.5).abs() < 1e-3);
    }

    #[test]
    fn constant_image_stats() {
        let (w, h) = (64u32, 48u32);
        let depth = DepthImage::filled(w, h, 2.0);
        let rgb = RgbImage::filled(w, h, [10, 20, 30]);
        let mut out = Superpixels::default();
        let mut slic = Slic::new(SlicParams {
            num_superpixels: 12,
            color_weight: 1.0,
            ..SlicParams::default()
        });
        slic.segment(&depth, Some(&rgb), &mut out).expect("segment");
        assert_consistent(&out, &depth);
        assert_eq!(out.len(), 12);
        for s in &out.stats {
            assert_eq!(s.valid_depth_count, s.pixel_count);
            assert_eq!(s.mean_depth_m, 2.0);
            assert_eq!(s.mean_rgb, [10.0, 20.0, 30.0]);
            // A centroid of an axis-aligned rectangle is its centre.
            let cx = (s.x_min + s.x_max + 1) as f32 / 2.0;
            let cy = (s.y_min + s.y_max + 1) as f32 / 2.0;
            if s.pixel_count == (s.x_max - s.x_min + 1) * (s.y_max - s.y_min + 1) {
                assert!((s.centroid_x_px - cx).abs() < 1e-4 && (s.centroid_y_px - cy).abs() < 1e-4);
            }
        }
    }

    #[test]
    fn colour_separates_what_depth_cannot() {
        let (w, h, split) = (120u32, 90u32, 53u32);
        let depth = DepthImage::filled(w, h, 2.0);
        let px = (0..w * h)
            .map(|i| if i % w < split { [200, 30, 30] } else { [30, 30, 200] })
            .collect();
        let rgb = RgbImage::from_vec(w, h, px).expect("size");
        let truth = Image::from_vec(w, h, (0..w * h).map(|i| u32::from(i % w >= split)).collect()).expect("size");
        let mut out = Superpixels::default();
        let params = SlicParams {
            color_weight: 1.0,
            ..SlicParams::default()
        };
        Slic::new(params)
            .segment(&depth, Some(&rgb), &mut out)
            .expect("segment");
        assert_consistent(&out, &depth);
        assert_eq!(boundary_recall(&out.labels, &truth, 1), 1.0);
        // Depth only: colour is ignored for clustering but still reported.
        let mut depth_only = Superpixels::default();
        Slic::new(SlicParams::default())
            .segment(&depth, Some(&rgb), &mut depth_only)
            .expect("segment");
        assert!(depth_only.stats.iter().all(|s| s.mean_rgb != [0.0; 3]));
    }

    #[test]
    fn tiny_odd_and_invalid_images() {
        for (w, h) in [
            (1u32, 1u32),
            (1, 7),
            (7, 1),
            (2, 3),
            (5, 5),
            (13, 7),
            (31, 17),
            (101, 3),
        ] {
            for k in [1usize, 4, 100] {
                let depth = depth_from(w, h, |x, y| 1.0 + ((x * 7 + y * 3) % 5) as f32 * 0.3);
                let sp = segment(
                    &depth,
                    SlicParams {
                        num_superpixels: k,
                        ..SlicParams::default()
                    },
                );
                assert_consistent(&sp, &depth);
                assert!(sp.len() <= (w * h) as usize);
            }
        }
        let sp = segment(&DepthImage::filled(1, 1, 0.0), SlicParams::default());
        assert_eq!(sp.stats.len(), 1);
        assert_eq!(sp.labels.pixels(), &[0]);
        let s = sp.stats[0];
        assert_eq!((s.pixel_count, s.valid_depth_count, s.mean_depth_m), (1, 0, 0.0));
        assert_eq!((s.centroid_x_px, s.centroid_y_px), (0.5, 0.5));
        // All invalid, including NaN and infinities.
        let depth = depth_from(40, 30, |x, _| match x % 4 {
            0 => 0.0,
            1 => f32::NAN,
            2 => f32::INFINITY,
            _ => -1.0,
        });
        let sp = segment(&depth, SlicParams::default());
        assert_consistent(&sp, &depth);
        assert!(
            sp.stats
                .iter()
                .all(|s| s.valid_depth_count == 0 && s.mean_depth_m == 0.0)
        );
        assert_eq!(sp.deepest(), None);
    }

    #[test]
    fn holes_do_not_blend_into_far_surfaces() {
        // A far wall with a block of missing depth: the hole's superpixels hold
        // no valid depth, the wall's have the wall's depth.
        let depth = depth_from(160, 120, |x, y| {
            if (40..80).contains(&x) && (30..70).contains(&y) {
                0.0
            } else {
                4.0
            }
        });
        let sp = segment(&depth, SlicParams::default());
        assert_consistent(&sp, &depth);
        for s in &sp.stats {
            assert!(s.valid_depth_count == 0 || s.mean_depth_m == 4.0);
            assert!(
                s.valid_depth_count == 0 || s.valid_depth_count * 10 >= s.pixel_count * 9,
                "{s:?}"
            );
        }
    }

    #[test]
    fn deterministic_and_reusable() {
        let depth = room(160, 120);
        let mut slic = Slic::new(SlicParams::default());
        let mut a = Superpixels::default();
        slic.segment(&depth, None, &mut a).expect("segment");
        // Another size in between must not leak state.
        let mut b = Superpixels::default();
        slic.segment(&room(97, 61), None, &mut b).expect("segment");
        slic.segment(&depth, None, &mut b).expect("segment");
        assert_eq!(a, b);
        let c = segment(&depth, SlicParams::default());
        assert_eq!(a, c);
    }

    #[test]
    fn zero_iterations_gives_the_grid() {
        let depth = room(120, 90);
        let sp = segment(
            &depth,
            SlicParams {
                iterations: 0,
                num_superpixels: 12,
                ..SlicParams::default()
            },
        );
        assert_consistent(&sp, &depth);
        assert_eq!(sp.len(), 12);
        assert!(sp.stats.iter().all(|s| s.pixel_count == 30 * 30));
    }

    #[test]
    fn errors() {
        let depth = DepthImage::filled(8, 6, 1.0);
        let mut out = Superpixels::default();
        let mut slic = Slic::new(SlicParams::default());
        let rgb = RgbImage::filled(6, 8, [0, 0, 0]);
        assert!(matches!(
            slic.segment(&depth, Some(&rgb), &mut out),
            Err(SlicError::SizeMismatch { .. })
        ));
        assert!(matches!(
            slic.segment(&DepthImage::default(), None, &mut out),
            Err(SlicError::EmptyImage { .. })
        ));
        assert!(matches!(
            slic.segment(&DepthImage::filled(0, 5, 1.0), None, &mut out),
            Err(SlicError::EmptyImage { .. })
        ));
        for params in [
            SlicParams {
                num_superpixels: 0,
                ..SlicParams::default()
            },
            SlicParams {
                compactness: f32::NAN,
                ..SlicParams::default()
            },
            SlicParams {
                depth_scale_m: 0.0,
                ..SlicParams::default()
            },
            SlicParams {
                color_weight: -1.0,
                ..SlicParams::default()
            },
        ] {
            assert!(matches!(
                Slic::new(params).segment(&depth, None, &mut out),
                Err(SlicError::InvalidParameter { .. })
            ));
        }
    }
}
