//! The crowd simulator (SPEC §1): geometry, ORCA, seeds and the world itself.

pub mod geom;
pub mod orca;
pub mod seeds;
pub mod world;

pub use geom::{Planar, Vec2};
pub use world::{Human, Outcome, Robot, StepReport, World};
