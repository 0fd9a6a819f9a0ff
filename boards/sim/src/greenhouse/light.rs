//! Light in the glasshouse: the sun's position from latitude, day and
//! solar time; clear or overcast sky irradiance; the glass roof's Fresnel
//! transmission and the shadows of its bars, gutters and trusses; the crop
//! rows as a leaf medium that lets the sun through in leaf-sized gaps
//! (sunflecks); sky light through the aisle; light scattered by the canopy.
//!
//! Irradiance is in kW/m² and a Lambertian surface of albedo `a` under
//! irradiance `E` has the (relative) radiance `a E`, as in the lab; the
//! camera's auto exposure scales the result.

use std::f64::consts::PI;
use std::sync::OnceLock;

use nalgebra::Vector3;
use rand::{Rng, RngExt};

use super::params::Greenhouse;
use crate::rng::{normal, uniform};

/// Angular diameter of the sun (radians): 0.533 degrees.
pub const SUN_DIAMETER_RAD: f64 = 0.0093;
/// Leaf angle distribution's projection factor G (a spherical distribution).
pub const LEAF_PROJECTION_G: f64 = 0.5;
/// Size of a sunfleck's noise cell in the plane across the sun's rays (m):
/// gaps between leaves of 10-25 cm blades.
const FLECK_CELL_M: f64 = 0.07;

/// The sun's elevation and azimuth (radians; azimuth clockwise from north)
/// at `latitude_deg`, day of year `day` and local solar time `hour`
/// (Cooper's declination, the hour angle, spherical astronomy).
pub fn sun_position(latitude_deg: f64, day: f64, hour: f64) -> (f64, f64) {
    let phi = latitude_deg.to_radians();
    let decl = 23.45f64.to_radians() * (2.0 * PI * (284.0 + day) / 365.0).sin();
    let omega = (15.0 * (hour - 12.0)).to_radians();
    let sin_el = phi.sin() * decl.sin() + phi.cos() * decl.cos() * omega.cos();
    let el = sin_el.clamp(-1.0, 1.0).asin();
    let cos_az =
        ((decl.sin() - sin_el * phi.sin()) / (el.cos() * phi.cos()).max(1e-9)).clamp(-1.0, 1.0);
    let az = cos_az.acos();
    (el, if omega > 0.0 { 2.0 * PI - az } else { az })
}

/// Clear-sky direct normal irradiance (kW/m²) at solar elevation `el`
/// (radians): Meinel's `1.353 * 0.7^(AM^0.678)` with Kasten and Young's air
/// mass.
pub fn clear_sky_dni(el: f64) -> f64 {
    if el <= 0.0 {
        return 0.0;
    }
    let deg = el.to_degrees();
    let am = 1.0 / (el.sin() + 0.50572 * (deg + 6.07995).powf(-1.6364));
    1.353 * 0.7f64.powf(am.powf(0.678))
}

/// Transmission of a glass pane (two interfaces, multiple reflections, no
/// absorption) for a ray at `cos_i` to its normal, refractive index `n`:
/// the mean over both polarisations of `(1 - R) / (1 + R)`.
pub fn pane_transmission(cos_i: f64, n: f64) -> f64 {
    let ci = cos_i.clamp(0.0, 1.0);
    let si = (1.0 - ci * ci).sqrt();
    let st = si / n;
    let ct = (1.0 - st * st).max(0.0).sqrt();
    let rs = ((ci - n * ct) / (ci + n * ct)).powi(2);
    let rp = ((ct - n * ci) / (ct + n * ci)).powi(2);
    0.5 * ((1.0 - rs) / (1.0 + rs) + (1.0 - rp) / (1.0 + rp))
}

/// One family of parallel roof members: spacing, width and offset (m)
/// along the axis that crosses them (`along_x`: the position is x).
#[derive(Debug, Clone, Copy)]
pub struct Members {
    spacing: f64,
    width: f64,
    offset: f64,
    along_x: bool,
}

