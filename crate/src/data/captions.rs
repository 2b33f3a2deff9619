//! Captions (being written).
