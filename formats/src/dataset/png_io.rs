//! Reading and writing the view PNGs with the format's bit depths and colour
//! types checked. The encoder settings are fixed (fast deflate, the filter
//! that setting implies, no metadata chunks), so equal pixels give equal bytes.

use std::fs::File;
use std::io::{BufReader, BufWriter, Read, Seek, SeekFrom};
use std::path::Path;

use png::{BitDepth, ColorType, Compression, Decoder, Encoder, Transformations};

use super::DatasetError;

/// The pixel format a view PNG must have.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PngFormat {
    color: ColorType,
    depth: BitDepth,
    name: &'static str,
}

/// 8-bit RGB: colour frames.
pub const RGB8: PngFormat = PngFormat {
    color: ColorType::Rgb,
    depth: BitDepth::Eight,
    name: "8-bit RGB",
};
/// 8-bit grayscale: truth masks.
pub const GRAY8: PngFormat = PngFormat {
    color: ColorType::Grayscale,
    depth: BitDepth::Eight,
    name: "8-bit Grayscale",
};
/// 16-bit grayscale: depth frames (PNG stores the samples big-endian).
pub const GRAY16: PngFormat = PngFormat {
    color: ColorType::Grayscale,
    depth: BitDepth::Sixteen,
    name: "16-bit Grayscale",
};

impl PngFormat {
    /// Bytes per pixel.
    fn bytes_per_pixel(self) -> usize {
        self.color.samples()
            * if self.depth == BitDepth::Sixteen {
                2
            } else {
                1
            }
    }
}

/// The size a PNG must have, and the file that says so (a view's JSON).
#[derive(Debug, Clone, Copy)]
pub struct ExpectedSize<'a> {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Where the size comes from, for the error message.
    pub reference: &'a Path,
}

fn describe(color: ColorType, depth: BitDepth) -> String {
    format!("{}-bit {:?}", depth as u8, color)
}

/// Decodes `path` into `out` (resized to the image's bytes; a buffer of the
/// right length is reused as it is). The header is checked first: the pixel
/// format must be `format` and the size `want`, so a file that claims a
/// huge size is refused before anything is decoded or allocated for it.
pub fn decode_into(
    path: &Path,
    format: PngFormat,
    want: ExpectedSize<'_>,
    out: &mut Vec<u8>,
) -> Result<(), DatasetError> {
    let mut file = File::open(path).map_err(|e| DatasetError::io(path, e))?;
    let png_err = |e: png::DecodingError| DatasetError::Png {
        path: path.to_path_buf(),
        message: e.to_string(),
    };
    // The claimed size, from the header's bytes, before the png crate sees
    // it: its own memory limit refuses a huge image (before our check) where
    // `usize` is 32 bits.
    let mut head = [0u8; IHDR_SIZE_END];
    let got = read_up_to(&mut file, &mut head).map_err(|e| DatasetError::io(path, e))?;
    if let Some((width, height)) = claimed_size(&head[..got]) {
        check_size(path, width, height, want)?;
    }
    file.seek(SeekFrom::Start(0))
        .map_err(|e| DatasetError::io(path, e))?;
    let mut decoder = Decoder::new(BufReader::new(file));
    decoder.set_transformations(Transformations::IDENTITY);
    let mut reader = decoder.read_info().map_err(png_err)?;
    let info = reader.info();
    if info.color_type != format.color || info.bit_depth != format.depth {
        return Err(DatasetError::PngFormat {
            path: path.to_path_buf(),
            expected: format.name,
            found: describe(info.color_type, info.bit_depth),
        });
    }
    check_size(path, info.width, info.height, want)?;
    let size = (want.width as usize)
        .checked_mul(want.height as usize)
        .and_then(|n| n.checked_mul(format.bytes_per_pixel()))
        .filter(|&n| reader.output_buffer_size() == Some(n))
        .ok_or_else(|| DatasetError::Png {
            path: path.to_path_buf(),
            message: format!(
                "a {}x{} {} image does not fit in memory",
                want.width, want.height, format.name
            ),
        })?;
    out.resize(size, 0);
    reader.next_frame(out).map_err(png_err)?;
    Ok(())
}

/// Where the IHDR chunk's height ends: signature (8), chunk length (4) and
/// type (4), width (4), height (4).
const IHDR_SIZE_END: usize = 24;

