//! How much of the target the scene hides from a camera, measured by
//! rendering ids: the target alone gives its silhouette (fruit-wall pixels)
//! and depth, an occluder's triangles cover the silhouette pixels where they
//! are nearer. The scene places occluders until the measured occlusion
//! from viewpoint 0 is the drawn one.

use nalgebra::{Isometry3, Point3};
use pepper_core::camera::Intrinsics;

use crate::mesh::{Material, Mesh};
use crate::raster::{NO_TRIANGLE, ZBuffer};

/// Projects a mesh's vertices into a camera: `(x, y, 1/z)`, `None` behind
/// or beside it.
pub fn project(
    mesh: &Mesh,
    world_to_cam: &Isometry3<f64>,
    k: &Intrinsics,
    offset: (f32, f32),
) -> Vec<Option<[f32; 3]>> {
    mesh.pos
        .iter()
        .map(|p| {
            let p = world_to_cam * Point3::from(*p);
            if p.z < 0.02 {
                return None;
            }
            let q = Point3::new(p.x as f32, p.y as f32, p.z as f32);
            k.project(&q)
                .map(|(x, y)| [x - offset.0, y - offset.1, (1.0 / p.z) as f32])
        })
        .collect()
}

/// Draws a projected mesh's triangles into a z-buffer with ids `first + t`.
pub fn draw(zb: &mut ZBuffer, mesh: &Mesh, screen: &[Option<[f32; 3]>], first: u32) {
    for (t, tri) in mesh.tris.iter().enumerate() {
        let [a, b, c] = tri.map(|i| screen[i as usize]);
        if let (Some(a), Some(b), Some(c)) = (a, b, c) {
            zb.draw([a, b, c], first + t as u32, true);
        }
    }
}

/// The target as one camera sees it alone, and what covers it.
pub struct TargetView {
    world_to_cam: Isometry3<f64>,
    k: Intrinsics,
    /// Bounding box of the silhouette: u0, v0, width, height.
    bbox: (usize, usize, usize, usize),
    /// Per bbox pixel: the target's depth key (1/z) where its fruit wall
    /// shows, else `NEG_INFINITY`.
    key: Vec<f32>,
    /// Per bbox pixel: covered by a committed occluder.
    covered: Vec<bool>,
    silhouette: usize,
    covered_count: usize,
}

impl TargetView {
    /// The view of `target` (its body and calyx, world frame) from a camera
    /// at `cam_pose` (camera-to-base).
    pub fn new(target: &Mesh, cam_pose: &Isometry3<f64>, k: &Intrinsics) -> Self {
        let world_to_cam = cam_pose.inverse();
        let (w, h) = (k.width as usize, k.height as usize);
        let screen = project(target, &world_to_cam, k, (0.0, 0.0));
        let mut zb = ZBuffer::new(w, h, true);
        draw(&mut zb, target, &screen, 0);
        let wall = |i: usize| {
            zb.tri[i] != NO_TRIANGLE && target.mat[zb.tri[i] as usize] == Material::Pepper
        };
        let (mut u0, mut v0, mut u1, mut v1) = (w, h, 0, 0);
        for v in 0..h {
            for u in 0..w {
                if wall(v * w + u) {
                    u0 = u0.min(u);
                    v0 = v0.min(v);
                    u1 = u1.max(u + 1);
                    v1 = v1.max(v + 1);
                }
            }
        }
        if u1 <= u0 {
            (u0, v0, u1, v1) = (0, 0, 0, 0);
        }
        let (bw, bh) = (u1 - u0, v1 - v0);
        let mut key = vec![f32::NEG_INFINITY; bw * bh];
        let mut silhouette = 0;
        for y in 0..bh {
            for x in 0..bw {
                let i = (v0 + y) * w + u0 + x;
                if wall(i) {
                    key[y * bw + x] = zb.key[i];
                    silhouette += 1;
                }
            }
        }
        Self {
            world_to_cam,
            k: *k,
            bbox: (u0, v0, bw, bh),
            key,
            covered: vec![false; bw * bh],
            silhouette,
            covered_count: 0,
        }
    }

