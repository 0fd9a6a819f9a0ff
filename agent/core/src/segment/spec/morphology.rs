//! The opening of the chosen component and the closing of the final pepper
//! (steps 5 and 6 of the [module docs](crate::segment), the rules of
//! [`crate::segment::opening`]'s docs), as plain erosions and dilations by
//! their structuring elements.

use alloc::vec::Vec;

use super::regions::{Aim, Connectivity, best, components};
use super::{Image, Px, contains, grow};

/// The chamfer 3-4 distance of the offset `(dx, dy)` (Borgefors): the
/// shortest path on the 8-connected grid with steps of 3 along a row or
/// column and 4 along a diagonal, `4 min(|dx|, |dy|) + 3 (max - min)`.
fn chamfer(dx: isize, dy: isize) -> usize {
    let (a, b) = (dx.unsigned_abs(), dy.unsigned_abs());
    4 * a.min(b) + 3 * (a.max(b) - a.min(b))
}

/// The structuring element of radius `radius`: every offset within chamfer
/// distance `radius` of the origin.
fn ball(radius: usize) -> Vec<(isize, isize)> {
    let reach = (radius / 3) as isize;
    let mut b = Vec::new();
    for dy in -reach..=reach {
        for dx in -reach..=reach {
            if chamfer(dx, dy) <= radius {
                b.push((dx, dy));
            }
        }
    }
    b
}

/// Dilation of `set` by the ball of `radius`: the cells within that chamfer
/// distance of a cell of `set` (nothing lies beyond the grid).
fn dilate(set: &Image<bool>, radius: usize) -> Image<bool> {
    let b = ball(radius);
    Image::from_fn(set.w, set.h, |x, y| {
        b.iter()
            .any(|&(dx, dy)| set.at(x as isize + dx, y as isize + dy) == Some(true))
    })
}

/// Step 5, the opening (when `open_radius_px` `R > 0`; `C` is
/// `close_radius_px`). It works on a grid of 2x2-pixel cells over the
/// pepper's bounding box grown by `2 (ceil(R/2) + 2 ceil(C/2)) + 2` pixels
/// (clipped to the image; cells at its right and bottom edge may hold fewer
/// pixels), radii halved, rounding up, in chamfer units `c = 3 ceil(C/2)`,
/// `r = 3 ceil(R/2)`:
///
/// * the *surface* `S`: cells at least half of whose pixels have a valid
///   depth and are neither cut band nor on an edge (any colour);
/// * the *core*: `S` dilated by `c`, then eroded by `r + c` (the closing's
///   erosion and the opening's in one): the cells all of whose cells within
///   chamfer distance `r + c` are in the dilated set; beyond a side of the
///   grid lies outside, unless that side is the image border (which does not
///   erode the pepper). This takes a little more than eroding by `c` and then
///   by `r` (see the test below), and is what the segmentation does;
/// * of the core's 4-connected blobs, the one the centre-weighted rule
///   prefers, each scored by its cells holding a pepper pixel (on the grid:
///   the aim point and sigma halved); none eligible: the pepper is kept as it
///   is;
/// * that blob dilated by `r + c + 3`: pepper pixels in cells outside it
///   leave the pepper (they become [`Px::Elsewhere`]).
pub(super) fn open(
    px: &mut Image<Px>,
    depth: &Image<u16>,
    valid: &impl Fn(u16) -> bool,
    radius: u8,
    close: u8,
    aim: &Aim,
) {
    let (w, h) = (px.w, px.h);
    let Some(kept) = px.bounding_box(|p| p == Px::Pepper) else {
        return;
    };
    let (r2, c2) = (
        usize::from(radius).div_ceil(2),
        usize::from(close).div_ceil(2),
    );
    let b = grow(kept, 2 * (r2 + 2 * c2) + 2, w, h);
    let (x0, y0) = (b.u_min as usize, b.v_min as usize);
    let (gw, gh) = (
        (b.width() as usize).div_ceil(2),
        (b.height() as usize).div_ceil(2),
    );
    let pixels = |gx: usize, gy: usize| {
        let corners = [(0, 0), (1, 0), (0, 1), (1, 1)];
        corners
            .into_iter()
            .map(move |(i, j)| (x0 + 2 * gx + i, y0 + 2 * gy + j))
            .filter(move |&(x, y)| contains(&b, x, y))
    };
    let surface = |(x, y): (usize, usize)| {
        valid(depth.get(x, y)) && !matches!(px.get(x, y), Px::CutBand | Px::OnEdge)
    };
    let s = Image::from_fn(gw, gh, |gx, gy| {
        2 * pixels(gx, gy).filter(|&p| surface(p)).count() >= pixels(gx, gy).count()
    });
    let (r, c) = (3 * r2, 3 * c2);
    let closed = dilate(&s, c);
    let erosion = ball(r + c);
    let inside = |gx: isize, gy: isize| match closed.at(gx, gy) {
        Some(v) => v,
        None => {
            let beyond_outside = (gx < 0 && b.u_min > 0)
                || (gy < 0 && b.v_min > 0)
                || (gx >= gw as isize && (b.u_max as usize) < w - 1)
                || (gy >= gh as isize && (b.v_max as usize) < h - 1);
            !beyond_outside
        }
    };
    let core = Image::from_fn(gw, gh, |gx, gy| {
        erosion
            .iter()
            .all(|&(dx, dy)| inside(gx as isize + dx, gy as isize + dy))
    });
    let blobs = components(gw, gh, |gx, gy| core.get(gx, gy), Connectivity::Four);
    let holds_pepper =
        |gx: usize, gy: usize| pixels(gx, gy).any(|(x, y)| px.get(x, y) == Px::Pepper);
    let scored = blobs.iter().map(|blob| {
        let counted: Vec<&(usize, usize)> = blob
            .iter()
            .filter(|&&(gx, gy)| holds_pepper(gx, gy))
            .collect();
        let su = counted.iter().map(|&&(gx, _)| gx as u64).sum();
        let sv = counted.iter().map(|&&(_, gy)| gy as u64).sum();
        (counted.len() as u32, su, sv)
    });
    let grid_aim = Aim {
        at: ((aim.at.0 - x0 as f32) / 2.0, (aim.at.1 - y0 as f32) / 2.0),
        inv_sigma2: aim.inv_sigma2 * 4.0,
    };
    let Some(k) = best(scored, 1, &grid_aim) else {
        return;
    };
    let mut chosen = Image::from_fn(gw, gh, |_, _| false);
    for &(gx, gy) in &blobs[k] {
        chosen.set(gx, gy, true);
    }
    let near = dilate(&chosen, r + c + 3);
    for (x, y) in px.coords() {
        if px.get(x, y) == Px::Pepper && !near.get((x - x0) / 2, (y - y0) / 2) {
            px.set(x, y, Px::Elsewhere);
        }
    }
}

