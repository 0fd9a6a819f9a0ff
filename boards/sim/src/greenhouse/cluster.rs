//! Fruits of a cluster side by side: each pepper's outline as a table of
//! its radius by direction (a pepper is star-shaped about its centre), the
//! clearance between two placed peppers, the centre distance that gives a
//! wanted gap (touching or up to 10 cm apart), and the neighbours hung
//! beside the target that way.

use std::f64::consts::TAU;

use nalgebra::{Isometry3, Point3, Translation3, Unit, UnitQuaternion, Vector3};
use rand::{Rng, RngExt};

use super::occlusion::TargetView;
use super::plant::Stem;
use super::scene::{Neighbour, Site};
use crate::mesh::{Material, Mesh, add_tube};
use crate::params::{Greenhouse, SimParams};
use crate::pepper::Pepper;
use crate::rng::{Purpose, normal, stream, uniform, weighted};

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

/// The fruits placed so far: the target first, then its neighbours.
pub struct Fruits<'a> {
    /// Hull and pose of each.
    pub placed: Vec<Placed<'a>>,
}

impl Fruits<'_> {
    /// Whether every point lies more than `margin` outside every fruit.
    pub fn clear_of(&self, points: &[Vector3<f64>], margin: f64) -> bool {
        points
            .iter()
            .all(|p| self.placed.iter().all(|f| f.outside(p) > margin))
    }
}

/// Hangs the drawn neighbours (`candidates`, from [`sample_neighbours`])
/// beside the target with their peduncles to `stem`: each mesh goes into
/// `plant` and counts in `view0`'s occlusion, each placed fruit joins
/// `fruits`. Returns the neighbours kept.
#[allow(clippy::too_many_arguments)]
pub fn hang_neighbours<'a>(
    seed: u64,
    id: u32,
    g: &Greenhouse,
    site: &Site,
    candidates: &'a [(Pepper, Hull)],
    stem: &Stem,
    drawn: f64,
    view0: &mut TargetView,
    fruits: &mut Fruits<'a>,
    plant: &mut Mesh,
) -> Vec<Neighbour> {
    let mut neighbours = Vec::new();
    for (k_n, (npep, nhull)) in candidates.iter().enumerate() {
        let mut nrng = stream(seed, id, Purpose::GhNeighbour, 16 + k_n as u64);
        let index = neighbours.len() as u8;
        let Some(pose) = place_neighbour(
            &mut nrng,
            g,
            fruits,
            nhull,
            stem,
            drawn,
            view0,
            &|p: &Vector3<f64>| site.at_lens(p),
            |pose| neighbour_mesh(npep, pose, index),
        ) else {
            continue;
        };
        let mut m = neighbour_mesh(npep, &pose, index);
        // Its peduncle to the target's stem.
        let ntop = pose * Point3::new(0.0, 0.0, npep.shape.top_z() + 0.002);
        let nattach = stem.at(ntop.z + uniform(&mut nrng, 0.03, 0.08));
        let q0 = ntop.coords;
        let q1 = q0 + Vector3::new(0.0, 0.0, uniform(&mut nrng, 0.02, 0.035));
        let nr = uniform(&mut nrng, 0.003, 0.0045);
        add_tube(
            &mut m,
            12,
            Material::NeighbourCalyx(index),
            |t| q0 * (1.0 - t) * (1.0 - t) + q1 * 2.0 * t * (1.0 - t) + nattach * t * t,
            |t| nr * (1.0 + 0.3 * (1.0 - t)),
        );
        view0.commit(&m);
        plant.append(&m);
        fruits.placed.push(Placed { hull: nhull, pose });
        neighbours.push(Neighbour {
            pepper: npep.clone(),
            pose,
        });
    }
    neighbours
}

/// The neighbours' peppers (count and classes from their weights), each
/// from its own stream, with their hulls.
pub fn sample_neighbours(seed: u64, target: &Pepper, params: &SimParams) -> Vec<(Pepper, Hull)> {
    let g = &params.greenhouse;
    let id = target.id;
    let mut crng = stream(seed, id, Purpose::GhNeighbour, 0);
    let count = weighted(&mut crng, &g.neighbour_count_weights);
    (0..count)
        .map(|k| {
            let class = weighted(&mut crng, &g.neighbour_class_weights) as u8 + 1;
            let mut prng = stream(seed, id, Purpose::GhNeighbour, 1 + k as u64);
            let p = Pepper::sample(&mut prng, id, target.variety, class, params);
            let hull = Hull::new(&[&p.body_mesh()]);
            (p, hull)
        })
        .collect()
}

/// A neighbour's body and calyx in the world, as neighbour `index`.
fn neighbour_mesh(p: &Pepper, pose: &Isometry3<f64>, index: u8) -> Mesh {
    let mut m = p.mesh();
    for mat in &mut m.mat {
        *mat = match mat {
            Material::Pepper => Material::Neighbour(index),
            _ => Material::NeighbourCalyx(index),
        };
    }
    m.transform(pose);
    m
}

/// Where a neighbour hangs: beside the target (touching, or a gap up to
/// 10 cm), clear of the other fruits, the target's stem and the cameras,
/// and hiding no more of the target from viewpoint 0 than the drawn
/// occlusion allows. `None` after ten tries.
#[allow(clippy::too_many_arguments)]
fn place_neighbour(
    rng: &mut impl Rng,
    g: &Greenhouse,
    fruits: &Fruits,
    hull: &Hull,
    stem: &Stem,
    drawn: f64,
    view0: &TargetView,
    at_lens: &dyn Fn(&Vector3<f64>) -> bool,
    mesh_at: impl Fn(&Isometry3<f64>) -> Mesh,
) -> Option<Isometry3<f64>> {
    let target = &fruits.placed[0];
    let centre = target.pose.translation.vector;
    for _ in 0..10 {
        let az = uniform(rng, 0.0, TAU);
        let el = uniform(rng, -35f64, 35.0).to_radians();
        let dir = Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin());
        let yaw = uniform(rng, 0.0, TAU);
        let tilt_axis = Vector3::new(normal(rng), normal(rng), 1e-9);
        let tilt = uniform(rng, 0.0, 15f64.to_radians());
        let rot = UnitQuaternion::from_axis_angle(&Unit::new_normalize(tilt_axis), tilt)
            * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw);
        let gap = if rng.random::<f64>() < g.touching_probability {
            uniform(rng, 0.0005, 0.002)
        } else {
            uniform(rng, g.neighbour_gap_m[0], g.neighbour_gap_m[1])
        };
        let d = distance_for_gap(target, hull, &rot, &dir, gap);
        let pose = Isometry3::from_parts(Translation3::from(centre + dir * d), rot);
        let me = Placed { hull, pose };
        if fruits.placed[1..]
            .iter()
            .any(|f| clearance(f, &me) < 0.0005)
        {
            continue;
        }
        // Clear of the stem (a vertical-ish line near the fruit).
        let c = pose.translation.vector;
        let s = stem.at(c.z);
        let horizontal = Vector3::new(c.x - s.x, c.y - s.y, 0.0).norm();
        if horizontal < hull.max_radius() + stem.radius + 0.003 {
            continue;
        }
        if hull
            .points()
            .any(|p| at_lens(&(pose * Point3::from(*p)).coords))
        {
            continue;
        }
        if view0.occlusion_with(&mesh_at(&pose)) > drawn + 0.02 {
            continue;
        }
        return Some(pose);
    }
    None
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
