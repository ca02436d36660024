//! Evaluation metrics shared by `sim eval`, benchmarks and tests.

pub mod depth;
pub mod detection;
pub mod direction;
pub mod segmentation;
pub mod superpixel;
