//! A z-buffer triangle rasteriser (pixel centres at integer coordinates, as
//! librealsense projects), used for the camera image and the shadow map.

/// Marks a pixel no triangle covers.
pub const NO_TRIANGLE: u32 = u32::MAX;

/// Depth buffer with the nearest triangle and its barycentrics per pixel.
pub struct ZBuffer {
    /// Width.
    pub width: usize,
    /// Height.
    pub height: usize,
    /// Depth key per pixel; larger is nearer (1/z for a perspective camera).
    pub key: Vec<f32>,
    /// Nearest triangle per pixel.
    pub tri: Vec<u32>,
    /// Perspective-correct barycentrics of the 2nd and 3rd vertex.
    pub bary: Vec<[f32; 2]>,
}

impl ZBuffer {
    /// An empty buffer.
    pub fn new(width: usize, height: usize, with_bary: bool) -> Self {
        let n = width * height;
        Self {
            width,
            height,
            key: vec![f32::NEG_INFINITY; n],
            tri: if with_bary {
                vec![NO_TRIANGLE; n]
            } else {
                Vec::new()
            },
            bary: if with_bary {
                vec![[0.0; 2]; n]
            } else {
                Vec::new()
            },
        }
    }

    /// Draws a triangle given its screen vertices `(x, y, key)`. With
    /// `perspective`, the key is 1/z and barycentrics are perspective-corrected.
    pub fn draw(&mut self, v: [[f32; 3]; 3], id: u32, perspective: bool) {
        let [a, b, c] = v;
        let area = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);
        if area.abs() < 1e-9 || !area.is_finite() {
            return;
        }
        let inv = 1.0 / area;
        let min_x = a[0].min(b[0]).min(c[0]).ceil().max(0.0);
        let max_x = a[0]
            .max(b[0])
            .max(c[0])
            .floor()
            .min(self.width as f32 - 1.0);
        let min_y = a[1].min(b[1]).min(c[1]).ceil().max(0.0);
        let max_y = a[1]
            .max(b[1])
            .max(c[1])
            .floor()
            .min(self.height as f32 - 1.0);
        if min_x > max_x || min_y > max_y {
            return;
        }
        const EPS: f32 = -1e-5;
        let store = !self.tri.is_empty();
        for y in min_y as usize..=max_y as usize {
            let py = y as f32;
            for x in min_x as usize..=max_x as usize {
                let px = x as f32;
                let w1 = ((px - a[0]) * (c[1] - a[1]) - (py - a[1]) * (c[0] - a[0])) * inv;
                let w2 = ((b[0] - a[0]) * (py - a[1]) - (b[1] - a[1]) * (px - a[0])) * inv;
                let w0 = 1.0 - w1 - w2;
                if w0 < EPS || w1 < EPS || w2 < EPS {
                    continue;
                }
                let key = w0 * a[2] + w1 * b[2] + w2 * c[2];
                let i = y * self.width + x;
                if key > self.key[i] {
                    self.key[i] = key;
                    if store {
                        self.tri[i] = id;
                        self.bary[i] = if perspective {
                            [w1 * b[2] / key, w2 * c[2] / key]
                        } else {
                            [w1, w2]
                        };
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearer_triangle_wins_and_barycentrics_are_perspective_correct() {
        let mut z = ZBuffer::new(10, 10, true);
        // Far square-ish triangle covering everything, then a near one.
        z.draw(
            [[-5.0, -5.0, 0.5], [30.0, -5.0, 0.5], [-5.0, 30.0, 0.5]],
            0,
            true,
        );
        z.draw([[2.0, 2.0, 2.0], [8.0, 2.0, 2.0], [2.0, 8.0, 2.0]], 1, true);
        assert_eq!(z.tri[3 * 10 + 3], 1);
        assert_eq!(z.tri[9 * 10 + 9], 0);
        assert!((z.key[3 * 10 + 3] - 2.0).abs() < 1e-6);
        // A triangle with key (1/z) 1 at a and 0.5 at b: the screen midpoint
        // of a-b has perspective barycentric of b = 0.5*0.5/0.75 = 1/3.
        let mut z = ZBuffer::new(10, 10, true);
        z.draw([[0.0, 0.0, 1.0], [8.0, 0.0, 0.5], [0.0, 8.0, 1.0]], 7, true);
        let [b1, b2] = z.bary[4];
        assert!(
            (b1 - 1.0 / 3.0).abs() < 1e-6 && b2.abs() < 1e-6,
            "{b1} {b2}"
        );
    }

    #[test]
    fn shared_edges_leave_no_cracks() {
        let mut z = ZBuffer::new(20, 20, true);
        z.draw(
            [[0.0, 0.0, 1.0], [19.0, 0.0, 1.0], [19.0, 19.0, 1.0]],
            0,
            false,
        );
        z.draw(
            [[0.0, 0.0, 1.0], [19.0, 19.0, 1.0], [0.0, 19.0, 1.0]],
            1,
            false,
        );
        assert!(z.tri.iter().all(|&t| t != NO_TRIANGLE));
    }
}
