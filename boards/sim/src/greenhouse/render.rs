//! Rendering one view of a greenhouse shot: the camera at its true pose
//! (reported pose x arm error x hand-eye error), the plant swayed for this
//! view, sunlight through the roof and canopy with hard shadows, skylight,
//! gloss and translucent leaves, auto exposure metered on the frame, the
//! lab's colour sensor, and the D435's depth in sunlight; plus the view's
//! truth (labels, visible fraction, neighbours, true poses).

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use pepper_core::camera::Distortion;
use pepper_formats::dataset::{PoseRecord, View, ViewTruth, label};

use super::scene::{GreenhouseScene, LOCAL_RADIUS_M};
use crate::mesh::{Material, Mesh};
use crate::params::SimParams;
use crate::pepper::ripeness;
use crate::raster::{NO_TRIANGLE, ZBuffer};
use crate::render::{
    DepthConditions, Rendered, ShadowMap, arm_camera, blur, colour_sensor, depth_sensor,
};
use crate::rig::Rig;
use crate::rng::{PixelNoise, Purpose, normal, stream};

/// Shadow-map resolution: 1024² over 1.1 m, about 1 mm texels.
const SHADOW_RES: usize = 1024;
/// Sky-map resolution: 256² over 1.1 m, about 4 mm texels.
const SKY_RES: usize = 256;

/// The shot's light maps: the sun's shadow map and the sky's (from the
/// middle of the aisle's sky slot) of the geometry within
/// [`LOCAL_RADIUS_M`] of the target; farther leaves shade through the leaf
/// medium.
pub struct LightMaps {
    /// The sun's (about 1 mm texels); `None` under an overcast sky.
    pub sun: Option<ShadowMap>,
    /// The sky's (about 4 mm texels, read with a soft filter).
    pub sky: ShadowMap,
}

/// Renders the shot's light maps.
pub fn light_maps(scene: &GreenhouseScene) -> LightMaps {
    let c = scene.pepper_pose.translation.vector;
    let near = |m: &Mesh| Mesh {
        pos: m.pos.clone(),
        tris: (0..m.tris.len())
            .filter(|&t| {
                let [a, b, cc] = m.tris[t].map(|i| m.pos[i as usize]);
                ((a + b + cc) / 3.0 - c).norm() < LOCAL_RADIUS_M
            })
            .map(|t| m.tris[t])
            .collect(),
        ..Mesh::default()
    };
    let (plant, row) = (near(&scene.plant), near(&scene.row));
    let meshes = [&plant, &row];
    let half = LOCAL_RADIUS_M + 0.05;
    let sun = scene
        .light
        .sunny
        .then(|| ShadowMap::covering(&meshes, scene.light.sun_dir, c, SHADOW_RES, half));
    let (towards, _) = scene.light.sky_slot(c.z);
    let sky = ShadowMap::covering(&meshes, towards, c, SKY_RES, half);
    LightMaps { sun, sky }
}

/// The part of the ray `p + t s` (unit `s`) inside the sphere at `c` of
/// radius `r`, as `(t_in, t_out)` (empty when it misses).
fn sphere_span(p: &Vector3<f64>, s: &Vector3<f64>, c: &Vector3<f64>, r: f64) -> (f64, f64) {
    let oc = p - c;
    let b = oc.dot(s);
    let disc = b * b - (oc.norm_squared() - r * r);
    if disc <= 0.0 {
        return (0.0, 0.0);
    }
    let q = disc.sqrt();
    ((-b - q).max(0.0), (-b + q).max(0.0))
}

/// The plant's sway at one view: a rotation about the pivot and a shift.
pub fn sway(
    scene: &GreenhouseScene,
    rng: &mut impl rand::Rng,
    params: &SimParams,
) -> Isometry3<f64> {
    let g = &params.greenhouse;
    let dr = Vector3::new(normal(rng), normal(rng), normal(rng))
        * (g.sway_rotation_sigma_deg.to_radians() / 3f64.sqrt());
    let dt = Vector3::new(normal(rng), normal(rng), normal(rng)) * g.sway_translation_sigma_m;
    let p = scene.pivot;
    Isometry3::from_parts(
        Translation3::from(p + dt),
        UnitQuaternion::from_scaled_axis(dr),
    ) * Isometry3::from_parts(Translation3::from(-p), UnitQuaternion::identity())
}