impl Members {
    /// The share of the sun's disc the members block, seen from a point
    /// whose ray towards the sun crosses the roof at `(x, y)` after
    /// `distance` metres (the penumbra is the sun's diameter times the
    /// distance).
    fn blocked(&self, x: f64, y: f64, distance: f64) -> f64 {
        let u = if self.along_x { x } else { y } - self.offset;
        let (p, b) = (self.spacing, self.width);
        // How much of 0..x the members cover (x - p floor(x / p) is x mod p).
        let covered = |x: f64| {
            let k = (x / p).floor();
            k * b + (x - k * p).min(b)
        };
        let w = distance * SUN_DIAMETER_RAD;
        if w < 1e-6 {
            return if u - (u / p).floor() * p < b {
                1.0
            } else {
                0.0
            };
        }
        ((covered(u + w / 2.0) - covered(u - w / 2.0)) / w).clamp(0.0, 1.0)
    }
}

/// The double rows: slabs of leaf medium along y.
#[derive(Debug, Clone, Copy)]
pub struct Rows {
    /// The aisle-side face of the target's row (m, base x).
    pub front_x: f64,
    /// Depth of a double row from its aisle face (m).
    pub depth: f64,
    /// Centre-to-centre spacing of the double rows (m).
    pub spacing: f64,
    /// Bottom and top of the leaf layer (m, base z).
    pub z: [f64; 2],
    /// Extinction coefficient of the leaf medium (G x leaf area density, 1/m).
    pub extinction: f64,
}

impl Rows {
    /// Length of the ray `o + t d`, `t` in `t0..t1`, inside the rows.
    pub fn path_length(&self, o: &Vector3<f64>, d: &Vector3<f64>, t0: f64, t1: f64) -> f64 {
        // Clip to the leaf layer's height.
        let (mut lo, mut hi) = (t0, t1);
        if d.z.abs() < 1e-12 {
            if o.z < self.z[0] || o.z > self.z[1] {
                return 0.0;
            }
        } else {
            let a = (self.z[0] - o.z) / d.z;
            let b = (self.z[1] - o.z) / d.z;
            lo = lo.max(a.min(b));
            hi = hi.min(a.max(b));
        }
        if hi <= lo {
            return 0.0;
        }
        let len = d.norm();
        if d.x.abs() < 1e-9 {
            return if self.inside_x(o.x) {
                (hi - lo) * len
            } else {
                0.0
            };
        }
        // Slabs crossed between x(lo) and x(hi).
        let (xa, xb) = (o.x + lo * d.x, o.x + hi * d.x);
        let (x0, x1) = (xa.min(xb), xa.max(xb));
        let first = ((x0 - self.front_x) / self.spacing).floor() as i64;
        let last = ((x1 - self.front_x) / self.spacing).floor() as i64;
        let mut inside = 0.0;
        for k in first..=last.min(first + 64) {
            let s0 = self.front_x + k as f64 * self.spacing;
            let s1 = s0 + self.depth;
            inside += (x1.min(s1) - x0.max(s0)).max(0.0);
        }
        inside / d.x.abs() * len
    }

    /// Whether `x` lies in a row (not in an aisle).
    pub fn inside_x(&self, x: f64) -> bool {
        self.offset_in_period(x) < self.depth
    }

    /// `x - front_x` modulo the row spacing.
    fn offset_in_period(&self, x: f64) -> f64 {
        let d = x - self.front_x;
        d - (d / self.spacing).floor() * self.spacing
    }

    /// Depth (m) of `x` into its row from the row's aisle face, 0 in an aisle.
    pub fn depth_into(&self, x: f64) -> f64 {
        let d = self.offset_in_period(x);
        if d < self.depth { d } else { 0.0 }
    }
}

