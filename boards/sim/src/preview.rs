//! Pictures for people: depth as false colour, masks and truth labels as
//! overlays, and contact sheets of the dataset's peppers (one scene, or the
//! lab and the greenhouse side by side).

use pepper_core::Variety;
use pepper_formats::dataset::{DatasetError, DatasetSource, ShotLabel, Split, View, label};

use crate::colour::hsv_to_linear;
use crate::dataset::SimDataset;

/// An 8-bit RGB picture.
pub struct Picture {
    /// Width.
    pub width: usize,
    /// Height.
    pub height: usize,
    /// RGB bytes.
    pub rgb: Vec<u8>,
}

impl Picture {
    fn new(width: usize, height: usize) -> Self {
        Self {
            width,
            height,
            rgb: vec![24; width * height * 3],
        }
    }

    fn blit_half(&mut self, src: &[u8], sw: usize, sh: usize, ox: usize, oy: usize) {
        for y in 0..sh / 2 {
            for x in 0..sw / 2 {
                for c in 0..3 {
                    let s: u32 = [(0, 0), (1, 0), (0, 1), (1, 1)]
                        .iter()
                        .map(|(dx, dy)| src[((2 * y + dy) * sw + 2 * x + dx) * 3 + c] as u32)
                        .sum();
                    let (tx, ty) = (ox + x, oy + y);
                    if tx < self.width && ty < self.height {
                        self.rgb[(ty * self.width + tx) * 3 + c] = (s / 4) as u8;
                    }
                }
            }
        }
    }
}

/// Depth as false colour: 0.1 m blue to 0.5 m red, no data black, beyond
/// 0.5 m dark grey.
pub fn depth_false_colour(view: &View) -> Vec<u8> {
    let scale = view.camera.depth_scale;
    let mut out = Vec::with_capacity(view.depth.len() * 3);
    for &d in &view.depth {
        let z = d as f32 * scale;
        let c = if d == 0 {
            [0, 0, 0]
        } else if z > 0.5 {
            [60, 60, 60]
        } else {
            let t = ((z - 0.1) / 0.4).clamp(0.0, 1.0) as f64;
            let l = hsv_to_linear(240.0 * (1.0 - t), 1.0, 1.0);
            [l.x, l.y, l.z].map(|v| (crate::colour::linear_to_srgb(v) * 255.0) as u8)
        };
        out.extend_from_slice(&c);
    }
    out
}

/// The colour image darkened outside the ground-truth mask.
pub fn mask_overlay(view: &View) -> Vec<u8> {
    let mut out = view.rgb.clone();
    if let Some(mask) = &view.truth_mask {
        for (i, &m) in mask.iter().enumerate() {
            if m == 0 {
                for c in 0..3 {
                    out[i * 3 + c] /= 4;
                }
            }
        }
    }
    out
}

/// The truth labels as colours over the darkened image: the target red,
/// neighbours orange to yellow, the calyces and peduncles magenta, leaves
/// green, stems cyan, the row's other fruit violet; the target's unoccluded
/// silhouette outlined in white.
/// The mask overlay when the view has no labels.
pub fn labels_overlay(view: &View) -> Vec<u8> {
    let Some(labels) = view.truth.as_ref().and_then(|t| t.labels.as_ref()) else {
        return mask_overlay(view);
    };
    let w = view.width as usize;
    let mut out = Vec::with_capacity(labels.len() * 3);
    for (i, &l) in labels.iter().enumerate() {
        let code = l & !label::SILHOUETTE;
        let tint: [u8; 3] = match code {
            label::TARGET => [255, 40, 40],
            2..=5 => [255, 120 + 40 * (code - 2), 0],
            label::TARGET_CALYX | label::NEIGHBOUR_CALYX => [230, 0, 230],
            label::LEAF => [0, 200, 0],
            label::STEM => [0, 200, 220],
            label::OTHER_FRUIT => [120, 60, 255],
            _ => [0, 0, 0],
        };
        let inside = |j: usize| labels[j] & label::SILHOUETTE != 0;
        let (x, y) = (i % w, i / w);
        let edge = inside(i)
            && (x == 0
                || y == 0
                || x + 1 == w
                || i + w >= labels.len()
                || !inside(i - 1)
                || !inside(i + 1)
                || !inside(i - w)
                || !inside(i + w));
        for (c, &t) in tint.iter().enumerate() {
            let px = view.rgb[i * 3 + c] as u32;
            out.push(if edge {
                255
            } else if code == label::OTHER {
                (px / 3) as u8
            } else {
                ((px + 2 * t as u32) / 3) as u8
            });
        }
    }
    out
}

/// The first shot of each (variety, class) outside the repeatability set.
fn one_per_class(ds: &SimDataset) -> Vec<ShotLabel> {
    let mut rows = Vec::new();
    for v in Variety::ALL {
        for class in 2..=4 {
            if let Some(l) = ds
                .labels()
                .iter()
                .find(|l| l.variety == v && l.class == class && l.split != Split::Repeatability)
            {
                rows.push(*l);
            }
        }
    }
    rows
}

/// A contact sheet: one row per (variety, class) with the first such pepper,
/// columns = viewpoints 0..=5 colour, viewpoint 0 depth, viewpoint 0 mask
/// (greenhouse: labels) (all at half resolution).
pub fn contact_sheet(ds: &SimDataset) -> Result<Picture, DatasetError> {
    let rows = one_per_class(ds);
    let (tw, th) = (320usize, 240usize);
    let mut sheet = Picture::new(tw * 8, th * rows.len().max(1));
    for (r, label) in rows.iter().enumerate() {
        let views = ds.load_shot(label)?;
        let (w, h) = (views[0].width as usize, views[0].height as usize);
        for (c, view) in views.iter().enumerate() {
            sheet.blit_half(&view.rgb, w, h, c * tw, r * th);
        }
        sheet.blit_half(&depth_false_colour(&views[0]), w, h, 6 * tw, r * th);
        sheet.blit_half(&labels_overlay(&views[0]), w, h, 7 * tw, r * th);
    }
    Ok(sheet)
}

/// The lab and the greenhouse side by side: one row per (variety, class)
/// with the same target pepper in both (the scenes share the plan and the
/// peppers); columns = lab viewpoints 0 and 3, a gap, greenhouse viewpoints
/// 0..=5, greenhouse viewpoint 0 depth and labels (half resolution).
pub fn side_by_side(lab: &SimDataset, greenhouse: &SimDataset) -> Result<Picture, DatasetError> {
    let rows = one_per_class(greenhouse);
    let (tw, th, gap) = (320usize, 240usize, 16usize);
    let mut sheet = Picture::new(tw * 10 + gap, th * rows.len().max(1));
    for (r, label) in rows.iter().enumerate() {
        for (c, vp) in [0u8, 3].into_iter().enumerate() {
            let v = lab.load_view(label, vp)?;
            sheet.blit_half(&v.rgb, v.width as usize, v.height as usize, c * tw, r * th);
        }
        let views = greenhouse.load_shot(label)?;
        let (w, h) = (views[0].width as usize, views[0].height as usize);
        let x0 = 2 * tw + gap;
        for (c, view) in views.iter().enumerate() {
            sheet.blit_half(&view.rgb, w, h, x0 + c * tw, r * th);
        }
        sheet.blit_half(&depth_false_colour(&views[0]), w, h, x0 + 6 * tw, r * th);
        sheet.blit_half(&labels_overlay(&views[0]), w, h, x0 + 7 * tw, r * th);
    }
    Ok(sheet)
}
