//! PLY point clouds with colour: `x y z` (metres) and a colour per vertex, in
//! ASCII, binary little-endian or binary big-endian, as Open3D, PCL,
//! CloudCompare, numpy (`plyfile`) and photogrammetry tools write them.
//!
//! The reader takes the `vertex` element (other elements after it, such as
//! faces or PCL's `camera`, are ignored; elements before it are skipped if
//! they have no list properties) with any scalar property types for x, y, z.
//! The colour is the properties `red green blue` (or, when those are absent,
//! `r g b`), converted to 8 bits by their type:
//!
//! | type | values | 8-bit colour |
//! |---|---|---|
//! | `uchar` / `uint8` | integers `0..=255` | as they are |
//! | `ushort` / `uint16` | integers `0..=65535` | `round(v / 257)` (the inverse of the usual `c * 257` widening: `257 c` gives back `c`) |
//! | `float` / `double` (`float32` / `float64`) | `0..1` | `round(clamp(v, 0, 1) * 255)`; values more than [`FLOAT_COLOUR_SLACK`] outside `0..1` are refused (a file of 0..255 floats would otherwise turn white) |
//!
//! (`round` is half away from zero.) Other colour types (`char`, `short`,
//! `int`, `uint`) are refused naming the property's header line. Other vertex
//! properties (normals, alpha, ...) are read and dropped. Errors name the file
//! and the header line, data line or byte offset at fault.

use pepper_core::voxel_grid::ColoredPoint;
use std::io::Write;
use std::path::{Path, PathBuf};

