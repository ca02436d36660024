//! Drawing on RGB images: lines, boxes, discs and text, for overlays, maps and plots.

use std::sync::OnceLock;

use ab_glyph::{Font, FontRef, PxScale, ScaleFont};
use navigator::image::RgbImage;

static FONT: OnceLock<Option<FontRef<'static>>> = OnceLock::new();

fn font() -> Option<&'static FontRef<'static>> {
    FONT.get_or_init(|| FontRef::try_from_slice(include_bytes!("../../assets/fonts/DejaVuSansMono.ttf")).ok())
        .as_ref()
}

pub type Rgb = [u8; 3];

pub const WHITE: Rgb = [255, 255, 255];
pub const BLACK: Rgb = [0, 0, 0];
pub const RED: Rgb = [230, 40, 40];
pub const GREEN: Rgb = [40, 200, 60];
pub const BLUE: Rgb = [40, 100, 230];
pub const YELLOW: Rgb = [250, 210, 0];
pub const ORANGE: Rgb = [255, 140, 0];
pub const CYAN: Rgb = [0, 200, 220];
pub const MAGENTA: Rgb = [220, 0, 200];
pub const GREY: Rgb = [128, 128, 128];

/// A drawing surface over an RGB image.
#[derive(Debug)]
pub struct Canvas<'a> {
    pub img: &'a mut RgbImage,
}

impl<'a> Canvas<'a> {
    pub fn new(img: &'a mut RgbImage) -> Self {
        Self { img }
    }

    pub fn width(&self) -> i32 {
        self.img.width() as i32
    }

    pub fn height(&self) -> i32 {
        self.img.height() as i32
    }

    #[inline]
    pub fn blend(&mut self, x: i32, y: i32, c: Rgb, alpha: f32) {
        if x < 0 || y < 0 || x >= self.width() || y >= self.height() {
            return;
        }
        let i = y as usize * self.img.width() as usize + x as usize;
        let p = &mut self.img.pixels_mut()[i];
        for k in 0..3 {
            p[k] = (f32::from(p[k]) * (1.0 - alpha) + f32::from(c[k]) * alpha).round() as u8;
        }
    }

    #[inline]
    pub fn set(&mut self, x: i32, y: i32, c: Rgb) {
        self.blend(x, y, c, 1.0);
    }

