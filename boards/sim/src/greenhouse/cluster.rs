//! Fruits of a cluster side by side: each pepper's outline as a table of
//! its radius by direction (a pepper is star-shaped about its centre), the
//! clearance between two placed peppers, and the centre distance that gives
//! a wanted gap (touching or up to 10 cm apart).

use nalgebra::{Isometry3, Point3, Vector3};

use crate::mesh::Mesh;

/// Bins per cube face side: directions are binned on the faces of a cube
/// (no trigonometry), 24 x 24 per face, about 4 degrees.
const FACE_BINS: usize = 24;
const BINS: usize = 6 * FACE_BINS * FACE_BINS;

/// For each bin, the bins whose centre directions lie within 2.5 bin
/// widths (made once).
fn near_bins() -> &'static [Vec<u16>] {
    static NEAR: std::sync::OnceLock<Vec<Vec<u16>>> = std::sync::OnceLock::new();
    NEAR.get_or_init(|| {
        let dirs: Vec<Vector3<f64>> = (0..BINS).map(|b| bin_direction(b).normalize()).collect();
        let cos_reach = (2.5 * std::f64::consts::FRAC_PI_2 / FACE_BINS as f64).cos();
        dirs.iter()
            .map(|d| {
                (0..BINS)
                    .filter(|&c| d.dot(&dirs[c]) >= cos_reach)
                    .map(|c| c as u16)
                    .collect()
            })
            .collect()
    })
}

/// A pepper's radius by direction in its own frame.
#[derive(Debug, Clone)]
pub struct Hull {
    radius: Vec<f64>,
    /// Some vertices of the body, pepper frame (every fourth).
    points: Vec<Vector3<f64>>,
}

/// The cube face (0..6) and the face coordinates (0..FACE_BINS) of a direction.
fn face_coords(d: &Vector3<f64>) -> (usize, usize, usize) {
    let a = d.abs();
    let (face, major, u, v) = if a.x >= a.y && a.x >= a.z {
        (usize::from(d.x < 0.0), a.x, d.y, d.z)
    } else if a.y >= a.z {
        (2 + usize::from(d.y < 0.0), a.y, d.x, d.z)
    } else {
        (4 + usize::from(d.z < 0.0), a.z, d.x, d.y)
    };
    let m = major.max(1e-300);
    let cell = |c: f64| (((c / m + 1.0) * 0.5 * FACE_BINS as f64) as usize).min(FACE_BINS - 1);
    (face, cell(u), cell(v))
}

fn bin(d: &Vector3<f64>) -> usize {
    let (f, i, j) = face_coords(d);
    (f * FACE_BINS + j) * FACE_BINS + i
}

/// The direction at the centre of a bin.
fn bin_direction(b: usize) -> Vector3<f64> {
    let (f, rest) = (b / (FACE_BINS * FACE_BINS), b % (FACE_BINS * FACE_BINS));
    let (j, i) = (rest / FACE_BINS, rest % FACE_BINS);
    let c = |k: usize| (k as f64 + 0.5) / FACE_BINS as f64 * 2.0 - 1.0;
    let (u, v) = (c(i), c(j));
    let s = if f % 2 == 0 { 1.0 } else { -1.0 };
    match f / 2 {
        0 => Vector3::new(s, u, v),
        1 => Vector3::new(u, s, v),
        _ => Vector3::new(u, v, s),
    }
}

impl Hull {
    /// The hull of body meshes in the pepper frame (several for a pepper that
    /// is twisted between repetitions: the largest radius of them).
    pub fn new(meshes: &[&Mesh]) -> Self {
        let mut radius = vec![0.0f64; BINS];
        for m in meshes {
            for p in &m.pos {
                let b = bin(p);
                radius[b] = radius[b].max(p.norm());
            }
        }
        // Each bin also holds its neighbours' radii (within one bin's
        // angle): the table is an outer bound, and bins no vertex fell in
        // are filled.
        let radius: Vec<f64> = near_bins()
            .iter()
            .map(|near| near.iter().map(|&c| radius[c as usize]).fold(0.0, f64::max))
            .collect();
        let points = meshes
            .first()
            .map(|m| m.pos.iter().step_by(4).copied().collect())
            .unwrap_or_default();
        Self { radius, points }
    }

