//! Kernel tests: every op's gradient against finite differences on the CPU, and every
//! WGSL kernel against the CPU backend on shapes that are not multiples of the tile size.

mod adam;
mod attention;
mod common;
mod eigh;
mod fma_peak;
mod fused_ops;
mod generation;
mod gpu_kernels;
mod gpu_ops;
mod gradcheck;
mod sampling;
