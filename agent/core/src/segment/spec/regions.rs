//! Connected components, the centre-weighted choice among them, regrowth into
//! the cut band and hole filling (steps 4, 6 and 7 of the
//! [module docs](crate::segment)), by plain breadth-first floods.

use alloc::collections::VecDeque;
use alloc::vec;
use alloc::vec::Vec;

use super::{Image, Px};

/// Which neighbours touch.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Connectivity {
    /// Left, right, up, down.
    Four,
    /// Those and the four diagonal neighbours.
    Eight,
}

impl Connectivity {
    fn offsets(self) -> &'static [(isize, isize)] {
        const FOUR: [(isize, isize); 4] = [(-1, 0), (1, 0), (0, -1), (0, 1)];
        const EIGHT: [(isize, isize); 8] = [
            (-1, 0),
            (1, 0),
            (0, -1),
            (0, 1),
            (-1, -1),
            (1, -1),
            (-1, 1),
            (1, 1),
        ];
        match self {
            Self::Four => &FOUR,
            Self::Eight => &EIGHT,
        }
    }
}

/// The connected components of the pixels `(x, y)` of a `w x h` grid with
/// `member(x, y)`, in the raster order of their first pixels; each is the
/// list of its pixels.
pub(super) fn components(
    w: usize,
    h: usize,
    member: impl Fn(usize, usize) -> bool,
    connectivity: Connectivity,
) -> Vec<Vec<(usize, usize)>> {
    let mut seen = Image::from_fn(w, h, |_, _| false);
    let mut parts = Vec::new();
    for (x, y) in seen.coords() {
        if seen.get(x, y) || !member(x, y) {
            continue;
        }
        let mut part = vec![(x, y)];
        seen.set(x, y, true);
        let mut queue = VecDeque::from([(x, y)]);
        while let Some((x, y)) = queue.pop_front() {
            for &(dx, dy) in connectivity.offsets() {
                let (nx, ny) = (x as isize + dx, y as isize + dy);
                if seen.at(nx, ny) == Some(false) && member(nx as usize, ny as usize) {
                    let n = (nx as usize, ny as usize);
                    seen.set(n.0, n.1, true);
                    part.push(n);
                    queue.push_back(n);
                }
            }
        }
        parts.push(part);
    }
    parts
}

/// A component's area and the sums of its columns and rows.
pub(super) fn area_and_sums(pixels: &[(usize, usize)]) -> (u32, u64, u64) {
    let su = pixels.iter().map(|&(x, _)| x as u64).sum();
    let sv = pixels.iter().map(|&(_, y)| y as u64).sum();
    (pixels.len() as u32, su, sv)
}

/// Where the centre weighting aims, in the units of the grid scored.
#[derive(Debug, Clone, Copy)]
pub(super) struct Aim {
    /// The aim point `(u, v)`.
    pub at: (f32, f32),
    /// `1 / sigma^2`.
    pub inv_sigma2: f32,
}

/// The centre-weighted score of a component of `area` pixels with column and
/// row sums `sum_u`, `sum_v`: `A / (1 + d^2 / sigma^2)`, `d` the distance from
/// its centroid to the aim point, in `f32` as the rule is stated (the
/// centroid from the integer sums, `1 / sigma^2` precomputed).
fn score(area: u32, sum_u: u64, sum_v: u64, aim: &Aim) -> f32 {
    let a = area as f32;
    let du = sum_u as f32 / a - aim.at.0;
    let dv = sum_v as f32 / a - aim.at.1;
    a / (1.0 + (du * du + dv * dv) * aim.inv_sigma2)
}

/// The index of the component to keep among `(area, sum_u, sum_v)`: the
/// highest score among those with at least `min_area` pixels (and at least
/// one); of equal scores the first. `None` when none is large enough.
pub(super) fn best(
    parts: impl Iterator<Item = (u32, u64, u64)>,
    min_area: u32,
    aim: &Aim,
) -> Option<usize> {
    let mut best: Option<(usize, f32)> = None;
    for (k, (area, su, sv)) in parts.enumerate() {
        if area == 0 || area < min_area {
            continue;
        }
        let s = score(area, su, sv, aim);
        if best.is_none_or(|(_, b)| s > b) {
            best = Some((k, s));
        }
    }
    best.map(|(k, _)| k)
}

/// Step 6, regrowth: `steps` times, every cut-band pixel 4-adjacent to a
/// pepper pixel joins the pepper (all of a layer at once). Pixels on an edge
/// are never crossed.
pub(super) fn regrow(px: &mut Image<Px>, steps: u8) {
    for _ in 0..steps {
        let layer: Vec<(usize, usize)> = px
            .coords()
            .filter(|&(x, y)| {
                px.get(x, y) == Px::CutBand
                    && Connectivity::Four.offsets().iter().any(|&(dx, dy)| {
                        px.at(x as isize + dx, y as isize + dy) == Some(Px::Pepper)
                    })
            })
            .collect();
        for (x, y) in layer {
            px.set(x, y, Px::Pepper);
        }
    }
}

/// Step 7: a hole is an 8-connected region of pixels outside the pepper that
/// does not reach the image border. It is filled when it has at most
/// `max_hole` pixels and holds no pixel of another component (neither
/// [`Px::Elsewhere`] nor an unregrown [`Px::CutBand`]: a leaf tip in front).
/// Returns the pixels filled.
pub(super) fn fill_holes(px: &mut Image<Px>, max_hole: u32) -> u32 {
    let (w, h) = (px.w, px.h);
    let holes = components(w, h, |x, y| px.get(x, y) != Px::Pepper, Connectivity::Eight);
    let mut filled = 0;
    for hole in holes {
        let reaches_border = hole
            .iter()
            .any(|&(x, y)| x == 0 || y == 0 || x == w - 1 || y == h - 1);
        let foreign = hole
            .iter()
            .any(|&(x, y)| matches!(px.get(x, y), Px::Elsewhere | Px::CutBand));
        if !reaches_border && !foreign && hole.len() as u32 <= max_hole {
            for &(x, y) in &hole {
                px.set(x, y, Px::Pepper);
            }
            filled += hole.len() as u32;
        }
    }
    filled
}