/// The light of one session (one pepper's shots).
#[derive(Debug, Clone)]
pub struct SessionLight {
    /// Whether the sun shines (else overcast).
    pub sunny: bool,
    /// Unit vector towards the sun (base frame); meaningful when `sunny`.
    pub sun_dir: Vector3<f64>,
    /// Solar elevation (degrees).
    pub sun_elevation_deg: f64,
    /// Direct normal irradiance under the glass (kW/m²), before the roof
    /// members and the canopy; 0 when overcast.
    pub sun: f64,
    /// Diffuse horizontal irradiance under the roof (kW/m²).
    pub sky: f64,
    /// Colour of direct sunlight (linear RGB, green 1).
    pub sun_colour: Vector3<f64>,
    /// Colour of skylight.
    pub sky_colour: Vector3<f64>,
    /// Roof height (m, base z).
    pub roof_z: f64,
    /// Floor height (m, base z).
    pub floor_z: f64,
    members: [Members; 3],
    /// The crop rows as a leaf medium.
    pub rows: Rows,
    /// Width of the aisle in front of the target's row (m).
    pub aisle: f64,
    /// Albedo of the floor under the rows and in the aisles.
    pub floor_albedo: [f64; 2],
    fleck_key: u64,
    fleck_e1: Vector3<f64>,
    fleck_e2: Vector3<f64>,
    /// Mean share of the sun reaching the fruit zone through the canopy
    /// (for the light the canopy scatters).
    pub mean_gap: f64,
}

impl SessionLight {
    /// Draws a session: time, day and weather; `front_x` is the aisle face
    /// of the target's row, `floor_z` the floor, `canopy_top` the crop's top
    /// (base frame), `extinction` the leaf medium's (1/m).
    pub fn sample(
        rng: &mut impl Rng,
        g: &Greenhouse,
        front_x: f64,
        floor_z: f64,
        canopy_top: f64,
        extinction: f64,
    ) -> Self {
        let day = uniform(rng, g.day_of_year[0], g.day_of_year[1]);
        let hour = uniform(rng, g.solar_hour[0], g.solar_hour[1]);
        let sunny_draw: f64 = rng.random();
        // The robot works one side of the row or the other: base +x faces
        // the row's bearing + 90 or - 90 degrees.
        let side = if rng.random::<bool>() { 90.0 } else { -90.0 };
        let (el, az) = sun_position(g.latitude_deg, day, hour);
        let bearing_y = g.row_bearing_deg.to_radians();
        let bearing_x = (g.row_bearing_deg + side).to_radians();
        let enu = |b: f64| Vector3::new(b.sin(), b.cos(), 0.0);
        let (ex, ey) = (enu(bearing_x), enu(bearing_y));
        let sun_enu = Vector3::new(el.cos() * az.sin(), el.cos() * az.cos(), el.sin());
        let sun_dir = Vector3::new(sun_enu.dot(&ex), sun_enu.dot(&ey), sun_enu.z).normalize();
        let dni = clear_sky_dni(el);
        // Clear sky: diffuse about a tenth of the direct beam on the
        // horizontal; overcast (Kasten and Czeplak, 8 oktas): a quarter of the
        // clear-sky global irradiance, all diffuse.
        let clear_diffuse = 0.1 * dni * el.sin().max(0.0) + 0.02;
        let clear_global = dni * el.sin().max(0.0) + clear_diffuse;
        let sunny = sunny_draw < g.sun_probability && el > 5f64.to_radians();
        // Venlo roof panes sloping 22 degrees either way across the gutters
        // (which run along y): the beam passes the pane facing it.
        let slope = 22f64.to_radians();
        let pane = |sx: f64| Vector3::new(sx * slope.sin(), 0.0, slope.cos());
        let glass = [pane(1.0), pane(-1.0)]
            .iter()
            .map(|n| pane_transmission(n.dot(&sun_dir).max(0.0), g.glass_refractive_index))
            .fold(0.0, f64::max);
        let (sun, sky) = if sunny {
            (dni * glass, clear_diffuse * g.glass_diffuse_transmission)
        } else {
            (0.0, 0.25 * clear_global * g.glass_diffuse_transmission)
        };
        let members = [
            Members {
                spacing: g.gutter_m[0],
                width: g.gutter_m[1],
                offset: uniform(rng, 0.0, g.gutter_m[0]),
                along_x: true,
            },
            Members {
                spacing: g.glazing_bar_m[0],
                width: g.glazing_bar_m[1],
                offset: uniform(rng, 0.0, g.glazing_bar_m[0]),
                along_x: false,
            },
            Members {
                spacing: g.truss_m[0],
                width: g.truss_m[1],
                offset: uniform(rng, 0.0, g.truss_m[0]),
                along_x: false,
            },
        ];
        let depth = super::scene::ROW_DEPTH_SHARE * g.row_spacing_m;
        let rows = Rows {
            front_x,
            depth,
            spacing: g.row_spacing_m,
            // Leaves hang about 10 cm below the lowest node.
            z: [floor_z + super::scene::LEAF_FLOOR_M - 0.1, canopy_top],
            extinction,
        };
        let helper = if sun_dir.z.abs() < 0.9 {
            Vector3::z()
        } else {
            Vector3::x()
        };
        let fleck_e1 = sun_dir.cross(&helper).normalize();
        let fleck_e2 = sun_dir.cross(&fleck_e1);
        // Sunlight at 5500 K and the blue sky, relative to a daylight white
        // balance (green = 1).
        let sun_colour = Vector3::new(1.0, 0.97, 0.9);
        let sky_colour = Vector3::new(0.82, 0.95, 1.2);
        let fleck_key = rng.random::<u64>();
        let mut light = Self {
            sunny,
            sun_dir,
            sun_elevation_deg: el.to_degrees(),
            sun,
            sky,
            sun_colour,
            sky_colour,
            roof_z: floor_z + g.roof_height_m,
            floor_z,
            members,
            rows,
            aisle: g.row_spacing_m - depth,
            floor_albedo: g.floor_albedo,
            fleck_key,
            fleck_e1,
            fleck_e2,
            mean_gap: 0.0,
        };
        // The canopy's mean gap at the fruit zone: a point half a metre
        // into the row, as the sun sees it.
        let probe = Vector3::new(front_x + 0.25, 0.0, 0.5 * (floor_z + canopy_top));
        light.mean_gap = light.canopy_gap(&probe, (0.0, 0.0));
        light
    }

