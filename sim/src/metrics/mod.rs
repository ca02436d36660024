//! Evaluation metrics shared by `sim eval`, benchmarks and tests.

pub mod superpixel;
