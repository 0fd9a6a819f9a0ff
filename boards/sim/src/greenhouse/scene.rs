//! The greenhouse scene of one shot: the target on its stem with 0-4
//! neighbours, the leaves and stems placed in front of it until the drawn
//! occlusion from viewpoint 0 is reached, the rest of its double row, the
//! next double row, the floor's pipe rails, and the session's light,
//! hand-eye error and white balance.

use std::f64::consts::{PI, TAU};

use nalgebra::{Isometry3, Point3, Rotation3, Translation3, Unit, UnitQuaternion, Vector3};
use pepper_core::viewpoint::camera_pose;
use rand::{Rng, RngExt};

use super::cluster::{Hull, Placed, clearance, distance_for_gap};
use super::light::{LEAF_PROJECTION_G, SessionLight, white_balance};
use super::occlusion::{TargetView, bisect};
use super::plant::{Frusta, Leaf, LeafLook, Stem, add_stalk, leaf_look};
use crate::colour::hsv_to_linear;
use crate::mesh::{Material, Mesh, add_tube, add_tube_ring};
use crate::params::SimParams;
use crate::pepper::Pepper;
use crate::rig::Rig;
use crate::rng::{Purpose, beta, normal, stream, uniform, weighted};
use crate::scene::TARGET;

/// Leaf looks in a scene's palette.
const LOOKS: usize = 32;
/// Radius (m) around the target inside which every leaf is modelled (and
/// casts shadows through the shadow map); beyond it leaves are modelled
/// only where a camera may see them, and the canopy's shade is the leaf
/// medium of [`SessionLight`].
pub const LOCAL_RADIUS_M: f64 = 0.5;
/// Leaves per node: one on the main stem, one on the pruned side shoot.
const LEAVES_PER_NODE: usize = 2;
/// Petiole length range (m).
const PETIOLE_M: [f64; 2] = [0.03, 0.08];
/// Depth of a double row from its aisle face to the far aisle (m), as a
/// share of the row spacing.
pub const ROW_DEPTH_SHARE: f64 = 0.45;
/// How far the plant line lies behind its row's aisle face (m): leaves and
/// fruit reach into the aisle.
const LINE_BEHIND_FACE_M: f64 = 0.12;
/// Distance between the two plant lines of a double row (m).
const LINE_GAP_M: f64 = 0.5;
/// Height of the lowest leaves above the floor (m): the leaves below are
/// picked off.
pub const LEAF_FLOOR_M: f64 = 0.35;

/// A neighbouring fruit of the target's cluster.
#[derive(Debug, Clone)]
pub struct Neighbour {
    /// The fruit (its class 1..=4 is the truth's neighbour class).
    pub pepper: Pepper,
    /// Pepper frame to world.
    pub pose: Isometry3<f64>,
}

/// Another fruit of the row, outside the cluster (on a stem of the row,
/// at least 25 cm from the target).
#[derive(Debug, Clone)]
pub struct RowFruit {
    /// The fruit.
    pub pepper: Pepper,
    /// Pepper frame to world.
    pub pose: Isometry3<f64>,
}

/// Most other fruits of the row in one scene.
const MAX_ROW_FRUITS: usize = 64;

/// Everything in one greenhouse shot.
#[derive(Debug, Clone)]
pub struct GreenhouseScene {
    /// The target.
    pub pepper: Pepper,
    /// Where the arm aims (the nominal target centre).
    pub aim: Point3<f64>,
    /// Target frame to world (true centre and orientation, with the twist).
    pub pepper_pose: Isometry3<f64>,
    /// The cluster's other fruits.
    pub neighbours: Vec<Neighbour>,
    /// The row's other fruits (label `OTHER_FRUIT`).
    pub others: Vec<RowFruit>,
    /// What sways with the target (its stem, peduncle, leaves, the
    /// neighbours and the occluding leaves); the first `target_tris`
    /// triangles are the target's body and calyx.
    pub plant: Mesh,
    /// Triangles of the target (body and calyx) at the start of `plant`.
    pub target_tris: usize,
    /// What stays (the other stems and leaves, the other rows, the pipes).
    pub row: Mesh,
    /// Leaf looks by `Material::Leaf` index.
    pub leaves: Vec<LeafLook>,
    /// Stem and petiole colour.
    pub stem: Vector3<f64>,
    /// The sway's pivot: where the target's peduncle joins its stem.
    pub pivot: Vector3<f64>,
    /// The session's light.
    pub light: SessionLight,
    /// Camera white-balance gains (r, g, b).
    pub white_balance: Vector3<f64>,
    /// The hand-eye calibration error of the session, in the camera frame:
    /// true pose = reported pose x arm error x `hand_eye`.
    pub hand_eye: Isometry3<f64>,
    /// The drawn occlusion of the target from viewpoint 0.
    pub occlusion_drawn: f64,
    /// The occlusion measured when placing (commanded viewpoint 0, no sway,
    /// no arm or hand-eye error, the untwisted target).
    pub occlusion_placed: f64,
}