    /// Share of the roof's light left by its members for a ray from `p`
    /// towards the sun.
    pub fn roof(&self, p: &Vector3<f64>) -> f64 {
        let s = &self.sun_dir;
        if s.z <= 1e-6 {
            return 0.0;
        }
        let t = (self.roof_z - p.z) / s.z;
        let (x, y) = (p.x + t * s.x, p.y + t * s.y);
        self.members
            .iter()
            .map(|m| 1.0 - m.blocked(x, y, t))
            .product()
    }

    /// The chance that the sun's ray from `p` passes the canopy, leaving
    /// out the ray's part from `skip.0` to `skip.1` metres (the part
    /// modelled by explicit leaves): `exp(-extinction * path)`
    /// (Beer-Lambert).
    pub fn canopy_gap(&self, p: &Vector3<f64>, skip: (f64, f64)) -> f64 {
        let s = &self.sun_dir;
        if s.z <= 1e-6 {
            return 0.0;
        }
        let t_top = (self.rows.z[1] - p.z).max(0.0) / s.z;
        let (a, b) = (skip.0.clamp(0.0, t_top), skip.1.clamp(0.0, t_top));
        let len = self.rows.path_length(p, s, 0.0, a.min(b))
            + self.rows.path_length(p, s, a.max(b), t_top);
        (-self.rows.extinction * len).exp()
    }

    /// Whether the sun's ray from `p` passes the canopy (leaving out
    /// `skip` as [`SessionLight::canopy_gap`] does): a smooth 0..1 pattern
    /// of leaf-sized gaps whose mean is the canopy gap (sunflecks).
    pub fn fleck(&self, p: &Vector3<f64>, skip: (f64, f64)) -> f64 {
        self.gap_pattern(p, self.canopy_gap(p, skip))
    }

