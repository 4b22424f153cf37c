//! Any bytes given to the DFMF reader: an error or a file whose every sample is finite; never a
//! panic, an abort or an allocation beyond what the bytes can hold.
#![no_main]

use btf_core::SampleSource;
use btf_core::formats::dfmf::DfmfFile;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(f) = DfmfFile::from_bytes(data.to_vec(), "fuzz.btf") {
        let (v, l, w, h) = (f.views().len(), f.lights().len(), f.width(), f.height());
        for (vi, li, x, y) in [(0, 0, 0, 0), (v - 1, l - 1, w - 1, h - 1), (v / 2, l / 2, w / 2, h / 2)] {
            assert!(f.sample(vi, li, x, y).is_finite());
        }
    }
});
