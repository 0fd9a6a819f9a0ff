//! The greenhouse scene of one shot, assembled: the target on its stem with 0-4
//! neighbours, the leaves and stems placed in front of it until the drawn
//! occlusion from viewpoint 0 is reached, the rest of its double row, the
//! next double row, the floor's pipe rails, and the session's light,
//! hand-eye error and white balance.

use std::f64::consts::TAU;

use nalgebra::{Isometry3, Point3, Translation3, Unit, UnitQuaternion, Vector3};
use pepper_core::viewpoint::camera_pose;

use super::cluster::{Fruits, Hull, Placed, hang_neighbours, sample_neighbours};
use super::light::{SessionLight, white_balance};
use super::occluders::{cross_stem, hang_leaves};
use super::occlusion::TargetView;
use super::plant::{Frusta, LeafLook, Stem, leaf_look};
use super::row::{NodeLeaves, canopy_density, grow_leaves, grow_rows, pipe_rails};
use crate::colour::hsv_to_linear;
use crate::mesh::{Material, Mesh, add_tube};
use crate::params::SimParams;
use crate::pepper::Pepper;
use crate::rig::Rig;
use crate::rng::{Purpose, beta, normal, stream, uniform};
use crate::scene::TARGET;

/// Leaf looks in a scene's palette.
pub const LOOKS: usize = 32;
/// Radius (m) around the target inside which every leaf is modelled (and
/// casts shadows through the shadow map); beyond it leaves are modelled
/// only where a camera may see them, and the canopy's shade is the leaf
/// medium of [`SessionLight`].
pub const LOCAL_RADIUS_M: f64 = 0.5;
/// Depth of a double row from its aisle face to the far aisle (m), as a
/// share of the row spacing.
pub const ROW_DEPTH_SHARE: f64 = 0.45;
/// How far the plant line lies behind its row's aisle face (m): leaves and
/// fruit reach into the aisle.
const LINE_BEHIND_FACE_M: f64 = 0.12;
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

/// `v` normalised (z for a zero vector).
pub fn unit(v: Vector3<f64>) -> Vector3<f64> {
    v.try_normalize(1e-12).unwrap_or(Vector3::z())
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
        let site = Site::new(rig, aim, centre, floor_z, canopy_top);
        let mut target0 = pepper.mesh();
        target0.transform(&pose0);
        let mut view0 = TargetView::new(&target0, &site.cams[0], &rig.intrinsics);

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

        // Neighbours, then the occluders until the drawn occlusion.
        let candidates = sample_neighbours(seed, &pepper, params);
        let mut fruits = Fruits {
            placed: vec![Placed {
                hull: &target_hull,
                pose: pepper_pose,
            }],
        };
        let neighbours = hang_neighbours(
            seed,
            id,
            g,
            &site,
            &candidates,
            &target_stem,
            drawn,
            &mut view0,
            &mut fruits,
            &mut plant,
        );
        cross_stem(
            &mut orng,
            g,
            &site,
            &target_hull,
            r_p,
            drawn,
            &mut view0,
            &mut row,
        );
        hang_leaves(
            &mut orng,
            g,
            &site,
            (&target_hull, &pose0, r_p, top.z),
            &target_stem,
            &fruits,
            drawn,
            &mut view0,
            &mut plant,
        );
        let occlusion_placed = view0.occlusion();

        // Natural leaves: on the target's stem (sway with it) and on the
        // row's stems; none in front of the target from viewpoint 0 (the
        // occluders above are those) or inside a fruit.
        let depth0 = view0.depth_of(&centre);
        let view_blocked = |p: &Vector3<f64>| view0.in_front(p, depth0, 12.0) || site.at_lens(p);
        let keep_out =
            |pts: &[Vector3<f64>]| fruits.clear_of(pts, 0.004) && !pts.iter().any(view_blocked);
        let mut lrng = stream(seed, id, Purpose::GhPlant, 1);
        grow_leaves(
            &mut lrng,
            g,
            &NodeLeaves {
                stem: &target_stem,
                first_z: floor_z + LEAF_FLOOR_M,
                top_z: canopy_top,
            },
            &site.frusta,
            &centre,
            &keep_out,
            &mut plant,
        );
        target_stem.add(&mut plant, 12, 64);

        // The rest of the double row and the next one, the pipe rails.
        let cluster: Vec<(Vector3<f64>, f64)> = fruits
            .placed
            .iter()
            .map(|f| (f.pose.translation.vector, f.hull.max_radius()))
            .collect();
        let others = grow_rows(
            seed,
            &pepper,
            params,
            &site,
            (stem_x, stem_y),
            &cluster,
            &keep_out,
            &view_blocked,
            &mut row,
        );
        pipe_rails(g, front_x, floor_z, &site.frusta, &mut row);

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

/// Where the target hangs and what the cameras need kept clear: its
/// centre, the floor and canopy heights, the commanded camera poses of the
/// six viewpoints and their view volumes.
pub struct Site {
    /// The target's true centre (base frame).
    pub centre: Vector3<f64>,
    /// Floor height (m).
    pub floor_z: f64,
    /// Canopy top (m).
    pub canopy_top: f64,
    /// Commanded camera-to-base poses by viewpoint.
    pub cams: Vec<Isometry3<f64>>,
    lenses: Vec<Isometry3<f64>>,
    tan: (f64, f64),
    /// The six cameras' view volumes.
    pub frusta: Frusta,
}

impl Site {
    /// The site of a target at `centre` under the rig's viewpoints around
    /// the aim point.
    pub fn new(
        rig: &Rig,
        aim: Point3<f64>,
        centre: Vector3<f64>,
        floor_z: f64,
        canopy_top: f64,
    ) -> Self {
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
        let tan = (
            k.width as f64 / 2.0 / k.fx as f64,
            k.height as f64 / 2.0 / k.fy as f64,
        );
        Self {
            centre,
            floor_z,
            canopy_top,
            lenses: cams.iter().map(|c| c.inverse()).collect(),
            frusta: Frusta::new(&cams, tan.0, tan.1),
            cams,
            tan,
        }
    }

    /// Whether a base-frame point is where a camera and the arm's wrist
    /// are, or within 12 cm in front of a lens.
    pub fn at_lens(&self, p: &Vector3<f64>) -> bool {
        self.lenses
            .iter()
            .any(|w| near_lens(&(w * Point3::from(*p)), self.tan.0, self.tan.1))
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
