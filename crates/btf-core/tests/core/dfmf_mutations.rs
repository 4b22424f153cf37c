//! Hostile DFMF files: for small fixtures, every truncation length, seeded random byte flips and
//! edits of every integer header field. Each must either read (and then give finite values for
//! every sample) or fail with an error; none may panic, and no allocation made while parsing may
//! exceed a bound proportional to the file's length (a counting allocator checks it).

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};

use btf_core::Precision;
use btf_core::SampleSource;
use btf_core::formats::dfmf::{ColourModel, DfmfFactors, DfmfFile, DfmfHeader, FactorChannel};

/// Records the largest single allocation made on threads that opted in.
struct Counting;

static LARGEST: AtomicUsize = AtomicUsize::new(0);
thread_local! {
    static TRACK: Cell<bool> = const { Cell::new(false) };
}

// SAFETY: forwards to the system allocator unchanged; only records sizes.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if TRACK.try_with(Cell::get).unwrap_or(false) {
            LARGEST.fetch_max(layout.size(), Ordering::Relaxed);
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if TRACK.try_with(Cell::get).unwrap_or(false) {
            LARGEST.fetch_max(new_size, Ordering::Relaxed);
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static ALLOC: Counting = Counting;

/// Deterministic 64-bit generator (PCG-style LCG step, high bits).
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        self.0 >> 17
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
    fn unit(&mut self) -> f32 {
        (self.next() % 10_000) as f32 / 10_000.0
    }
}

/// A small file built straight from seeded factors (no SVD).
fn fixture(version: u32, scalar: Precision, model: ColourModel, rotations: bool, seed: u64) -> Vec<u8> {
    let mut rng = Rng(seed);
    let (nv, nl, w, h, k) = (2usize, 3usize, 3u32, 2u32, 2usize);
    let rows = nv * nl;
    let cols = (w * h) as usize;
    let channel = |rng: &mut Rng| FactorChannel {
        scalar,
        singular_values: (0..k).map(|i| 2.0 - i as f32).collect(),
        u: (0..rows * k).map(|_| rng.unit() - 0.5).collect(),
        sxv: (0..cols * k).map(|_| rng.unit() - 0.5).collect(),
    };
    let f = DfmfFactors {
        header: DfmfHeader {
            version,
            xml: "<m/>".into(),
            channel_names: ["Y".into(), "U".into(), "V".into()],
            ..Default::default()
        },
        cosine_flag: version > 1,
        view_angles: vec![[0.0, 0.0], [0.5, 1.0]],
        light_angles: vec![[0.1, 0.0], [0.6, 2.0], [1.2, -1.0]],
        width: w,
        height: h,
        rotations: rotations.then(|| vec![[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]; 2]),
        max_components: k as u32,
        colour_model: model,
        colour_mean: [0.0; 3],
        colour_transform: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        channels: [channel(&mut rng), channel(&mut rng), channel(&mut rng)],
    };
    f.to_bytes().expect("fixture is valid")
}

#[derive(Default, Debug)]
struct Counts {
    tried: usize,
    ok: usize,
    err: usize,
}

/// Parses `bytes`; on success every sample must be finite. Returns whether it was accepted.
fn probe(bytes: Vec<u8>, counts: &mut Counts) -> bool {
    let len = bytes.len();
    LARGEST.store(0, Ordering::Relaxed);
    TRACK.with(|t| t.set(true));
    let result = DfmfFile::from_bytes(bytes, "mutant.btf");
    TRACK.with(|t| t.set(false));
    // The copy of the bytes is made by the caller; parsing may allocate U in f32 (at most 2x the
    // file for f16 factors), direction sets and strings: 8x the file plus 4 KiB bounds it.
    let largest = LARGEST.load(Ordering::Relaxed);
    assert!(largest <= 8 * len + 4096, "an allocation of {largest} bytes while parsing a {len}-byte file");
    counts.tried += 1;
    match result {
        Ok(f) => {
            counts.ok += 1;
            for v in 0..f.views().len() {
                for l in 0..f.lights().len() {
                    for y in 0..f.height() {
                        for x in 0..f.width() {
                            let s = f.sample(v, l, x, y);
                            assert!(s.is_finite(), "accepted file gives {s} at ({v}, {l}, {x}, {y})");
                        }
                    }
                }
            }
            true
        }
        Err(e) => {
            counts.err += 1;
            assert!(!e.to_string().is_empty());
            false
        }
    }
}

