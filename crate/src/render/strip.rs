//! PNG strips (being written).
