//! Caller-owned working memory of the segmentation.

use super::SegmentError;

/// Working memory for [`segment`](super::segment): three buffers of at least
/// `width * height` elements each, allocated once by the caller (statics on a
/// microcontroller, `pepper_formats::buffers::ScratchBuffers` on std) and reused for every frame.
///
/// For 640x480 this is 2.1 MB: `grad` 600 kB, `edges` 300 kB, `queue` 1.2 MB.
#[derive(Debug)]
pub struct Scratch<'a> {
    pub(crate) grad: &'a mut [u16],
    pub(crate) edges: &'a mut [u8],
    pub(crate) queue: &'a mut [u32],
}

impl<'a> Scratch<'a> {
    /// Wraps the buffers after checking that each holds at least
    /// `width * height` elements. Frames of that size or smaller can then be
    /// segmented.
    pub fn new(
        width: u32,
        height: u32,
        grad: &'a mut [u16],
        edges: &'a mut [u8],
        queue: &'a mut [u32],
    ) -> Result<Self, SegmentError> {
        let s = Self { grad, edges, queue };
        s.check(super::frame::pixel_count(width, height)?)?;
        Ok(s)
    }

    /// Wraps the buffers as they are; [`segment`](super::segment) checks
    /// their lengths against each frame and refuses one they cannot serve.
    pub fn from_buffers(grad: &'a mut [u16], edges: &'a mut [u8], queue: &'a mut [u32]) -> Self {
        Self { grad, edges, queue }
    }

    /// The largest pixel count these buffers can serve.
    pub fn capacity(&self) -> usize {
        self.grad.len().min(self.edges.len()).min(self.queue.len())
    }

    pub(crate) fn check(&self, pixels: usize) -> Result<(), SegmentError> {
        super::check_len("scratch.grad", self.grad.len(), pixels, false)?;
        super::check_len("scratch.edges", self.edges.len(), pixels, false)?;
        super::check_len("scratch.queue", self.queue.len(), pixels, false)
    }
}