fn fixtures() -> Vec<(&'static str, Vec<u8>)> {
    vec![
        ("v4 f16 model 11 rotations", fixture(4, Precision::F16, ColourModel::YlogUvOverY, true, 1)),
        ("v2 f32 rgb", fixture(2, Precision::F32, ColourModel::Rgb, false, 2)),
        ("v1 f16 rgb", fixture(1, Precision::F16, ColourModel::Rgb, false, 3)),
        ("v3 f32 model 11 rotations", fixture(3, Precision::F32, ColourModel::YlogUvOverY, true, 4)),
    ]
}

#[test]
fn every_truncation_is_an_error() {
    let mut counts = Counts::default();
    for (name, bytes) in fixtures() {
        assert!(probe(bytes.clone(), &mut counts), "{name}: the fixture itself must read");
        for len in 0..bytes.len() {
            assert!(!probe(bytes[..len].to_vec(), &mut counts), "{name}: truncated to {len} bytes was accepted");
        }
    }
    println!("truncations: {counts:?}");
}

#[test]
fn seeded_byte_flips_never_panic() {
    const FLIPS_PER_FIXTURE: usize = 2500;
    let mut counts = Counts::default();
    let mut rng = Rng(0xF11F);
    for (_, bytes) in fixtures() {
        for i in 0..FLIPS_PER_FIXTURE {
            let mut m = bytes.clone();
            let n = 1 + (i % 3); // 1 to 3 bytes changed
            for _ in 0..n {
                let at = rng.below(m.len());
                if rng.next().is_multiple_of(2) {
                    m[at] ^= 1 << rng.below(8);
                } else {
                    m[at] = rng.next() as u8;
                }
            }
            probe(m, &mut counts);
        }
    }
    println!("byte flips: {counts:?}");
    assert_eq!(counts.tried, 4 * FLIPS_PER_FIXTURE);
}

#[test]
fn header_field_edits_never_panic() {
    let mut counts = Counts::default();
    let mut fields_edited = 0;
    for (name, bytes) in fixtures() {
        let file = DfmfFile::from_bytes(bytes.clone(), name).unwrap();
        for f in file.header_fields() {
            fields_edited += 1;
            let at = f.offset as usize;
            let orig =
                if f.len == 4 { u32::from_le_bytes(bytes[at..at + 4].try_into().unwrap()) } else { bytes[at] as u32 };
            let values = [
                0,
                1,
                2,
                3,
                4,
                8,
                11,
                0xFF,
                0x52,
                1000,
                65_535,
                65_536,
                1_000_000,
                1 << 31,
                u32::MAX,
                u32::MAX - 1,
                orig.wrapping_add(1),
                orig.wrapping_sub(1),
                orig.wrapping_mul(2),
                orig.wrapping_mul(1000),
            ];
            for v in values {
                let mut m = bytes.clone();
                if f.len == 4 {
                    m[at..at + 4].copy_from_slice(&v.to_le_bytes());
                } else {
                    m[at] = v as u8;
                }
                probe(m, &mut counts);
            }
        }
    }
    println!("header edits: {fields_edited} fields, {counts:?}");
    assert!(fields_edited > 60);
}

/// Values no valid file holds, each an error naming the field: a cosine flag other than 0 or 1,
/// a non-finite colour transform, a non-finite singular value.
#[test]
fn invalid_field_values_are_named() {
    let base = fixture(4, Precision::F32, ColourModel::Rgb, false, 3);
    let f = DfmfFile::from_bytes(base.clone(), "ok.btf").unwrap();
    let at = |name: &str| f.header_fields().iter().find(|h| h.name == name).unwrap().offset as usize;
    let open_err = |b: Vec<u8>| DfmfFile::from_bytes(b, "bad.btf").unwrap_err().to_string();
    let mut b = base.clone();
    b[at("meta.cosine_flag")..][..4].copy_from_slice(&2u32.to_le_bytes());
    assert!(open_err(b).contains("the cosine flag is 2"));
    // colour_model (4 bytes), the colour mean (3 f32), then the transform (9 f32).
    let mut b = base.clone();
    let transform = at("colour_model") + 4 + 12;
    b[transform..][..4].copy_from_slice(&f32::NAN.to_le_bytes());
    assert!(open_err(b).contains("colour mean or transform holds NaN"));
    // Channel 0's singular values follow its four header fields.
    let mut b = base;
    let singular = at("channel[0].cols") + 4;
    b[singular..][..4].copy_from_slice(&f32::INFINITY.to_le_bytes());
    let e = open_err(b);
    assert!(e.contains("singular values") && e.contains("inf"), "{e}");
}
