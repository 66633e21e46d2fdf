//! Neural-network building blocks and their optimiser.

pub mod adam;

pub use adam::{Adam, AdamConfig};
