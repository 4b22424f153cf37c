//! Any bytes given to the UBO2003 / ATRIUM archive reader: an error or an archive whose samples
//! are finite; never a panic. The decoded size is capped low so that fuzzing stays fast.
#![no_main]

use btf_core::SampleSource;
use btf_core::formats::ubo2003::{Ubo2003Archive, Ubo2003Options};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let opts = Ubo2003Options { max_bytes: 64 << 20, ..Default::default() };
    if let Ok(a) = Ubo2003Archive::from_bytes(data, "fuzz.zip", opts) {
        let (v, l, w, h) = (a.views().len(), a.lights().len(), a.width(), a.height());
        assert!(a.sample(v - 1, l - 1, w - 1, h - 1).is_finite());
    }
});