    /// The committed occluders' share of the silhouette.
    pub fn occlusion(&self) -> f64 {
        self.covered_count as f64 / self.silhouette.max(1) as f64
    }

    /// Silhouette pixels `mesh` covers (bbox indices).
    fn cover(&self, mesh: &Mesh) -> Vec<usize> {
        let (u0, v0, bw, bh) = self.bbox;
        if bw == 0 || mesh.tris.is_empty() {
            return Vec::new();
        }
        let screen = project(mesh, &self.world_to_cam, &self.k, (u0 as f32, v0 as f32));
        let mut zb = ZBuffer::new(bw, bh, false);
        for tri in &mesh.tris {
            let [a, b, c] = tri.map(|i| screen[i as usize]);
            if let (Some(a), Some(b), Some(c)) = (a, b, c) {
                zb.draw([a, b, c], 0, true);
            }
        }
        (0..bw * bh)
            .filter(|&i| self.key[i] > f32::NEG_INFINITY && zb.key[i] > self.key[i])
            .collect()
    }

    /// The occlusion if `mesh` were added to the committed occluders.
    pub fn occlusion_with(&self, mesh: &Mesh) -> f64 {
        let extra = self
            .cover(mesh)
            .into_iter()
            .filter(|&i| !self.covered[i])
            .count();
        (self.covered_count + extra) as f64 / self.silhouette.max(1) as f64
    }

    /// Adds `mesh` to the committed occluders.
    pub fn commit(&mut self, mesh: &Mesh) {
        for i in self.cover(mesh) {
            if !self.covered[i] {
                self.covered[i] = true;
                self.covered_count += 1;
            }
        }
    }

    /// Whether the camera sees `p` within `margin` pixels of the silhouette's
    /// box and nearer than `depth` metres: in front of the target.
    pub fn in_front(&self, p: &nalgebra::Vector3<f64>, depth: f64, margin: f64) -> bool {
        let c = self.world_to_cam * Point3::from(*p);
        if c.z <= 0.0 || c.z >= depth {
            return false;
        }
        let u = self.k.fx as f64 * c.x / c.z + self.k.ppx as f64;
        let v = self.k.fy as f64 * c.y / c.z + self.k.ppy as f64;
        let (u0, v0, bw, bh) = self.bbox;
        u >= u0 as f64 - margin
            && v >= v0 as f64 - margin
            && u <= (u0 + bw) as f64 + margin
            && v <= (v0 + bh) as f64 + margin
    }

    /// Depth (m) of a base-frame point in this camera.
    pub fn depth_of(&self, p: &nalgebra::Vector3<f64>) -> f64 {
        (self.world_to_cam * Point3::from(*p)).z
    }
}

/// Finds `s` in `0..=s_max` where `f(s)` is nearest `want`, by bisection on
/// the sign of `f(s) - want` (`f(0)` is the most coverage, `f(s_max)` the
/// least); returns `s` and `f(s)`.
pub fn bisect(want: f64, s_max: f64, mut f: impl FnMut(f64) -> f64) -> (f64, f64) {
    let f0 = f(0.0);
    if f0 <= want {
        return (0.0, f0);
    }
    let (mut lo, mut hi) = (0.0, s_max);
    let (mut best, mut best_f) = (0.0, f0);
    for _ in 0..14 {
        let mid = 0.5 * (lo + hi);
        let fm = f(mid);
        if (fm - want).abs() < (best_f - want).abs() {
            (best, best_f) = (mid, fm);
        }
        if (fm - want).abs() < 0.004 {
            break;
        }
        if fm > want {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    (best, best_f)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bisection_finds_a_monotone_crossing() {
        let (s, fs) = bisect(0.3, 1.0, |s| (1.0 - s).max(0.0));
        assert!((s - 0.7).abs() < 0.005 && (fs - 0.3).abs() < 0.005);
        // Not enough coverage even at 0: stays at 0.
        assert_eq!(bisect(0.9, 1.0, |s| 0.5 * (1.0 - s)), (0.0, 0.5));
    }
}
