//! The rest of the row around the target's plant: leaves grown node by
//! node on every stem, the other stems of the target's double row and of
//! the next one, the row's other fruit, the heating-pipe rails; and the
//! leaf area the crop amounts to.

use std::f64::consts::{PI, TAU};

use nalgebra::{Isometry3, Point3, Rotation3, Translation3, Unit, UnitQuaternion, Vector3};
use rand::{Rng, RngExt};

use super::light::LEAF_PROJECTION_G;
use super::plant::{Frusta, Leaf, Stem, add_stalk};
use super::scene::{LEAF_FLOOR_M, LOCAL_RADIUS_M, LOOKS, ROW_DEPTH_SHARE, RowFruit, Site, unit};
use crate::mesh::{Material, Mesh, add_tube_ring};
use crate::params::{Greenhouse, SimParams};
use crate::pepper::Pepper;
use crate::rng::{Purpose, normal, stream, uniform, weighted};

/// Leaves per node: one on the main stem, one on the pruned side shoot.
const LEAVES_PER_NODE: usize = 2;
/// Petiole length range (m).
const PETIOLE_M: [f64; 2] = [0.03, 0.08];
/// Distance between the two plant lines of a double row (m).
const LINE_GAP_M: f64 = 0.5;
/// Most other fruits of the row in one scene.
const MAX_ROW_FRUITS: usize = 64;

/// The expected blade area (m²) of a leaf whose length is uniform in
/// `length_m`: 0.70 x length x width (the ovate outline, checked in the
/// plant tests), width 0.475 x length on average.
fn mean_leaf_area(length_m: [f64; 2]) -> f64 {
    let [a, b] = length_m;
    let mean_square = (a * a + a * b + b * b) / 3.0;
    0.70 * 0.475 * mean_square
}

/// The crop's leaf area index and the extinction coefficient (G x leaf
/// area density, 1/m) of the rows' leaf medium implied by the leaf size,
/// node spacing and stem density, for a leafy height of `height` metres.
pub fn canopy_density(g: &Greenhouse, height: f64) -> (f64, f64) {
    let per_node = LEAVES_PER_NODE as f64 * mean_leaf_area(g.leaf_length_m);
    let per_stem_metre = per_node / (0.5 * (g.internode_m[0] + g.internode_m[1]));
    let stems_per_row_metre = 2.0 / (0.5 * (g.stem_spacing_m[0] + g.stem_spacing_m[1]));
    let area_per_row_metre = per_stem_metre * stems_per_row_metre * height;
    let lai = area_per_row_metre / g.row_spacing_m;
    let lad = area_per_row_metre / (ROW_DEPTH_SHARE * g.row_spacing_m * height);
    (lai, LEAF_PROJECTION_G * lad)
}

/// The leaves of one stem's nodes.
pub struct NodeLeaves<'a> {
    /// The stem.
    pub stem: &'a Stem,
    /// Height of the lowest node (m).
    pub first_z: f64,
    /// Height of the stem's top (m).
    pub top_z: f64,
}