/// Fills `buf` from `r` as far as `r` goes; the number of bytes read.
fn read_up_to(r: &mut impl Read, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut n = 0;
    while n < buf.len() {
        match r.read(&mut buf[n..]) {
            Ok(0) => break,
            Ok(k) => n += k,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(n)
}

/// The width and height a PNG's first bytes claim; `None` unless they are a
/// PNG signature and an IHDR chunk (the png crate then names what is wrong).
fn claimed_size(head: &[u8]) -> Option<(u32, u32)> {
    const SIGNATURE: [u8; 8] = [0x89, b'P', b'N', b'G', b'\r', b'\n', 0x1a, b'\n'];
    let head: &[u8; IHDR_SIZE_END] = head.try_into().ok()?;
    if head[..8] != SIGNATURE || &head[12..16] != b"IHDR" {
        return None;
    }
    let be = |at: usize| u32::from_be_bytes([head[at], head[at + 1], head[at + 2], head[at + 3]]);
    Some((be(16), be(20)))
}

fn check_size(
    path: &Path,
    width: u32,
    height: u32,
    want: ExpectedSize<'_>,
) -> Result<(), DatasetError> {
    if (width, height) == (want.width, want.height) {
        return Ok(());
    }
    Err(DatasetError::SizeMismatch {
        path: path.to_path_buf(),
        found_width: width,
        found_height: height,
        reference: want.reference.display().to_string(),
        width: want.width,
        height: want.height,
    })
}

/// 16-bit samples from the big-endian bytes of a [`GRAY16`] PNG.
pub fn gray16_samples(raw: &[u8], out: &mut Vec<u16>) {
    out.clear();
    out.extend(
        raw.chunks_exact(2)
            .map(|b| u16::from_be_bytes([b[0], b[1]])),
    );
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A PNG whose header claims `width x height`, with the pixels of a 2x2
    /// image behind it (the IHDR CRC fixed up).
    fn claiming(dir: &Path, width: u32, height: u32) -> std::path::PathBuf {
        let path = dir.join("small.png");
        write_gray16(&path, 2, 2, &[1, 2, 3, 4]).unwrap();
        let mut bytes = std::fs::read(&path).unwrap();
        // Signature (8), IHDR length (4) and type (4), then width and height.
        bytes[16..20].copy_from_slice(&width.to_be_bytes());
        bytes[20..24].copy_from_slice(&height.to_be_bytes());
        let crc = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC).checksum(&bytes[12..29]);
        bytes[29..33].copy_from_slice(&crc.to_be_bytes());
        let liar = dir.join("liar.png");
        std::fs::write(&liar, bytes).unwrap();
        liar
    }

    #[test]
    fn the_claimed_size_is_read_only_from_a_png_signature_and_ihdr() {
        let dir = tempfile::tempdir().unwrap();
        let liar = std::fs::read(claiming(dir.path(), 70_000, 3)).unwrap();
        assert_eq!(claimed_size(&liar[..IHDR_SIZE_END]), Some((70_000, 3)));
        assert_eq!(claimed_size(&liar[..IHDR_SIZE_END - 1]), None, "short");
        let mut other = liar[..IHDR_SIZE_END].to_vec();
        other[12..16].copy_from_slice(b"IDAT");
        assert_eq!(claimed_size(&other), None, "first chunk not IHDR");
        other[..8].copy_from_slice(b"GIF89a\0\0");
        assert_eq!(claimed_size(&other), None, "not a PNG");
        // A file shorter than the header goes on to the png crate's error.
        let short = dir.path().join("short.png");
        std::fs::write(&short, &liar[..10]).unwrap();
        let want = ExpectedSize {
            width: 2,
            height: 2,
            reference: &short,
        };
        let e = decode_into(&short, GRAY16, want, &mut Vec::new()).unwrap_err();
        assert!(matches!(e, DatasetError::Png { .. }), "{e}");
    }

    #[test]
    fn a_huge_claimed_size_is_refused_from_the_header() {
        let dir = tempfile::tempdir().unwrap();
        let liar = claiming(dir.path(), 65_000, 65_000);
        let json = dir.path().join("view0.json");
        let want = ExpectedSize {
            width: 640,
            height: 480,
            reference: &json,
        };
        let mut out = Vec::new();
        let e = decode_into(&liar, GRAY16, want, &mut out).unwrap_err();
        assert!(
            matches!(
                e,
                DatasetError::SizeMismatch {
                    found_width: 65_000,
                    found_height: 65_000,
                    ..
                }
            ),
            "{e}"
        );
        assert_eq!(out.capacity(), 0, "nothing was allocated for the pixels");
        // The right size and format decode, reusing the buffer.
        let small = dir.path().join("small.png");
        let two = ExpectedSize {
            width: 2,
            height: 2,
            reference: &json,
        };
        decode_into(&small, GRAY16, two, &mut out).unwrap();
        let mut samples = Vec::new();
        gray16_samples(&out, &mut samples);
        assert_eq!(samples, [1, 2, 3, 4]);
        let e = decode_into(&small, RGB8, two, &mut out).unwrap_err();
        assert!(e.to_string().contains("8-bit RGB"), "{e}");
    }
}
