//! Rendering one view of a scene as the D435 on the arm sees it: rasterised
//! geometry, shading with shadows, the colour sensor's optics and noise, and
//! the stereo depth's noise and artefacts.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use pepper_core::camera::{DepthCamera, Distortion};
use pepper_core::viewpoint::camera_pose;
use pepper_formats::dataset::{View, ViewMeta};

use crate::colour::SrgbLut;
use crate::mesh::{Material, Mesh};
use crate::params::SimParams;
use crate::pepper::ripeness;
use crate::raster::{NO_TRIANGLE, ZBuffer};
use crate::rig::Rig;
use crate::rng::{PixelNoise, Purpose, normal, stream};
use crate::scene::Scene;

/// An orthographic shadow map along the key light.
pub struct ShadowMap {
    e1: Vector3<f64>,
    e2: Vector3<f64>,
    l: Vector3<f64>,
    centre: Vector3<f64>,
    scale: f64,
    res: usize,
    z: ZBuffer,
}

const SHADOW_RES: usize = 512;
const SHADOW_HALF_M: f64 = 0.25;
const SHADOW_BIAS_M: f32 = 0.003;

impl ShadowMap {
    /// Renders the scene's geometry as seen from the key light.
    pub fn new(scene: &Scene) -> Self {
        Self::covering(
            &[&scene.mesh],
            scene.light.dir,
            scene.target.coords,
            SHADOW_RES,
            SHADOW_HALF_M,
        )
    }

    /// Renders `meshes` as seen from a light in direction `l` (unit, towards
    /// the light) into a `res`² map covering `half_m` around `centre`.
    pub fn covering(
        meshes: &[&Mesh],
        l: Vector3<f64>,
        centre: Vector3<f64>,
        res: usize,
        half_m: f64,
    ) -> Self {
        let helper = if l.z.abs() < 0.9 {
            Vector3::z()
        } else {
            Vector3::x()
        };
        let e1 = l.cross(&helper).normalize();
        let e2 = l.cross(&e1);
        let scale = res as f64 / (2.0 * half_m);
        let mut map = Self {
            e1,
            e2,
            l,
            centre,
            scale,
            res,
            z: ZBuffer::new(res, res, false),
        };
        for mesh in meshes {
            let verts: Vec<[f32; 3]> = mesh.pos.iter().map(|p| map.project(p)).collect();
            for (t, tri) in mesh.tris.iter().enumerate() {
                let v = tri.map(|i| verts[i as usize]);
                map.z.draw(v, t as u32, false);
            }
        }
        map
    }

    /// Where `p` falls in the map: its distance along the light from the
    /// map's centre plane (m) and whether it is inside the map's square.
    pub fn along_light(&self, p: &Vector3<f64>) -> (f64, bool) {
        let [x, y, _] = self.project(p);
        let inside = x >= 0.0 && y >= 0.0 && x < self.res as f32 && y < self.res as f32;
        ((p - self.centre).dot(&self.l), inside)
    }

    fn project(&self, p: &Vector3<f64>) -> [f32; 3] {
        let d = p - self.centre;
        let h = self.res as f64 / 2.0;
        [
            (d.dot(&self.e1) * self.scale + h) as f32,
            (d.dot(&self.e2) * self.scale + h) as f32,
            d.dot(&self.l) as f32,
        ]
    }