/// Grows a stem's leaves node by node: two per node (golden-angle
/// phyllotaxis), each on a petiole rising 15-55 degrees, a blade whose
/// angle, droop, fold and twist are drawn; a leaf is kept when some camera
/// may see it or it lies within [`LOCAL_RADIUS_M`] of the target (then
/// finely meshed), and `keep_out` allows its points.
pub fn grow_leaves(
    rng: &mut impl Rng,
    g: &Greenhouse,
    nodes: &NodeLeaves,
    frusta: &Frusta,
    local_centre: &Vector3<f64>,
    keep_out: &impl Fn(&[Vector3<f64>]) -> bool,
    mesh: &mut Mesh,
) {
    let mut z = nodes.first_z + uniform(rng, 0.0, g.internode_m[1]);
    let mut phase = uniform(rng, 0.0, TAU);
    while z < nodes.top_z - 0.05 {
        let node = nodes.stem.at(z);
        for side in 0..LEAVES_PER_NODE {
            let az = phase + side as f64 * PI;
            let rise = uniform(rng, 15f64, 55.0).to_radians();
            let plen = uniform(rng, PETIOLE_M[0], PETIOLE_M[1]);
            let pdir = Vector3::new(rise.cos() * az.cos(), rise.cos() * az.sin(), rise.sin());
            let base = node + pdir * plen;
            let blade_angle = uniform(rng, -10f64, 35.0).to_radians();
            let horizontal = unit(Vector3::new(pdir.x, pdir.y, 0.0));
            let axis = unit(horizontal * blade_angle.cos() - Vector3::z() * blade_angle.sin());
            let roll = uniform(rng, -0.5, 0.5);
            let up0 = unit(Vector3::z() - axis * axis.z);
            let up = unit(Rotation3::from_axis_angle(&Unit::new_normalize(axis), roll) * up0);
            let look = (rng.random::<u32>() % LOOKS as u32) as u8;
            let leaf = Leaf::sample(rng, base, axis, up, g.leaf_length_m, look);
            let r_petiole = uniform(rng, 0.0012, 0.0022);
            let (bc, br) = leaf.bounds();
            let local = (bc - local_centre).norm() < LOCAL_RADIUS_M + br;
            if !local && !frusta.sees(&bc, br) {
                continue;
            }
            let mut pts = leaf.sample_points();
            pts.extend((1..=4).map(|i| node + (base - node) * (i as f64 / 4.0)));
            if !keep_out(&pts) {
                continue;
            }
            let near = (bc - local_centre).norm() < 0.8;
            if near {
                leaf.add(mesh, 14, 6);
            } else {
                leaf.add(mesh, 6, 2);
            }
            add_stalk(mesh, node, base, (0.004, r_petiole), Material::Stem, near);
        }
        phase += 2.399_963; // the golden angle
        z += uniform(rng, g.internode_m[0], g.internode_m[1]);
    }
}

