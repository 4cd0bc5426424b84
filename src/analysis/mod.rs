//! Measurements of the paper, computed on copies of the world (replicas) or on recorded
//! series, never on the live world.

pub mod angles;
pub mod rattlers;
pub mod slips;
pub mod spectrum;
