//! SLIC benchmark (placeholder, being written).
