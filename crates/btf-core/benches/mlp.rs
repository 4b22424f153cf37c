//! The MLP kernels on one block of [`LANES`] queries, default widths 24 -> 32 -> 32 -> 32 -> 3,
//! single thread: forward alone (inference) and forward + backward (one training block), for
//! every kernel variant this CPU runs. Throughput is in queries per second; one query is
//! 2 * 2912 FLOP forward and about twice that backward.
use std::hint::black_box;

use btf_core::model::mlp::{Activations, Kernel, LANES, Mlp, MlpGrads};
use btf_core::rng::Rng;
use criterion::{Criterion, Throughput, criterion_group, criterion_main};

/// The default widths of the neural BTF model.
const WIDTHS: [usize; 5] = [24, 32, 32, 32, 3];

/// Kernel variants this CPU supports, best first.
fn kernels() -> Vec<Kernel> {
    let mut ks = Vec::new();
    #[cfg(target_arch = "x86_64")]
    {
        if Kernel::detect() == Kernel::Avx512 {
            ks.push(Kernel::Avx512);
        }
        if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
            ks.push(Kernel::Avx2Fma);
        }
    }
    ks.push(Kernel::Baseline);
    ks
}

fn mlp_block(c: &mut Criterion) {
    let mlp = Mlp::new(&WIDTHS, btf_core::model::mlp::Output::Relu, &[0.3, 0.2, 0.1], 5).expect("valid widths");
    let mut rng = Rng::new(1);
    let mut acts = Activations::new(&mlp);
    for row in acts.input_mut() {
        for v in row.iter_mut() {
            *v = rng.normal();
        }
    }
    let mut group = c.benchmark_group("mlp_block");
    group.throughput(Throughput::Elements(LANES as u64));
    for k in kernels() {
        group.bench_function(format!("forward/{k:?}"), |b| {
            b.iter(|| {
                mlp.forward(k, black_box(&mut acts));
                black_box(acts.output()[0][0])
            })
        });
        let mut grads = MlpGrads::new(&mlp);
        group.bench_function(format!("forward_backward/{k:?}"), |b| {
            b.iter(|| {
                mlp.forward(k, black_box(&mut acts));
                // An L1 loss's output gradient: +-1 / batch per lane, as in training.
                for (c, row) in grads.output_grad_mut().iter_mut().enumerate() {
                    for (l, v) in row.iter_mut().enumerate() {
                        *v = if (c + l) % 2 == 0 { 3e-5 } else { -3e-5 };
                    }
                }
                mlp.backward(k, &acts, black_box(&mut grads));
                black_box(grads.input_grad()[0][0])
            })
        });
    }
    group.finish();
}

criterion_group!(benches, mlp_block);
criterion_main!(benches);
