//! Rust emitter (being written).
