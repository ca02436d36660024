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
/// A frame or report file that could not be written, or a dumped file that
/// could not be read back; `reason` says which.
#[error("{path}: {reason}")]
pub struct DumpError {
    pub path: String,
    pub reason: String,
}

fn read_err(path: &Path, e: impl std::fmt::Display) -> DumpError {
    DumpError {
        path: path.display().to_string(),
        reason: format!("cannot read: {e}"),
    }
}

fn dump_err(path: &Path, e: impl std::fmt::Display) -> DumpError {
    DumpError {
        path: path.display().to_string(),
        reason: format!("cannot write: {e}"),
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
    // A name no other writer uses: two processes writing the same file
    // each rename their own complete copy.
    static SERIAL: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let serial = SERIAL.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let tmp = dir.join(format!(".{name}.{}.{serial}.partial", std::process::id()));
    std::fs::write(&tmp, bytes).map_err(|e| dump_err(path, e))?;
    std::fs::rename(&tmp, path).map_err(|e| dump_err(path, e))
}

/// A run's hold on its output folder: a `.lock` file naming the process,
/// created only if no live process holds it, removed when dropped.
#[derive(Debug)]
pub struct FolderLock {
    path: std::path::PathBuf,
}

/// Why a run may not write into a folder.
#[derive(Debug, thiserror::Error)]
pub enum LockError {
    #[error("{dir}: another run (process {pid}) is writing into this folder; give another --out")]
    Held { dir: std::path::PathBuf, pid: u32 },
    #[error("{dir}: cannot take the folder for this run: {cause}")]
    Io {
        dir: std::path::PathBuf,
        cause: std::io::Error,
    },
}

impl FolderLock {
    pub fn take(dir: &Path) -> Result<FolderLock, LockError> {
        let io = |cause| LockError::Io {
            dir: dir.to_path_buf(),
            cause,
        };
        std::fs::create_dir_all(dir).map_err(io)?;
        let path = dir.join(".lock");
        for _ in 0..2 {
            match std::fs::OpenOptions::new().write(true).create_new(true).open(&path) {
                Ok(mut f) => {
                    use std::io::Write;
                    write!(f, "{}", std::process::id()).map_err(io)?;
                    return Ok(FolderLock { path });
                }
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                    let pid = std::fs::read_to_string(&path)
                        .ok()
                        .and_then(|s| s.trim().parse::<u32>().ok());
                    match pid {
                        // A holder that is still alive (on Linux, /proc tells).
                        Some(pid) if pid != std::process::id() && Path::new(&format!("/proc/{pid}")).exists() => {
                            return Err(LockError::Held {
                                dir: dir.to_path_buf(),
                                pid,
                            });
                        }
                        // A lock left by a killed run, or by this process: take it over.
                        _ => std::fs::remove_file(&path).map_err(io)?,
                    }
                }
                Err(e) => return Err(io(e)),
            }
        }
        Err(io(std::io::Error::other("the lock file keeps coming back")))
    }
}

impl Drop for FolderLock {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
    }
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

/// Writes a value as pretty JSON, atomically.
pub fn save_json<T: serde::Serialize + ?Sized>(path: &Path, value: &T) -> Result<(), DumpError> {
    let bytes = serde_json::to_vec_pretty(value).map_err(|e| DumpError {
        path: path.display().to_string(),
        reason: format!("cannot write: {e}"),
    })?;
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
    let img = image::open(path).map_err(|e| read_err(path, e))?.into_luma16();
    let (w, h) = img.dimensions();
    DepthImage::from_vec(
        w,
        h,
        img.into_raw().into_iter().map(|mm| f32::from(mm) / 1000.0).collect(),
    )
    .map_err(|e| read_err(path, e))
}

pub fn load_rgb(path: &Path) -> Result<RgbImage, DumpError> {
    let img = image::open(path).map_err(|e| read_err(path, e))?.into_rgb8();
    let (w, h) = img.dimensions();
    let px: Vec<[u8; 3]> = img.into_raw().chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
    RgbImage::from_vec(w, h, px).map_err(|e| read_err(path, e))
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
