//! Benchmarks behind `sim bench`.

pub mod slic;