    /// The gap pattern with mean `gap` at `p`: noise in the plane across the
    /// sun's rays, cut at its `1 - gap` quantile, softened by the penumbra
    /// of leaves about a metre away.
    fn gap_pattern(&self, p: &Vector3<f64>, gap: f64) -> f64 {
        if gap >= 0.999 {
            return 1.0;
        }
        if gap <= 1e-4 {
            return 0.0;
        }
        let (u, v) = (
            p.dot(&self.fleck_e1) / FLECK_CELL_M,
            p.dot(&self.fleck_e2) / FLECK_CELL_M,
        );
        let n = fleck_noise(self.fleck_key, u, v);
        let q = noise_quantile(1.0 - gap);
        // Penumbra of a leaf 1 m away: 9 mm, an eighth of a cell, over which
        // the noise changes by about a third of its range.
        let soft = 0.3;
        ((n - q) / soft + 0.5).clamp(0.0, 1.0)
    }

    /// Direct sun irradiance (kW/m², normal to the beam) reaching `p`
    /// through the roof members and the canopy (leaving out `skip`);
    /// `shadow` is the explicit leaves' shadow (1 = lit).
    pub fn sun_at(&self, p: &Vector3<f64>, skip: (f64, f64), shadow: f64) -> f64 {
        if !self.sunny || shadow <= 0.0 {
            return 0.0;
        }
        self.sun * self.roof(p) * self.fleck(p, skip) * shadow
    }

    /// The middle direction of the sky seen through the aisle from height
    /// `z` and the share of the aisle-facing half of the sky that is open:
    /// the slot from elevation `e0 = atan(height below the top / aisle
    /// width)` to the zenith, its middle at `(e0 + 90 deg) / 2` (by the
    /// half-angle formulas, no trigonometry).
    pub fn sky_slot(&self, z: f64) -> (Vector3<f64>, f64) {
        let below_top = (self.rows.z[1] - z).max(0.0);
        let sin_e0 = below_top / below_top.hypot(self.aisle);
        let towards = Vector3::new(
            -(0.5 * (1.0 - sin_e0)).sqrt(),
            0.0,
            (0.5 * (1.0 + sin_e0)).sqrt(),
        );
        (towards, 1.0 - sin_e0)
    }

    /// Skylight irradiance (kW/m²) on a surface at `p` with normal `n`:
    /// the sky seen through the aisle above the opposite row (a 2-D slot
    /// of elevation `atan(height below the top / aisle width)` to the
    /// zenith), dimmed by the leaves between `p` and the aisle, plus light
    /// reflected by the floor onto surfaces facing down.
    pub fn skylight(&self, p: &Vector3<f64>, n: &Vector3<f64>) -> f64 {
        let (towards, open) = self.sky_slot(p.z);
        let inside = self.rows.depth_into(p.x);
        let dim = (-self.rows.extinction * inside * 1.5).exp();
        let sky = self.sky * (0.25 + open) * dim * (0.15 + 0.85 * n.dot(&towards).max(0.0));
        // The floor (foil under the rows) lit by what passes the canopy.
        let floor_light = (self.sun * self.sun_dir.z.max(0.0) * self.mean_gap + self.sky * 0.5)
            * self.floor_albedo[0];
        sky + floor_light * 0.25 * (0.5 - 0.5 * n.z)
    }

    /// The sky's radiance in direction `d` from `p` (for specular
    /// reflections of the aisle's sky on glossy skins and leaves): the
    /// skylight's radiance where `d` points into the aisle's open slot.
    pub fn sky_radiance(&self, p: &Vector3<f64>, d: &Vector3<f64>) -> f64 {
        if d.x > 0.0 && self.rows.depth_into(p.x + 0.02) > 0.0 {
            return 0.0;
        }
        // The slot's edge (the opposite row's top, at sin(elevation)
        // `sin_e0`) blurred by the gloss over 0.3 in the sine of the
        // elevation.
        let below_top = (self.rows.z[1] - p.z).max(0.0);
        let sin_e0 = below_top / below_top.hypot(self.aisle);
        let edge = ((d.z / d.norm() - sin_e0) / 0.3).clamp(0.0, 1.0);
        self.sky * 1.4 * edge
    }