    /// Anti-aliased line of the given width (Wu-style coverage).
    pub fn line(&mut self, x0: f32, y0: f32, x1: f32, y1: f32, c: Rgb, width: f32) {
        let (dx, dy) = (x1 - x0, y1 - y0);
        let len = (dx * dx + dy * dy).sqrt();
        if !len.is_finite() {
            return;
        }
        let half = 0.5 * width.max(1.0);
        let (minx, maxx) = (x0.min(x1) - half - 1.0, x0.max(x1) + half + 1.0);
        let (miny, maxy) = (y0.min(y1) - half - 1.0, y0.max(y1) + half + 1.0);
        let (minx, maxx) = (minx.max(0.0) as i32, maxx.min(self.width() as f32) as i32);
        let (miny, maxy) = (miny.max(0.0) as i32, maxy.min(self.height() as f32) as i32);
        if (maxx - minx) as i64 * (maxy - miny) as i64 > 4_000_000 {
            return;
        }
        for y in miny..=maxy {
            for x in minx..=maxx {
                let (px, py) = (x as f32 + 0.5, y as f32 + 0.5);
                let t = if len > 0.0 {
                    (((px - x0) * dx + (py - y0) * dy) / (len * len)).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                let (qx, qy) = (x0 + t * dx - px, y0 + t * dy - py);
                let d = (qx * qx + qy * qy).sqrt();
                let a = (half + 0.5 - d).clamp(0.0, 1.0);
                if a > 0.0 {
                    self.blend(x, y, c, a);
                }
            }
        }
    }

    pub fn polyline(&mut self, pts: &[(f32, f32)], c: Rgb, width: f32) {
        for w in pts.windows(2) {
            self.line(w[0].0, w[0].1, w[1].0, w[1].1, c, width);
        }
    }

    /// A circle's outline, as 48 chords.
    pub fn circle(&mut self, cx: f32, cy: f32, r: f32, c: Rgb, width: f32) {
        let ring: Vec<(f32, f32)> = (0..=48)
            .map(|i| {
                let a = std::f32::consts::TAU * i as f32 / 48.0;
                (cx + r * a.cos(), cy + r * a.sin())
            })
            .collect();
        self.polyline(&ring, c, width);
    }

    pub fn rect(&mut self, x0: f32, y0: f32, x1: f32, y1: f32, c: Rgb, width: f32) {
        self.line(x0, y0, x1, y0, c, width);
        self.line(x1, y0, x1, y1, c, width);
        self.line(x1, y1, x0, y1, c, width);
        self.line(x0, y1, x0, y0, c, width);
    }

    pub fn fill_rect(&mut self, x0: i32, y0: i32, x1: i32, y1: i32, c: Rgb, alpha: f32) {
        for y in y0.max(0)..y1.min(self.height()) {
            for x in x0.max(0)..x1.min(self.width()) {
                self.blend(x, y, c, alpha);
            }
        }
    }

    pub fn disc(&mut self, cx: f32, cy: f32, r: f32, c: Rgb) {
        let (x0, x1) = ((cx - r - 1.0) as i32, (cx + r + 1.0) as i32);
        let (y0, y1) = ((cy - r - 1.0) as i32, (cy + r + 1.0) as i32);
        for y in y0..=y1 {
            for x in x0..=x1 {
                let d = ((x as f32 + 0.5 - cx).powi(2) + (y as f32 + 0.5 - cy).powi(2)).sqrt();
                let a = (r + 0.5 - d).clamp(0.0, 1.0);
                if a > 0.0 {
                    self.blend(x, y, c, a);
                }
            }
        }
    }

    /// Filled convex or concave polygon (even-odd scanline fill).
    pub fn fill_polygon(&mut self, pts: &[(f32, f32)], c: Rgb, alpha: f32) {
        if pts.len() < 3 {
            return;
        }
        let miny = pts.iter().map(|p| p.1).fold(f32::INFINITY, f32::min).max(0.0) as i32;
        let maxy = pts
            .iter()
            .map(|p| p.1)
            .fold(f32::NEG_INFINITY, f32::max)
            .min(self.height() as f32) as i32;
        let mut xs = Vec::new();
        for y in miny..=maxy {
            let py = y as f32 + 0.5;
            xs.clear();
            for i in 0..pts.len() {
                let (a, b) = (pts[i], pts[(i + 1) % pts.len()]);
                if (a.1 <= py) != (b.1 <= py) {
                    xs.push(a.0 + (py - a.1) / (b.1 - a.1) * (b.0 - a.0));
                }
            }
            xs.sort_by(f32::total_cmp);
            for pair in xs.chunks_exact(2) {
                let (xa, xb) = ((pair[0] - 0.5).ceil() as i32, (pair[1] - 0.5).floor() as i32);
                for x in xa..=xb {
                    self.blend(x, y, c, alpha);
                }
            }
        }
    }

    /// Text with its top-left corner at `(x, y)`; returns the drawn width.
    pub fn text(&mut self, x: f32, y: f32, size_px: f32, c: Rgb, s: &str) -> f32 {
        let Some(font) = font() else {
            return 0.0;
        };
        let scaled = font.as_scaled(PxScale::from(size_px));
        let mut caret = x;
        let baseline = y + scaled.ascent();
        for ch in s.chars() {
            let id = font.glyph_id(ch);
            let glyph = id.with_scale_and_position(PxScale::from(size_px), ab_glyph::point(caret, baseline));
            caret += scaled.h_advance(id);
            if let Some(outlined) = font.outline_glyph(glyph) {
                let b = outlined.px_bounds();
                outlined.draw(|gx, gy, cov| {
                    self.blend(b.min.x as i32 + gx as i32, b.min.y as i32 + gy as i32, c, cov);
                });
            }
        }
        caret - x
    }

    /// Text on a translucent dark backdrop, for labels over images.
    pub fn label(&mut self, x: f32, y: f32, size_px: f32, c: Rgb, s: &str) {
        let w = text_width(size_px, s);
        self.fill_rect(
            x as i32 - 1,
            y as i32,
            (x + w) as i32 + 2,
            (y + size_px * 1.2) as i32,
            BLACK,
            0.55,
        );
        self.text(x, y, size_px, c, s);
    }
}

pub fn text_width(size_px: f32, s: &str) -> f32 {
    let Some(font) = font() else {
        return 0.0;
    };
    let scaled = font.as_scaled(PxScale::from(size_px));
    s.chars().map(|ch| scaled.h_advance(font.glyph_id(ch))).sum()
}

/// Perceptually ordered false colour (Google's Turbo, polynomial fit), `t` in 0..1.
pub fn turbo(t: f32) -> Rgb {
    let t = f64::from(t.clamp(0.0, 1.0));
    let poly = |c: [f64; 6]| c[0] + t * (c[1] + t * (c[2] + t * (c[3] + t * (c[4] + t * c[5]))));
    let r = poly([
        0.135_721_38,
        4.615_392_6,
        -42.660_322_58,
        132.131_082_34,
        -152.942_393_96,
        59.286_379_43,
    ]);
    let g = poly([
        0.091_402_61,
        2.194_188_39,
        4.842_966_58,
        -14.185_033_33,
        4.277_298_57,
        2.829_566_04,
    ]);
    let b = poly([
        0.106_673_3,
        12.641_946_08,
        -60.582_048_36,
        110.362_767_71,
        -89.903_109_12,
        27.348_249_73,
    ]);
    [r, g, b].map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8)
}

/// A distinct colour per id.
pub fn id_color(id: u32) -> Rgb {
    if id == 0 {
        return BLACK;
    }
    let mut x = id.wrapping_mul(2_654_435_761);
    x ^= x >> 13;
    x = x.wrapping_mul(0x5bd1_e995);
    x ^= x >> 15;
    [
        (x & 0xff) as u8 | 0x30,
        ((x >> 8) & 0xff) as u8 | 0x30,
        ((x >> 16) & 0xff) as u8 | 0x30,
    ]
}
