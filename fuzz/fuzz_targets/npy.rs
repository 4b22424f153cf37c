//! Any bytes given to the .npy reader: an error or a 2D array whose size matches its shape;
//! never a panic or an allocation beyond what the bytes hold.
#![no_main]

use btf_core::formats::npy::parse_npy;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(a) = parse_npy(data, std::path::Path::new("fuzz.npy")) {
        assert_eq!(a.data.len(), a.rows * a.cols);
    }
});