    /// Fraction of the key light reaching `p`.
    /// `ndl` is the cosine between the surface normal and the light: the
    /// depth bias grows at grazing light to avoid shadow acne.
    pub fn lit(&self, p: &Vector3<f64>, ndl: f64) -> f64 {
        let [x, y, key] = self.project(p);
        let bias = slope_bias(ndl);
        // 2x2 percentage-closer filter around the sample point.
        let (x0, y0) = ((x - 0.5).floor() as i64, (y - 0.5).floor() as i64);
        let mut lit = 0;
        for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
            let (u, v) = (x0 + dx, y0 + dy);
            if u < 0
                || v < 0
                || u >= self.res as i64
                || v >= self.res as i64
                || self.z.key[v as usize * self.res + u as usize] <= key + bias
            {
                lit += 1;
            }
        }
        lit as f64 / 4.0
    }

    /// As [`ShadowMap::lit`], but the 2x2 samples weighted by where `p`
    /// falls between texels (bilinear), so that a shadow's edge is a ramp
    /// one texel wide instead of a staircase where the map's texels project
    /// long on the surface (the greenhouse's sun on leaves at grazing
    /// incidence).
    pub fn lit_bilinear(&self, p: &Vector3<f64>, ndl: f64) -> f64 {
        self.lit_soft(p, 0, 1, slope_bias(ndl))
    }

    /// Fraction of the light reaching `p` over a percentage-closer filter
    /// of `(2 radius + 2)²` samples `step` texels apart with depth bias
    /// `bias_m`, the outer rows and columns weighted by where `p` falls
    /// between texels (so the result varies smoothly): a soft shadow (the
    /// greenhouse's sky light from above the aisle).
    pub fn lit_soft(&self, p: &Vector3<f64>, radius: i64, step: i64, bias_m: f32) -> f64 {
        let [x, y, key] = self.project(p);
        let (gx, gy) = (x / step as f32 - 0.5, y / step as f32 - 0.5);
        let (x0, y0) = (gx.floor(), gy.floor());
        let (fx, fy) = (gx - x0, gy - y0);
        let n = 2 * radius + 1;
        let weight = |i: i64, f: f32| {
            if i == 0 {
                1.0 - f
            } else if i == n {
                f
            } else {
                1.0
            }
        };
        let (mut lit, mut all) = (0f32, 0f32);
        for j in 0..=n {
            for i in 0..=n {
                let wgt = weight(i, fx) * weight(j, fy);
                let u = (x0 as i64 - radius + i) * step + step / 2;
                let v = (y0 as i64 - radius + j) * step + step / 2;
                all += wgt;
                if u < 0
                    || v < 0
                    || u >= self.res as i64
                    || v >= self.res as i64
                    || self.z.key[v as usize * self.res + u as usize] <= key + bias_m
                {
                    lit += wgt;
                }
            }
        }
        f64::from(lit / all.max(1e-6))
    }
}

/// The depth bias of a shadow-map lookup on a surface at `ndl` (the cosine
/// between its normal and the light): [`SHADOW_BIAS_M`], more at grazing
/// incidence, at most 2 cm.
fn slope_bias(ndl: f64) -> f32 {
    let c = ndl.abs().clamp(0.05, 1.0);
    (SHADOW_BIAS_M as f64 * (1.0 + 2.0 * (1.0 - c * c).sqrt() / c)).min(0.02) as f32
}

/// The commanded camera (what the robot reports, written to the JSON) and
/// the true camera pose (commanded pose plus the arm's repeatability error).
pub fn camera_poses(
    scene: &Scene,
    rig: &Rig,
    viewpoint: u8,
    noise_seed: (u64, u32, u64),
    params: &SimParams,
) -> (DepthCamera, Isometry3<f64>) {
    let (seed, id, shot) = noise_seed;
    let mut rng = stream(seed, id, Purpose::View, shot * 16 + viewpoint as u64 + 1000);
    arm_camera(scene.target, rig, viewpoint, &mut rng, params)
}

/// The commanded camera at `viewpoint` around the aim point `t` (what the
/// robot reports) and the true pose: commanded pose times the arm's error
/// (drawn from `rng`).
pub fn arm_camera(
    t: Point3<f64>,
    rig: &Rig,
    viewpoint: u8,
    rng: &mut impl rand::Rng,
    params: &SimParams,
) -> (DepthCamera, Isometry3<f64>) {
    let vp = rig.viewpoints[viewpoint as usize];
    let commanded = camera_pose(
        Point3::new(t.x as f32, t.y as f32, t.z as f32),
        vp.azimuth_deg,
        vp.tilt_deg,
        vp.distance_m,
    );
    let meta = ViewMeta::from_camera(
        viewpoint,
        &DepthCamera {
            intrinsics: rig.intrinsics,
            depth_scale: rig.depth_scale,
            pose: commanded,
        },
    );
    let reported = meta.camera();
    let ph = &params.physical;
    let dt = Vector3::new(normal(rng), normal(rng), normal(rng)) * ph.arm_translation_sigma_m;
    let dr = Vector3::new(normal(rng), normal(rng), normal(rng))
        * (ph.arm_rotation_sigma_deg.to_radians() / 3f64.sqrt());
    let error = Isometry3::from_parts(Translation3::from(dt), UnitQuaternion::from_scaled_axis(dr));
    let truth: Isometry3<f64> = nalgebra::convert(reported.pose);
    (reported, truth * error)
}

/// Everything a render produces: the view as the robot records it, plus truth.
pub struct Rendered {
    /// The view (colour, depth, ground-truth mask, reported camera).
    pub view: View,
    /// The true camera-to-base pose used to render.
    pub true_pose: Isometry3<f64>,
}