/// Step 6's closing (when `close_radius_px` `C > 0`): the pepper dilated and
/// then eroded by the `(2C + 1)`-pixel square, pixels off the image counting
/// as outside the dilated set. The pixels of the closing that failed the
/// thresholds join the pepper (cut band, edges and other components never
/// do). Returns how many joined.
pub(super) fn close(px: &mut Image<Px>, radius: u8) -> u32 {
    let c = isize::from(radius);
    let square = |x: usize, y: usize| {
        (-c..=c).flat_map(move |dy| (-c..=c).map(move |dx| (x as isize + dx, y as isize + dy)))
    };
    let dilated = Image::from_fn(px.w, px.h, |x, y| {
        square(x, y).any(|(qx, qy)| px.at(qx, qy) == Some(Px::Pepper))
    });
    let mut added = 0;
    for (x, y) in px.coords() {
        if px.get(x, y) == Px::Failed
            && square(x, y).all(|(qx, qy)| dilated.at(qx, qy) == Some(true))
        {
            px.set(x, y, Px::Pepper);
            added += 1;
        }
    }
    added
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chamfer_balls_by_hand() {
        assert_eq!((chamfer(6, 6), chamfer(-2, 5), chamfer(0, -3)), (24, 17, 9));
        // Radius 3: the cross; 4: the 3x3 square; 6: the diamond of radius 2.
        assert_eq!((ball(3).len(), ball(4).len(), ball(6).len()), (5, 9, 13));
    }

    #[test]
    fn eroding_by_r_plus_c_takes_more_than_by_c_then_by_r() {
        // Eroding by c and then by r is eroding by the sum of their balls.
        // For c = 3, r = 21 (the simulator's close 2 and open 14 on the
        // grid) that sum lacks the offset (6, 6), which the ball of 24 holds.
        let sum: Vec<(isize, isize)> = ball(3)
            .iter()
            .flat_map(|a| ball(21).into_iter().map(move |b| (a.0 + b.0, a.1 + b.1)))
            .collect();
        let at_once = ball(24);
        assert!(sum.iter().all(|v| at_once.contains(v)));
        assert!(at_once.contains(&(6, 6)) && !sum.contains(&(6, 6)));
    }
}
