//! Checking the input view, and pixel-rectangle helpers.

use super::SegmentError;
use crate::camera::RgbdView;

/// Checks a view's buffer lengths against its size and its depth scale;
/// returns the pixel count.
pub fn validate(frame: &RgbdView<'_>) -> Result<usize, SegmentError> {
    let n = pixel_count(frame.width(), frame.height())?;
    super::check_len("rgb", frame.rgb.len(), n * 3, true)?;
    super::check_len("depth", frame.depth.len(), n, true)?;
    let scale = frame.depth_scale();
    if !(scale.is_finite() && scale > 0.0) {
        return Err(SegmentError::BadDepthScale(scale));
    }
    Ok(n)
}

/// `width * height` if the frame is at least 3x3 and its pixels can be
/// indexed by `u32`.
pub fn pixel_count(width: u32, height: u32) -> Result<usize, SegmentError> {
    let n = u64::from(width) * u64::from(height);
    if width < 3 || height < 3 || n > u64::from(u32::MAX) {
        return Err(SegmentError::BadFrameSize { width, height });
    }
    Ok(n as usize)
}

/// An inclusive pixel rectangle: columns `u_min..=u_max`, rows `v_min..=v_max`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BoundingBox {
    /// First column.
    pub u_min: u32,
    /// First row.
    pub v_min: u32,
    /// Last column (inclusive).
    pub u_max: u32,
    /// Last row (inclusive).
    pub v_max: u32,
}

impl BoundingBox {
    /// Width in pixels.
    pub fn width(&self) -> u32 {
        self.u_max - self.u_min + 1
    }

    /// Height in pixels.
    pub fn height(&self) -> u32 {
        self.v_max - self.v_min + 1
    }

    /// The run of columns `lo..=hi` in row `v`.
    pub(crate) fn row(v: u32, lo: u32, hi: u32) -> Self {
        Self {
            u_min: lo,
            v_min: v,
            u_max: hi,
            v_max: v,
        }
    }

    /// The smallest box holding both.
    pub(crate) fn union(self, other: Self) -> Self {
        Self {
            u_min: self.u_min.min(other.u_min),
            v_min: self.v_min.min(other.v_min),
            u_max: self.u_max.max(other.u_max),
            v_max: self.v_max.max(other.v_max),
        }
    }

    /// `b` grown to hold the run of columns `lo..=hi` in row `v` (the first
    /// run when `b` is `None`).
    pub(crate) fn with_row(b: Option<Self>, v: u32, lo: u32, hi: u32) -> Self {
        let run = Self::row(v, lo, hi);
        b.map_or(run, |b| b.union(run))
    }

    /// Grows the box by `r` pixels on every side, clipped to the image.
    pub(crate) fn grow(self, r: u32, width: u32, height: u32) -> Self {
        Self {
            u_min: self.u_min.saturating_sub(r),
            v_min: self.v_min.saturating_sub(r),
            u_max: (self.u_max + r).min(width - 1),
            v_max: (self.v_max + r).min(height - 1),
        }
    }

    /// The part of the box off the image border (`1..=width-2` by
    /// `1..=height-2`), if any.
    pub(crate) fn clip_interior(self, width: u32, height: u32) -> Option<Self> {
        let b = Self {
            u_min: self.u_min.max(1),
            v_min: self.v_min.max(1),
            u_max: self.u_max.min(width.saturating_sub(2)),
            v_max: self.v_max.min(height.saturating_sub(2)),
        };
        (b.u_min <= b.u_max && b.v_min <= b.v_max).then_some(b)
    }
}
