//! btf-core's integration tests, one test binary (each binary links the whole crate: one link
//! instead of ten). Each module is one area: hostile input, DFMF files, Rusinkiewicz, synthesis.

mod bad_input;
mod dfmf_mutations;
mod dfmf_roundtrip;
mod dfmf_ubo2003;
mod rusinkiewicz;
mod synth_common;
mod synth_far;
mod synth_histogram;
mod synth_repetition;
mod synth_seams;
mod synth_structure;
