//! Owned, heap-allocated working memory for the core's borrowed-buffer APIs:
//! allocate once per frame size, then lend it per frame (no allocation on
//! the per-frame path). A microcontroller would hold the same buffers in
//! `static`s instead.

use pepper_core::camera::{CameraError, Intrinsics, RayTable};
use pepper_core::cloud::{AGENT_VOXELS, PepperCloud};
use pepper_core::perception::{Perception, PerceptionError};
use pepper_core::registration::{Registrar, RegistrationParams};
use pepper_core::segment::{Scratch, SegmentError, pixel_count};

/// Segmentation scratch for one frame size: see [`Scratch`].
#[derive(Debug, Clone)]
pub struct ScratchBuffers {
    grad: Vec<u16>,
    edges: Vec<u8>,
    queue: Vec<u32>,
}

impl ScratchBuffers {
    /// Allocates buffers for `width x height` frames.
    pub fn new(width: u32, height: u32) -> Result<Self, SegmentError> {
        let n = pixel_count(width, height)?;
        Ok(Self {
            grad: vec![0; n],
            edges: vec![0; n],
            queue: vec![0; n],
        })
    }

    /// Lends the buffers as a [`Scratch`].
    pub fn scratch(&mut self) -> Scratch<'_> {
        Scratch::from_buffers(&mut self.grad, &mut self.edges, &mut self.queue)
    }
}

/// Memory for one [`Perception`] at a given frame size, allocated once.
pub struct PerceptionBuffers {
    pipeline: Box<PepperCloud<AGENT_VOXELS>>,
    scratch: ScratchBuffers,
    mask: Vec<u8>,
    rays: RayTable<Vec<[f32; 2]>>,
    registrar: Box<Registrar<AGENT_VOXELS>>,
    registration: RegistrationParams,
}

impl PerceptionBuffers {
    /// Buffers for `width x height` frames with the paper's cloud settings
    /// and registration off ([`set_registration`](Self::set_registration)).
    ///
    /// The pipeline is about a megabyte: call this on a thread with a large
    /// stack in debug builds (see the `pepper-agent` binary).
    pub fn new(width: u32, height: u32) -> Result<Self, PerceptionError> {
        let scratch = ScratchBuffers::new(width, height)?;
        Ok(PerceptionBuffers {
            pipeline: Box::new(PepperCloud::paper()),
            mask: vec![0; scratch.grad.len()],
            rays: RayTable::new(vec![[0.0; 2]; scratch.grad.len()]),
            registrar: Box::new(Registrar::new()),
            registration: RegistrationParams::DEFAULT,
            scratch,
        })
    }

    /// How later [`perception`](Self::perception)s register views (the
    /// board profile's `[registration]`).
    pub fn set_registration(&mut self, params: RegistrationParams) {
        self.registration = params;
    }

    /// Builds the ray table for `intrinsics` unless it holds them already
    /// (a comparison, no work, on every later frame of the same camera); later
    /// [`perception`](Self::perception)s back-project through it. On an error
    /// (a camera this table cannot serve: another frame size, a model that
    /// cannot deproject) the table is empty and back-projection inverts the
    /// distortion per pixel, reporting the error itself if it has to.
    pub fn prepare_rays(&mut self, intrinsics: &Intrinsics) -> Result<(), CameraError> {
        self.rays.prepare(intrinsics)
    }

    /// A [`Perception`] over these buffers, with the ray table if built.
    pub fn perception(&mut self) -> Perception<'_, AGENT_VOXELS> {
        Perception::new(&mut self.pipeline, self.scratch.scratch(), &mut self.mask)
            .with_rays(self.rays.rays())
            .with_registration(&mut self.registrar, self.registration)
    }

    /// The segmentation mask of the last view added (255 on pepper pixels;
    /// the frame's `width * height` first bytes).
    pub fn mask(&self) -> &[u8] {
        &self.mask
    }

    /// The filtered cloud of the last [`Perception::describe`].
    pub fn filtered(&self) -> &[pepper_core::voxel_grid::ColoredPoint] {
        self.pipeline.filtered()
    }
}
