//! Batch fetch speed of a UBO2014-sized DFMF file (151 x 151 directions, 400 x 400 texels,
//! K = 32 per channel, factors seeded at random): samples per second of `sample_batch` on
//! random (view, light, x, y) batches as training draws them, and on whole slices.
//!
//! `cargo bench -p btf-core --bench dfmf`; throughput is reported in samples (elements) per second.

use btf_core::formats::dfmf::{ColourModel, DfmfFactors, DfmfFile, DfmfHeader, FactorChannel};
use btf_core::{DirectionSet, Precision, SampleIndex, SampleSource};
use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use glam::Vec3;

const K: usize = 32;
const SIDE: u32 = 400;
const BATCH: usize = 1 << 16;

struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        self.0 >> 33
    }
    fn unit(&mut self) -> f32 {
        (self.next() % 1_000_000) as f32 / 1_000_000.0 - 0.5
    }
}

fn file(scalar: Precision) -> DfmfFile {
    let dome = DirectionSet::ubo2014();
    let rows = dome.len() * dome.len();
    let cols = (SIDE * SIDE) as usize;
    let mut rng = Lcg(7);
    let mut channel = || FactorChannel {
        scalar,
        singular_values: (0..K).map(|k| 1.0 / (k + 1) as f32).collect(),
        u: (0..rows * K).map(|_| rng.unit() * 0.02).collect(),
        sxv: (0..cols * K).map(|_| rng.unit()).collect(),
    };
    let f = DfmfFactors {
        header: DfmfHeader::default(),
        cosine_flag: true,
        view_angles: dome.angles().to_vec(),
        light_angles: dome.angles().to_vec(),
        width: SIDE,
        height: SIDE,
        rotations: None,
        max_components: K as u32,
        colour_model: ColourModel::YlogUvOverY,
        colour_mean: [0.0; 3],
        colour_transform: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        channels: [channel(), channel(), channel()],
    };
    DfmfFile::from_bytes(f.to_bytes().expect("valid factors"), "bench.btf").expect("readable")
}

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("dfmf_fetch");
    g.sample_size(10).measurement_time(std::time::Duration::from_secs(3));
    for scalar in [Precision::F16, Precision::F32] {
        let f = file(scalar);
        let mut rng = Lcg(11);
        let n = f.views().len() as u64;
        let random: Vec<SampleIndex> = (0..BATCH)
            .map(|_| SampleIndex {
                view: (rng.next() % n) as u32,
                light: (rng.next() % n) as u32,
                x: (rng.next() % SIDE as u64) as u32,
                y: (rng.next() % SIDE as u64) as u32,
            })
            .collect();
        let slice: Vec<SampleIndex> =
            (0..SIDE).flat_map(|y| (0..SIDE).map(move |x| SampleIndex { view: 40, light: 90, x, y })).collect();
        let mut out = vec![Vec3::ZERO; slice.len()];
        g.throughput(Throughput::Elements(random.len() as u64));
        g.bench_function(BenchmarkId::new("random_batch", format!("{scalar:?}")), |b| {
            b.iter(|| f.sample_batch(&random, &mut out[..random.len()]))
        });
        g.bench_function(BenchmarkId::new("random_serial", format!("{scalar:?}")), |b| {
            b.iter(|| {
                for (o, i) in out.iter_mut().zip(&random) {
                    *o = f.sample(i.view as usize, i.light as usize, i.x, i.y);
                }
            })
        });
        g.throughput(Throughput::Elements(slice.len() as u64));
        g.bench_function(BenchmarkId::new("slice_batch", format!("{scalar:?}")), |b| {
            b.iter(|| f.sample_batch(&slice, &mut out))
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
