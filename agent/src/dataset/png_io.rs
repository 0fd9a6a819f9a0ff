//! Reading and writing the view PNGs with the format's bit depths and colour
//! types checked. The encoder settings are fixed (fast deflate, the filter
//! that setting implies, no metadata chunks), so equal pixels give equal bytes.

use std::fs::File;
use std::io::{BufReader, BufWriter};
use std::path::Path;

use png::{BitDepth, ColorType, Compression, Decoder, Encoder, Transformations};

use super::DatasetError;

/// A decoded image: width, height, samples.
pub struct Image<T> {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Samples, row-major, channels interleaved.
    pub data: Vec<T>,
}

fn describe(color: ColorType, depth: BitDepth) -> String {
    format!("{}-bit {:?}", depth as u8, color)
}

fn decode(
    path: &Path,
    color: ColorType,
    depth: BitDepth,
    expected: &'static str,
) -> Result<(u32, u32, Vec<u8>), DatasetError> {
    let file = File::open(path).map_err(|e| DatasetError::io(path, e))?;
    let png_err = |e: png::DecodingError| DatasetError::Png {
        path: path.to_path_buf(),
        message: e.to_string(),
    };
    let mut decoder = Decoder::new(BufReader::new(file));
    decoder.set_transformations(Transformations::IDENTITY);
    let mut reader = decoder.read_info().map_err(png_err)?;
    let info = reader.info();
    if info.color_type != color || info.bit_depth != depth {
        return Err(DatasetError::PngFormat {
            path: path.to_path_buf(),
            expected,
            found: describe(info.color_type, info.bit_depth),
        });
    }
    let (w, h) = (info.width, info.height);
    let size = reader
        .output_buffer_size()
        .ok_or_else(|| DatasetError::Png {
            path: path.to_path_buf(),
            message: format!("{w}x{h} image is too large"),
        })?;
    let mut buf = vec![0u8; size];
    reader.next_frame(&mut buf).map_err(png_err)?;
    Ok((w, h, buf))
}

/// Reads an 8-bit RGB PNG.
pub fn read_rgb8(path: &Path) -> Result<Image<u8>, DatasetError> {
    let (width, height, data) = decode(path, ColorType::Rgb, BitDepth::Eight, "8-bit RGB")?;
    Ok(Image {
        width,
        height,
        data,
    })
}

/// Reads an 8-bit grayscale PNG.
pub fn read_gray8(path: &Path) -> Result<Image<u8>, DatasetError> {
    let (width, height, data) = decode(
        path,
        ColorType::Grayscale,
        BitDepth::Eight,
        "8-bit Grayscale",
    )?;
    Ok(Image {
        width,
        height,
        data,
    })
}

/// Reads a 16-bit grayscale PNG (PNG stores 16-bit samples big-endian).
pub fn read_gray16(path: &Path) -> Result<Image<u16>, DatasetError> {
    let (width, height, raw) = decode(
        path,
        ColorType::Grayscale,
        BitDepth::Sixteen,
        "16-bit Grayscale",
    )?;
    let data = raw
        .chunks_exact(2)
        .map(|b| u16::from_be_bytes([b[0], b[1]]))
        .collect();
    Ok(Image {
        width,
        height,
        data,
    })
}

fn encode(
    path: &Path,
    width: u32,
    height: u32,
    color: ColorType,
    depth: BitDepth,
    bytes: &[u8],
) -> Result<(), DatasetError> {
    let file = File::create(path).map_err(|e| DatasetError::io(path, e))?;
    let png_err = |e: png::EncodingError| DatasetError::Png {
        path: path.to_path_buf(),
        message: e.to_string(),
    };
    let mut enc = Encoder::new(BufWriter::new(file), width, height);
    enc.set_color(color);
    enc.set_depth(depth);
    enc.set_compression(Compression::Fast);
    let mut writer = enc.write_header().map_err(png_err)?;
    writer.write_image_data(bytes).map_err(png_err)?;
    writer.finish().map_err(png_err)
}

fn check_len(path: &Path, len: usize, expected: usize) -> Result<(), DatasetError> {
    if len != expected {
        return Err(DatasetError::Png {
            path: path.to_path_buf(),
            message: format!("{len} samples given, the image needs {expected}"),
        });
    }
    Ok(())
}

/// Writes an 8-bit RGB PNG.
pub fn write_rgb8(path: &Path, width: u32, height: u32, rgb: &[u8]) -> Result<(), DatasetError> {
    check_len(path, rgb.len(), width as usize * height as usize * 3)?;
    encode(path, width, height, ColorType::Rgb, BitDepth::Eight, rgb)
}

/// Writes an 8-bit grayscale PNG.
pub fn write_gray8(path: &Path, width: u32, height: u32, g: &[u8]) -> Result<(), DatasetError> {
    check_len(path, g.len(), width as usize * height as usize)?;
    encode(
        path,
        width,
        height,
        ColorType::Grayscale,
        BitDepth::Eight,
        g,
    )
}

/// Writes a 16-bit grayscale PNG.
pub fn write_gray16(path: &Path, width: u32, height: u32, g: &[u16]) -> Result<(), DatasetError> {
    check_len(path, g.len(), width as usize * height as usize)?;
    let bytes: Vec<u8> = g.iter().flat_map(|v| v.to_be_bytes()).collect();
    encode(
        path,
        width,
        height,
        ColorType::Grayscale,
        BitDepth::Sixteen,
        &bytes,
    )
}
