//! SLIC superpixels (placeholder, being written).
