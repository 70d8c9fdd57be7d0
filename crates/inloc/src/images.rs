//! Image files of the layout (JPEG photos and cut-outs, 8-bit RGB and 16-bit label PNGs) and
//! the query resizing to the DensePV resolution.

use crate::error::{InlocError, Result, io_err};
use image::codecs::jpeg::JpegEncoder;
use image::codecs::png::{CompressionType, FilterType, PngEncoder};
use image::{DynamicImage, ExtendedColorType, ImageDecoder, ImageEncoder, ImageReader};
use rp_core::{Grid, ade20k};
use std::io::BufWriter;
use std::path::Path;

/// JPEG quality of exported photos and cut-outs (their exact pixels travel losslessly beside).
pub const JPEG_QUALITY: u8 = 95;

/// A JPEG must end with its end-of-image marker: the decoder would fill a truncated file with
/// grey instead of failing.
fn check_not_truncated(path: &Path) -> Result<()> {
    use std::io::{Read, Seek, SeekFrom};
    let mut f = std::fs::File::open(path).map_err(|e| io_err(path, e))?;
    let mut head = [0u8; 2];
    if f.read_exact(&mut head).is_err() || head != [0xFF, 0xD8] {
        return Ok(()); // not a JPEG; the decoder judges it
    }
    let len = f.seek(SeekFrom::End(0)).map_err(|e| io_err(path, e))?;
    let tail_len = len.min(64);
    f.seek(SeekFrom::End(-(tail_len as i64))).map_err(|e| io_err(path, e))?;
    let mut tail = vec![0u8; tail_len as usize];
    f.read_exact(&mut tail).map_err(|e| io_err(path, e))?;
    while tail.last().is_some_and(|&b| b == 0 || b.is_ascii_whitespace()) {
        tail.pop();
    }
    if !tail.ends_with(&[0xFF, 0xD9]) {
        return Err(crate::error::layout(path, "truncated JPEG (no end-of-image marker)"));
    }
    Ok(())
}

fn reader(path: &Path) -> Result<ImageReader<std::io::BufReader<std::fs::File>>> {
    ImageReader::open(path).map_err(|e| io_err(path, e))?.with_guessed_format().map_err(|e| io_err(path, e))
}

/// Width and height from the file header (no decoding).
pub fn dimensions(path: &Path) -> Result<(usize, usize)> {
    let (w, h) = reader(path)?.into_dimensions().map_err(|source| InlocError::Image { path: path.into(), source })?;
    Ok((w as usize, h as usize))
}

fn decode(path: &Path) -> Result<DynamicImage> {
    check_not_truncated(path)?;
    reader(path)?.decode().map_err(|source| InlocError::Image { path: path.into(), source })
}

/// Any image file as 8-bit RGB, as stored (EXIF orientation not applied).
pub fn read_rgb(path: &Path) -> Result<Grid<u8>> {
    let img = decode(path)?.into_rgb8();
    let (w, h) = img.dimensions();
    Ok(Grid { width: w as usize, height: h as usize, channels: 3, data: img.into_raw() })
}

/// A photo as 8-bit RGB, upright: the EXIF orientation (iPhone JPEGs carry one; 1 = as stored,
/// 6 = turn 90° clockwise, …) applied. Returns the image and the orientation found (1 if none).
pub fn read_photo(path: &Path) -> Result<(Grid<u8>, u8)> {
    let img_err = |source| InlocError::Image { path: path.into(), source };
    check_not_truncated(path)?;
    let mut decoder = reader(path)?.into_decoder().map_err(img_err)?;
    let orientation = decoder.orientation().map_err(img_err)?;
    let mut img = DynamicImage::from_decoder(decoder).map_err(img_err)?;
    img.apply_orientation(orientation);
    let code = orientation.to_exif();
    let img = img.into_rgb8();
    let (w, h) = img.dimensions();
    Ok((Grid { width: w as usize, height: h as usize, channels: 3, data: img.into_raw() }, code))
}

/// Width and height of a photo once its EXIF orientation is applied (header only).
pub fn photo_dimensions(path: &Path) -> Result<(usize, usize)> {
    let img_err = |source| InlocError::Image { path: path.into(), source };
    let mut decoder = reader(path)?.into_decoder().map_err(img_err)?;
    let (w, h) = decoder.dimensions();
    let turned = matches!(decoder.orientation().map_err(img_err)?.to_exif(), 5..=8);
    Ok(if turned { (h as usize, w as usize) } else { (w as usize, h as usize) })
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

/// `imresize(I, scale)` as InLoc shrinks its queries (bicubic, antialiased; the project's one
/// implementation, `rp_synth::imresize`, equal to Octave's image package on its fixtures).
pub fn imresize_rgb(g: &Grid<u8>, scale: f64) -> Grid<u8> {
    rp_synth::imresize::imresize(g, scale)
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