/// Renders viewpoint `viewpoint` of a scene. `shot` numbers the acquisition
/// (0 for the main set, 1 + k for repetition k) so each gets its own noise.
pub fn render_view(
    scene: &Scene,
    shadow: &ShadowMap,
    rig: &Rig,
    viewpoint: u8,
    seed: u64,
    shot: u64,
    params: &SimParams,
) -> Rendered {
    let id = scene.pepper.id;
    let (reported, true_pose) = camera_poses(scene, rig, viewpoint, (seed, id, shot), params);
    let k = rig.intrinsics;
    let (w, h) = (k.width as usize, k.height as usize);
    let world_to_cam = true_pose.inverse();
    let cam_pos = true_pose.translation.vector;
    let mesh = &scene.mesh;

    // Geometry.
    let screen: Vec<Option<[f32; 3]>> = mesh
        .pos
        .iter()
        .map(|p| {
            let p = world_to_cam * Point3::from(*p);
            if p.z < 0.02 {
                return None;
            }
            let q = Point3::new(p.x as f32, p.y as f32, p.z as f32);
            k.project(&q).map(|(x, y)| [x, y, (1.0 / p.z) as f32])
        })
        .collect();
    let mut zb = ZBuffer::new(w, h, true);
    for (t, tri) in mesh.tris.iter().enumerate() {
        let [a, b, c] = tri.map(|i| screen[i as usize]);
        if let (Some(a), Some(b), Some(c)) = (a, b, c) {
            zb.draw([a, b, c], t as u32, true);
        }
    }

    // Shading.
    let light = &scene.light;
    let pepper = &scene.pepper;
    let mut radiance = vec![[0f32; 3]; w * h];
    // Per pixel: the depth of the surface seen and the cosine of its incidence.
    let mut z = vec![0f32; w * h];
    let mut cos_incidence = vec![0f32; w * h];
    let mut mask = vec![0u8; w * h];
    let gain = light.white_balance * light.exposure;
    let rot = true_pose.rotation.to_rotation_matrix();
    let (fx, fy, ppx, ppy) = (k.fx as f64, k.fy as f64, k.ppx as f64, k.ppy as f64);
    for v in 0..h {
        for u in 0..w {
            let i = v * w + u;
            let t = zb.tri[i];
            let (col, zi, ci) = if t == NO_TRIANGLE {
                // Camera-frame ray with z = 1, so the hit parameter is the depth.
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
                let (depth, n, albedo) = scene.room.hit(&cam_pos, &d);
                let ndl = n.dot(&light.dir).max(0.0);
                let irr = light.ambient * (0.6 + 0.2 * (1.0 + n.z)) + light.key * ndl * 0.6;
                (
                    albedo * irr,
                    depth as f32,
                    (n.dot(&d).abs() / d.norm()) as f32,
                )
            } else {
                let t = t as usize;
                let [b1, b2] = zb.bary[i].map(|b| b as f64);
                let b0 = 1.0 - b1 - b2;
                let [ia, ib, ic] = mesh.tris[t].map(|x| x as usize);
                let p = mesh.pos[ia] * b0 + mesh.pos[ib] * b1 + mesh.pos[ic] * b2;
                let mut n = (mesh.nrm[ia] * b0 + mesh.nrm[ib] * b1 + mesh.nrm[ic] * b2)
                    .try_normalize(1e-12)
                    .unwrap_or(mesh.face[t]);
                let view = (cam_pos - p).normalize();
                let front = mesh.face[t].dot(&view) >= 0.0;
                if !front {
                    n = -n;
                }
                let attr = mesh.attr[ia] as f64 * b0
                    + mesh.attr[ib] as f64 * b1
                    + mesh.attr[ic] as f64 * b2;
                let (albedo, spec, shin, transmit) = match mesh.mat[t] {
                    Material::Pepper => {
                        mask[i] = 255;
                        let r = ripeness(attr, pepper.threshold, pepper.band);
                        let a = pepper.look.green * (1.0 - r) + pepper.look.ripe * r;
                        (a, pepper.look.specular, pepper.look.shininess, 0.0)
                    }
                    Material::Calyx => (pepper.look.calyx, 0.08, 20.0, 0.0),
                    Material::Stem => (scene.stem, 0.05, 15.0, 0.0),
                    Material::Leaf(li) => {
                        let look = scene.leaves[li as usize];
                        let mut a = if front { look.upper } else { look.lower };
                        if attr.abs() < 0.06 {
                            a *= 1.35;
                        }
                        (a, 0.12, 25.0, 0.3)
                    }
                    // Greenhouse parts; lab scenes have none.
                    Material::Neighbour(_)
                    | Material::NeighbourCalyx(_)
                    | Material::Peduncle
                    | Material::Structure
                    | Material::Fruit(_)
                    | Material::FruitCalyx(_) => (scene.stem, 0.05, 15.0, 0.0),
                };
                let ndl = n.dot(&light.dir);
                let lit = shadow.lit(&p, ndl);
                let hemi = 0.6 + 0.2 * (1.0 + n.z);
                let mut c = albedo * (light.ambient * hemi + light.key * ndl.max(0.0) * lit);
                if ndl > 0.0 && lit > 0.0 {
                    let half = (light.dir + view).normalize();
                    let nh = n.dot(&half).max(0.0);
                    c += Vector3::repeat(spec * light.key * lit * nh.powf(shin));
                } else if ndl < 0.0 && transmit > 0.0 {
                    c += albedo * (transmit * light.key * -ndl);
                }
                (c, 1.0 / zb.key[i], mesh.face[t].dot(&view).abs() as f32)
            };
            let c = col.component_mul(&gain);
            radiance[i] = [c.x as f32, c.y as f32, c.z as f32];
            z[i] = zi;
            cos_incidence[i] = ci;
        }
    }

    let mut noise = PixelNoise::new(stream(
        seed,
        id,
        Purpose::View,
        shot * 16 + viewpoint as u64,
    ));
    for _ in 0..params.physical.blur_passes {
        blur(&mut radiance, w, h);
    }
    let rgb = colour_sensor(&radiance, &mut noise, params);
    let depth = depth_sensor(
        &z,
        &cos_incidence,
        w,
        k.fx as f64,
        rig.depth_scale,
        &mut noise,
        params,
        None,
    );

    let view = View {
        viewpoint,
        camera: reported,
        width: w as u32,
        height: h as u32,
        rgb,
        depth,
        truth_mask: Some(mask),
        truth: None,
    };
    Rendered { view, true_pose }
}