fn unit(v: Vector3<f64>) -> Vector3<f64> {
    v.try_normalize(1e-12).unwrap_or(Vector3::z())
}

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
/// node spacing and stem density.
pub fn canopy_density(g: &crate::params::Greenhouse, height: f64) -> (f64, f64) {
    let per_node = LEAVES_PER_NODE as f64 * mean_leaf_area(g.leaf_length_m);
    let per_stem_metre = per_node / (0.5 * (g.internode_m[0] + g.internode_m[1]));
    let stems_per_row_metre = 2.0 / (0.5 * (g.stem_spacing_m[0] + g.stem_spacing_m[1]));
    let area_per_row_metre = per_stem_metre * stems_per_row_metre * height;
    let lai = area_per_row_metre / g.row_spacing_m;
    let lad = area_per_row_metre / (ROW_DEPTH_SHARE * g.row_spacing_m * height);
    (lai, LEAF_PROJECTION_G * lad)
}

/// What the builder needs about fruits placed so far.
struct Fruits<'a> {
    placed: Vec<Placed<'a>>,
}

impl Fruits<'_> {
    /// Least distance of any point outside every fruit.
    fn clear_of(&self, points: &[Vector3<f64>], margin: f64) -> bool {
        points
            .iter()
            .all(|p| self.placed.iter().all(|f| f.outside(p) > margin))
    }
}

/// The leaves of one stem's nodes.
struct NodeLeaves<'a> {
    stem: &'a Stem,
    first_z: f64,
    top_z: f64,
}

