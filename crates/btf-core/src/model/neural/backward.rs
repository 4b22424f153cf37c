//! The training half of the neural models: training samples at texel centres with precomputed
//! direction codes, their encoding, and the forward and backward pass over one block (the
//! hand-written backward pass, checked against finite differences below). The optimiser,
//! schedule and checkpoints that drive it are in [`crate::model::train`].

#![allow(
    clippy::needless_range_loop,
    reason = "explicit lane indices keep the kernels in the shape LLVM vectorises, and comparable to the forward pass"
)]

use glam::{Vec2, Vec3};

use super::{BlockTaps, DirectionCode, NeuralModel, PARALLAX_MAX_HEIGHT, parallax_shift};
use crate::model::mlp::{Activations, Kernel, LANES, Lane, MlpGrads};
use crate::model::plane::Addressing;

impl NeuralModel {
    /// Every parameter group's length, in the flat order used by training:
    /// f_U, f_H, f_D (when present), then the MLP (per layer: weights, biases).
    pub fn param_groups(&self) -> Vec<(&'static str, usize)> {
        let mut g = vec![("plane_u", self.plane_u.data().len())];
        if let (Some(h), Some(d)) = (&self.plane_h, &self.plane_d) {
            g.push(("plane_h", h.data().len()));
            g.push(("plane_d", d.data().len()));
        }
        g.push(("mlp", self.mlp.param_count()));
        g
    }

    /// Fills the input rows from training-style samples (texel-centre positions, precomputed
    /// direction codes); short blocks repeat their last sample.
    fn encode_samples(&self, samples: &[TrainSample], acts: &mut Activations, taps: &mut BlockTaps) {
        #[cfg(target_arch = "x86_64")]
        if !self.config.parallax && super::simd_avx2::supported() {
            // SAFETY: `supported()` checked AVX2, FMA and F16C.
            return unsafe { super::simd_avx2::fill_samples(self, samples, acts, taps) };
        }
        self.encode_samples_scalar(samples, acts, taps);
    }

    /// [`NeuralModel::encode_samples`] one lane at a time (the reference, and the parallax path).
    pub(super) fn encode_samples_scalar(&self, samples: &[TrainSample], acts: &mut Activations, taps: &mut BlockTaps) {
        let cu = self.config.u_channels;
        let mut f = [0.0f32; crate::model::plane::MAX_CHANNELS];
        for l in 0..LANES {
            let s = &samples[l.min(samples.len() - 1)];
            taps.u[l] = self.plane_u.taps(s.uv, Addressing::Wrap);
            if self.config.parallax {
                taps.z[l] = taps.u[l];
                let z = self.plane_u.fetch_channel(&taps.z[l], 0);
                // Where the height is clamped it does not move the fetch: no gradient.
                taps.slope[l] = if z.abs() <= PARALLAX_MAX_HEIGHT { s.slope } else { Vec2::ZERO };
                taps.u[l] = self.plane_u.taps(s.uv + parallax_shift(z, s.slope, &self.plane_u), Addressing::Wrap);
            }
            self.plane_u.fetch(&taps.u[l], &mut f);
            let input = acts.input_mut();
            for c in 0..cu {
                input[c][l] = f[c];
            }
            self.encode_directions(l, s.code, acts, taps);
        }
    }

    /// Forward pass over one block of training-style samples (validation).
    pub(crate) fn eval_samples(
        &self,
        kernel: Kernel,
        block: &[TrainSample],
        acts: &mut Activations,
        taps: &mut BlockTaps,
    ) -> Vec<Vec3> {
        self.encode_samples(block, acts, taps);
        self.mlp.forward(kernel, acts);
        let o = acts.output();
        (0..block.len()).map(|l| Vec3::new(o[0][l], o[1][l], o[2][l])).collect()
    }