    /// How far `q` (pepper frame) lies outside the hull along its direction
    /// (negative inside).
    pub fn outside(&self, q: &Vector3<f64>) -> f64 {
        q.norm() - self.radius[bin(q)]
    }

    /// The radius towards direction `d` (pepper frame).
    pub fn radius_towards(&self, d: &Vector3<f64>) -> f64 {
        self.radius[bin(d)]
    }

    /// Some points of the body (pepper frame).
    pub fn points(&self) -> impl Iterator<Item = &Vector3<f64>> {
        self.points.iter()
    }

    /// The largest radius.
    pub fn max_radius(&self) -> f64 {
        self.radius.iter().cloned().fold(0.0, f64::max)
    }
}

/// A placed fruit: its hull and pose.
#[derive(Debug, Clone)]
pub struct Placed<'a> {
    /// The hull (pepper frame).
    pub hull: &'a Hull,
    /// Pepper frame to world.
    pub pose: Isometry3<f64>,
}

impl Placed<'_> {
    /// How far a world point lies outside the fruit.
    pub fn outside(&self, p: &Vector3<f64>) -> f64 {
        self.hull
            .outside(&(self.pose.inverse() * Point3::from(*p)).coords)
    }
}

/// The gap between two fruits: the least distance of either's points
/// outside the other (radially; negative when they overlap).
pub fn clearance(a: &Placed, b: &Placed) -> f64 {
    let one_way = |x: &Placed, y: &Placed| {
        let to_y = y.pose.inverse() * x.pose;
        x.hull
            .points
            .iter()
            .map(|p| y.hull.outside(&(to_y * Point3::from(*p)).coords))
            .fold(f64::INFINITY, f64::min)
    };
    one_way(a, b).min(one_way(b, a))
}

/// The distance along the unit `dir` from `a`'s centre at which `b` (with
/// rotation `b_rot`) has clearance `gap` from `a` (bisection; the clearance
/// grows with the distance).
pub fn distance_for_gap(
    a: &Placed,
    b_hull: &Hull,
    b_rot: &nalgebra::UnitQuaternion<f64>,
    dir: &Vector3<f64>,
    gap: f64,
) -> f64 {
    let centre = a.pose.translation.vector;
    let at = |d: f64| Placed {
        hull: b_hull,
        pose: Isometry3::from_parts((centre + dir * d).into(), *b_rot),
    };
    let (mut lo, mut hi) = (0.0, a.hull.max_radius() + b_hull.max_radius() + gap + 0.01);
    for _ in 0..22 {
        let mid = 0.5 * (lo + hi);
        if clearance(a, &at(mid)) < gap {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    hi
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::UnitQuaternion;
    use std::f64::consts::{PI, TAU};

    fn sphere(r: f64) -> Mesh {
        let mut m = Mesh::default();
        m.add_grid(48, 24, true, crate::mesh::Material::Pepper, |u, v| {
            let (t, p) = (u * TAU, -PI / 2.0 + v * PI);
            (
                Vector3::new(r * p.cos() * t.cos(), r * p.cos() * t.sin(), r * p.sin()),
                0.0,
            )
        });
        m
    }

    #[test]
    fn spheres_touch_at_the_sum_of_their_radii() {
        let (a, b) = (sphere(0.04), sphere(0.03));
        let (ha, hb) = (Hull::new(&[&a]), Hull::new(&[&b]));
        assert!((ha.radius_towards(&Vector3::x()) - 0.04).abs() < 1e-9);
        assert!(ha.outside(&Vector3::new(0.05, 0.0, 0.0)) > 0.0);
        assert!(ha.outside(&Vector3::new(0.0, 0.03, 0.0)) < 0.0);
        let pa = Placed {
            hull: &ha,
            pose: Isometry3::translation(0.6, 0.0, 0.9),
        };
        for gap in [0.001, 0.05] {
            let d = distance_for_gap(
                &pa,
                &hb,
                &UnitQuaternion::identity(),
                &Vector3::new(0.0, 0.6, 0.8),
                gap,
            );
            assert!((d - (0.07 + gap)).abs() < 0.001, "{gap}: {d}");
        }
    }
}