impl GreenhouseScene {
    /// Builds the scene of pepper `pepper` (already sampled) for dataset
    /// `seed`, the target twisted `twist_deg` about the vertical; `rig`
    /// gives the cameras (viewpoint 0 for the occlusion, all six for what
    /// must be modelled).
    pub fn build(seed: u64, pepper: Pepper, twist_deg: f64, params: &SimParams, rig: &Rig) -> Self {
        let id = pepper.id;
        let g = &params.greenhouse;
        let ph = &params.physical;
        let mut rng = stream(seed, id, Purpose::GhPlant, 0);
        let aim = Point3::new(TARGET[0], TARGET[1], TARGET[2]);
        let centre = aim.coords
            + Vector3::new(normal(&mut rng), normal(&mut rng), normal(&mut rng))
                * ph.placement_sigma_m;
        let yaw = uniform(&mut rng, 0.0, TAU);
        let tilt_axis = Vector3::new(normal(&mut rng), normal(&mut rng), 1e-9);
        let tilt = uniform(&mut rng, 0.0, 12f64.to_radians());
        let hang = UnitQuaternion::from_axis_angle(&Unit::new_normalize(tilt_axis), tilt)
            * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw);
        let twist = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), twist_deg.to_radians());
        let pose0 = Isometry3::from_parts(Translation3::from(centre), hang);
        let pepper_pose = Isometry3::from_parts(Translation3::from(centre), twist * hang);
        let floor_z = centre.z - uniform(&mut rng, g.fruit_height_m[0], g.fruit_height_m[1]);
        let canopy_top = floor_z + uniform(&mut rng, g.canopy_top_m[0], g.canopy_top_m[1]);
        let looks: Vec<LeafLook> = (0..LOOKS).map(|_| leaf_look(&mut rng)).collect();
        let stem_colour = hsv_to_linear(
            uniform(&mut rng, 75.0, 95.0),
            uniform(&mut rng, 0.4, 0.55),
            uniform(&mut rng, 0.28, 0.4),
        );

        // The target's outline over all three twists (so that neighbours and
        // leaves placed once clear it in every repetition).
        let body = pepper.body_mesh();
        let twisted: Vec<Mesh> = [120.0f64, 240.0]
            .iter()
            .map(|deg| {
                let mut m = body.clone();
                // The twist is about the world vertical through the centre:
                // in the pepper frame, hang^-1 * twist * hang.
                let q = hang.inverse()
                    * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), deg.to_radians())
                    * hang;
                m.transform(&Isometry3::from_parts(Translation3::identity(), q));
                m
            })
            .collect();
        let target_hull = Hull::new(&[&body, &twisted[0], &twisted[1]]);
        let r_p = pepper.shape.radius;

        // The target's stem: 2-5 cm behind the fruit, leaning towards the
        // aisle (the V system), from the slab to the canopy's top.
        let stem_x = centre.x + r_p + uniform(&mut rng, 0.02, 0.05);
        let stem_y = centre.y + uniform(&mut rng, -0.03, 0.03);
        let lean = Vector3::new(
            -uniform(&mut rng, 2f64, 12.0).to_radians().tan(),
            0.05 * normal(&mut rng),
            0.0,
        );
        let target_stem = Stem {
            anchor: Vector3::new(stem_x, stem_y, centre.z),
            lean,
            bow: (uniform(&mut rng, 0.0, 0.012), uniform(&mut rng, 0.0, TAU)),
            radius: uniform(&mut rng, 0.005, 0.008),
            z: [floor_z + 0.1, canopy_top],
        };
        let front_x = stem_x - LINE_BEHIND_FACE_M;

        // Cameras: viewpoint 0 for the occlusion, all six for what to model.
        let cams: Vec<Isometry3<f64>> = rig
            .viewpoints
            .iter()
            .map(|vp| {
                nalgebra::convert(camera_pose(
                    Point3::new(aim.x as f32, aim.y as f32, aim.z as f32),
                    vp.azimuth_deg,
                    vp.tilt_deg,
                    vp.distance_m,
                ))
            })
            .collect();
        let k = rig.intrinsics;
        let frusta = Frusta::new(
            &cams,
            k.width as f64 / 2.0 / k.fx as f64,
            k.height as f64 / 2.0 / k.fy as f64,
        );
        let mut target0 = pepper.mesh();
        target0.transform(&pose0);
        let mut view0 = TargetView::new(&target0, &cams[0], &k);
        let lenses: Vec<Isometry3<f64>> = cams.iter().map(|c| c.inverse()).collect();
        let (tan_x, tan_y) = (
            k.width as f64 / 2.0 / k.fx as f64,
            k.height as f64 / 2.0 / k.fy as f64,
        );
        let cam0_dir = unit(centre - cams[0].translation.vector);

        // The drawn occlusion.
        let mut orng = stream(seed, id, Purpose::GhOcclusion, 0);
        let drawn = g.occlusion_max * beta(&mut orng, g.occlusion_beta[0], g.occlusion_beta[1]);

        // The plant mesh: the target (twisted), then its peduncle.
        let mut plant = pepper.mesh();
        plant.transform(&pepper_pose);
        let target_tris = plant.tris.len();
        let mut row = Mesh::default();
        let top = pepper_pose * Point3::new(0.0, 0.0, pepper.shape.top_z() + 0.002);
        let attach = target_stem.at(top.z + uniform(&mut rng, 0.035, 0.065));
        {
            let p0 = top.coords;
            let p1 = p0 + Vector3::new(0.0, 0.0, uniform(&mut rng, 0.025, 0.04));
            let ped_r = uniform(&mut rng, 0.0035, 0.005);
            let mut ped = Mesh::default();
            add_tube(
                &mut ped,
                16,
                Material::Peduncle,
                |t| p0 * (1.0 - t) * (1.0 - t) + p1 * 2.0 * t * (1.0 - t) + attach * t * t,
                |t| ped_r * (1.0 + 0.3 * (1.0 - t)),
            );
            view0.commit(&ped);
            plant.append(&ped);
        }

        // Neighbours.
        let candidates = sample_neighbours(seed, &pepper, params);
        let mut fruits = Fruits {
            placed: vec![Placed {
                hull: &target_hull,
                pose: pepper_pose,
            }],
        };
        let mut neighbours = Vec::new();
        for (k_n, (npep, nhull)) in candidates.iter().enumerate() {
            let mut nrng = stream(seed, id, Purpose::GhNeighbour, 16 + k_n as u64);
            let index = neighbours.len() as u8;
            let Some(pose) = place_neighbour(
                &mut nrng,
                g,
                &fruits,
                nhull,
                &target_stem,
                drawn,
                &view0,
                &|p: &Vector3<f64>| {
                    lenses
                        .iter()
                        .any(|w| near_lens(&(w * Point3::from(*p)), tan_x, tan_y))
                },
                |pose| neighbour_mesh(npep, pose, index),
            ) else {
                continue;
            };
            let mut m = neighbour_mesh(npep, &pose, index);
            // Its peduncle to the target's stem.
            let ntop = pose * Point3::new(0.0, 0.0, npep.shape.top_z() + 0.002);
            let nattach = target_stem.at(ntop.z + uniform(&mut nrng, 0.03, 0.08));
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

        // A stem of the row crossing in front of the target.
        if orng.random::<f64>() < g.crossing_stem_probability && drawn - view0.occlusion() > 0.08 {
            let gap = uniform(&mut orng, 0.01, 0.05);
            let slant = uniform(&mut orng, 5.0f64, 20.0).to_radians().tan()
                * if orng.random::<bool>() { 1.0 } else { -1.0 };
            let radius = uniform(&mut orng, 0.005, 0.008);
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
            stem.add(&mut row, 12, 48);
            view0.commit(&local(s));
        }

        // Leaves hanging in front of the target until the drawn occlusion.
        let mut occluders = 0;
        while view0.occlusion() < drawn - 0.01 && occluders < 4 {
            occluders += 1;
            let look = (orng.random::<u32>() % LOOKS as u32) as u8;
            let psi = uniform(&mut orng, -75f64, 75.0).to_radians();
            let gap = uniform(&mut orng, 0.005, 0.04);
            let along = uniform(&mut orng, -0.25, 0.25);
            let tilt_up = uniform(&mut orng, -0.35, 0.35);
            let node_z = centre.z + uniform(&mut orng, 0.06, 0.22);
            let ped_r = uniform(&mut orng, 0.0012, 0.0022);
            let shape = Leaf::sample(
                &mut orng,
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
            let up =
                unit(Rotation3::from_axis_angle(&Unit::new_normalize(axis), tilt_up) * -cam0_dir);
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
            let node = target_stem.at(node_z);
            let with_petiole = |leaf: &Leaf, nu: usize, nv: usize| {
                let mut m = Mesh::default();
                leaf.add(&mut m, nu, nv);
                let b = leaf.base;
                let lift = Vector3::new(b.x, b.y, node.z.max(top.z + 0.02));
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
        let occlusion_placed = view0.occlusion();

        // Natural leaves: on the target's stem (sway with it) and on the
        // row's stems; none in front of the target from viewpoint 0 (the
        // occluders above are those) or inside a fruit.
        let depth0 = view0.depth_of(&centre);
        let keep_out = |pts: &[Vector3<f64>]| {
            fruits.clear_of(pts, 0.004)
                && !pts.iter().any(|p| {
                    view0.in_front(p, depth0, 12.0)
                        || lenses
                            .iter()
                            .any(|w| near_lens(&(w * Point3::from(*p)), tan_x, tan_y))
                })
        };
        let local_centre = centre;
        let mut lrng = stream(seed, id, Purpose::GhPlant, 1);
        grow_leaves(
            &mut lrng,
            g,
            &NodeLeaves {
                stem: &target_stem,
                first_z: floor_z + LEAF_FLOOR_M,
                top_z: canopy_top,
            },
            &frusta,
            &local_centre,
            &keep_out,
            &mut plant,
        );
        target_stem.add(&mut plant, 12, 64);

        // The rest of the double row and the next one.
        let mut rrng = stream(seed, id, Purpose::GhPlant, 2);
        let mut others: Vec<RowFruit> = Vec::new();
        let cluster: Vec<(Vector3<f64>, f64)> = fruits
            .placed
            .iter()
            .map(|f| (f.pose.translation.vector, f.hull.max_radius()))
            .collect();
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
                        let class = weighted(&mut prng, &g.neighbour_class_weights) as u8 + 1;
                        let fruit = Pepper::sample(&mut prng, id, pepper.variety, class, params);
                        let bound = fruit.shape.radius.max(fruit.shape.half_height) * 1.1;
                        let c = stem.at(z)
                            + Vector3::new(side.cos(), side.sin(), 0.0)
                                * (stem.radius + bound + 0.01);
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
                            && !probes.iter().any(|p| {
                                view0.in_front(p, depth0, 12.0)
                                    || lenses
                                        .iter()
                                        .any(|w| near_lens(&(w * Point3::from(*p)), tan_x, tan_y))
                            });
                        if !clear {
                            continue;
                        }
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
                    &frusta,
                    &local_centre,
                    &clear_of_fruit,
                    &mut row,
                );
                let near = (stem.at(centre.z) - local_centre).norm() < 1.0;
                if near {
                    stem.add(&mut row, 10, 40);
                } else {
                    stem.add(&mut row, 5, 12);
                }
            }
        }
        // Heating-pipe rails (51 mm tubes 10 cm above the floor, 0.6 m
        // apart) in the aisles.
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
                        &mut row,
                        8,
                        40,
                        Material::Structure,
                        |t| Vector3::new(x, -5.0 + 10.0 * t, z),
                        |_| 0.0255,
                    );
                }
            }
        }

        // Light.
        let (_, extinction) = canopy_density(g, canopy_top - floor_z - LEAF_FLOOR_M);
        let mut light_rng = stream(seed, id, Purpose::GhLight, 0);
        let light =
            SessionLight::sample(&mut light_rng, g, front_x, floor_z, canopy_top, extinction);
        let illuminant = if light.sunny {
            let sun = light.sun * light.sun_dir.z.max(0.05) * light.mean_gap;
            (light.sun_colour * sun + light.sky_colour * light.sky) / (sun + light.sky)
        } else {
            light.sky_colour
        };
        let white_balance = white_balance(
            &mut light_rng,
            params.difficulty.white_balance_sigma,
            &illuminant,
        );
        let mut he = stream(seed, id, Purpose::GhLight, 1);
        let dt = Vector3::new(normal(&mut he), normal(&mut he), normal(&mut he))
            * g.hand_eye_translation_sigma_m;
        let dr = Vector3::new(normal(&mut he), normal(&mut he), normal(&mut he))
            * (g.hand_eye_rotation_sigma_deg.to_radians() / 3f64.sqrt());
        let hand_eye =
            Isometry3::from_parts(Translation3::from(dt), UnitQuaternion::from_scaled_axis(dr));

        Self {
            pepper,
            aim,
            pepper_pose,
            neighbours,
            others,
            plant,
            target_tris,
            row,
            leaves: looks,
            stem: stem_colour,
            pivot: attach,
            light,
            white_balance,
            hand_eye,
            occlusion_drawn: drawn,
            occlusion_placed,
        }
    }

    /// The maturity classes of the neighbours, by label index.
    pub fn neighbour_classes(&self) -> Vec<u8> {
        self.neighbours.iter().map(|n| n.pepper.class).collect()
    }
}

