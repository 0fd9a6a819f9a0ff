//! PLY point clouds with colour: `x y z` (metres) and `red green blue` (u8), in
//! ASCII or binary little-endian, as Open3D, PCL and CloudCompare write them.
//!
//! The reader takes the `vertex` element (other elements after it, such as
//! faces, are ignored; elements before it are skipped if they have no list
//! properties) with any scalar property types for x, y, z and `uchar` colours;
//! other vertex properties (normals, alpha, ...) are read and dropped. Errors
//! name the file and the header line, data line or byte offset at fault.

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

    fn size(self) -> usize {
        match self {
            Scalar::I8 | Scalar::U8 => 1,
            Scalar::I16 | Scalar::U16 => 2,
            Scalar::I32 | Scalar::U32 | Scalar::F32 => 4,
            Scalar::F64 => 8,
        }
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
}

struct Header {
    format: Format,
    /// Bytes of fixed-size elements to skip before the vertices.
    skip_bytes: usize,
    /// ASCII lines to skip before the vertices.
    skip_lines: usize,
    vertices: usize,
    props: Vec<(String, Scalar)>,
    body_start: usize,
    /// Line number of `end_header`.
    end_line: usize,
    /// Whether elements (faces, ...) follow the vertices.
    more_elements: bool,
}

/// One `element` of the header.
struct Element {
    name: String,
    count: usize,
    props: Vec<(String, Scalar)>,
    has_list: bool,
}

/// The slots of x, y, z, red, green, blue in a vertex's property list.
struct Slots([usize; 6]);

const WANTED: [&str; 6] = ["x", "y", "z", "red", "green", "blue"];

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
                    other => {
                        return Err(herr(
                            lineno,
                            format!(
                                "format `{other}` is not supported (ascii or binary_little_endian)"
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
                e.props.push((name.to_string(), s));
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
            .checked_mul(e.props.iter().map(|p| p.1.size()).sum::<usize>())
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
    let mut s = [0usize; 6];
    for (k, want) in WANTED.iter().enumerate() {
        let i = h
            .props
            .iter()
            .position(|p| p.0 == *want)
            .ok_or_else(|| PlyError::Header {
                file: file.to_path_buf(),
                line: h.end_line,
                why: format!("vertex has no `{want}` property (need x y z red green blue)"),
            })?;
        if k >= 3 && h.props[i].1 != Scalar::U8 {
            return Err(PlyError::Header {
                file: file.to_path_buf(),
                line: h.end_line,
                why: format!("colour property `{want}` must be uchar"),
            });
        }
        s[k] = i;
    }
    Ok(Slots(s))
}

fn point_from(
    file: &Path,
    at: &dyn Fn() -> String,
    v: &[f64],
    s: &Slots,
) -> Result<ColoredPoint, PlyError> {
    let xyz = [v[s.0[0]] as f32, v[s.0[1]] as f32, v[s.0[2]] as f32];
    if xyz.iter().any(|c| !c.is_finite()) {
        return Err(PlyError::Body {
            file: file.to_path_buf(),
            at: at(),
            why: format!("coordinate is not finite: {xyz:?}"),
        });
    }
    let mut rgb = [0u8; 3];
    for (k, c) in rgb.iter_mut().enumerate() {
        let x = v[s.0[3 + k]];
        if !(0.0..=255.0).contains(&x) || x.fract() != 0.0 {
            return Err(PlyError::Body {
                file: file.to_path_buf(),
                at: at(),
                why: format!("colour `{}` = {x} is not a uchar", WANTED[3 + k]),
            });
        }
        *c = x as u8;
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
        Format::BinaryLe => {
            let stride: usize = h.props.iter().map(|p| p.1.size()).sum();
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
                    *slot = p.1.read_le(&body[off..off + p.1.size()]);
                    off += p.1.size();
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
                        why: format!("`{w}` is not a number (property `{}`)", p.0),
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
        let e = bad(&head.replace("ascii", "binary_big_endian"));
        assert!(e.contains("binary_big_endian"), "{e}");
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
}
