//! Plant geometry of the glasshouse row: leaf blades (curled, folded,
//! twisted, with a wavy margin), petioles, main stems in the V system, and
//! which of them any of the six cameras can see.

use std::f64::consts::PI;

use nalgebra::{Isometry3, Point3, Vector3};
use rand::Rng;

use crate::colour::hsv_to_linear;
use crate::mesh::{Material, Mesh, add_tube_ring};
use crate::rng::uniform;

/// Colours and gloss of a greenhouse leaf (linear RGB).
#[derive(Debug, Clone, Copy)]
pub struct LeafLook {
    /// Upper (adaxial) side: dark, glossy.
    pub upper: Vector3<f64>,
    /// Lower side: lighter, matte.
    pub lower: Vector3<f64>,
    /// Transmittance: the yellow-green glow of a leaf lit from behind.
    pub transmit: Vector3<f64>,
    /// Specular strength of the upper side.
    pub specular: f64,
    /// Blinn-Phong exponent of the upper side.
    pub shininess: f64,
}

/// Draws a leaf's look: sweet-pepper leaves are dark green and waxy above
/// (reflectance about 5 % red, 10 % green, 4 % blue), paler below, and
/// transmit about 10 % of green light.
pub fn leaf_look(rng: &mut impl Rng) -> LeafLook {
    let h = uniform(rng, 95.0, 115.0);
    let s = uniform(rng, 0.6, 0.8);
    let v = uniform(rng, 0.26, 0.4);
    let t = uniform(rng, 0.8, 1.2);
    LeafLook {
        upper: hsv_to_linear(h, s, v),
        lower: hsv_to_linear(h - 8.0, s * 0.7, v * 1.35),
        transmit: Vector3::new(0.035, 0.11, 0.012) * t,
        specular: uniform(rng, 0.08, 0.22),
        shininess: uniform(rng, 25.0, 70.0),
    }
}

/// One leaf blade.
#[derive(Debug, Clone, Copy)]
pub struct Leaf {
    /// Where the blade starts (the petiole's end).
    pub base: Vector3<f64>,
    /// Unit direction of the midrib at the base.
    pub axis: Vector3<f64>,
    /// Unit normal of the upper side at the base (perpendicular to `axis`).
    pub up: Vector3<f64>,
    /// Blade length (m).
    pub length: f64,
    /// Blade width (m).
    pub width: f64,
    /// Total bend of the midrib towards the lower side (rad): a drooping tip.
    pub droop: f64,
    /// Cross curvature (1/m): the halves rise towards the upper side by
    /// `fold * across^2` (negative: a convex blade).
    pub fold: f64,
    /// Twist about the midrib from base to tip (rad).
    pub twist: f64,
    /// Amplitude of the wavy margin (m).
    pub wave: f64,
    /// Index of its look in the scene's leaf palette.
    pub look: u8,
}

/// A frame along the midrib: position, tangent, upper normal.
type Station = (Vector3<f64>, Vector3<f64>, Vector3<f64>);

impl Leaf {
    /// Draws a leaf's shape around a given base, axis and upper normal.
    pub fn sample(
        rng: &mut impl Rng,
        base: Vector3<f64>,
        axis: Vector3<f64>,
        up: Vector3<f64>,
        length_m: [f64; 2],
        look: u8,
    ) -> Self {
        let length = uniform(rng, length_m[0], length_m[1]);
        Self {
            base,
            axis,
            up,
            length,
            width: length * uniform(rng, 0.4, 0.55),
            droop: uniform(rng, 0.2, 1.3),
            fold: uniform(rng, -6.0, 14.0) * 0.15 / length,
            twist: uniform(rng, -0.6, 0.6),
            wave: uniform(rng, 0.0, 0.004),
            look,
        }
    }

    /// Stations along the midrib, `n + 1` of them.
    fn stations(&self, n: usize) -> Vec<Station> {
        let mut out = Vec::with_capacity(n + 1);
        let mut p = self.base;
        let step = self.length / n as f64;
        for i in 0..=n {
            let u = i as f64 / n as f64;
            let theta = self.droop * u;
            let t = self.axis * theta.cos() - self.up * theta.sin();
            let up0 = self.up * theta.cos() + self.axis * theta.sin();
            let tau = self.twist * u;
            let up = up0 * tau.cos() + t.cross(&up0) * tau.sin();
            out.push((p, t, up));
            // Midpoint rule for the next station.
            let tm = self.droop * (u + 0.5 / n as f64);
            p += (self.axis * tm.cos() - self.up * tm.sin()) * step;
        }
        out
    }