/// The colour optics' blur: a separable [1 2 1]/4 kernel (edges clamped).
pub(crate) fn blur(img: &mut [[f32; 3]], w: usize, h: usize) {
    let mut tmp = img.to_vec();
    for y in 0..h {
        for x in 0..w {
            let l = img[y * w + x.saturating_sub(1)];
            let c = img[y * w + x];
            let r = img[y * w + (x + 1).min(w - 1)];
            for ch in 0..3 {
                tmp[y * w + x][ch] = 0.25 * l[ch] + 0.5 * c[ch] + 0.25 * r[ch];
            }
        }
    }
    for y in 0..h {
        for x in 0..w {
            let u = tmp[y.saturating_sub(1) * w + x];
            let c = tmp[y * w + x];
            let d = tmp[(y + 1).min(h - 1) * w + x];
            for ch in 0..3 {
                img[y * w + x][ch] = 0.25 * u[ch] + 0.5 * c[ch] + 0.25 * d[ch];
            }
        }
    }
}

/// Shot and read noise on linear values, clipping, sRGB, 8-bit quantisation.
pub(crate) fn colour_sensor(
    radiance: &[[f32; 3]],
    noise: &mut PixelNoise,
    params: &SimParams,
) -> Vec<u8> {
    let lut = SrgbLut::shared();
    let ph = &params.physical;
    let fw = ph.full_well_electrons as f32;
    let read2 = (ph.read_noise_electrons * ph.read_noise_electrons) as f32;
    let scale = params.difficulty.colour_noise_scale as f32;
    let mut out = Vec::with_capacity(radiance.len() * 3);
    for px in radiance {
        for &l in px {
            let e = l.max(0.0) * fw;
            let sigma = (e + read2).sqrt() * scale;
            let n = noise.normal();
            out.push(lut.encode((e + sigma * n) / fw));
        }
    }
    out
}

/// Per-pixel conditions beyond the lab's that change the depth (the
/// greenhouse's sunlight and thin structures).
pub(crate) struct DepthConditions {
    /// A further chance of no depth per pixel (combined with the
    /// grazing-angle holes as independent causes).
    pub hole: Vec<f32>,
    /// Multiplier on the noise standard deviation per pixel.
    pub sigma_scale: Vec<f32>,
}