    /// Whether the roof point `(x, y)` lies on a bar, gutter or truss.
    pub fn member_at(&self, x: f64, y: f64) -> bool {
        self.members.iter().any(|m| m.blocked(x, y, 0.0) > 0.5)
    }

    /// Which floor albedo lies under base `x` (foil under a row, concrete in
    /// an aisle).
    pub fn floor_at(&self, x: f64) -> f64 {
        if self.rows.inside_x(x) {
            self.floor_albedo[0]
        } else {
            self.floor_albedo[1]
        }
    }
}

/// A hash of integer lattice coordinates to -1..1.
fn lattice(key: u64, i: i64, j: i64) -> f64 {
    let mut z = key
        ^ (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (j as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    (z >> 11) as f64 / (1u64 << 52) as f64 - 1.0
}

fn value_noise(key: u64, u: f64, v: f64) -> f64 {
    let (i, j) = (u.floor(), v.floor());
    let (fu, fv) = (u - i, v - j);
    let s = |t: f64| t * t * (3.0 - 2.0 * t);
    let (su, sv) = (s(fu), s(fv));
    let (i, j) = (i as i64, j as i64);
    let a = lattice(key, i, j);
    let b = lattice(key, i + 1, j);
    let c = lattice(key, i, j + 1);
    let d = lattice(key, i + 1, j + 1);
    let top = a + (b - a) * su;
    let bottom = c + (d - c) * su;
    top + (bottom - top) * sv
}

/// Two octaves of value noise (cells 1 and 0.45), the pattern of gaps in
/// the canopy.
fn fleck_noise(key: u64, u: f64, v: f64) -> f64 {
    value_noise(key, u, v) + 0.5 * value_noise(key.rotate_left(17), u / 0.45 + 7.1, v / 0.45)
}

/// The `q`-quantile of [`fleck_noise`]'s values (from 16384 samples, made once).
fn noise_quantile(q: f64) -> f64 {
    static TABLE: OnceLock<Vec<f64>> = OnceLock::new();
    let t = TABLE.get_or_init(|| {
        let mut rng = crate::rng::stream(0, 0, crate::rng::Purpose::GhLight, u64::MAX);
        let mut v: Vec<f64> = (0..16384)
            .map(|_| {
                let u = uniform(&mut rng, -500.0, 500.0);
                let w = uniform(&mut rng, -500.0, 500.0);
                fleck_noise(0x5EED, u, w)
            })
            .collect();
        v.sort_by(f64::total_cmp);
        v
    });
    let i = (q.clamp(0.0, 1.0) * (t.len() - 1) as f64).round() as usize;
    t[i]
}

/// A white-balance gain around 1 for the camera's auto white balance, which
/// corrects most of the light's colour.
pub fn white_balance(rng: &mut impl Rng, sigma: f64, light_colour: &Vector3<f64>) -> Vector3<f64> {
    let g = light_colour.y;
    Vector3::new(
        (sigma * normal(rng)).exp() * (g / light_colour.x).powf(0.8),
        1.0,
        (sigma * normal(rng)).exp() * (g / light_colour.z).powf(0.8),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    #[test]
    fn sun_positions_by_hand() {
        // Equinox (day 81 gives declination ~0) at noon: elevation 90 - latitude, due south.
        let (el, az) = sun_position(52.0, 81.0, 12.0);
        assert!((el.to_degrees() - 38.0).abs() < 0.5, "{}", el.to_degrees());
        assert!((az.to_degrees() - 180.0).abs() < 0.5, "{}", az.to_degrees());
        // Midsummer noon at 52 N: 90 - 52 + 23.45 = 61.45.
        let (el, _) = sun_position(52.0, 172.0, 12.0);
        assert!((el.to_degrees() - 61.45).abs() < 0.1, "{}", el.to_degrees());
        // Morning sun is in the east, afternoon in the west.
        let (_, am) = sun_position(52.0, 172.0, 8.0);
        let (_, pm) = sun_position(52.0, 172.0, 16.0);
        assert!(am.to_degrees() < 180.0 && pm.to_degrees() > 180.0);
        assert!((am.to_degrees() + pm.to_degrees() - 360.0).abs() < 1e-6);
    }

    #[test]
    fn irradiance_and_glass_by_hand() {
        // Meinel at the zenith: 1.353 * 0.7^1 = 0.947 kW/m2 (AM ~ 1).
        assert!((clear_sky_dni(FRAC_PI_2) - 0.947).abs() < 0.005);
        assert!(clear_sky_dni(5f64.to_radians()) < 0.5);
        // Glass at normal incidence: R = (0.52/2.52)^2 = 0.0426, T = 0.918.
        assert!((pane_transmission(1.0, 1.52) - 0.918).abs() < 0.001);
        assert!(pane_transmission(0.2, 1.52) < pane_transmission(0.8, 1.52));
    }

    #[test]
    fn members_block_their_share_on_average() {
        let m = Members {
            spacing: 1.0,
            width: 0.05,
            offset: 0.3,
            along_x: false,
        };
        for distance in [0.0, 3.0, 20.0] {
            let n = 10_000;
            let mean = (0..n)
                .map(|i| m.blocked(0.0, i as f64 * 0.001_37, distance))
                .sum::<f64>()
                / n as f64;
            assert!((mean - 0.05).abs() < 0.003, "{distance}: {mean}");
        }
        // Far away the penumbra (0.0093 x 20 m = 19 cm) spreads the 5 cm bar.
        assert!(m.blocked(0.0, 0.325, 20.0) < 0.3);
        assert_eq!(m.blocked(0.0, 0.325, 0.0), 1.0);
    }

    #[test]
    fn ray_paths_through_rows_by_hand() {
        let rows = Rows {
            front_x: 1.0,
            depth: 0.7,
            spacing: 1.6,
            z: [0.0, 3.0],
            extinction: 1.0,
        };
        let o = Vector3::new(0.0, 0.0, 1.0);
        // Along +x from x = 0 to 4: rows -0.6-0.1, 1.0-1.7 and 2.6-3.3.
        let len = rows.path_length(&o, &Vector3::new(1.0, 0.0, 0.0), 0.0, 4.0);
        assert!((len - 1.5).abs() < 1e-9, "{len}");
        // Slanted at 45 degrees in x-z: the same x-span, times sqrt(2).
        let d = Vector3::new(1.0, 0.0, 1.0);
        let len = rows.path_length(&o, &d, 0.0, 1.9);
        assert!((len - 0.8 * 2f64.sqrt()).abs() < 1e-9, "{len}");
        // Straight up from inside a row: up to the top, 2 m.
        let inside = Vector3::new(1.2, 0.0, 1.0);
        let up = rows.path_length(&inside, &Vector3::new(0.0, 0.0, 1.0), 0.0, 10.0);
        assert!((up - 2.0).abs() < 1e-9, "{up}");
        assert!(rows.inside_x(1.2) && !rows.inside_x(2.0) && rows.inside_x(-0.5));
    }

    #[test]
    fn flecks_average_to_the_gap() {
        let mut rng = crate::rng::stream(3, 0, crate::rng::Purpose::GhLight, 9);
        let g = Greenhouse {
            sun_probability: 1.0,
            solar_hour: [12.0, 12.0],
            day_of_year: [172.0, 172.0],
            ..Greenhouse::default()
        };
        let light = SessionLight::sample(&mut rng, &g, 0.65, 0.0, 3.0, 1.2);
        assert!(light.sunny);
        let gap = light.canopy_gap(&Vector3::new(0.8, 0.0, 1.0), (0.0, 0.0));
        assert!(gap > 0.01 && gap < 0.9, "{gap}");
        for want in [0.1, 0.35, 0.7] {
            let n = 40_000;
            let mean = (0..n)
                .map(|i| {
                    let q = light.fleck_e1 * (i % 200) as f64 * 0.013
                        + light.fleck_e2 * (i / 200) as f64 * 0.013;
                    light.gap_pattern(&q, want)
                })
                .sum::<f64>()
                / n as f64;
            assert!((mean - want).abs() < 0.05, "mean {mean} want {want}");
        }
    }
}