    /// Half the blade's width at `u` (0 base, 1 tip): an ovate blade with an
    /// acuminate tip, widest a third of the way up.
    fn half_width(&self, u: f64) -> f64 {
        0.5 * self.width * (PI * u.powf(0.7)).sin().max(0.0).powf(0.8)
    }

    /// The blade point at `u` along and `s` (-1..1) across.
    fn point(&self, st: &Station, u: f64, s: f64) -> Vector3<f64> {
        let (c, t, up) = st;
        let side = up.cross(t);
        let across = s * self.half_width(u);
        let lift = self.fold * across * across
            + self.wave * s * s * (2.0 * PI * 4.0 * u + 1.7 * self.look as f64).sin();
        c + side * across + up * lift
    }

    /// Adds the blade to `mesh` as an `nu x nv` grid (the upper side faces
    /// the triangles' normals; the attribute is the across coordinate, 0 on
    /// the midrib).
    pub fn add(&self, mesh: &mut Mesh, nu: usize, nv: usize) {
        let st = self.stations(nu);
        mesh.add_grid(nu, nv, false, Material::Leaf(self.look), |u, v| {
            let i = ((u * nu as f64).round() as usize).min(nu);
            let s = 2.0 * v - 1.0;
            (self.point(&st[i], u, s), s as f32)
        });
    }

    /// A few points on the blade (for collision and visibility tests).
    pub fn sample_points(&self) -> Vec<Vector3<f64>> {
        let n = 8;
        let st = self.stations(n);
        let mut out = Vec::with_capacity(3 * (n + 1));
        for (i, station) in st.iter().enumerate() {
            let u = i as f64 / n as f64;
            for s in [-1.0, 0.0, 1.0] {
                out.push(self.point(station, u, s));
            }
        }
        out
    }

    /// Centre and radius of a sphere around the blade.
    pub fn bounds(&self) -> (Vector3<f64>, f64) {
        let pts = self.sample_points();
        let c = pts.iter().sum::<Vector3<f64>>() / pts.len() as f64;
        let r = pts.iter().map(|p| (p - c).norm()).fold(0.0, f64::max);
        (c, r)
    }
}

/// Adds a petiole (or any thin stalk) from `a` to `b` sagging by `sag`
/// metres in the middle, radius `r`, as material `mat`; `fine` for one
/// near the cameras (8 sides, 5 segments; else 4 and 2).
pub fn add_stalk(
    mesh: &mut Mesh,
    a: Vector3<f64>,
    b: Vector3<f64>,
    (sag, r): (f64, f64),
    mat: Material,
    fine: bool,
) {
    let mid = (a + b) / 2.0 - Vector3::z() * sag;
    let (ring, segments) = if fine { (8, 5) } else { (4, 2) };
    add_tube_ring(
        mesh,
        ring,
        segments,
        mat,
        |t| a * (1.0 - t) * (1.0 - t) + mid * 2.0 * t * (1.0 - t) + b * t * t,
        |t| r * (1.0 + 0.25 * (1.0 - t)),
    );
}

/// A main stem: a slightly bowed line through `anchor` leaning by `lean`
/// (a horizontal offset per metre of height), from `z[0]` to `z[1]`.
#[derive(Debug, Clone, Copy)]
pub struct Stem {
    /// A point on the stem (base frame).
    pub anchor: Vector3<f64>,
    /// Horizontal offset per metre of height.
    pub lean: Vector3<f64>,
    /// Bow amplitude (m) and phase (rad) of its gentle S-shape.
    pub bow: (f64, f64),
    /// Radius (m).
    pub radius: f64,
    /// Lowest and highest z (m).
    pub z: [f64; 2],
}

impl Stem {
    /// The stem's centre at height `z`.
    pub fn at(&self, z: f64) -> Vector3<f64> {
        let (a, ph) = self.bow;
        let dz = z - self.anchor.z;
        let wiggle = a * ((2.0 * PI * dz / 1.3 + ph).sin() - ph.sin());
        Vector3::new(
            self.anchor.x + self.lean.x * dz + wiggle,
            self.anchor.y + self.lean.y * dz + 0.5 * wiggle,
            z,
        )
    }

