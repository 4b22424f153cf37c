//! # btf-core
//!
//! The CPU reference of dynamic, by-example BTF synthesis: directions and Rusinkiewicz
//! coordinates, measured BTF samples and their files, the procedural "measured-like" material
//! generator, images and quality metrics. The GPU crate `btf-gpu` mirrors the per-query math here
//! in WGSL, file for file; the `btf` command line (crate `btf-viewer`) wires both to users.
//!
//! Conventions (used everywhere, see `ARCHITECTURE.md`): local frame with z the normal and x the
//! tangent; `view` points to the camera and `light` to the light; angles in radians; sample
//! values are BTF x cos(theta_light) ([`samples::Quantity::ReflectanceCosine`]).
//!
//! ```
//! use btf_core::{generate::{Material, ProceduralBtf}, DirectionSet, Direction, SampleSource};
//! use btf_core::rusinkiewicz::half_diff;
//!
//! // A small procedural leather, evaluated on the fly on the UBO2003 dome.
//! let btf = ProceduralBtf::new(Material::Leather, 16, DirectionSet::ubo2003(), DirectionSet::ubo2003(), 7)?;
//! let rgb = btf.sample(0, 10, 3, 4); // view 0 (the normal), light 10, texel (3, 4)
//! assert!(rgb.min_element() >= 0.0);
//!
//! // Directions are validated once; the Rusinkiewicz transform takes them as they are.
//! let view = Direction::from_spherical_deg(30.0, 0.0)?;
//! let light = Direction::from_spherical_deg(30.0, 180.0)?;
//! let hd = half_diff(view, light);
//! assert!((hd.half - glam::Vec3::Z).length() < 1e-6);
//! # Ok::<(), btf_core::Error>(())
//! ```

pub mod bench;
pub mod concentric;
pub mod demo;
pub mod direction;
pub mod error;
pub mod evaluate;
pub mod formats;
pub mod frame_check;
pub mod fs;
pub mod generate;
pub mod gpu_layout;
pub mod image;
pub mod lookup;
pub mod metrics;
pub mod model;
mod num;
pub mod position;
pub mod render;
pub mod rng;
pub mod rusinkiewicz;
pub mod samples;
pub mod source;
pub mod split;
pub mod sweep;
pub mod synth;
pub mod visualize;

/// The vector types of the API (re-exported so a dependent crate uses the same glam).
pub use glam;

pub use direction::{Direction, DirectionSet, Dome};
pub use error::{Error, Result};
pub use samples::{BtfMeta, BtfSamples, Precision, Quantity, SampleIndex, SampleSource};

/// Progress reporting for long jobs: called with (done, total) work units, from any thread.
/// The command line shows it as a progress bar; libraries pass [`no_progress`].
pub type Progress<'a> = &'a (dyn Fn(u64, u64) + Sync);

/// A [`Progress`] that ignores updates.
pub fn no_progress(_done: u64, _total: u64) {}

/// The README's library example, compiled and run as a doc test.
#[cfg(doctest)]
#[doc = include_str!("../../../README.md")]
pub struct ReadmeDoctests;
