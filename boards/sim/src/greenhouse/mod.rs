//! The greenhouse scene (issue 22; `docs/simulation.md`, "The
//! greenhouse"): the target pepper in a cluster of 0-4 neighbours on a
//! sweet-pepper row of a Venlo glasshouse, occluded from viewpoint 0 as
//! much as a drawn share, in sunlight or under an overcast sky, seen by
//! the lab's D435 on the arm (with a hand-eye error) while the plant
//! sways between views; every view carries its truth (labels, visible
//! fraction, neighbours' classes, true poses).

mod cluster;
pub mod light;
mod occluders;
mod occlusion;
pub mod params;
pub mod plant;
pub mod render;
pub mod row;
pub mod scene;

pub use render::{LightMaps, light_maps, render_view};
pub use row::canopy_density;
pub use scene::{GreenhouseScene, Neighbour, RowFruit};
