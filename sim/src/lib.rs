//! Simulation-backed development environment for vision-only cleaning robots.

pub mod assets;
pub mod bench;
pub mod dataset;
pub mod draw;
pub mod dump;
pub mod eval;
pub mod faults;
pub mod hostile;
pub mod learned;
pub mod link;
pub mod metrics;
pub mod oracle;
pub mod overlay;
pub mod perturb;
pub mod physics;
pub mod plot;
pub mod record;
pub mod render;
pub mod robot;
pub mod scenario;
pub mod scene;
pub mod sensor;
pub mod study;
pub mod timed;
pub mod world;
