//! Image files of the layout (JPEG photos and cut-outs, 8-bit RGB and 16-bit label PNGs) and
//! the query resizing to the DensePV resolution.

use crate::error::{InlocError, Result, io_err};
use image::codecs::jpeg::JpegEncoder;
use image::codecs::png::{CompressionType, FilterType, PngEncoder};
use image::{DynamicImage, ExtendedColorType, ImageEncoder, ImageReader};
use rp_core::{Grid, ade20k};
use std::io::BufWriter;
use std::path::Path;

/// JPEG quality of exported photos and cut-outs (their exact pixels travel losslessly beside).
pub const JPEG_QUALITY: u8 = 95;

fn reader(path: &Path) -> Result<ImageReader<std::io::BufReader<std::fs::File>>> {
    ImageReader::open(path).map_err(|e| io_err(path, e))?.with_guessed_format().map_err(|e| io_err(path, e))
}

/// Width and height from the file header (no decoding).
pub fn dimensions(path: &Path) -> Result<(usize, usize)> {
    let (w, h) = reader(path)?.into_dimensions().map_err(|source| InlocError::Image { path: path.into(), source })?;
    Ok((w as usize, h as usize))
}

fn decode(path: &Path) -> Result<DynamicImage> {
    reader(path)?.decode().map_err(|source| InlocError::Image { path: path.into(), source })
}

/// Any image file as 8-bit RGB.
pub fn read_rgb(path: &Path) -> Result<Grid<u8>> {
    let img = decode(path)?.into_rgb8();
    let (w, h) = img.dimensions();
    Ok(Grid { width: w as usize, height: h as usize, channels: 3, data: img.into_raw() })
}

/// A 16-bit grayscale PNG of ADE20K labels (0..=150).
pub fn read_labels(path: &Path) -> Result<Grid<u16>> {
    match decode(path)? {
        DynamicImage::ImageLuma16(img) => {
            let (w, h) = img.dimensions();
            let data = img.into_raw();
            if let Some(&v) = data.iter().find(|&&v| v > ade20k::NUM_CLASSES) {
                return Err(InlocError::Layout {
                    path: path.into(),
                    message: format!("label {v} is outside 0..={}", ade20k::NUM_CLASSES),
                });
            }
            Ok(Grid { width: w as usize, height: h as usize, channels: 1, data })
        }
        other => Err(InlocError::Layout {
            path: path.into(),
            message: format!("expected a 16-bit grayscale label PNG, found {:?}", other.color()),
        }),
    }
}

fn create(path: &Path) -> Result<BufWriter<std::fs::File>> {
    Ok(BufWriter::new(std::fs::File::create(path).map_err(|e| io_err(path, e))?))
}

fn check(path: &Path, ok: bool) -> Result<()> {
    if ok { Ok(()) } else { Err(crate::error::layout(path, "grid shape does not match its data")) }
}

pub fn write_png_rgb(path: &Path, g: &Grid<u8>) -> Result<()> {
    check(path, g.channels == 3 && g.data.len() == g.pixels() * 3)?;
    PngEncoder::new_with_quality(create(path)?, CompressionType::Default, FilterType::Adaptive)
        .write_image(&g.data, g.width as u32, g.height as u32, ExtendedColorType::Rgb8)
        .map_err(|source| InlocError::Image { path: path.into(), source })
}

pub fn write_png_labels(path: &Path, g: &Grid<u16>) -> Result<()> {
    check(path, g.channels == 1 && g.data.len() == g.pixels())?;
    let bytes: Vec<u8> = g.data.iter().flat_map(|v| v.to_ne_bytes()).collect();
    PngEncoder::new_with_quality(create(path)?, CompressionType::Default, FilterType::Adaptive)
        .write_image(&bytes, g.width as u32, g.height as u32, ExtendedColorType::L16)
        .map_err(|source| InlocError::Image { path: path.into(), source })
}

pub fn write_jpeg(path: &Path, g: &Grid<u8>) -> Result<()> {
    check(path, g.channels == 3 && g.data.len() == g.pixels() * 3)?;
    JpegEncoder::new_with_quality(create(path)?, JPEG_QUALITY)
        .write_image(&g.data, g.width as u32, g.height as u32, ExtendedColorType::Rgb8)
        .map_err(|source| InlocError::Image { path: path.into(), source })
}

/// Size after scaling by `s`, as [`rp_core::Intrinsics::scaled`] computes it.
pub fn scaled_size(w: usize, h: usize, s: f64) -> (usize, usize) {
    (((w as f64 * s).round() as usize).max(1), ((h as f64 * s).round() as usize).max(1))
}

/// Colour resize with an antialiased cubic filter (MATLAB `imresize`'s default is bicubic with
/// antialiasing; InLoc resizes queries that way).
pub fn resize_rgb(g: &Grid<u8>, w: usize, h: usize) -> Grid<u8> {
    if (g.width, g.height) == (w, h) {
        return g.clone();
    }
    let Some(img) = image::RgbImage::from_raw(g.width as u32, g.height as u32, g.data.clone()) else {
        return g.clone(); // not a consistent RGB grid; callers only pass decoded images
    };
    let out = image::imageops::resize(&img, w as u32, h as u32, image::imageops::FilterType::CatmullRom);
    Grid { width: w, height: h, channels: 3, data: out.into_raw() }
}

/// Nearest-neighbour resize (labels, normals): output pixel centres mapped to the source.
pub fn resize_nearest<T: Copy>(g: &Grid<T>, w: usize, h: usize) -> Grid<T> {
    if (g.width, g.height) == (w, h) {
        return Grid { width: w, height: h, channels: g.channels, data: g.data.clone() };
    }
    let mut data = Vec::with_capacity(w * h * g.channels);
    for y in 0..h {
        let sy = (((y as f64 + 0.5) * g.height as f64 / h as f64) as usize).min(g.height - 1);
        for x in 0..w {
            let sx = (((x as f64 + 0.5) * g.width as f64 / w as f64) as usize).min(g.width - 1);
            data.extend_from_slice(g.pixel(sx, sy));
        }
    }
    Grid { width: w, height: h, channels: g.channels, data }
}