/// The other stems of the target's double row (its plant line for ±3 m,
/// the second line 0.5 m behind) and of the next double row (±4 m), each
/// with its leaves and, on the three nearest lines, 0-2 more fruit in the
/// fruit zone; only stems a camera may see or near the target. `keep_out`
/// says where leaves may not go (fruits, lenses, viewpoint 0's view of the
/// target); `view_blocked` where a fruit may not (the lenses, viewpoint 0's
/// view of the target).
#[allow(clippy::too_many_arguments)]
pub fn grow_rows(
    seed: u64,
    target: &Pepper,
    params: &SimParams,
    site: &Site,
    (stem_x, stem_y): (f64, f64),
    cluster: &[(Vector3<f64>, f64)],
    keep_out: &impl Fn(&[Vector3<f64>]) -> bool,
    view_blocked: &impl Fn(&Vector3<f64>) -> bool,
    row: &mut Mesh,
) -> Vec<RowFruit> {
    let g = &params.greenhouse;
    let id = target.id;
    let (centre, floor_z, canopy_top) = (site.centre, site.floor_z, site.canopy_top);
    let local_centre = centre;
    let frusta = &site.frusta;
    let mut rrng = stream(seed, id, Purpose::GhPlant, 2);
    let mut others: Vec<RowFruit> = Vec::new();
    let lines = [
        (stem_x, -1.0, 3.0),
        (stem_x + LINE_GAP_M, 1.0, 3.0),
        (stem_x + g.row_spacing_m, -1.0, 4.0),
        (stem_x + g.row_spacing_m + LINE_GAP_M, 1.0, 4.0),
    ];
    for (li, &(x, lean_sign, half_len)) in lines.iter().enumerate() {
        // Stems outward from the target's stem (line 0) or from a random
        // start, every 20-30 cm both ways.
        let start = if li == 0 {
            stem_y
        } else {
            stem_y + uniform(&mut rrng, -0.12, 0.12)
        };
        let mut places = Vec::new();
        for dir in [1.0, -1.0] {
            let mut y = start;
            let mut n = 0u64;
            while (y - stem_y).abs() < half_len {
                if n > 0 || (li > 0 && dir > 0.0) {
                    places.push((y, 2 * n + u64::from(dir < 0.0)));
                }
                y += dir * uniform(&mut rrng, g.stem_spacing_m[0], g.stem_spacing_m[1]);
                n += 1;
            }
        }
        for (this_y, ordinal) in places {
            let stem = Stem {
                anchor: Vector3::new(x + 0.03 * normal(&mut rrng), this_y, centre.z),
                lean: Vector3::new(
                    lean_sign * uniform(&mut rrng, 2f64, 12.0).to_radians().tan(),
                    0.05 * normal(&mut rrng),
                    0.0,
                ),
                bow: (uniform(&mut rrng, 0.0, 0.012), uniform(&mut rrng, 0.0, TAU)),
                radius: uniform(&mut rrng, 0.005, 0.008),
                z: [floor_z + 0.1, canopy_top + 0.1 * normal(&mut rrng)],
            };
            let seen = (0..=20).any(|i| {
                let z = stem.z[0] + (stem.z[1] - stem.z[0]) * i as f64 / 20.0;
                let p = stem.at(z);
                frusta.sees(&p, 0.1) || (p - local_centre).norm() < LOCAL_RADIUS_M
            });
            if !seen {
                continue;
            }
            let mut srng = stream(seed, id, Purpose::GhPlant, 1000 * (li as u64 + 1) + ordinal);
            // Fruit on the lines nearest the cameras: 0-2 a stem in the
            // fruit zone, each from its own stream.
            let first_fruit = others.len();
            if li < 3 {
                let count = weighted(&mut srng, &[0.5, 0.35, 0.15]);
                for j in 0..count {
                    let k = others.len();
                    if k >= MAX_ROW_FRUITS {
                        break;
                    }
                    let mut prng = stream(
                        seed,
                        id,
                        Purpose::GhNeighbour,
                        1000 * (li as u64 + 1) + 10 * ordinal + j as u64,
                    );
                    let z = centre.z + uniform(&mut srng, -0.5, 0.6);
                    let side = uniform(&mut srng, 0.0, TAU);
                    let yaw = uniform(&mut srng, 0.0, TAU);
                    let tilt = uniform(&mut srng, 0.0, 10f64.to_radians());
                    // Room for the largest fruit; the fruit is drawn once
                    // there is room.
                    let ph = &params.physical;
                    let bound = 0.55 * ph.pepper_width_m[1].max(ph.pepper_height_m[1]);
                    let c = stem.at(z)
                        + Vector3::new(side.cos(), side.sin(), 0.0) * (stem.radius + bound + 0.01);
                    let probes: Vec<Vector3<f64>> = [
                        Vector3::zeros(),
                        Vector3::x(),
                        -Vector3::x(),
                        Vector3::y(),
                        -Vector3::y(),
                        Vector3::z(),
                        -Vector3::z(),
                    ]
                    .iter()
                    .map(|d| c + d * bound)
                    .collect();
                    let clear = (c - centre).norm() > 0.25
                        && frusta.sees(&c, bound)
                        && cluster
                            .iter()
                            .chain(
                                others
                                    .iter()
                                    .map(|o| (o.pose.translation.vector, 0.06))
                                    .collect::<Vec<_>>()
                                    .iter(),
                            )
                            .all(|(q, r)| (c - q).norm() > bound + r + 0.01)
                        && !probes.iter().any(view_blocked);
                    if !clear {
                        continue;
                    }
                    let class = weighted(&mut prng, &g.neighbour_class_weights) as u8 + 1;
                    let fruit = Pepper::sample(&mut prng, id, target.variety, class, params);
                    let pose = Isometry3::from_parts(
                        Translation3::from(c),
                        UnitQuaternion::from_axis_angle(
                            &Unit::new_normalize(Vector3::new(side.sin(), -side.cos(), 1e-9)),
                            tilt,
                        ) * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
                    );
                    let near = (c - local_centre).norm() < 0.8;
                    let mut m = if near {
                        fruit.mesh_with((60, 30), (20, 3))
                    } else {
                        fruit.mesh_with((30, 15), (10, 2))
                    };
                    for mat in &mut m.mat {
                        *mat = match mat {
                            Material::Pepper => Material::Fruit(k as u8),
                            _ => Material::FruitCalyx(k as u8),
                        };
                    }
                    m.transform(&pose);
                    let top = pose * Point3::new(0.0, 0.0, fruit.shape.top_z() + 0.002);
                    let node = stem.at(top.z + uniform(&mut srng, 0.03, 0.06));
                    add_stalk(
                        &mut m,
                        top.coords,
                        node,
                        (-0.01, 0.0035),
                        Material::FruitCalyx(k as u8),
                        near,
                    );
                    row.append(&m);
                    others.push(RowFruit {
                        pepper: fruit,
                        pose,
                    });
                }
            }
            let stem_fruit: Vec<(Vector3<f64>, f64)> = others[first_fruit..]
                .iter()
                .map(|o| {
                    (
                        o.pose.translation.vector,
                        o.pepper.shape.half_height.max(o.pepper.shape.radius) * 1.1,
                    )
                })
                .collect();
            let clear_of_fruit = |pts: &[Vector3<f64>]| {
                keep_out(pts)
                    && pts
                        .iter()
                        .all(|p| stem_fruit.iter().all(|(c, r)| (p - c).norm() > r + 0.004))
            };
            grow_leaves(
                &mut srng,
                g,
                &NodeLeaves {
                    stem: &stem,
                    first_z: floor_z + LEAF_FLOOR_M,
                    top_z: stem.z[1],
                },
                frusta,
                &local_centre,
                &clear_of_fruit,
                row,
            );
            let near = (stem.at(centre.z) - local_centre).norm() < 1.0;
            if near {
                stem.add(row, 10, 40);
            } else {
                stem.add(row, 5, 12);
            }
        }
    }
    others
}

