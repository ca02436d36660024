//! PNG output of frames and labels. Every file is written to a temporary
//! name in the same folder and renamed into place, so a reader never sees a
//! half-written image and an interrupted run leaves earlier files intact.

use std::path::Path;

use image::{ImageBuffer, Luma, Rgb as ImgRgb};
use navigator::image::{DepthImage, Image, RgbImage};

use crate::draw::{Canvas, id_color, turbo};
use crate::render::{InstanceBox, RenderedFrame};
use crate::world::SemanticClass;

#[derive(Debug, thiserror::Error)]
#[error("writing {path}: {reason}")]
pub struct DumpError {
    pub path: String,
    pub reason: String,
}

fn dump_err(path: &Path, e: impl std::fmt::Display) -> DumpError {
    DumpError {
        path: path.display().to_string(),
        reason: e.to_string(),
    }
}

/// Writes bytes atomically (temp file + rename).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), DumpError> {
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).map_err(|e| dump_err(path, e))?;
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = dir.join(format!(".{name}.partial"));
    std::fs::write(&tmp, bytes).map_err(|e| dump_err(path, e))?;
    std::fs::rename(&tmp, path).map_err(|e| dump_err(path, e))
}

fn encode_png<P: image::PixelWithColorType>(
    path: &Path,
    img: &ImageBuffer<P, Vec<P::Subpixel>>,
) -> Result<(), DumpError>
where
    [P::Subpixel]: image::EncodableLayout,
{
    let mut bytes = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut bytes), image::ImageFormat::Png)
        .map_err(|e| dump_err(path, e))?;
    write_atomic(path, &bytes)
}

pub fn save_rgb(path: &Path, img: &RgbImage) -> Result<(), DumpError> {
    let flat: Vec<u8> = img.pixels().iter().flatten().copied().collect();
    let buf: ImageBuffer<ImgRgb<u8>, Vec<u8>> =
        ImageBuffer::from_raw(img.width(), img.height(), flat).ok_or_else(|| dump_err(path, "buffer size mismatch"))?;
    encode_png(path, &buf)
}

/// 8-bit single-channel PNG (label maps).
pub fn save_gray8(path: &Path, width: u32, height: u32, px: Vec<u8>) -> Result<(), DumpError> {
    let buf: ImageBuffer<Luma<u8>, Vec<u8>> =
        ImageBuffer::from_raw(width, height, px).ok_or_else(|| dump_err(path, "buffer size mismatch"))?;
    encode_png(path, &buf)
}

/// 16-bit single-channel PNG (instance maps).
pub fn save_gray16(path: &Path, width: u32, height: u32, px: Vec<u16>) -> Result<(), DumpError> {
    let buf: ImageBuffer<Luma<u16>, Vec<u16>> =
        ImageBuffer::from_raw(width, height, px).ok_or_else(|| dump_err(path, "buffer size mismatch"))?;
    encode_png(path, &buf)
}

/// 16-bit PNG in millimetres (0 = no measurement), the convention of RGB-D datasets.
pub fn save_depth_mm16(path: &Path, depth: &DepthImage) -> Result<(), DumpError> {
    let mm: Vec<u16> = depth.pixels().iter().map(|d| depth_to_mm(*d)).collect();
    let buf: ImageBuffer<Luma<u16>, Vec<u16>> = ImageBuffer::from_raw(depth.width(), depth.height(), mm)
        .ok_or_else(|| dump_err(path, "buffer size mismatch"))?;
    encode_png(path, &buf)
}

pub fn depth_to_mm(d: f32) -> u16 {
    if d > 0.0 && d.is_finite() {
        (d * 1000.0).round().clamp(1.0, 65535.0) as u16
    } else {
        0
    }
}

/// Reads a 16-bit millimetre depth PNG back into metres.
pub fn load_depth_mm16(path: &Path) -> Result<DepthImage, DumpError> {
    let img = image::open(path).map_err(|e| dump_err(path, e))?.into_luma16();
    let (w, h) = img.dimensions();
    DepthImage::from_vec(
        w,
        h,
        img.into_raw().into_iter().map(|mm| f32::from(mm) / 1000.0).collect(),
    )
    .map_err(|e| dump_err(path, e))
}

pub fn load_rgb(path: &Path) -> Result<RgbImage, DumpError> {
    let img = image::open(path).map_err(|e| dump_err(path, e))?.into_rgb8();
    let (w, h) = img.dimensions();
    let px: Vec<[u8; 3]> = img.into_raw().chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
    RgbImage::from_vec(w, h, px).map_err(|e| dump_err(path, e))
}

/// False-colour depth for people (Turbo, near = blue, far = red; black = no depth).
pub fn depth_false_color(depth: &DepthImage, max_m: f32) -> RgbImage {
    let px = depth
        .pixels()
        .iter()
        .map(|d| if *d > 0.0 { turbo(d / max_m) } else { [0, 0, 0] })
        .collect();
    RgbImage::from_vec(depth.width(), depth.height(), px).unwrap_or_default()
}

pub fn semantic_color(semantic: &Image<u8>) -> RgbImage {
    let px = semantic
        .pixels()
        .iter()
        .map(|c| {
            SemanticClass::from_u8(*c)
                .map(SemanticClass::palette_rgb)
                .unwrap_or([255, 0, 0])
        })
        .collect();
    RgbImage::from_vec(semantic.width(), semantic.height(), px).unwrap_or_default()
}

pub fn instance_color(instance: &Image<u32>) -> RgbImage {
    let px = instance.pixels().iter().map(|i| id_color(*i)).collect();
    RgbImage::from_vec(instance.width(), instance.height(), px).unwrap_or_default()
}

/// RGB with the boxes of fixtures, obstacles and litter drawn over it.
pub fn boxes_over(rgb: &RgbImage, boxes: &[InstanceBox]) -> RgbImage {
    let mut out = rgb.clone();
    let mut c = Canvas::new(&mut out);
    let size = (rgb.height() as f32 / 22.0).clamp(8.0, 16.0);
    for b in boxes {
        if matches!(
            b.class,
            SemanticClass::Floor | SemanticClass::Wall | SemanticClass::Ceiling | SemanticClass::Void
        ) {
            continue;
        }
        let color = b.class.palette_rgb();
        c.rect(
            b.x_min as f32,
            b.y_min as f32,
            b.x_max as f32 + 1.0,
            b.y_max as f32 + 1.0,
            color,
            1.5,
        );
        c.label(
            b.x_min as f32 + 1.0,
            (b.y_min as f32 - size * 1.2).max(0.0),
            size,
            color,
            b.class.name(),
        );
    }
    out
}

/// Writes every output of a render into `dir` with file names `{stem}_*.png`.
pub fn save_frame(dir: &Path, stem: &str, f: &RenderedFrame, max_depth_m: f32) -> Result<(), DumpError> {
    save_rgb(&dir.join(format!("{stem}_rgb.png")), &f.rgb)?;
    save_depth_mm16(&dir.join(format!("{stem}_depth_mm.png")), &f.depth)?;
    save_rgb(
        &dir.join(format!("{stem}_depth.png")),
        &depth_false_color(&f.depth, max_depth_m),
    )?;
    save_rgb(&dir.join(format!("{stem}_semantic.png")), &semantic_color(&f.semantic))?;
    save_rgb(&dir.join(format!("{stem}_instance.png")), &instance_color(&f.instance))?;
    save_rgb(&dir.join(format!("{stem}_boxes.png")), &boxes_over(&f.rgb, &f.boxes))?;
    Ok(())
}
