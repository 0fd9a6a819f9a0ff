//! One bell pepper: a blocky, lobed superquadric body with a calyx, a
//! ripening colour field on it, and its colours.
//!
//! The body is parametrised by the azimuth `theta` around its vertical axis and
//! a meridian angle `phi` from the blossom end (-90 deg) to the top (+90 deg).
//! The meridian is a superellipse (exponent `e > 2` gives the blocky shoulders),
//! tapered towards the bottom, with lobe grooves running top to bottom, a
//! stem cavity on top and lobe "feet" at the bottom.

use std::f64::consts::{FRAC_PI_2, PI, TAU};

use nalgebra::Vector3;
use pepper_core::Variety;
use rand::{Rng, RngExt};

use crate::colour::hsv_to_linear;
use crate::mesh::{Material, Mesh};
use crate::params::SimParams;
use crate::rng::{normal, uniform};

/// Grid resolution of the body (around, along the meridian).
pub const BODY_GRID: (usize, usize) = (120, 60);

/// The ripening field: a sum of von Mises-Fisher bumps on the unit sphere of
/// surface directions, standardised over the surface area.
#[derive(Debug, Clone)]
pub struct ColourField {
    centres: Vec<Vector3<f64>>,
    amplitudes: Vec<f64>,
    kappa: f64,
    mean: f64,
    std: f64,
}

impl ColourField {
    fn sample(rng: &mut impl Rng, bumps: usize, kappa: f64) -> Self {
        let mut centres = Vec::with_capacity(bumps);
        let mut amplitudes = Vec::with_capacity(bumps);
        for _ in 0..bumps.max(1) {
            let v = Vector3::new(normal(rng), normal(rng), normal(rng));
            centres.push(v.try_normalize(1e-12).unwrap_or(Vector3::z()));
            amplitudes.push(normal(rng));
        }
        Self {
            centres,
            amplitudes,
            kappa,
            mean: 0.0,
            std: 1.0,
        }
    }

    /// The standardised field value in direction `d` (unit, pepper frame).
    pub fn value(&self, d: &Vector3<f64>) -> f64 {
        let raw: f64 = self
            .centres
            .iter()
            .zip(&self.amplitudes)
            .map(|(c, a)| a * (self.kappa * (d.dot(c) - 1.0)).exp())
            .sum();
        (raw - self.mean) / self.std
    }
}

