//! Plain row-major image buffers shared by perception and planning.

/// A row-major image of `T` pixels. Pixel `(u, v)` covers the continuous
/// image area `[u, u+1) x [v, v+1)`; its centre is `(u + 0.5, v + 0.5)`.
#[derive(Clone, Debug, PartialEq)]
pub struct Image<T> {
    width_px: u32,
    height_px: u32,
    pixels: Vec<T>,
}

/// 8-bit sRGB colour image.
pub type RgbImage = Image<[u8; 3]>;
/// Metric depth along the camera's optical axis, in metres; `0.0` means "no
/// measurement" (a hole, out of range, or not estimated).
pub type DepthImage = Image<f32>;

/// Error for a buffer whose length does not match its dimensions.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
#[error("image buffer holds {actual} pixels but {width_px}x{height_px} needs {expected}")]
pub struct ImageSizeError {
    pub width_px: u32,
    pub height_px: u32,
    pub expected: usize,
    pub actual: usize,
}

impl<T: Clone> Image<T> {
    /// An image filled with `value`.
    pub fn filled(width_px: u32, height_px: u32, value: T) -> Self {
        Self {
            width_px,
            height_px,
            pixels: vec![value; width_px as usize * height_px as usize],
        }
    }

    /// Resizes to the given dimensions (reusing the allocation) and fills it.
    pub fn reset(&mut self, width_px: u32, height_px: u32, value: T) {
        self.width_px = width_px;
        self.height_px = height_px;
        self.pixels.clear();
        self.pixels.resize(width_px as usize * height_px as usize, value);
    }

    /// Gives the image these dimensions for a caller that overwrites every
    /// pixel: an image already that size keeps its buffer untouched (no fill),
    /// any other is [`reset`](Self::reset) to `value`.
    pub fn resize_for_overwrite(&mut self, width_px: u32, height_px: u32, value: T) {
        if self.width_px != width_px
            || self.height_px != height_px
            || self.pixels.len() != width_px as usize * height_px as usize
        {
            self.reset(width_px, height_px, value);
        }
    }
}

impl<T> Image<T> {
    /// Wraps an existing buffer; fails when its length is not `width * height`.
    pub fn from_vec(width_px: u32, height_px: u32, pixels: Vec<T>) -> Result<Self, ImageSizeError> {
        let expected = width_px as usize * height_px as usize;
        if pixels.len() != expected {
            return Err(ImageSizeError {
                width_px,
                height_px,
                expected,
                actual: pixels.len(),
            });
        }
        Ok(Self {
            width_px,
            height_px,
            pixels,
        })
    }

    pub fn width(&self) -> u32 {
        self.width_px
    }

    pub fn height(&self) -> u32 {
        self.height_px
    }

    /// `(width, height)` in pixels.
    pub fn dimensions(&self) -> (u32, u32) {
        (self.width_px, self.height_px)
    }

    pub fn pixels(&self) -> &[T] {
        &self.pixels
    }

    pub fn pixels_mut(&mut self) -> &mut [T] {
        &mut self.pixels
    }

    pub fn into_vec(self) -> Vec<T> {
        self.pixels
    }

    /// Pixel at column `u`, row `v`; `None` outside the image.
    pub fn get(&self, u: u32, v: u32) -> Option<&T> {
        if u < self.width_px && v < self.height_px {
            self.pixels.get(v as usize * self.width_px as usize + u as usize)
        } else {
            None
        }
    }

    /// Row `v` as a slice (empty outside the image).
    pub fn row(&self, v: u32) -> &[T] {
        if v >= self.height_px {
            return &[];
        }
        let w = self.width_px as usize;
        let start = v as usize * w;
        &self.pixels[start..start + w]
    }

    pub fn is_empty(&self) -> bool {
        self.pixels.is_empty()
    }

    pub fn same_size<U>(&self, other: &Image<U>) -> bool {
        self.width_px == other.width_px && self.height_px == other.height_px
    }
}

impl<T: Clone + Default> Default for Image<T> {
    fn default() -> Self {
        Self {
            width_px: 0,
            height_px: 0,
            pixels: Vec::new(),
        }
    }
}

/// Luminance (Rec. 601) of an sRGB pixel, in 0..=255.
#[inline]
pub fn luminance(px: [u8; 3]) -> f32 {
    0.299 * f32::from(px[0]) + 0.587 * f32::from(px[1]) + 0.114 * f32::from(px[2])
}
