//! Skeleto-temporal VAE (being written).
