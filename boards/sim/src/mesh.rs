//! Triangle meshes of the scene, built from parametric grids.

use nalgebra::{Isometry3, Vector3};

/// What a triangle is made of.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Material {
    /// The pepper's fruit wall (ground-truth mask, ripening colour field).
    Pepper,
    /// The calyx (green sepals on top of the fruit).
    Calyx,
    /// The peduncle (fruit stalk) and the plant's main stem.
    Stem,
    /// A leaf, by index into the scene's leaf colours.
    Leaf(u8),
    /// A neighbouring fruit's wall (greenhouse), neighbour 0..=3.
    Neighbour(u8),
    /// A neighbouring fruit's calyx or peduncle (greenhouse), neighbour 0..=3.
    NeighbourCalyx(u8),
    /// The target's peduncle (greenhouse; the lab draws it as `Stem`).
    Peduncle,
    /// Greenhouse structure on the floor (heating-pipe rails).
    Structure,
    /// The wall of another fruit of the row, outside the cluster
    /// (greenhouse), by index.
    Fruit(u8),
    /// That fruit's calyx or peduncle.
    FruitCalyx(u8),
}

/// A triangle mesh. Each vertex carries one scalar attribute (the ripening
/// field value on the pepper, a shading variation elsewhere).
#[derive(Debug, Clone, Default)]
pub struct Mesh {
    /// Vertex positions (world frame, metres).
    pub pos: Vec<Vector3<f64>>,
    /// Smoothed vertex normals (unit; orientation arbitrary, see `face`).
    pub nrm: Vec<Vector3<f64>>,
    /// Per-vertex scalar attribute.
    pub attr: Vec<f32>,
    /// Triangles as vertex indices.
    pub tris: Vec<[u32; 3]>,
    /// Material per triangle.
    pub mat: Vec<Material>,
    /// Unit face normal per triangle.
    pub face: Vec<Vector3<f64>>,
}

impl Mesh {
    /// Adds a grid of `(nu + 1) x (nv + 1)` vertices (or `nu x (nv + 1)` when
    /// `wrap_u`, closing the grid around u) evaluated by `f(u, v)` with u, v in
    /// 0..=1, and computes its normals from its own faces.
    pub fn add_grid(
        &mut self,
        nu: usize,
        nv: usize,
        wrap_u: bool,
        material: Material,
        mut f: impl FnMut(f64, f64) -> (Vector3<f64>, f32),
    ) {
        let base = self.pos.len() as u32;
        let cols = if wrap_u { nu } else { nu + 1 };
        for j in 0..=nv {
            for i in 0..cols {
                let (p, a) = f(i as f64 / nu as f64, j as f64 / nv as f64);
                self.pos.push(p);
                self.attr.push(a);
            }
        }
        let first_tri = self.tris.len();
        let idx = |i: usize, j: usize| base + (j * cols + (i % cols)) as u32;
        for j in 0..nv {
            for i in 0..nu {
                let (a, b, c, d) = (idx(i, j), idx(i + 1, j), idx(i + 1, j + 1), idx(i, j + 1));
                self.tris.push([a, b, c]);
                self.tris.push([a, c, d]);
                self.mat.push(material);
                self.mat.push(material);
            }
        }
        self.finish_part(base as usize, first_tri);
    }

    fn finish_part(&mut self, first_vertex: usize, first_tri: usize) {
        self.nrm.resize(self.pos.len(), Vector3::zeros());
        for t in first_tri..self.tris.len() {
            let [a, b, c] = self.tris[t].map(|i| i as usize);
            let n = (self.pos[b] - self.pos[a]).cross(&(self.pos[c] - self.pos[a]));
            // Area-weighted accumulation.
            for v in [a, b, c] {
                self.nrm[v] += n;
            }
            let len = n.norm();
            self.face
                .push(if len > 0.0 { n / len } else { Vector3::z() });
        }
        for n in &mut self.nrm[first_vertex..] {
            let len = n.norm();
            *n = if len > 0.0 { *n / len } else { Vector3::z() };
        }
    }

    /// Appends another mesh.
    pub fn append(&mut self, other: &Mesh) {
        let base = self.pos.len() as u32;
        self.pos.extend_from_slice(&other.pos);
        self.nrm.extend_from_slice(&other.nrm);
        self.attr.extend_from_slice(&other.attr);
        self.tris
            .extend(other.tris.iter().map(|t| t.map(|i| i + base)));
        self.mat.extend_from_slice(&other.mat);
        self.face.extend_from_slice(&other.face);
    }

    /// Applies a rigid transform to positions and normals.
    pub fn transform(&mut self, t: &Isometry3<f64>) {
        for p in &mut self.pos {
            *p = (t * nalgebra::Point3::from(*p)).coords;
        }
        for n in self.nrm.iter_mut().chain(self.face.iter_mut()) {
            *n = t.rotation * *n;
        }
    }

    /// Area of triangle `t`.
    pub fn area(&self, t: usize) -> f64 {
        let [a, b, c] = self.tris[t].map(|i| i as usize);
        0.5 * (self.pos[b] - self.pos[a])
            .cross(&(self.pos[c] - self.pos[a]))
            .norm()
    }
}

/// Adds a tube of radius `radius(t)` around the curve `centre(t)`, t in 0..=1.
pub fn add_tube(
    mesh: &mut Mesh,
    segments: usize,
    material: Material,
    centre: impl Fn(f64) -> Vector3<f64>,
    radius: impl Fn(f64) -> f64,
) {
    add_tube_ring(mesh, 12, segments, material, centre, radius);
}

/// [`add_tube`] with `ring` vertices around (fewer for thin or far stalks).
pub fn add_tube_ring(
    mesh: &mut Mesh,
    ring: usize,
    segments: usize,
    material: Material,
    centre: impl Fn(f64) -> Vector3<f64>,
    radius: impl Fn(f64) -> f64,
) {
    mesh.add_grid(ring, segments, true, material, |u, t| {
        let c = centre(t);
        let dt = 1e-3;
        let tangent = (centre((t + dt).min(1.0)) - centre((t - dt).max(0.0))).normalize();
        let helper = if tangent.z.abs() < 0.9 {
            Vector3::z()
        } else {
            Vector3::x()
        };
        let n1 = tangent.cross(&helper).normalize();
        let n2 = tangent.cross(&n1);
        let a = u * std::f64::consts::TAU;
        (c + (n1 * a.cos() + n2 * a.sin()) * radius(t), 0.0)
    });
}