/// The blend weight of the ripe colour for field value `f` with threshold `q`
/// and transition half-width `band` (a smoothstep; a hard step when band = 0).
pub fn ripeness(f: f64, q: f64, band: f64) -> f64 {
    if band <= 0.0 {
        return if f >= q { 1.0 } else { 0.0 };
    }
    let t = ((f - (q - band)) / (2.0 * band)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// Shape parameters of one pepper.
#[derive(Debug, Clone)]
pub struct Shape {
    /// Half-width (m).
    pub radius: f64,
    /// Half-height (m).
    pub half_height: f64,
    /// Groove angles (rad), one per lobe boundary.
    pub grooves: Vec<f64>,
    groove_width: Vec<f64>,
    lobe_size: Vec<f64>,
    groove_mid: f64,
    groove_bottom: f64,
    taper: f64,
    e_top: f64,
    e_bottom: f64,
    cavity_depth: f64,
    cavity_radius: f64,
    feet: f64,
    /// Calyx radius (m).
    pub calyx_radius: f64,
    calyx_sepals: u32,
}

fn ang_dist(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(TAU);
    d.min(TAU - d)
}

impl Shape {
    fn sample(rng: &mut impl Rng, p: &SimParams) -> Self {
        let ph = &p.physical;
        let width = uniform(rng, ph.pepper_width_m[0], ph.pepper_width_m[1]);
        // Blocky bell peppers are about as tall as wide.
        let height =
            (width * uniform(rng, 0.9, 1.3)).clamp(ph.pepper_height_m[0], ph.pepper_height_m[1]);
        let lobes = if rng.random::<f64>() < 0.5 { 3 } else { 4 };
        let phase = uniform(rng, 0.0, TAU);
        let mut grooves = Vec::new();
        let mut groove_width = Vec::new();
        let mut lobe_size = Vec::new();
        for k in 0..lobes {
            grooves.push(phase + TAU * k as f64 / lobes as f64 + uniform(rng, -0.18, 0.18));
            groove_width.push(uniform(rng, 0.18, 0.32));
            lobe_size.push(uniform(rng, -0.06, 0.06));
        }
        Self {
            // Lobes bulge a little beyond the base radius: keep the total width.
            radius: width / 2.0 / 1.03,
            half_height: height / 2.0,
            grooves,
            groove_width,
            lobe_size,
            groove_mid: uniform(rng, 0.06, 0.12),
            groove_bottom: uniform(rng, 0.12, 0.22),
            taper: uniform(rng, 0.08, 0.28),
            e_top: uniform(rng, 2.8, 4.0),
            e_bottom: uniform(rng, 2.3, 3.2),
            cavity_depth: uniform(rng, 0.18, 0.3) * height / 2.0,
            cavity_radius: uniform(rng, 0.28, 0.38) * width / 2.0,
            feet: uniform(rng, 0.08, 0.2),
            calyx_radius: uniform(rng, 0.2, 0.28) * width / 2.0,
            calyx_sepals: 5 + (rng.random::<u32>() % 2),
        }
    }

    /// Groove profile at azimuth `theta`: -1 in a groove, 0 on a lobe, plus
    /// the per-lobe size variation.
    fn grooves_at(&self, theta: f64) -> (f64, f64) {
        let mut g = 0.0;
        let mut size = 0.0;
        let n = self.grooves.len();
        for k in 0..n {
            let d = ang_dist(theta, self.grooves[k]) / self.groove_width[k];
            g -= (-d * d).exp();
            // Lobe k lies between groove k and groove k + 1.
            let next = self.grooves[(k + 1) % n] + if k + 1 == n { TAU } else { 0.0 };
            let centre = 0.5 * (self.grooves[k] + next);
            let dc = ang_dist(theta, centre) / 0.7;
            size += self.lobe_size[k] * (-dc * dc).exp();
        }
        (g.max(-1.0), size)
    }

    /// The body surface point at azimuth `theta` and meridian angle `phi`.
    pub fn point(&self, theta: f64, phi: f64) -> Vector3<f64> {
        let (s, c) = phi.sin_cos();
        let e = if s >= 0.0 { self.e_top } else { self.e_bottom };
        let rm = c.abs().powf(2.0 / e);
        let zm = s.signum() * s.abs().powf(2.0 / e);
        let (g, size) = self.grooves_at(theta);
        let below = (-s).max(0.0);
        let depth = self.groove_mid * (1.0 - 0.6 * s.max(0.0)) + self.groove_bottom * below;
        let taper = 1.0 - self.taper * (1.0 - zm) / 2.0;
        let r = self.radius * rm * taper * (1.0 + size + depth * g + 0.03);
        let mut z = self.half_height * zm;
        // Stem cavity on top.
        if s > 0.0 {
            let q = r / self.cavity_radius;
            z -= self.cavity_depth * (-q * q).exp() * s;
        } else {
            // Lobe feet: the grooves rise at the blossom end, the lobes stay low;
            // a small blossom-end dimple in the middle.
            let q = r / (0.35 * self.radius);
            let away = 1.0 - (-q * q).exp();
            z -= self.feet * self.half_height * (1.0 + g) * below.powi(3) * away;
            z += 0.08 * self.half_height * (-q * q).exp() * below;
        }
        Vector3::new(r * theta.cos(), r * theta.sin(), z)
    }

    /// Height of the top surface near the axis (for seating the calyx).
    fn top_at(&self, theta: f64, radius: f64) -> f64 {
        // Find phi whose point has this radius on the top half (bisection).
        let (mut lo, mut hi) = (0.0, FRAC_PI_2);
        for _ in 0..40 {
            let mid = 0.5 * (lo + hi);
            let p = self.point(theta, mid);
            if p.xy().norm() > radius {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        self.point(theta, 0.5 * (lo + hi)).z
    }

    /// Top of the body on its axis (m, pepper frame).
    pub fn top_z(&self) -> f64 {
        self.point(0.0, FRAC_PI_2).z
    }
}

/// Surface colours of one pepper (linear RGB) and its gloss.
#[derive(Debug, Clone, Copy)]
pub struct PepperLook {
    /// Unripe green.
    pub green: Vector3<f64>,
    /// Ripe red or yellow.
    pub ripe: Vector3<f64>,
    /// Calyx green.
    pub calyx: Vector3<f64>,
    /// Specular strength.
    pub specular: f64,
    /// Blinn-Phong exponent.
    pub shininess: f64,
}

/// One simulated pepper.
#[derive(Debug, Clone)]
pub struct Pepper {
    /// Pepper id.
    pub id: u32,
    /// Variety.
    pub variety: Variety,
    /// Maturity class (2..=4; 1..=4 for a greenhouse neighbour).
    pub class: u8,
    /// The true coloured fraction of the body surface.
    pub coloured_fraction: f64,
    /// Shape.
    pub shape: Shape,
    /// Ripening field.
    pub field: ColourField,
    /// Field threshold giving the coloured fraction.
    pub threshold: f64,
    /// Transition half-width (field units).
    pub band: f64,
    /// Colours.
    pub look: PepperLook,
}

/// The coloured-fraction range of a maturity class (paper Table 1; class 1,
/// more than 95 % green, from the paper's section 4), with a 0.5 % margin
/// inside the class boundaries.
pub fn class_fraction_range(class: u8) -> (f64, f64) {
    match class {
        1 => (0.0, 0.045),
        2 => (0.055, 0.495),
        3 => (0.505, 0.945),
        _ => (0.955, 1.0),
    }
}

impl Pepper {
    /// Samples a pepper of a variety and class from its own stream.
    pub fn sample(rng: &mut impl Rng, id: u32, variety: Variety, class: u8, p: &SimParams) -> Self {
        let d = &p.difficulty;
        let (lo, hi) = class_fraction_range(class);
        let coloured_fraction = uniform(rng, lo, hi);
        let shape = Shape::sample(rng, p);
        let field = ColourField::sample(rng, d.field_bumps, d.field_concentration);
        let mut j = |sd: f64| sd * normal(rng);
        let green = hsv_to_linear(
            d.green_hue_deg + j(d.hue_jitter_deg),
            0.78 + j(d.saturation_jitter),
            0.45 + j(d.value_jitter),
        );
        let ripe = match variety {
            Variety::Red => hsv_to_linear(
                d.red_hue_deg + j(d.hue_jitter_deg),
                0.88 + j(d.saturation_jitter),
                0.76 + j(d.value_jitter),
            ),
            Variety::Yellow => hsv_to_linear(
                d.yellow_hue_deg + j(d.hue_jitter_deg),
                0.9 + j(d.saturation_jitter),
                0.9 + j(d.value_jitter),
            ),
        };
        let calyx = hsv_to_linear(
            uniform(rng, 80.0, 100.0),
            uniform(rng, 0.45, 0.65),
            uniform(rng, 0.25, 0.38),
        );
        let look = PepperLook {
            green,
            ripe,
            calyx,
            specular: uniform(rng, 0.25, 0.55),
            shininess: uniform(rng, 40.0, 140.0),
        };
        let mut pepper = Self {
            id,
            variety,
            class,
            coloured_fraction,
            shape,
            field,
            threshold: 0.0,
            band: d.transition_band,
            look,
        };
        pepper.calibrate();
        pepper
    }

    /// Standardises the field over the body's area and finds the threshold
    /// whose mean ripeness over the area equals the coloured fraction.
    fn calibrate(&mut self) {
        let mesh = self.body_mesh();
        let mut w = vec![0.0; mesh.pos.len()];
        for t in 0..mesh.tris.len() {
            let a = mesh.area(t) / 3.0;
            for &v in &mesh.tris[t] {
                w[v as usize] += a;
            }
        }
        let total: f64 = w.iter().sum();
        let f: Vec<f64> = mesh.attr.iter().map(|&a| a as f64).collect();
        let mean = f.iter().zip(&w).map(|(f, w)| f * w).sum::<f64>() / total;
        let var = f
            .iter()
            .zip(&w)
            .map(|(f, w)| (f - mean).powi(2) * w)
            .sum::<f64>()
            / total;
        self.field.mean = mean;
        self.field.std = var.sqrt().max(1e-12);
        let f: Vec<f64> = f.iter().map(|x| (x - mean) / self.field.std).collect();
        let frac = |q: f64| {
            f.iter()
                .zip(&w)
                .map(|(&f, w)| ripeness(f, q, self.band) * w)
                .sum::<f64>()
                / total
        };
        let lo_f = f.iter().cloned().fold(f64::INFINITY, f64::min) - 2.0 * self.band - 1e-6;
        let hi_f = f.iter().cloned().fold(f64::NEG_INFINITY, f64::max) + 2.0 * self.band + 1e-6;
        let (mut lo, mut hi) = (lo_f, hi_f);
        for _ in 0..60 {
            let mid = 0.5 * (lo + hi);
            if frac(mid) > self.coloured_fraction {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        self.threshold = 0.5 * (lo + hi);
    }

    /// The body mesh in the pepper frame (centre at the origin, z up); the
    /// attribute is the standardised ripening field.
    pub fn body_mesh(&self) -> Mesh {
        self.body_mesh_with(BODY_GRID)
    }

    /// [`Pepper::body_mesh`] on a `(around, along)` grid (coarser for fruit
    /// far from the camera).
    pub fn body_mesh_with(&self, (nt, np): (usize, usize)) -> Mesh {
        let mut m = Mesh::default();
        m.add_grid(nt, np, true, Material::Pepper, |u, v| {
            let theta = u * TAU;
            let phi = -FRAC_PI_2 + v * PI;
            let p = self.shape.point(theta, phi);
            let d = p.try_normalize(1e-12).unwrap_or(Vector3::z());
            (p, self.field.value(&d) as f32)
        });
        m
    }

    /// Body plus calyx, in the pepper frame.
    pub fn mesh(&self) -> Mesh {
        self.mesh_with(BODY_GRID, (40, 6))
    }

    /// Body plus calyx on the given grids (body as in
    /// [`Pepper::body_mesh_with`], calyx around and out).
    pub fn mesh_with(&self, body: (usize, usize), (ct, cr): (usize, usize)) -> Mesh {
        let mut m = self.body_mesh_with(body);
        let s = &self.shape;
        let sepals = s.calyx_sepals as f64;
        let mut calyx = Mesh::default();
        calyx.add_grid(ct, cr, true, Material::Calyx, |u, v| {
            let theta = u * TAU;
            let lobe = 0.7 + 0.3 * (0.5 + 0.5 * (sepals * theta).cos()).powf(0.6);
            let r = s.calyx_radius * lobe * v;
            let lift = 0.0015 + 0.006 * (1.0 - v).powi(2);
            let z = s.top_at(theta, r.max(1e-4)) + lift;
            (Vector3::new(r * theta.cos(), r * theta.sin(), z), 0.0)
        });
        m.append(&calyx);
        m
    }

    /// Mean ripeness (the rendered coloured fraction) over `n` area-weighted
    /// random points of the body mesh, interpolating the field as the
    /// renderer does.
    pub fn measured_fraction(&self, rng: &mut impl Rng, n: usize) -> f64 {
        let mesh = self.body_mesh();
        let areas: Vec<f64> = (0..mesh.tris.len()).map(|t| mesh.area(t)).collect();
        let total: f64 = areas.iter().sum();
        let mut cdf = Vec::with_capacity(areas.len());
        let mut acc = 0.0;
        for a in &areas {
            acc += a / total;
            cdf.push(acc);
        }
        let mut sum = 0.0;
        for _ in 0..n {
            let x: f64 = rng.random();
            let t = cdf.partition_point(|&c| c < x).min(areas.len() - 1);
            let (mut a, mut b): (f64, f64) = (rng.random(), rng.random());
            if a + b > 1.0 {
                a = 1.0 - a;
                b = 1.0 - b;
            }
            let [i, j, k] = mesh.tris[t].map(|i| mesh.attr[i as usize] as f64);
            let f = (1.0 - a - b) * i + a * j + b * k;
            sum += ripeness(f, self.threshold, self.band);
        }
        sum / n as f64
    }
}