    /// Forward and backward over one block of training samples at texel centres with precomputed
    /// direction codes. Returns the sum of |error| over the block's valid lanes; accumulates
    /// parameter gradients (scaled by `grad_scale`, e.g. 1 / batch size, for the L1 mean) into
    /// `plane_grads` (f_U, f_H, f_D and ring-table data-shaped buffers) and `mlp_grads`.
    #[allow(clippy::too_many_arguments, reason = "the hot training kernel takes its buffers explicitly")]
    pub(crate) fn train_block(
        &self,
        kernel: Kernel,
        loss_fn: crate::model::train::Loss,
        samples: &[TrainSample],
        grad_scale: f32,
        acts: &mut Activations,
        taps: &mut BlockTaps,
        mlp_grads: &mut MlpGrads,
        plane_grads: &mut [Vec<f32>; 4],
    ) -> f64 {
        let n = samples.len();
        self.encode_samples(samples, acts, taps);
        self.mlp.forward(kernel, acts);
        let mut loss = 0.0f64;
        {
            let out = acts.output();
            let g = mlp_grads.output_grad_mut();
            for c in 0..3 {
                for l in 0..LANES {
                    if l < n {
                        let (v, d) = loss_fn.of(out[c][l] - samples[l].target[c]);
                        loss += v as f64;
                        g[c][l] = d * grad_scale;
                    } else {
                        g[c][l] = 0.0;
                    }
                }
            }
        }
        if self.mlp.output_relu() {
            // Recoverable output ReLU: where an output is clamped to 0 but the target lies above
            // it, let the gradient through (as if the unit were linear there). The forward pass
            // keeps the paper's ReLU; without this, a channel whose pre-activation turns negative
            // everywhere early in training (dark materials: mean values ~0.01) never recovers.
            // The output rows are read by the backward pass only for this mask.
            let g = mlp_grads.output_grad_mut();
            let out = acts.acts.last_mut().expect("invariant: an output layer");
            for c in 0..3 {
                for l in 0..LANES {
                    if out[c][l] <= 0.0 && g[c][l] < 0.0 {
                        out[c][l] = f32::MIN_POSITIVE;
                    }
                }
            }
        }
        self.mlp.backward(kernel, acts, mlp_grads);
        self.scatter_samples(n, mlp_grads.input_grad(), taps, plane_grads);
        loss
    }

    /// The MLP's input gradient `gin` of a block's first `n` lanes back into the planes'
    /// gradients through the taps the encoder kept: the AVX2 scatter for 8-channel planes
    /// without the parallax offset (the default models), else [`Self::scatter_samples_scalar`];
    /// the same sums either way.
    fn scatter_samples(&self, n: usize, gin: &[Lane], taps: &BlockTaps, plane_grads: &mut [Vec<f32>; 4]) {
        #[cfg(target_arch = "x86_64")]
        if self.config.u_channels == 8
            && (self.plane_h.is_none() || self.config.dir_channels == 8)
            && !self.config.parallax
            && super::simd_avx2::supported()
        {
            // SAFETY: `supported()` checked AVX2 (with FMA and F16C).
            return unsafe { super::simd_avx2::scatter_samples(self, n, gin, taps, plane_grads) };
        }
        self.scatter_samples_scalar(n, gin, taps, plane_grads);
    }

    /// [`Self::scatter_samples`] one lane and channel at a time (the reference, and the path of
    /// the parallax offset and other channel counts).
    pub(super) fn scatter_samples_scalar(
        &self,
        n: usize,
        gin: &[Lane],
        taps: &BlockTaps,
        plane_grads: &mut [Vec<f32>; 4],
    ) {
        let cu = self.config.u_channels;
        let mut gf = [0.0f32; crate::model::plane::MAX_CHANNELS];
        for l in 0..n {
            for c in 0..cu {
                gf[c] = gin[c][l];
            }
            if self.config.parallax {
                // The height moves the fetch: d loss / d height = grad . (d f_U / d position)
                // along the slope, scattered into channel 0 where the height was read.
                let dz = self.plane_u.directional_grad(&taps.u[l], &gf[..cu], taps.slope[l]);
                self.plane_u.scatter_channel_grad(&taps.z[l], 0, dz, &mut plane_grads[0]);
            }
            self.plane_u.scatter_grad(&taps.u[l], &gf[..cu], &mut plane_grads[0]);
            if let (Some(ph), Some(pd)) = (&self.plane_h, &self.plane_d) {
                let cd = self.config.dir_channels;
                for c in 0..cd {
                    gf[c] = gin[cu + c][l];
                }
                ph.scatter_grad(&taps.h[l], &gf[..cd], &mut plane_grads[1]);
                for c in 0..cd {
                    gf[c] = gin[cu + cd + c][l];
                }
                let w = taps.ring_w[l];
                if w > 0.0
                    && let Some(r) = &self.ring_d
                {
                    // The blend (1 - w) f_D + w R: R's share goes to the ring table's gradient,
                    // which the trainer takes back to f_D (`pole::ring_table_adjoint`).
                    let mut gr = [0.0f32; crate::model::plane::MAX_CHANNELS];
                    for c in 0..cd {
                        gr[c] = w * gf[c];
                        gf[c] *= 1.0 - w;
                    }
                    r.scatter_grad(&taps.ring[l], &gr[..cd], &mut plane_grads[3]);
                }
                pd.scatter_grad(&taps.d[l], &gf[..cd], &mut plane_grads[2]);
            }
        }
    }
}