/// Heating-pipe rails (51 mm tubes 10 cm above the floor, 0.6 m apart) in
/// the aisles before and behind the target's double row, where a camera
/// may see them.
pub fn pipe_rails(g: &Greenhouse, front_x: f64, floor_z: f64, frusta: &Frusta, row: &mut Mesh) {
    for aisle_centre in [
        front_x - 0.5 * (1.0 - ROW_DEPTH_SHARE) * g.row_spacing_m,
        front_x
            + ROW_DEPTH_SHARE * g.row_spacing_m
            + 0.5 * (1.0 - ROW_DEPTH_SHARE) * g.row_spacing_m,
    ] {
        for dx in [-0.3, 0.3] {
            let x = aisle_centre + dx;
            let z = floor_z + 0.1;
            if (0..=16).any(|i| frusta.sees(&Vector3::new(x, -4.0 + 0.5 * i as f64, z), 0.3)) {
                add_tube_ring(
                    row,
                    8,
                    40,
                    Material::Structure,
                    |t| Vector3::new(x, -5.0 + 10.0 * t, z),
                    |_| 0.0255,
                );
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn canopy_density_by_hand() {
        // Leaves 10-25 cm: E[L^2] = (0.01 + 0.025 + 0.0625) / 3 = 0.0325,
        // blade 0.70 x 0.475 x 0.0325 = 0.010806 m2, two per node every 7 cm:
        // 0.30875 m2 per stem metre; 8 stems per metre of double row.
        let g = Greenhouse::default();
        let (lai, extinction) = canopy_density(&g, 2.5);
        let per_row_metre = 0.30875 * 8.0 * 2.5;
        assert!((lai - per_row_metre / 1.6).abs() < 0.01, "{lai}");
        assert!((extinction - 0.5 * per_row_metre / (0.72 * 2.5)).abs() < 0.01);
        // Sweet-pepper crops in Dutch glasshouses: LAI 3-4.
        assert!((3.0..4.5).contains(&lai), "{lai}");
    }
}
