//! Simulation-backed development environment for vision-only cleaning robots.

pub mod physics;
pub mod robot;
pub mod world;