/// The plant's motion at viewpoint `viewpoint` of acquisition `shot` (0
/// for the main set, 1 + k for repetition k): a point of the plant at rest
/// at `p` is at `motion * p` in that view.
pub fn view_motion(
    scene: &GreenhouseScene,
    seed: u64,
    shot: u64,
    viewpoint: u8,
    params: &SimParams,
) -> Isometry3<f64> {
    let index = shot * 16 + viewpoint as u64;
    sway(
        scene,
        &mut stream(seed, scene.pepper.id, Purpose::GhView, index + 2000),
        params,
    )
}

/// What a pixel's surface is made of.
struct Surface {
    albedo: Vector3<f64>,
    specular: f64,
    shininess: f64,
    transmit: Vector3<f64>,
    smooth: bool,
    label: u8,
}

/// A smooth 3-D value noise in -1..1 (cells of `cell` metres): the
/// mottling of a leaf blade's colour.
fn mottle(p: &Vector3<f64>, cell: f64) -> f64 {
    let q = p / cell;
    let (i, j, k) = (q.x.floor(), q.y.floor(), q.z.floor());
    let (fx, fy, fz) = (q.x - i, q.y - j, q.z - k);
    let s = |t: f64| t * t * (3.0 - 2.0 * t);
    let (sx, sy, sz) = (s(fx), s(fy), s(fz));
    let hash = |a: i64, b: i64, c: i64| {
        let mut z = (a as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
            ^ (b as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F)
            ^ (c as u64).wrapping_mul(0x1656_67B1_9E37_79F9);
        z = (z ^ (z >> 31)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z ^= z >> 29;
        (z >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    };
    let (i, j, k) = (i as i64, j as i64, k as i64);
    let lerp = |a: f64, b: f64, t: f64| a + (b - a) * t;
    let plane = |k: i64| {
        lerp(
            lerp(hash(i, j, k), hash(i + 1, j, k), sx),
            lerp(hash(i, j + 1, k), hash(i + 1, j + 1, k), sx),
            sy,
        )
    };
    lerp(plane(k), plane(k + 1), sz)
}

fn surface(
    scene: &GreenhouseScene,
    mat: Material,
    attr: f64,
    front: bool,
    rest: &Vector3<f64>,
) -> Surface {
    let pepper_wall = |p: &crate::pepper::Pepper, label: u8| {
        let r = ripeness(attr, p.threshold, p.band);
        Surface {
            albedo: p.look.green * (1.0 - r) + p.look.ripe * r,
            specular: p.look.specular,
            shininess: p.look.shininess,
            transmit: Vector3::zeros(),
            smooth: true,
            label,
        }
    };
    let matte = |albedo: Vector3<f64>, specular: f64, label: u8| Surface {
        albedo,
        specular,
        shininess: 15.0,
        transmit: Vector3::zeros(),
        smooth: false,
        label,
    };
    match mat {
        Material::Pepper => pepper_wall(&scene.pepper, label::TARGET),
        Material::Calyx => matte(scene.pepper.look.calyx, 0.08, label::TARGET_CALYX),
        Material::Peduncle => matte(scene.stem, 0.05, label::TARGET_CALYX),
        Material::Neighbour(k) => {
            pepper_wall(&scene.neighbours[k as usize].pepper, label::NEIGHBOUR + k)
        }
        Material::NeighbourCalyx(k) => matte(
            scene.neighbours[k as usize].pepper.look.calyx,
            0.08,
            label::NEIGHBOUR_CALYX,
        ),
        Material::Stem => matte(scene.stem, 0.05, label::STEM),
        Material::Fruit(k) => pepper_wall(&scene.others[k as usize].pepper, label::OTHER_FRUIT),
        Material::FruitCalyx(k) => matte(
            scene.others[k as usize].pepper.look.calyx,
            0.08,
            label::OTHER_FRUIT,
        ),
        Material::Structure => Surface {
            albedo: Vector3::repeat(0.4),
            specular: 0.35,
            shininess: 30.0,
            transmit: Vector3::zeros(),
            smooth: true,
            label: label::OTHER,
        },
        Material::Leaf(li) => {
            let look = &scene.leaves[li as usize];
            let mut a = if front { look.upper } else { look.lower };
            if attr.abs() < 0.05 {
                a *= 1.3;
            }
            // Blades are lighter along the midrib, darker towards the
            // margin, and mottled (±12 % over 1.5 cm, ±6 % over 5 mm).
            a *= (1.0 - 0.15 * attr * attr)
                * (1.0 + 0.12 * mottle(rest, 0.015) + 0.06 * mottle(rest, 0.005));
            Surface {
                albedo: a,
                specular: if front { look.specular } else { 0.03 },
                shininess: if front { look.shininess } else { 10.0 },
                transmit: look.transmit,
                smooth: false,
                label: label::LEAF,
            }
        }
    }
}

/// Per pixel, what the depth sensor needs besides depth: the cosine of
/// incidence, the share of full sun on the surface, a smooth surface, the
/// label.
struct PixelFacts {
    z: Vec<f32>,
    cos_incidence: Vec<f32>,
    sun: Vec<f32>,
    smooth: Vec<bool>,
}

/// Foreground structures narrower than `width` pixels along a row or a
/// column: runs of continuous depth (steps under 1.5 cm) with farther
/// surfaces (or nothing) on both sides.
fn thin_structures(z: &[f32], w: usize, h: usize, width: usize) -> Vec<bool> {
    let mut thin = vec![false; w * h];
    let far = |a: f32, b: f32| a <= 0.0 || a > b + 0.015;
    let scan = |len: usize, at: &dyn Fn(usize) -> usize, thin: &mut Vec<bool>| {
        let mut start = 0;
        while start < len {
            let mut end = start + 1;
            while end < len {
                let (a, b) = (z[at(end - 1)], z[at(end)]);
                if a <= 0.0 || b <= 0.0 || (a - b).abs() >= 0.015 {
                    break;
                }
                end += 1;
            }
            let zs = z[at(start)];
            if zs > 0.0 && end - start < width {
                let before = start == 0 || far(z[at(start - 1)], zs);
                let after = end == len || far(z[at(end)], z[at(end - 1)]);
                if before && after {
                    for i in start..end {
                        thin[at(i)] = true;
                    }
                }
            }
            start = end;
        }
    };
    for y in 0..h {
        scan(w, &|x| y * w + x, &mut thin);
    }
    for x in 0..w {
        scan(h, &|y| y * w + x, &mut thin);
    }
    thin
}

/// Renders viewpoint `viewpoint` of a greenhouse scene. `shot` numbers the
/// acquisition (0 for the main set, 1 + k for repetition k).
#[allow(clippy::too_many_arguments)]
pub fn render_view(
    scene: &GreenhouseScene,
    maps: &LightMaps,
    rig: &Rig,
    viewpoint: u8,
    seed: u64,
    shot: u64,
    params: &SimParams,
) -> Rendered {
    let id = scene.pepper.id;
    let g = &params.greenhouse;
    let index = shot * 16 + viewpoint as u64;
    let mut arm = stream(seed, id, Purpose::GhView, index + 1000);
    let (reported, arm_pose) = arm_camera(scene.aim, rig, viewpoint, &mut arm, params);
    let true_pose = arm_pose * scene.hand_eye;
    let motion = view_motion(scene, seed, shot, viewpoint, params);
    let k = rig.intrinsics;
    let (w, h) = (k.width as usize, k.height as usize);
    let world_to_cam = true_pose.inverse();
    let cam_pos = true_pose.translation.vector;
    let plant_to_cam = world_to_cam * motion;
    let light = &scene.light;

    // Geometry: the plant as swayed, the row as it stands, and the target
    // alone (for its silhouette).
    let project = |mesh: &Mesh, to_cam: &Isometry3<f64>| -> Vec<Option<[f32; 3]>> {
        mesh.pos
            .iter()
            .map(|p| {
                let p = to_cam * Point3::from(*p);
                if p.z < 0.02 {
                    return None;
                }
                let q = Point3::new(p.x as f32, p.y as f32, p.z as f32);
                k.project(&q).map(|(x, y)| [x, y, (1.0 / p.z) as f32])
            })
            .collect()
    };
    let plant_screen = project(&scene.plant, &plant_to_cam);
    let row_screen = project(&scene.row, &world_to_cam);
    let n_plant = scene.plant.tris.len() as u32;
    let mut zb = ZBuffer::new(w, h, true);
    let mut alone = ZBuffer::new(w, h, true);
    for (t, tri) in scene.plant.tris.iter().enumerate() {
        let [a, b, c] = tri.map(|i| plant_screen[i as usize]);
        if let (Some(a), Some(b), Some(c)) = (a, b, c) {
            zb.draw([a, b, c], t as u32, true);
            if t < scene.target_tris {
                alone.draw([a, b, c], t as u32, true);
            }
        }
    }
    for (t, tri) in scene.row.tris.iter().enumerate() {
        let [a, b, c] = tri.map(|i| row_screen[i as usize]);
        if let (Some(a), Some(b), Some(c)) = (a, b, c) {
            zb.draw([a, b, c], n_plant + t as u32, true);
        }
    }

    // Shading.
    let rot = true_pose.rotation.to_rotation_matrix();
    let (fx, fy, ppx, ppy) = (k.fx as f64, k.fy as f64, k.ppx as f64, k.ppy as f64);
    let s = light.sun_dir;
    let centre = scene.pepper_pose.translation.vector;
    let scatter =
        (light.sun * s.z.max(0.0) * light.mean_gap + light.sky) * Vector3::new(0.03, 0.074, 0.018);
    let mut radiance = vec![Vector3::<f64>::zeros(); w * h];
    let mut facts = PixelFacts {
        z: vec![0.0; w * h],
        cos_incidence: vec![0.0; w * h],
        sun: vec![0.0; w * h],
        smooth: vec![false; w * h],
    };
    let mut labels = vec![label::OTHER; w * h];
    let x_far = light.rows.front_x + light.rows.spacing + light.rows.depth;
    for v in 0..h {
        for u in 0..w {
            let i = v * w + u;
            let t = zb.tri[i];
            if alone.tri[i] != NO_TRIANGLE
                && scene.plant.mat[alone.tri[i] as usize] == Material::Pepper
            {
                labels[i] |= label::SILHOUETTE;
            }
            if t == NO_TRIANGLE {
                let dir_cam = match k.model {
                    Distortion::None => {
                        Vector3::new((u as f64 - ppx) / fx, (v as f64 - ppy) / fy, 1.0)
                    }
                    _ => k
                        .deproject(u as f32, v as f32, 1.0)
                        .map(|p| Vector3::new(p.x as f64, p.y as f64, p.z as f64))
                        .unwrap_or(Vector3::new(0.0, 0.0, 1.0)),
                };
                let d = rot * dir_cam;
                let (col, depth) = background(scene, &cam_pos, &d, x_far, &scatter);
                radiance[i] = col;
                facts.z[i] = depth as f32;
                facts.cos_incidence[i] = 1.0;
                continue;
            }
            let (mesh, tri, moved) = if t < n_plant {
                (&scene.plant, t as usize, true)
            } else {
                (&scene.row, (t - n_plant) as usize, false)
            };
            let [b1, b2] = zb.bary[i].map(|b| b as f64);
            let b0 = 1.0 - b1 - b2;
            let [ia, ib, ic] = mesh.tris[tri].map(|x| x as usize);
            let rest = mesh.pos[ia] * b0 + mesh.pos[ib] * b1 + mesh.pos[ic] * b2;
            let n_rest = (mesh.nrm[ia] * b0 + mesh.nrm[ib] * b1 + mesh.nrm[ic] * b2)
                .try_normalize(1e-12)
                .unwrap_or(mesh.face[tri]);
            let (p, mut n, face) = if moved {
                (
                    (motion * Point3::from(rest)).coords,
                    motion.rotation * n_rest,
                    motion.rotation * mesh.face[tri],
                )
            } else {
                (rest, n_rest, mesh.face[tri])
            };
            let view = (cam_pos - p).normalize();
            let front = face.dot(&view) >= 0.0;
            if !front {
                n = -n;
            }
            let attr =
                mesh.attr[ia] as f64 * b0 + mesh.attr[ib] as f64 * b1 + mesh.attr[ic] as f64 * b2;
            let surf = surface(scene, mesh.mat[tri], attr, front, &rest);
            labels[i] |= surf.label;
            let ndl = n.dot(&s);
            // Direct sun: the explicit leaves' shadow (looked up where the
            // point rests), the roof members, the canopy beyond the
            // explicit leaves.
            let sun = match &maps.sun {
                Some(map) if ndl > 0.0 || surf.transmit.x > 0.0 => {
                    let lit = map.lit_bilinear(&rest, ndl);
                    if lit > 0.0 {
                        let skip = sphere_span(&p, &s, &centre, LOCAL_RADIUS_M);
                        light.sun_at(&p, skip, lit)
                    } else {
                        0.0
                    }
                }
                _ => 0.0,
            };
            // Skylight, shaded by the leaves between the point and the sky
            // above the aisle (soft: 4 x 4 samples 3 texels apart, 5 cm).
            let sky_seen = 0.2 + 0.8 * maps.sky.lit_soft(&rest, 1, 3, 0.01);
            // Light scattered by the canopy comes mostly from the sunlit
            // leaves above, and is shaded by the near leaves too.
            let from_above = 0.35 + 0.65 * (0.5 + 0.5 * n.z);
            let mut c = surf.albedo.component_mul(
                &(light.sky_colour * (light.skylight(&p, &n) * sky_seen)
                    + scatter * (from_above * (0.5 + 0.5 * sky_seen))),
            );
            if sun > 0.0 {
                if ndl > 0.0 {
                    c += surf.albedo.component_mul(&light.sun_colour) * (sun * ndl);
                    let half = (s + view).normalize();
                    let nh = n.dot(&half).max(0.0);
                    c += light.sun_colour * (surf.specular * sun * nh.powf(surf.shininess));
                    facts.sun[i] = (sun * ndl / light.sun.max(1e-9)) as f32;
                } else {
                    c += surf.transmit.component_mul(&light.sun_colour) * (sun * -ndl);
                }
            }
            // Glossy reflection of the aisle's sky: Schlick's Fresnel
            // reflectance of a wax surface (n = 1.5, 4 % at normal
            // incidence), scaled by the gloss (a pepper's skin 1).
            let r = n * (2.0 * n.dot(&view)) - view;
            let env = light.sky_radiance(&p, &r);
            if env > 0.0 {
                let fresnel = 0.04 + 0.96 * (1.0 - n.dot(&view).max(0.0)).powi(5);
                let gloss = (surf.specular / 0.4).min(1.0);
                c += light.sky_colour * (gloss * fresnel * env);
            }
            radiance[i] = c;
            facts.z[i] = 1.0 / zb.key[i];
            facts.cos_incidence[i] = face.dot(&view).abs() as f32;
            facts.smooth[i] = surf.smooth;
        }
    }

    let wb = scene.white_balance;
    let exposure = auto_exposure(&radiance, &wb, w, (ppx, ppy), g.auto_exposure_target);
    let gain = wb * exposure;
    let mut img: Vec<[f32; 3]> = radiance
        .iter()
        .map(|c| {
            let c = c.component_mul(&gain);
            [c.x as f32, c.y as f32, c.z as f32]
        })
        .collect();

    // Depth conditions: sunlit surfaces lose the projector's pattern (more
    // noise; holes, most on smooth skin), thin structures fall below the
    // stereo window, glints saturate the imagers.
    let thin = thin_structures(&facts.z, w, h, g.thin_width_px as usize);
    let [hole_smooth, hole_textured] = g.sun_hole_probability.map(|x| x as f32);
    let [thin_shade, thin_sun] = g.thin_hole_probability.map(|x| x as f32);
    let sat = g.saturation_hole_level as f32;
    let mut cond = DepthConditions {
        hole: vec![0.0; w * h],
        sigma_scale: vec![1.0; w * h],
    };
    for i in 0..w * h {
        let sun = facts.sun[i].clamp(0.0, 1.0);
        let mut keep = 1.0
            - sun
                * if facts.smooth[i] {
                    hole_smooth
                } else {
                    hole_textured
                };
        if thin[i] {
            keep *= 1.0 - (thin_shade + (thin_sun - thin_shade) * sun);
        }
        let [r, gg, b] = img[i];
        if 0.2126 * r + 0.7152 * gg + 0.0722 * b > sat {
            keep = 0.0;
        }
        cond.hole[i] = 1.0 - keep;
        cond.sigma_scale[i] = 1.0 + (g.sun_noise_factor as f32 - 1.0) * sun;
    }

    let mut noise = PixelNoise::new(stream(seed, id, Purpose::GhView, index));
    for _ in 0..params.physical.blur_passes {
        blur(&mut img, w, h);
    }
    let rgb = colour_sensor(&img, &mut noise, params);
    let depth = depth_sensor(
        &facts.z,
        &facts.cos_incidence,
        w,
        fx,
        rig.depth_scale,
        &mut noise,
        params,
        Some(&cond),
    );

    // Truth.
    let mask: Vec<u8> = labels
        .iter()
        .map(|&l| {
            if l & !label::SILHOUETTE == label::TARGET {
                255
            } else {
                0
            }
        })
        .collect();
    let target_pixels = mask.iter().filter(|&&m| m != 0).count() as u32;
    let silhouette_pixels = labels
        .iter()
        .filter(|&&l| l & label::SILHOUETTE != 0)
        .count() as u32;
    let c = motion * Point3::from(centre);
    let f32_pose = |t: &Isometry3<f64>| PoseRecord::from_isometry(&nalgebra::convert(*t));
    let truth = ViewTruth {
        target_centre: [c.x as f32, c.y as f32, c.z as f32],
        target_pixels,
        silhouette_pixels,
        visible_fraction: ViewTruth::fraction(target_pixels, silhouette_pixels),
        occlusion_drawn: scene.occlusion_drawn as f32,
        neighbour_classes: scene.neighbour_classes(),
        camera_pose_true: f32_pose(&true_pose),
        plant_motion: f32_pose(&motion),
        labels: Some(labels),
    };
    let view = View {
        viewpoint,
        camera: reported,
        width: w as u32,
        height: h as u32,
        rgb,
        depth,
        truth_mask: Some(mask),
        truth: Some(truth),
    };
    Rendered { view, true_pose }
}

/// The auto exposure's gain: the one at which the centre-weighted mean
/// (Gaussian, sigma a quarter of the width) of the white-balanced
/// luminance, each pixel clipped at 1 as the sensor clips it, is `target`
/// (the fixed point the camera's AE loop settles at; bisection in log gain).
fn auto_exposure(
    radiance: &[Vector3<f64>],
    wb: &Vector3<f64>,
    w: usize,
    (cx, cy): (f64, f64),
    target: f64,
) -> f64 {
    let h = radiance.len() / w;
    let sigma2 = 2.0 * (0.25 * w as f64).powi(2);
    let mut samples = Vec::with_capacity(w * h / 4);
    for v in (0..h).step_by(2) {
        for u in (0..w).step_by(2) {
            let r = radiance[v * w + u].component_mul(wb);
            let y = 0.2126 * r.x + 0.7152 * r.y + 0.0722 * r.z;
            let (du, dv) = (u as f64 - cx, v as f64 - cy);
            samples.push(((-(du * du + dv * dv) / sigma2).exp(), y));
        }
    }
    let total: f64 = samples.iter().map(|(w, _)| w).sum();
    let mean_at = |gain: f64| {
        samples
            .iter()
            .map(|(w, y)| w * (gain * y).min(1.0))
            .sum::<f64>()
            / total
    };
    let (mut lo, mut hi) = ((1e-4f64).ln(), (1e6f64).ln());
    for _ in 0..40 {
        let mid = 0.5 * (lo + hi);
        if mean_at(mid.exp()) < target {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    (0.5 * (lo + hi)).exp()
}

/// What a ray that hits no triangle sees, and its depth (0 for none): the
/// canopy of the rows beyond the modelled ones (as a leaf medium), the
/// floor (foil under the rows, concrete in the aisles) or the roof (glass,
/// the sky through it, the members against it, the sun's disc).
fn background(
    scene: &GreenhouseScene,
    o: &Vector3<f64>,
    d: &Vector3<f64>,
    x_far: f64,
    scatter: &Vector3<f64>,
) -> (Vector3<f64>, f64) {
    let light = &scene.light;
    let (surface_t, is_floor) = if d.z < -1e-9 {
        ((light.floor_z - o.z) / d.z, true)
    } else if d.z > 1e-9 {
        ((light.roof_z - o.z) / d.z, false)
    } else {
        (1e3, false)
    };
    // The rows beyond the modelled ones.
    if d.x > 1e-9 {
        let t0 = ((x_far - o.x) / d.x).max(0.0);
        if t0 < surface_t {
            let len = light.rows.path_length(o, d, t0, surface_t);
            let optical = light.rows.extinction * len / d.norm();
            if optical > std::f64::consts::LN_2 {
                // The first leaves: where half the light is stopped.
                let mut lo = t0;
                let mut hi = surface_t;
                for _ in 0..20 {
                    let mid = 0.5 * (lo + hi);
                    let part =
                        light.rows.extinction * light.rows.path_length(o, d, t0, mid) / d.norm();
                    if part < std::f64::consts::LN_2 {
                        lo = mid;
                    } else {
                        hi = mid;
                    }
                }
                let p = o + d * hi;
                let leaf = scene.leaves[0].upper * 0.5 + scene.leaves[1].lower * 0.5;
                let sun = light.sun_at(&p, (0.0, 0.0), 1.0) * 0.5 * light.sun_dir.z.max(0.0);
                let c = leaf.component_mul(
                    &(light.sky_colour * light.skylight(&p, &-d.normalize())
                        + scatter
                        + light.sun_colour * sun),
                );
                return (c, hi);
            }
        }
    }
    if is_floor {
        let p = o + d * surface_t;
        let albedo = light.floor_at(p.x);
        let sun = light.sun_at(&p, (0.0, 0.0), 1.0) * light.sun_dir.z.max(0.0);
        let sky = light.skylight(&p, &Vector3::z());
        let c = (light.sun_colour * sun + light.sky_colour * sky) * albedo;
        return (c, surface_t);
    }
    // The roof: sky through the glass, or a member seen against it.
    let p = o + d * surface_t;
    let dn = d.normalize();
    let mut c = light.sky_colour * (light.sky * 1.3 * (0.7 + 0.3 * dn.z));
    if light.sunny {
        let angle = dn.dot(&light.sun_dir).clamp(-1.0, 1.0).acos();
        if angle < 0.5 * super::light::SUN_DIAMETER_RAD {
            // The sun's disc: far beyond any exposure.
            c += light.sun_colour * 1e3;
        } else {
            // Glare around it in the glass and the haze.
            c += light.sun_colour * (light.sun * 0.05 * (-angle / 0.08).exp());
        }
    }
    if light.member_at(p.x, p.y) {
        // Bars, gutters and trusses against the sky: lit by the house's
        // inside light only.
        c = Vector3::repeat(0.45) * (light.sky * 0.4);
    }
    (c, 0.0)
}