/// Errors reading or writing a PLY file.
#[derive(Debug, thiserror::Error)]
pub enum PlyError {
    /// The file could not be read or written.
    #[error("{file}: {source}")]
    Io {
        /// The file.
        file: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The header is malformed or describes something we cannot read.
    #[error("{file}: header line {line}: {why}")]
    Header {
        /// The file.
        file: PathBuf,
        /// 1-based header line.
        line: usize,
        /// What is wrong.
        why: String,
    },
    /// The body does not match the header.
    #[error("{file}: {at}: {why}")]
    Body {
        /// The file.
        file: PathBuf,
        /// Where: `line N` (ASCII) or `byte N` (binary).
        at: String,
        /// What is wrong.
        why: String,
    },
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Scalar {
    fn parse(s: &str) -> Option<Self> {
        Some(match s {
            "char" | "int8" => Scalar::I8,
            "uchar" | "uint8" => Scalar::U8,
            "short" | "int16" => Scalar::I16,
            "ushort" | "uint16" => Scalar::U16,
            "int" | "int32" => Scalar::I32,
            "uint" | "uint32" => Scalar::U32,
            "float" | "float32" => Scalar::F32,
            "double" | "float64" => Scalar::F64,
            _ => return None,
        })
    }

    /// The PLY 1.0 name of the type.
    fn name(self) -> &'static str {
        match self {
            Scalar::I8 => "char",
            Scalar::U8 => "uchar",
            Scalar::I16 => "short",
            Scalar::U16 => "ushort",
            Scalar::I32 => "int",
            Scalar::U32 => "uint",
            Scalar::F32 => "float",
            Scalar::F64 => "double",
        }
    }

    fn size(self) -> usize {
        match self {
            Scalar::I8 | Scalar::U8 => 1,
            Scalar::I16 | Scalar::U16 => 2,
            Scalar::I32 | Scalar::U32 | Scalar::F32 => 4,
            Scalar::F64 => 8,
        }
    }

    /// The value of the bytes `b` (little endian when `le`, else big endian).
    fn read(self, b: &[u8], le: bool) -> f64 {
        if le {
            return self.read_le(b);
        }
        let mut r = [0u8; 8];
        let n = self.size();
        for (d, s) in r[..n].iter_mut().zip(b[..n].iter().rev()) {
            *d = *s;
        }
        self.read_le(&r)
    }

    fn read_le(self, b: &[u8]) -> f64 {
        match self {
            Scalar::I8 => b[0] as i8 as f64,
            Scalar::U8 => b[0] as f64,
            Scalar::I16 => i16::from_le_bytes([b[0], b[1]]) as f64,
            Scalar::U16 => u16::from_le_bytes([b[0], b[1]]) as f64,
            Scalar::I32 => i32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            Scalar::U32 => u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            Scalar::F32 => f32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            Scalar::F64 => f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Format {
    Ascii,
    BinaryLe,
    BinaryBe,
}

/// How far outside `0..1` a float colour may be and still be clamped
/// (rounding in the writer); farther is refused.
pub const FLOAT_COLOUR_SLACK: f64 = 1e-3;

/// How a colour property's values become 8 bits (module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
enum ColourScale {
    /// `uchar`: integers 0..=255.
    U8,
    /// `ushort`: integers 0..=65535, `round(v / 257)`.
    U16,
    /// `float`, `double`: 0..1, `round(clamp(v, 0, 1) * 255)`.
    Unit,
}

impl ColourScale {
    fn of(s: Scalar) -> Option<Self> {
        match s {
            Scalar::U8 => Some(ColourScale::U8),
            Scalar::U16 => Some(ColourScale::U16),
            Scalar::F32 | Scalar::F64 => Some(ColourScale::Unit),
            _ => None,
        }
    }

    /// The 8-bit colour of `v`, or why `v` is not a colour of this type.
    fn to_u8(self, v: f64) -> Result<u8, String> {
        match self {
            ColourScale::U8 if (0.0..=255.0).contains(&v) && v.fract() == 0.0 => Ok(v as u8),
            ColourScale::U8 => Err(format!("{v} is not a uchar (0..=255)")),
            ColourScale::U16 if (0.0..=65535.0).contains(&v) && v.fract() == 0.0 => {
                Ok((v / 257.0).round() as u8)
            }
            ColourScale::U16 => Err(format!("{v} is not a ushort (0..=65535)")),
            ColourScale::Unit if (-FLOAT_COLOUR_SLACK..=1.0 + FLOAT_COLOUR_SLACK).contains(&v) => {
                Ok((v.clamp(0.0, 1.0) * 255.0).round() as u8)
            }
            ColourScale::Unit => Err(format!(
                "{v} is not a float colour in 0..1 (are this file's float colours 0..255?)"
            )),
        }
    }
}

struct Header {
    format: Format,
    /// Bytes of fixed-size elements to skip before the vertices.
    skip_bytes: usize,
    /// ASCII lines to skip before the vertices.
    skip_lines: usize,
    vertices: usize,
    props: Vec<Property>,
    body_start: usize,
    /// Line number of `end_header`.
    end_line: usize,
    /// Whether elements (faces, ...) follow the vertices.
    more_elements: bool,
}

/// One scalar `property` of the header.
#[derive(Debug, Clone)]
struct Property {
    name: String,
    ty: Scalar,
    /// Its 1-based header line.
    line: usize,
}

/// One `element` of the header.
struct Element {
    name: String,
    count: usize,
    props: Vec<Property>,
    has_list: bool,
}

/// The slots of x, y, z and the three colours in a vertex's property list,
/// and how each colour becomes 8 bits.
struct Slots {
    xyz: [usize; 3],
    rgb: [(usize, ColourScale); 3],
    /// The colour properties' names (`red green blue` or `r g b`).
    names: [&'static str; 3],
}

const XYZ: [&str; 3] = ["x", "y", "z"];
/// The colour property names read, in order of preference.
const COLOUR_NAMES: [[&str; 3]; 2] = [["red", "green", "blue"], ["r", "g", "b"]];

fn parse_header(file: &Path, data: &[u8]) -> Result<Header, PlyError> {
    let herr = |line: usize, why: String| PlyError::Header {
        file: file.to_path_buf(),
        line,
        why,
    };
    let mut pos = 0;
    let mut lineno = 0;
    let mut format = None;
    let mut current: Option<Element> = None;
    let mut elements: Vec<Element> = Vec::new();
    loop {
        let end = data[pos..]
            .iter()
            .position(|&b| b == b'\n')
            .ok_or_else(|| herr(lineno + 1, "header has no end_header line".into()))?;
        let raw = &data[pos..pos + end];
        pos += end + 1;
        lineno += 1;
        let line = std::str::from_utf8(raw)
            .map_err(|_| herr(lineno, "header is not text".into()))?
            .trim_end_matches('\r')
            .trim();
        let words: Vec<&str> = line.split_whitespace().collect();
        if lineno == 1 {
            if line != "ply" {
                return Err(herr(1, format!("expected `ply`, found `{line}`")));
            }
            continue;
        }
        match words.as_slice() {
            [] => {}
            ["comment", ..] | ["obj_info", ..] => {}
            ["format", f, v] => {
                if *v != "1.0" {
                    return Err(herr(lineno, format!("PLY version {v} is not 1.0")));
                }
                format = Some(match *f {
                    "ascii" => Format::Ascii,
                    "binary_little_endian" => Format::BinaryLe,
                    "binary_big_endian" => Format::BinaryBe,
                    other => {
                        return Err(herr(
                            lineno,
                            format!(
                                "format `{other}` is not a PLY format (ascii, binary_little_endian or binary_big_endian)"
                            ),
                        ));
                    }
                });
            }
            ["element", name, count] => {
                if let Some(e) = current.take() {
                    elements.push(e);
                }
                let n: u64 = count.parse().map_err(|_| {
                    herr(lineno, format!("element count `{count}` is not a number"))
                })?;
                // Past `usize` (a 32-bit target) no file can hold it either.
                let n = usize::try_from(n).map_err(|_| {
                    herr(
                        lineno,
                        format!("element `{name}` with {n} entries is larger than any file"),
                    )
                })?;
                current = Some(Element {
                    name: name.to_string(),
                    count: n,
                    props: Vec::new(),
                    has_list: false,
                });
            }
            ["property", "list", ..] => {
                let e = current
                    .as_mut()
                    .ok_or_else(|| herr(lineno, "property before any element".into()))?;
                e.has_list = true;
            }
            ["property", ty, name] => {
                let e = current
                    .as_mut()
                    .ok_or_else(|| herr(lineno, "property before any element".into()))?;
                let s = Scalar::parse(ty)
                    .ok_or_else(|| herr(lineno, format!("unknown property type `{ty}`")))?;
                e.props.push(Property {
                    name: name.to_string(),
                    ty: s,
                    line: lineno,
                });
            }
            ["end_header"] => break,
            _ => return Err(herr(lineno, format!("cannot read `{line}`"))),
        }
    }
    if let Some(e) = current.take() {
        elements.push(e);
    }
    let format = format.ok_or_else(|| herr(lineno, "no format line".into()))?;
    let vi = elements
        .iter()
        .position(|e| e.name == "vertex")
        .ok_or_else(|| herr(lineno, "no `vertex` element".into()))?;
    let too_large = |line: usize, name: &str, count: usize| {
        herr(
            line,
            format!("element `{name}` with {count} entries is larger than any file"),
        )
    };
    let mut skip_bytes: usize = 0;
    let mut skip_lines: usize = 0;
    for e in &elements[..vi] {
        if e.has_list {
            return Err(herr(
                lineno,
                format!(
                    "element `{}` before the vertices has list properties",
                    e.name
                ),
            ));
        }
        let bytes = e
            .count
            .checked_mul(e.props.iter().map(|p| p.ty.size()).sum::<usize>())
            .and_then(|b| b.checked_add(skip_bytes));
        skip_bytes = bytes.ok_or_else(|| too_large(lineno, &e.name, e.count))?;
        skip_lines = skip_lines
            .checked_add(e.count)
            .ok_or_else(|| too_large(lineno, &e.name, e.count))?;
    }
    let v = &elements[vi];
    if v.has_list {
        return Err(herr(lineno, "vertex element has list properties".into()));
    }
    Ok(Header {
        format,
        skip_bytes,
        skip_lines,
        vertices: v.count,
        props: v.props.clone(),
        body_start: pos,
        end_line: lineno,
        more_elements: vi + 1 < elements.len(),
    })
}

fn slots(file: &Path, h: &Header) -> Result<Slots, PlyError> {
    let herr = |line: usize, why: String| PlyError::Header {
        file: file.to_path_buf(),
        line,
        why,
    };
    let find = |name: &str| h.props.iter().position(|p| p.name == name);
    let mut xyz = [0usize; 3];
    for (slot, want) in xyz.iter_mut().zip(XYZ) {
        *slot = find(want).ok_or_else(|| {
            herr(
                h.end_line,
                format!("vertex has no `{want}` property (need x y z and red green blue)"),
            )
        })?;
    }
    let names = COLOUR_NAMES
        .into_iter()
        .find(|names| names.iter().any(|n| find(n).is_some()))
        .ok_or_else(|| {
            herr(
                h.end_line,
                "vertex has no colour: need properties `red green blue` (or `r g b`)".into(),
            )
        })?;
    let mut rgb = [(0usize, ColourScale::U8); 3];
    for (slot, want) in rgb.iter_mut().zip(names) {
        let i = find(want).ok_or_else(|| {
            herr(
                h.end_line,
                format!(
                    "vertex has no `{want}` property (colours are `{}`)",
                    names.join(" ")
                ),
            )
        })?;
        let p = &h.props[i];
        let scale = ColourScale::of(p.ty).ok_or_else(|| {
            herr(
                p.line,
                format!(
                    "colour property `{want}` is {}: colours are read as uchar (0..255), ushort (0..65535) or float/double (0..1)",
                    p.ty.name()
                ),
            )
        })?;
        *slot = (i, scale);
    }
    Ok(Slots { xyz, rgb, names })
}

fn point_from(
    file: &Path,
    at: &dyn Fn() -> String,
    v: &[f64],
    s: &Slots,
) -> Result<ColoredPoint, PlyError> {
    let xyz = s.xyz.map(|i| v[i] as f32);
    if xyz.iter().any(|c| !c.is_finite()) {
        return Err(PlyError::Body {
            file: file.to_path_buf(),
            at: at(),
            why: format!("coordinate is not finite: {xyz:?}"),
        });
    }
    let mut rgb = [0u8; 3];
    for ((c, (i, scale)), name) in rgb.iter_mut().zip(s.rgb).zip(s.names) {
        *c = scale.to_u8(v[i]).map_err(|why| PlyError::Body {
            file: file.to_path_buf(),
            at: at(),
            why: format!("colour `{name}` = {why}"),
        })?;
    }
    Ok(ColoredPoint { xyz, rgb })
}

/// Reads a coloured point cloud from a PLY file.
pub fn read(path: &Path) -> Result<Vec<ColoredPoint>, PlyError> {
    let data = std::fs::read(path).map_err(|source| PlyError::Io {
        file: path.to_path_buf(),
        source,
    })?;
    parse(path, &data)
}

/// Parses PLY bytes; `file` names them in errors.
pub fn parse(file: &Path, data: &[u8]) -> Result<Vec<ColoredPoint>, PlyError> {
    let h = parse_header(file, data)?;
    let s = slots(file, &h)?;
    let body = &data[h.body_start..];
    let mut vals = vec![0.0f64; h.props.len()];
    let mut out;
    match h.format {
        Format::BinaryLe | Format::BinaryBe => {
            let le = h.format == Format::BinaryLe;
            let stride: usize = h.props.iter().map(|p| p.ty.size()).sum();
            let need = stride
                .checked_mul(h.vertices)
                .and_then(|b| b.checked_add(h.skip_bytes))
                .ok_or_else(|| PlyError::Header {
                    file: file.to_path_buf(),
                    line: h.end_line,
                    why: format!(
                        "{} vertices of {stride} bytes are larger than any file",
                        h.vertices
                    ),
                })?;
            if body.len() < need {
                return Err(PlyError::Body {
                    file: file.to_path_buf(),
                    at: format!("byte {}", h.body_start + body.len()),
                    why: format!(
                        "file ends early: {} vertices of {stride} bytes need {need} bytes after the header, found {}",
                        h.vertices,
                        body.len()
                    ),
                });
            }
            if !h.more_elements && body.len() > need {
                let hint = if body
                    .iter()
                    .all(|b| b.is_ascii_graphic() || b.is_ascii_whitespace())
                {
                    " (the body looks like ASCII text: is the format line right?)"
                } else {
                    ""
                };
                return Err(PlyError::Body {
                    file: file.to_path_buf(),
                    at: format!("byte {}", h.body_start + need),
                    why: format!(
                        "{} bytes after the {} declared vertices{hint}",
                        body.len() - need,
                        h.vertices
                    ),
                });
            }
            // `need <= body.len()`, so this reserves no more than the file holds.
            out = Vec::with_capacity(h.vertices);
            for i in 0..h.vertices {
                let mut off = h.skip_bytes + i * stride;
                let start = off;
                for (slot, p) in vals.iter_mut().zip(&h.props) {
                    *slot = p.ty.read(&body[off..off + p.ty.size()], le);
                    off += p.ty.size();
                }
                let at = || format!("byte {} (vertex {i})", h.body_start + start);
                out.push(point_from(file, &at, &vals, &s)?);
            }
        }
        Format::Ascii => {
            let text = std::str::from_utf8(body).map_err(|e| PlyError::Body {
                file: file.to_path_buf(),
                at: format!("byte {}", h.body_start + e.valid_up_to()),
                why: "ASCII body is not text".into(),
            })?;
            let header_lines = data[..h.body_start].iter().filter(|&&b| b == b'\n').count();
            // Each vertex line holds at least one byte per value and separator.
            out = Vec::with_capacity(h.vertices.min(text.len() / (2 * h.props.len().max(1))));
            let mut lines = text.lines().enumerate().skip(h.skip_lines);
            for i in 0..h.vertices {
                let (ln, line) = lines.next().ok_or_else(|| PlyError::Body {
                    file: file.to_path_buf(),
                    at: format!("line {}", header_lines + h.skip_lines + i + 1),
                    why: format!("file ends after {i} of {} vertices", h.vertices),
                })?;
                let at = || format!("line {}", header_lines + ln + 1);
                let words: Vec<&str> = line.split_whitespace().collect();
                if words.len() != h.props.len() {
                    return Err(PlyError::Body {
                        file: file.to_path_buf(),
                        at: at(),
                        why: format!(
                            "{} values, the header declares {}",
                            words.len(),
                            h.props.len()
                        ),
                    });
                }
                for (slot, (w, p)) in vals.iter_mut().zip(words.iter().zip(&h.props)) {
                    *slot = w.parse::<f64>().map_err(|_| PlyError::Body {
                        file: file.to_path_buf(),
                        at: at(),
                        why: format!("`{w}` is not a number (property `{}`)", p.name),
                    })?;
                }
                out.push(point_from(file, &at, &vals, &s)?);
            }
            if !h.more_elements
                && let Some((ln, _)) = lines.find(|(_, l)| !l.trim().is_empty())
            {
                return Err(PlyError::Body {
                    file: file.to_path_buf(),
                    at: format!("line {}", header_lines + ln + 1),
                    why: format!("data after the {} declared vertices", h.vertices),
                });
            }
        }
    }
    Ok(out)
}

/// Writes a coloured point cloud as PLY (float x y z, uchar red green blue).
pub fn write(path: &Path, points: &[ColoredPoint], ascii: bool) -> Result<(), PlyError> {
    let io = |source| PlyError::Io {
        file: path.to_path_buf(),
        source,
    };
    let mut buf = Vec::with_capacity(256 + points.len() * 16);
    let format = if ascii {
        "ascii"
    } else {
        "binary_little_endian"
    };
    write!(
        buf,
        "ply\nformat {format} 1.0\ncomment pepper-agent\nelement vertex {}\n\
         property float x\nproperty float y\nproperty float z\n\
         property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n",
        points.len()
    )
    .map_err(io)?;
    for p in points {
        if ascii {
            writeln!(
                buf,
                "{} {} {} {} {} {}",
                p.xyz[0], p.xyz[1], p.xyz[2], p.rgb[0], p.rgb[1], p.rgb[2]
            )
            .map_err(io)?;
        } else {
            for c in p.xyz {
                buf.extend_from_slice(&c.to_le_bytes());
            }
            buf.extend_from_slice(&p.rgb);
        }
    }
    crate::safe_write::write_atomic(path, &buf).map_err(|e| match e {
        crate::safe_write::OutputError::Io { source, .. } => io(source),
        other => io(std::io::Error::other(other.to_string())),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pts() -> Vec<ColoredPoint> {
        vec![
            ColoredPoint {
                xyz: [0.1, -0.2, 0.25],
                rgb: [255, 0, 7],
            },
            ColoredPoint {
                xyz: [1.5e-3, 2.0, -3.25],
                rgb: [1, 2, 3],
            },
        ]
    }

    #[test]
    fn round_trips_ascii_and_binary() {
        let dir = tempfile::tempdir().unwrap();
        for ascii in [true, false] {
            let f = dir.path().join(format!("c{ascii}.ply"));
            write(&f, &pts(), ascii).unwrap();
            assert_eq!(read(&f).unwrap(), pts());
        }
    }

    #[test]
    fn reads_double_coordinates_extra_properties_and_faces() {
        let text = "ply\nformat ascii 1.0\ncomment x\nelement vertex 2\nproperty double x\nproperty double y\n\
                    property double z\nproperty float nx\nproperty uchar red\nproperty uchar green\n\
                    property uchar blue\nproperty uchar alpha\nelement face 1\nproperty list uchar int vertex_indices\n\
                    end_header\n0.1 -0.2 0.25 9 255 0 7 255\n0.0015 2 -3.25 9 1 2 3 255\n3 0 1 1\n";
        let got = parse(Path::new("t.ply"), text.as_bytes()).unwrap();
        assert_eq!(got, pts());
    }

    #[test]
    fn errors_name_the_file_and_place() {
        let bad = |body: &str| {
            parse(Path::new("bad.ply"), body.as_bytes())
                .unwrap_err()
                .to_string()
        };
        let head = "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\n\
                    property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n";
        let e = bad(&format!("{head}0 0 0 1 2 3\n"));
        assert!(
            e.contains("bad.ply") && e.contains("line 12") && e.contains("ends after 1 of 2"),
            "{e}"
        );
        let e = bad(&format!("{head}0 0 0 1 2 3\n0 zero 0 1 2 3\n"));
        assert!(e.contains("line 12") && e.contains("`zero`"), "{e}");
        let e = bad(&format!("{head}0 0 0 1 2 3\n0 0 0 1 2 300\n"));
        assert!(e.contains("not a uchar"), "{e}");
        let e = bad("plx\n");
        assert!(e.contains("header line 1"), "{e}");
        let e = bad(&head.replace("property float z\n", ""));
        assert!(e.contains("no `z` property"), "{e}");
        let e = bad(&head.replace("ascii", "binary_middle_endian"));
        assert!(
            e.contains("header line 2") && e.contains("`binary_middle_endian` is not a PLY format"),
            "{e}"
        );
        let bin = head.replace("ascii", "binary_little_endian");
        let e = bad(&format!("{bin}\u{1}\u{2}"));
        assert!(e.contains("file ends early"), "{e}");
        let e = bad("ply\nformat ascii 1.0\n");
        assert!(e.contains("no end_header"), "{e}");
    }

    #[test]
    fn huge_counts_are_errors_not_overflows_or_reservations() {
        let props = "property float x\nproperty float y\nproperty float z\n\
                     property uchar red\nproperty uchar green\nproperty uchar blue\n";
        for (fmt, before) in [
            ("binary_little_endian", ""),
            ("ascii", ""),
            (
                "binary_little_endian",
                "element junk 17216961135462248175\nproperty double a\n",
            ),
            (
                "binary_little_endian",
                "element junk 9223372036854775807\nproperty int a\n\
              element junk2 9223372036854775807\nproperty int a\n",
            ),
        ] {
            for count in ["17216961135462248175", "1229782938247303441", "3"] {
                let text = format!(
                    "ply\nformat {fmt} 1.0\n{before}element vertex {count}\n{props}end_header\n\
                     0 0 0 1 2 3\n"
                );
                let e = parse(Path::new("huge.ply"), text.as_bytes())
                    .unwrap_err()
                    .to_string();
                assert!(
                    e.contains("huge.ply")
                        && (e.contains("larger than any file")
                            || e.contains("ends early")
                            || e.contains("ends after")),
                    "{fmt} {before} {count}: {e}"
                );
            }
        }
    }

    #[test]
    fn undeclared_trailing_data_and_a_binary_header_over_text_are_refused() {
        let head = "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n\
                    property float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\n\
                    end_header\n";
        let e = parse(
            Path::new("t.ply"),
            format!("{head}0 0 0 1 2 3\n4 4 4 1 2 3\n").as_bytes(),
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("line 12") && e.contains("after the 1 declared"),
            "{e}"
        );
        // Blank trailing lines are fine.
        assert_eq!(
            parse(
                Path::new("t.ply"),
                format!("{head}0 0 0 1 2 3\n\n").as_bytes()
            )
            .unwrap()
            .len(),
            1
        );
        // 15 bytes per vertex; the text body is 20 bytes.
        let bin = head.replace("ascii", "binary_little_endian");
        let e = parse(
            Path::new("t.ply"),
            format!("{bin}0.1 0.2 0.3 255 0 0\n").as_bytes(),
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("5 bytes after") && e.contains("looks like ASCII"),
            "{e}"
        );
    }

    /// A PLY file as a writer lays it out: `format` (`ascii`,
    /// `binary_little_endian`, `binary_big_endian`), header lines `extra`
    /// before `end_header`, the vertex properties `(type, name)` and the
    /// vertices' values, each encoded in its property's type.
    fn ply_file(
        format: &str,
        comment: &str,
        props: &[(&str, &str)],
        rows: &[Vec<f64>],
        after: &str,
    ) -> Vec<u8> {
        let mut out = format!(
            "ply\nformat {format} 1.0\ncomment {comment}\nelement vertex {}\n",
            rows.len()
        );
        for (ty, name) in props {
            out.push_str(&format!("property {ty} {name}\n"));
        }
        out.push_str(after);
        out.push_str("end_header\n");
        let mut bytes = out.into_bytes();
        for row in rows {
            if format == "ascii" {
                let words: Vec<String> = row.iter().map(|v| format!("{v}")).collect();
                bytes.extend(format!("{}\n", words.join(" ")).bytes());
                continue;
            }
            for ((ty, _), &v) in props.iter().zip(row) {
                let mut b: Vec<u8> = match *ty {
                    "uchar" | "uint8" => vec![v as u8],
                    "char" => vec![v as i8 as u8],
                    "ushort" | "uint16" => (v as u16).to_le_bytes().to_vec(),
                    "short" => (v as i16).to_le_bytes().to_vec(),
                    "int" => (v as i32).to_le_bytes().to_vec(),
                    "uint" => (v as u32).to_le_bytes().to_vec(),
                    "float" | "float32" => (v as f32).to_le_bytes().to_vec(),
                    "double" | "float64" => v.to_le_bytes().to_vec(),
                    other => panic!("type {other}"),
                };
                if format == "binary_big_endian" {
                    b.reverse();
                }
                bytes.extend(b);
            }
        }
        bytes
    }

    fn points(xyz_rgb: &[([f32; 3], [u8; 3])]) -> Vec<ColoredPoint> {
        xyz_rgb
            .iter()
            .map(|&(xyz, rgb)| ColoredPoint { xyz, rgb })
            .collect()
    }

    const FORMATS: [&str; 3] = ["ascii", "binary_little_endian", "binary_big_endian"];

    /// Open3D's `write_point_cloud` (double coordinates and normals, uchar
    /// colours) and a big-endian writer's float cloud, in every format.
    #[test]
    fn reads_double_and_float_clouds_in_every_format() {
        let rows = vec![
            vec![0.125, -0.5, 0.75, 0.0, 0.0, 1.0, 255.0, 0.0, 7.0],
            vec![1.5, 2.0, -3.25, 1.0, 0.0, 0.0, 1.0, 2.0, 3.0],
        ];
        let want = points(&[
            ([0.125, -0.5, 0.75], [255, 0, 7]),
            ([1.5, 2.0, -3.25], [1, 2, 3]),
        ]);
        for xyz in ["double", "float"] {
            let props = [
                (xyz, "x"),
                (xyz, "y"),
                (xyz, "z"),
                (xyz, "nx"),
                (xyz, "ny"),
                (xyz, "nz"),
                ("uchar", "red"),
                ("uchar", "green"),
                ("uchar", "blue"),
            ];
            for f in FORMATS {
                let b = ply_file(f, "Created by Open3D", &props, &rows, "");
                assert_eq!(parse(Path::new("o3d.ply"), &b).unwrap(), want, "{xyz} {f}");
            }
        }
        // A big-endian file's bytes are not its little-endian reading.
        let props = [
            ("float", "x"),
            ("float", "y"),
            ("float", "z"),
            ("uchar", "red"),
            ("uchar", "green"),
            ("uchar", "blue"),
        ];
        let rows = vec![vec![0.25, 0.5, 1.0, 9.0, 8.0, 7.0]];
        let be = ply_file("binary_big_endian", "be", &props, &rows, "");
        let tail = be.len() - 15;
        assert_eq!(&be[tail..tail + 4], &0.25f32.to_be_bytes());
        assert_eq!(
            parse(Path::new("be.ply"), &be).unwrap(),
            points(&[([0.25, 0.5, 1.0], [9, 8, 7])])
        );
    }

    /// Float colours in 0..1 (CloudCompare, numpy / plyfile, Open3D arrays
    /// written as they are): `round(clamp(v, 0, 1) * 255)`.
    #[test]
    fn float_colours_are_scaled_from_0_to_1() {
        // (value, 8-bit colour) by hand: 0.5 * 255 = 127.5 -> 128 (half away
        // from zero), 0.2 * 255 = 51, 1/255 -> 1, 0.0019 * 255 = 0.48 -> 0,
        // just outside 0..1 clamps.
        let cases: [(f64, u8); 9] = [
            (0.0, 0),
            (1.0, 255),
            (0.5, 128),
            (0.2, 51),
            (1.0 / 255.0, 1),
            (0.0019, 0),
            (1.0005, 255),
            (-0.0005, 0),
            (-0.0, 0),
        ];
        for ty in ["float", "double"] {
            let props = [
                ("float", "x"),
                ("float", "y"),
                ("float", "z"),
                (ty, "red"),
                (ty, "green"),
                (ty, "blue"),
            ];
            let rows: Vec<Vec<f64>> = cases
                .iter()
                .map(|&(v, _)| vec![0.0, 0.0, 1.0, v, 1.0 - v.clamp(0.0, 1.0), 0.2])
                .collect();
            let want: Vec<ColoredPoint> = cases
                .iter()
                .map(|&(v, c)| ColoredPoint {
                    xyz: [0.0, 0.0, 1.0],
                    rgb: [
                        c,
                        (((1.0 - v.clamp(0.0, 1.0)) as f32 as f64) * 255.0).round() as u8,
                        51,
                    ],
                })
                .collect();
            for f in FORMATS {
                let b = ply_file(f, "Created by CloudCompare", &props, &rows, "");
                let got = parse(Path::new("cc.ply"), &b).unwrap();
                assert_eq!(got, want, "{ty} {f}");
            }
            // A float colour of 0..255 is refused, not saturated.
            let bad = ply_file(
                "ascii",
                "numpy",
                &props,
                &[vec![0.0, 0.0, 1.0, 0.5, 200.0, 0.1]],
                "",
            );
            let e = parse(Path::new("np.ply"), &bad).unwrap_err().to_string();
            assert!(
                e.contains("np.ply: line 12: colour `green` = 200 is not a float colour in 0..1"),
                "{e}"
            );
            let nan = ply_file(
                "binary_little_endian",
                "numpy",
                &props,
                &[vec![0.0, 0.0, 1.0, f64::NAN, 0.0, 0.0]],
                "",
            );
            let e = parse(Path::new("np.ply"), &nan).unwrap_err().to_string();
            assert!(e.contains("colour `red` = NaN"), "{e}");
        }
    }

    /// 16-bit colours: `round(v / 257)`, so `257 c` reads back as `c`.
    #[test]
    fn ushort_colours_are_scaled_by_257() {
        for c in 0..=255u8 {
            assert_eq!(ColourScale::U16.to_u8(f64::from(c) * 257.0), Ok(c));
        }
        // Between: 128 / 257 = 0.498 -> 0, 129 -> 0.502 -> 1, 32767 -> 127.498
        // -> 127, 32768 -> 127.502 -> 128, 65535 -> 255.
        let cases = [
            (128.0, 0u8),
            (129.0, 1),
            (32767.0, 127),
            (32768.0, 128),
            (65535.0, 255),
        ];
        for ty in ["ushort", "uint16"] {
            let props = [
                ("float", "x"),
                ("float", "y"),
                ("float", "z"),
                (ty, "red"),
                (ty, "green"),
                (ty, "blue"),
            ];
            let rows: Vec<Vec<f64>> = cases
                .iter()
                .map(|&(v, _)| vec![1.0, 2.0, 3.0, v, 0.0, 65535.0])
                .collect();
            let want: Vec<ColoredPoint> = cases
                .iter()
                .map(|&(_, c)| ColoredPoint {
                    xyz: [1.0, 2.0, 3.0],
                    rgb: [c, 0, 255],
                })
                .collect();
            for f in FORMATS {
                let b = ply_file(f, "16-bit colour", &props, &rows, "");
                assert_eq!(parse(Path::new("u16.ply"), &b).unwrap(), want, "{ty} {f}");
            }
        }
        let props = [
            ("float", "x"),
            ("float", "y"),
            ("float", "z"),
            ("ushort", "red"),
            ("ushort", "green"),
            ("ushort", "blue"),
        ];
        let bad = ply_file(
            "ascii",
            "",
            &props,
            &[vec![0.0, 0.0, 0.0, 65536.0, 0.0, 0.0]],
            "",
        );
        let e = parse(Path::new("u16.ply"), &bad).unwrap_err().to_string();
        assert!(e.contains("colour `red` = 65536 is not a ushort"), "{e}");
    }

    /// `r g b` colour names (some PCL and photogrammetry exports), with PCL's
    /// `camera` element after the vertices.
    #[test]
    fn r_g_b_colour_names_are_read() {
        let camera = "element camera 1\nproperty float view_px\nproperty float view_py\n\
                      property float view_pz\nproperty int viewport_width\n";
        let props = [
            ("float", "x"),
            ("float", "y"),
            ("float", "z"),
            ("uchar", "r"),
            ("uchar", "g"),
            ("uchar", "b"),
            ("uchar", "a"),
        ];
        let rows = vec![
            vec![0.5, 0.25, 1.0, 10.0, 20.0, 30.0, 255.0],
            vec![-1.0, 0.0, 2.0, 0.0, 0.0, 0.0, 255.0],
        ];
        let want = points(&[
            ([0.5, 0.25, 1.0], [10, 20, 30]),
            ([-1.0, 0.0, 2.0], [0, 0, 0]),
        ]);
        for f in FORMATS {
            let mut b = ply_file(f, "PCL generated", &props, &rows, camera);
            // The camera element's values, as PCL appends them.
            if f == "ascii" {
                b.extend(b"0 0 0 640\n");
            } else {
                b.extend([0u8; 16]);
            }
            assert_eq!(parse(Path::new("pcl.ply"), &b).unwrap(), want, "{f}");
        }
        // `red green blue` win over `r g b` when a file has both.
        let both = [
            ("float", "x"),
            ("float", "y"),
            ("float", "z"),
            ("uchar", "r"),
            ("uchar", "g"),
            ("uchar", "b"),
            ("uchar", "red"),
            ("uchar", "green"),
            ("uchar", "blue"),
        ];
        let b = ply_file(
            "ascii",
            "",
            &both,
            &[vec![0.0, 0.0, 1.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0]],
            "",
        );
        assert_eq!(
            parse(Path::new("both.ply"), &b).unwrap(),
            points(&[([0.0, 0.0, 1.0], [4, 5, 6])])
        );
    }

    #[test]
    fn other_colour_shapes_are_refused_naming_the_header_line() {
        let with = |colour: &[(&str, &str)]| {
            let mut props = vec![("float", "x"), ("float", "y"), ("float", "z")];
            props.extend_from_slice(colour);
            let b = ply_file("binary_little_endian", "", &props, &[], "");
            parse(Path::new("c.ply"), &b).unwrap_err().to_string()
        };
        // Lines: 1 ply, 2 format, 3 comment, 4 element, 5.. properties.
        let e = with(&[("int", "red"), ("int", "green"), ("int", "blue")]);
        assert_eq!(
            e,
            "c.ply: header line 8: colour property `red` is int: colours are read as uchar (0..255), ushort (0..65535) or float/double (0..1)"
        );
        let e = with(&[("uchar", "red"), ("char", "green"), ("uchar", "blue")]);
        assert!(
            e.contains("header line 9: colour property `green` is char"),
            "{e}"
        );
        let e = with(&[("uchar", "r"), ("uchar", "g")]);
        assert!(
            e.contains("header line 10") && e.contains("no `b` property (colours are `r g b`)"),
            "{e}"
        );
        let e = with(&[("float", "intensity")]);
        assert!(e.contains("vertex has no colour"), "{e}");
    }
}