/// Whether a camera-frame point is where the camera and the arm's wrist
/// are, or within 12 cm in front of the lens: a leaf there would have been
/// pushed aside by the arm.
fn near_lens(p: &Point3<f64>, tan_x: f64, tan_y: f64) -> bool {
    let z = p.z;
    (-0.08..0.12).contains(&z)
        && p.x.abs() < 0.06 + z.max(0.0) * tan_x
        && p.y.abs() < 0.05 + z.max(0.0) * tan_y
}

/// The neighbours' peppers (count and classes from their weights), each
/// from its own stream, with their hulls.
fn sample_neighbours(seed: u64, target: &Pepper, params: &SimParams) -> Vec<(Pepper, Hull)> {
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
    g: &crate::params::Greenhouse,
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

/// Grows a stem's leaves node by node: two per node (golden-angle
/// phyllotaxis), each on a petiole rising 15-55 degrees, a blade whose
/// angle, droop, fold and twist are drawn; a leaf is kept when some camera
/// may see it or it lies within [`LOCAL_RADIUS_M`] of the target (then
/// finely meshed), and `keep_out` allows its points.
fn grow_leaves(
    rng: &mut impl Rng,
    g: &crate::params::Greenhouse,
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn canopy_density_by_hand() {
        // Leaves 10-25 cm: E[L^2] = (0.01 + 0.025 + 0.0625) / 3 = 0.0325,
        // blade 0.70 x 0.475 x 0.0325 = 0.010806 m2, two per node every 7 cm:
        // 0.30875 m2 per stem metre; 8 stems per metre of double row.
        let g = crate::params::Greenhouse::default();
        let (lai, extinction) = canopy_density(&g, 2.5);
        let per_row_metre = 0.30875 * 8.0 * 2.5;
        assert!((lai - per_row_metre / 1.6).abs() < 0.01, "{lai}");
        assert!((extinction - 0.5 * per_row_metre / (0.72 * 2.5)).abs() < 0.01);
        // Sweet-pepper crops in Dutch glasshouses: LAI 3-4.
        assert!((3.0..4.5).contains(&lai), "{lai}");
    }
}
