//! Minimal and non-minimal PnP solvers, pure functions: samples of 2D-3D correspondences in,
//! candidate poses out.

pub mod epnp;
pub mod p3p;
pub mod upright_p2p;