    /// Adds the stem to `mesh` with `ring` sides and `segments` along.
    pub fn add(&self, mesh: &mut Mesh, ring: usize, segments: usize) {
        let [z0, z1] = self.z;
        add_tube_ring(
            mesh,
            ring,
            segments,
            Material::Stem,
            |t| self.at(z0 + (z1 - z0) * t),
            |_| self.radius,
        );
    }
}

/// The six cameras' view volumes (commanded poses), to leave out leaves
/// no camera can see.
pub struct Frusta {
    cams: Vec<Isometry3<f64>>,
    tan_x: f64,
    tan_y: f64,
}

impl Frusta {
    /// Frusta of camera-to-base poses with half-angle tangents `tan_x`, `tan_y`
    /// (a margin is added for the arm's and hand-eye errors and sway).
    pub fn new(poses: &[Isometry3<f64>], tan_x: f64, tan_y: f64) -> Self {
        Self {
            cams: poses.iter().map(|p| p.inverse()).collect(),
            tan_x: tan_x * 1.08,
            tan_y: tan_y * 1.08,
        }
    }

    /// Whether any camera may see part of a sphere.
    pub fn sees(&self, c: &Vector3<f64>, r: f64) -> bool {
        self.cams.iter().any(|w| {
            let p = w * Point3::from(*c);
            p.z > -r
                && p.x.abs() <= p.z.max(0.0) * self.tan_x + r * 1.5
                && p.y.abs() <= p.z.max(0.0) * self.tan_y + r * 1.5
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_flat_leaf_has_its_size_and_faces_up() {
        let leaf = Leaf {
            base: Vector3::zeros(),
            axis: Vector3::x(),
            up: Vector3::z(),
            length: 0.2,
            width: 0.09,
            droop: 0.0,
            fold: 0.0,
            twist: 0.0,
            wave: 0.0,
            look: 0,
        };
        let mut m = Mesh::default();
        leaf.add(&mut m, 40, 8);
        let (lo, hi) = m.pos.iter().fold(
            (Vector3::repeat(f64::MAX), Vector3::repeat(f64::MIN)),
            |(lo, hi), p| (lo.inf(p), hi.sup(p)),
        );
        assert!((hi.x - lo.x - 0.2).abs() < 1e-9);
        assert!((hi.y - lo.y - 0.09).abs() < 0.002, "{}", hi.y - lo.y);
        assert!(hi.z.abs() < 1e-12 && lo.z.abs() < 1e-12);
        // Blade area of the ovate profile: the integral of
        // sin(pi u^0.7)^0.8 over 0..1, 0.70, times length x width.
        let area: f64 = (0..m.tris.len()).map(|t| m.area(t)).sum();
        assert!((area / (0.2 * 0.09) - 0.70).abs() < 0.01, "{area}");
        assert!(m.face.iter().all(|n| n.z > 0.99));
    }

    #[test]
    fn droop_bends_the_tip_down_and_keeps_the_length() {
        let leaf = Leaf {
            base: Vector3::zeros(),
            axis: Vector3::x(),
            up: Vector3::z(),
            length: 0.2,
            width: 0.09,
            droop: PI / 2.0,
            fold: 0.0,
            twist: 0.0,
            wave: 0.0,
            look: 0,
        };
        let st = leaf.stations(200);
        let tip = st[200].0;
        // A quarter circle of length 0.2: radius 0.2 / (pi/2).
        let r = 0.2 / (PI / 2.0);
        assert!(
            (tip.x - r).abs() < 1e-4 && (tip.z + r).abs() < 1e-4,
            "{tip:?}"
        );
    }

    #[test]
    fn frusta_see_what_is_in_front() {
        let pose = Isometry3::identity();
        let f = Frusta::new(&[pose], 0.5, 0.4);
        assert!(f.sees(&Vector3::new(0.0, 0.0, 1.0), 0.01));
        assert!(f.sees(&Vector3::new(0.5, 0.0, 1.0), 0.01));
        assert!(!f.sees(&Vector3::new(0.8, 0.0, 1.0), 0.01));
        assert!(!f.sees(&Vector3::new(0.0, 0.0, -1.0), 0.1));
    }
}