/// A training sample: texel-centre position, precomputed direction code, measured value.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrainSample {
    /// Position in [0, 1)^2.
    pub uv: Vec2,
    /// Direction code of the measured (view, light) pair.
    pub code: DirectionCode,
    /// [`parallax_slope`](super::parallax_slope) of the pair's view (used when the model has a parallax offset).
    pub slope: Vec2,
    /// The measured RGB.
    pub target: Vec3,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::Repr;
    use crate::model::mlp::Output;
    use crate::model::neural::{NeuralConfigBuilder, PARALLAX_HEIGHT_SCALE, parallax_slope};
    use crate::model::plane::FeaturePlane;

    #[test]
    fn gradient_check_every_group_l1() {
        gradient_check(crate::model::train::Loss::L1, false, Output::Linear, false);
    }

    #[test]
    fn gradient_check_every_group_l2() {
        gradient_check(crate::model::train::Loss::L2, false, Output::Linear, false);
    }

    /// The parallax height's gradient goes through the bilinear slope of f_U at the moved
    /// position (and f_U's through both fetches).
    #[test]
    fn gradient_check_every_group_with_parallax() {
        gradient_check(crate::model::train::Loss::L2, true, Output::Linear, false);
    }

    /// Through the softplus output (its slope taken from the output value).
    #[test]
    fn gradient_check_every_group_softplus_output() {
        gradient_check(crate::model::train::Loss::L2, false, Output::Softplus, false);
    }

    /// Through the pole blend: f_D's share and the ring table's, taken back to f_D through the
    /// ring points (`pole::ring_table_adjoint`); half the samples lie near the mirror
    /// configuration, where the blend weighs.
    #[test]
    fn gradient_check_every_group_pole_blend() {
        gradient_check(crate::model::train::Loss::L2, false, Output::Linear, true);
    }

    /// Finite differences of the loss agree with the hand-written backward pass, for every
    /// parameter group (f_U, f_H, f_D, every MLP layer). Targets lie far below the outputs, so
    /// the L1 loss has no sign kink near the probe; a parameter whose +-step crosses a hidden
    /// ReLU kink has a one-sided derivative, so a small fraction `FD_KINK_FRACTION` may disagree.
    fn gradient_check(loss_fn: crate::model::train::Loss, parallax: bool, output: Output, pole_blend: bool) {
        const FD_STEP: f32 = 1e-3;
        /// Absolute + relative agreement: outputs carry f32 rounding ~1e-7 absolute, which over
        /// 2 * step is ~1e-4 at worst; 1% covers the rest.
        const FD_ABS: f32 = 2e-4;
        const FD_REL: f32 = 1e-2;
        const FD_KINK_FRACTION: f64 = 0.03;
        let cfg = NeuralConfigBuilder {
            u_channels: 2,
            dir_channels: 2,
            dir_resolution: 4,
            hidden: vec![8, 8],
            output_relu: false,
            output_softplus: false,
            repr: Repr::TriplePlane,
            parallax,
            pole_blend,
        }
        .output(output)
        .build()
        .unwrap();
        let mut model = NeuralModel::new(cfg, 4, 4, Vec3::splat(0.2), 9).unwrap();
        // Larger plane values so the planes matter.
        let mut rng = crate::rng::Rng::new(77);
        model.edit_plane_values(|p| p.iter_mut().for_each(|v| *v = rng.normal()));
        if parallax {
            // Heights of about a texel (a step of FD_STEP then moves the fetch a few hundredths
            // of a texel, so few probes cross a bilinear cell edge, where the slope jumps).
            let c = model.config.u_channels;
            model.plane_u.data_mut().iter_mut().step_by(c).for_each(|v| *v /= PARALLAX_HEIGHT_SCALE);
        }
        let target_offset = if loss_fn == crate::model::train::Loss::L1 { 20.0 } else { 0.5 };
        let samples: Vec<TrainSample> = (0..LANES)
            .map(|i| {
                let l = crate::Direction::from_spherical(rng.f32() * 1.4, rng.f32() * 6.0).unwrap();
                let v = if pole_blend && i % 2 == 0 {
                    // Near the light's mirror direction: theta_h of a few degrees.
                    let (t, p) =
                        (l.theta() + 0.1 * (rng.f32() - 0.5), l.phi() + std::f32::consts::PI + 0.1 * rng.f32());
                    crate::Direction::from_spherical(t.clamp(0.05, 1.4), p).unwrap()
                } else {
                    crate::Direction::from_spherical(rng.f32() * 1.4, rng.f32() * 6.0).unwrap()
                };
                TrainSample {
                    uv: Vec2::new(rng.f32(), rng.f32()),
                    code: model.direction_code(v, l),
                    slope: parallax_slope(v),
                    // L1: far below the outputs (no sign kink); L2 is smooth, so targets near the
                    // outputs keep its gradients as large as L1's (ReLU kinks then matter alike).
                    target: Vec3::new(rng.f32(), rng.f32(), rng.f32()) - target_offset,
                }
            })
            .collect();
        let scale = 1.0 / (3 * LANES) as f32;
        let kernel = Kernel::detect();
        let loss = |m: &NeuralModel| -> f64 {
            let mut a = Activations::new(&m.mlp);
            let mut t = BlockTaps::default();
            let out = m.eval_samples(kernel, &samples, &mut a, &mut t);
            let e = out.iter().zip(&samples).flat_map(|(o, s)| (*o - s.target).to_array());
            // In f64: e^2 of errors ~20 in f32 would round by more than the step's change.
            let of = |e: f64| if loss_fn == crate::model::train::Loss::L1 { e.abs() } else { e * e };
            e.map(|e| of(e as f64)).sum::<f64>() * scale as f64
        };
        // Analytic gradients (train_block scales by grad_scale per output component).
        let mut a = Activations::new(&model.mlp);
        let mut t = BlockTaps::default();
        let mut mg = MlpGrads::new(&model.mlp);
        let sizes = [
            model.plane_u.data().len(),
            model.plane_h.as_ref().unwrap().data().len(),
            model.plane_d.as_ref().unwrap().data().len(),
        ];
        let ring_len = model.ring_d.as_ref().map_or(0, |r| r.data().len());
        let mut pg = [vec![0.0; sizes[0]], vec![0.0; sizes[1]], vec![0.0; sizes[2]], vec![0.0; ring_len]];
        model.train_block(kernel, loss_fn, &samples, scale, &mut a, &mut t, &mut mg, &mut pg);
        if pole_blend {
            assert!(t.ring_w.iter().any(|w| *w > 0.0 && *w < 1.0), "no sample inside the blend: {:?}", t.ring_w);
            assert!(pg[3].iter().any(|v| *v != 0.0), "the ring table received no gradient");
            let ring_grad = std::mem::take(&mut pg[3]);
            super::super::pole::ring_table_adjoint(model.plane_d.as_ref().unwrap(), &ring_grad, &mut pg[2]);
        }
        let mut mlp_grad = vec![0.0; model.mlp.param_count()];
        mg.reduce_into(&mut mlp_grad);

        let mut checked = 0usize;
        let mut bad = 0usize;
        let mut check = |group: &str, i: usize, analytic: f32, plus: f64, minus: f64| {
            let fd = ((plus - minus) / (2.0 * FD_STEP as f64)) as f32;
            checked += 1;
            if (fd - analytic).abs() > FD_ABS + FD_REL * analytic.abs().max(fd.abs()) {
                bad += 1;
                eprintln!("{group}[{i}]: analytic {analytic}, finite difference {fd}");
            }
        };
        for g in 0..3 {
            for i in 0..sizes[g] {
                let mut m = model.clone();
                fn plane(m: &mut NeuralModel, g: usize) -> &mut FeaturePlane {
                    match g {
                        0 => &mut m.plane_u,
                        1 => m.plane_h.as_mut().unwrap(),
                        _ => m.plane_d.as_mut().unwrap(),
                    }
                }
                plane(&mut m, g).data_mut()[i] += FD_STEP;
                m.refresh_ring();
                let plus = loss(&m);
                plane(&mut m, g).data_mut()[i] -= 2.0 * FD_STEP;
                m.refresh_ring();
                let minus = loss(&m);
                check(["plane_u", "plane_h", "plane_d"][g], i, pg[g][i], plus, minus);
            }
        }
        let base = model.mlp.params();
        for i in 0..base.len() {
            let mut m = model.clone();
            let mut p = base.clone();
            p[i] += FD_STEP;
            m.mlp.set_params(&p).unwrap();
            let plus = loss(&m);
            p[i] -= 2.0 * FD_STEP;
            m.mlp.set_params(&p).unwrap();
            let minus = loss(&m);
            check("mlp", i, mlp_grad[i], plus, minus);
        }
        let frac = bad as f64 / checked as f64;
        println!("gradient check ({loss_fn:?}): {checked} parameters, {bad} disagree (kinks)");
        assert!(frac <= FD_KINK_FRACTION, "{bad} of {checked} gradients disagree with finite differences");
        // Every group must actually receive gradient.
        for (g, name) in ["plane_u", "plane_h", "plane_d"].iter().enumerate() {
            assert!(pg[g].iter().any(|v| *v != 0.0), "{name} received no gradient");
        }
    }
}
