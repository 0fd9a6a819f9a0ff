//! The occluders placed in front of the target until the drawn occlusion
//! from viewpoint 0 is reached: sometimes a stem of the row crossing in
//! front, then leaves hanging in front on petioles from the target's stem,
//! each slid across the view by bisection on the measured occlusion.

use nalgebra::{Isometry3, Rotation3, Unit, Vector3};
use rand::{Rng, RngExt};

use super::cluster::{Fruits, Hull};
use super::occlusion::{TargetView, bisect};
use super::plant::{Leaf, Stem};
use super::scene::{LOOKS, Site, unit};
use crate::mesh::{Material, Mesh, add_tube};
use crate::params::Greenhouse;
use crate::rng::uniform;

/// With probability `crossing_stem_probability`, when at least 0.08 of the
/// drawn occlusion is still missing, a stem of the row (radius 5-8 mm,
/// leaning 5-20 degrees) crossing 1-5 cm in front of the target, slid
/// across the view until the measured occlusion is the drawn one; added to
/// `row` and to `view0`'s occluders.
#[allow(clippy::too_many_arguments)]
pub fn cross_stem(
    orng: &mut impl Rng,
    g: &Greenhouse,
    site: &Site,
    target_hull: &Hull,
    r_p: f64,
    drawn: f64,
    view0: &mut TargetView,
    row: &mut Mesh,
) {
    let (centre, floor_z, canopy_top) = (site.centre, site.floor_z, site.canopy_top);
    // A stem of the row crossing in front of the target.
    if orng.random::<f64>() < g.crossing_stem_probability && drawn - view0.occlusion() > 0.08 {
        let gap = uniform(orng, 0.01, 0.05);
        let slant = uniform(orng, 5.0f64, 20.0).to_radians().tan()
            * if orng.random::<bool>() { 1.0 } else { -1.0 };
        let radius = uniform(orng, 0.005, 0.008);
        let side = if orng.random::<bool>() { 1.0 } else { -1.0 };
        let front = centre.x - target_hull.radius_towards(&-Vector3::x()) - gap - radius;
        let crossing = |s: f64| Stem {
            anchor: Vector3::new(front, centre.y + side * s, centre.z),
            lean: Vector3::new(0.0, slant, 0.0),
            bow: (0.0, 0.0),
            radius,
            z: [floor_z + 0.1, canopy_top],
        };
        let local = |s: f64| {
            let mut m = Mesh::default();
            let st = Stem {
                z: [centre.z - 0.2, centre.z + 0.2],
                ..crossing(s)
            };
            st.add(&mut m, 10, 16);
            m
        };
        let (s, _) = bisect(drawn, r_p + radius + 0.02, |s| {
            view0.occlusion_with(&local(s))
        });
        let stem = crossing(s);
        stem.add(row, 12, 48);
        view0.commit(&local(s));
    }
}

/// Leaves hanging in front of the target (up to four) until the measured
/// occlusion from viewpoint 0 is within 0.01 of the drawn one: each blade
/// across the view 1-4 cm from the fruit, hanging at up to 75 degrees from
/// vertical, on a petiole from a node of `stem` 6-22 cm above the fruit,
/// pushed towards the camera until it clears the fruits, and slid across
/// the view by bisection. Added to `plant` and to `view0`'s occluders.
#[allow(clippy::too_many_arguments)]
pub fn hang_leaves(
    orng: &mut impl Rng,
    g: &Greenhouse,
    site: &Site,
    (target_hull, pose0, r_p, top_z): (&Hull, &Isometry3<f64>, f64, f64),
    stem: &Stem,
    fruits: &Fruits,
    drawn: f64,
    view0: &mut TargetView,
    plant: &mut Mesh,
) {
    let centre = site.centre;
    let cams = &site.cams;
    let cam0_dir = unit(centre - cams[0].translation.vector);
    // Leaves hanging in front of the target until the drawn occlusion.
    let mut occluders = 0;
    while view0.occlusion() < drawn - 0.01 && occluders < 4 {
        occluders += 1;
        let look = (orng.random::<u32>() % LOOKS as u32) as u8;
        let psi = uniform(orng, -75f64, 75.0).to_radians();
        let gap = uniform(orng, 0.005, 0.04);
        let along = uniform(orng, -0.25, 0.25);
        let tilt_up = uniform(orng, -0.35, 0.35);
        let node_z = centre.z + uniform(orng, 0.06, 0.22);
        let ped_r = uniform(orng, 0.0012, 0.0022);
        let shape = Leaf::sample(
            orng,
            Vector3::zeros(),
            Vector3::x(),
            Vector3::z(),
            g.leaf_length_m,
            look,
        );
        // In the image plane of viewpoint 0: the hanging direction and
        // across it.
        let cam_right = cams[0].rotation * Vector3::x();
        let cam_down = cams[0].rotation * Vector3::y();
        let axis = unit(cam_down * psi.cos() + cam_right * psi.sin());
        let lateral = unit(cam0_dir.cross(&axis));
        let r_front = target_hull.radius_towards(&(pose0.rotation.inverse() * -cam0_dir));
        let up = unit(Rotation3::from_axis_angle(&Unit::new_normalize(axis), tilt_up) * -cam0_dir);
        let sign = if orng.random::<bool>() { 1.0 } else { -1.0 };
        let leaf_at = |s: f64, extra_gap: f64| {
            let f = centre - cam0_dir * (r_front + gap + extra_gap)
                + lateral * (sign * s)
                + axis * (along * shape.length);
            Leaf {
                base: f - axis * (0.45 * shape.length),
                axis,
                up,
                ..shape
            }
        };
        // Push the blade towards the camera until it clears the fruits.
        let clear_at = |s: f64| {
            let mut extra = 0.0;
            for _ in 0..6 {
                let leaf = leaf_at(s, extra);
                let worst = leaf
                    .sample_points()
                    .iter()
                    .flat_map(|p| fruits.placed.iter().map(move |f| f.outside(p)))
                    .fold(f64::INFINITY, f64::min);
                if worst > 0.003 {
                    break;
                }
                extra += 0.004 - worst.min(0.0);
            }
            leaf_at(s, extra)
        };
        let node = stem.at(node_z);
        let with_petiole = |leaf: &Leaf, nu: usize, nv: usize| {
            let mut m = Mesh::default();
            leaf.add(&mut m, nu, nv);
            let b = leaf.base;
            let lift = Vector3::new(b.x, b.y, node.z.max(top_z + 0.02));
            add_tube(
                &mut m,
                10,
                Material::Stem,
                |t| node * (1.0 - t) * (1.0 - t) + lift * 2.0 * t * (1.0 - t) + b * t * t,
                |_| ped_r,
            );
            m
        };
        let s_max = r_p + shape.width / 2.0 + 0.02;
        let (s, _) = bisect(drawn, s_max, |s| {
            view0.occlusion_with(&with_petiole(&clear_at(s), 10, 4))
        });
        let leaf = clear_at(s);
        let m = with_petiole(&leaf, 16, 6);
        view0.commit(&m);
        plant.append(&m);
    }
}
