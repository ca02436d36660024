//! Superpixel quality metrics (placeholder, being written).