/// Depth: stereo occlusion, grazing-angle holes, flying pixels, noise that
/// grows with z^2, the minimum range, quantisation to depth units. `z` and
/// `cos_incidence` are per pixel, `w` pixels a row; `extra` adds holes and
/// noise per pixel (the lab has none).
#[allow(clippy::too_many_arguments)]
pub(crate) fn depth_sensor(
    z: &[f32],
    cos_incidence: &[f32],
    w: usize,
    fx: f64,
    depth_scale: f32,
    noise: &mut PixelNoise,
    params: &SimParams,
    extra: Option<&DepthConditions>,
) -> Vec<u16> {
    let ph = &params.physical;
    let h = z.len() / w;
    let occluded = stereo_occlusion(z, w, h, fx * ph.stereo_baseline_m, ph.min_depth_m);
    let [c0, c1] = ph.grazing_hole_cos.map(|c| c as f32);
    let sigma25 = ph.depth_sigma_at_25cm_m as f32;
    let edge = ph.flying_pixel_edge_m as f32;
    let mut out = vec![0u16; w * h];
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            let mut zi = z[i];
            if occluded[i] || zi < ph.min_depth_m as f32 {
                continue;
            }
            let c = cos_incidence[i];
            let mut p_hole = if c <= c0 {
                1.0
            } else if c >= c1 {
                0.0
            } else {
                (c1 - c) / (c1 - c0)
            };
            if let Some(e) = extra {
                p_hole = 1.0 - (1.0 - p_hole) * (1.0 - e.hole[i]);
            }
            let n_hole = noise.uniform();
            if n_hole < p_hole || (zi > 1.0 && n_hole < ph.background_dropout as f32) {
                continue;
            }
            // Flying pixel: mixed with the neighbour across a depth edge.
            let mut far = 0.0f32;
            let mut other = zi;
            let mut consider = |j: usize| {
                let d = (z[j] - zi).abs();
                if d > far {
                    far = d;
                    other = z[j];
                }
            };
            if x > 0 {
                consider(i - 1);
            }
            if x + 1 < w {
                consider(i + 1);
            }
            if y > 0 {
                consider(i - w);
            }
            if y + 1 < h {
                consider(i + w);
            }
            if far > edge && noise.uniform() < ph.flying_pixel_probability as f32 {
                zi += (0.15 + 0.7 * noise.uniform()) * (other - zi);
            }
            let r = zi / 0.25;
            let sigma = match extra {
                Some(e) => sigma25 * e.sigma_scale[i],
                None => sigma25,
            };
            zi += sigma * r * r * noise.normal();
            let d = zi / depth_scale + 0.5;
            if d >= 1.0 && d <= u16::MAX as f32 && zi >= ph.min_depth_m as f32 {
                out[i] = d as u16;
            }
        }
    }
    out
}

/// Pixels the right imager (at +x, `fb` = focal length x baseline) cannot see
/// because something nearer hides them: the D435's invalid band beside
/// foreground edges.
pub(crate) fn stereo_occlusion(
    z: &[f32],
    w: usize,
    h: usize,
    fb: f64,
    min_depth: f64,
) -> Vec<bool> {
    let mut occ = vec![false; w * h];
    if fb <= 0.0 {
        return occ;
    }
    let margin = (fb / min_depth.max(0.05)).ceil() as usize + 2;
    let fb = fb as f32;
    let mut right = vec![f32::INFINITY; w + margin];
    for y in 0..h {
        right.fill(f32::INFINITY);
        let row = &z[y * w..(y + 1) * w];
        let xr = |u: usize| u as f32 - fb / row[u] + margin as f32;
        for u in 0..w {
            if row[u] <= 0.0 {
                continue;
            }
            let a = xr(u);
            let (lo, hi, zz) =
                if u + 1 < w && row[u + 1] > 0.0 && (row[u + 1] - row[u]).abs() < 0.01 {
                    let b = xr(u + 1);
                    (a.min(b), a.max(b), row[u].min(row[u + 1]))
                } else {
                    (a, a, row[u])
                };
            let (lo, hi) = (
                ((lo + 0.5).max(0.0)) as usize,
                (((hi + 0.5).max(0.0)) as usize).min(w + margin - 1),
            );
            for r in &mut right[lo.min(hi)..=hi] {
                *r = r.min(zz);
            }
        }
        for u in 0..w {
            if row[u] <= 0.0 {
                continue;
            }
            let idx = (((xr(u) + 0.5).max(0.0)) as usize).min(w + margin - 1);
            if right[idx] < row[u] - 0.01 {
                occ[y * w + u] = true;
            }
        }
    }
    occ
}
