//! The GPU's side of btf-core's speed-accuracy sweep ([`btf_core::sweep::GpuTimer`]): device
//! timestamps of a batch of queries through the evaluator, on a hardware adapter only (a
//! software adapter's timestamps are CPU time of a driver).

use std::time::Instant;

use btf_core::model::Query;
use btf_core::sweep::{GpuJob, GpuStatus, GpuTime, GpuTimer};

use crate::{AdapterChoice, EvalOptions, Evaluator, Gpu, PlanePrecision};

/// Timed calls per figure after one warm-up call (the fastest counts).
pub const TIMED_CALLS: usize = 3;

impl GpuTimer for Gpu {
    fn time(&self, job: GpuJob<'_>, queries: &[Query]) -> Result<GpuTime, String> {
        let eval = match job {
            GpuJob::Neural { model, synth, f16 } => {
                let precision = if f16 { PlanePrecision::F16 } else { PlanePrecision::F32 };
                Evaluator::with_options(self, model, synth, EvalOptions::with_precision(precision))
            }
            GpuJob::Pca(m) => Evaluator::with_pca(self, m),
        }
        .map_err(|e| e.to_string())?;
        eval.eval_timed(queries).map_err(|e| e.to_string())?;
        let (mut device, mut wall) = (f64::MAX, f64::MAX);
        for _ in 0..TIMED_CALLS {
            let t = Instant::now();
            let r = eval.eval_timed(queries).map_err(|e| e.to_string())?;
            wall = wall.min(t.elapsed().as_secs_f64());
            device = device.min(r.gpu_seconds.ok_or("the adapter returned no timestamps")?);
        }
        Ok(GpuTime { device_ms: device * 1e3, wall_ms: wall * 1e3 })
    }
}

/// The high-performance adapter when it is hardware with timestamps (`Some`), and what a
/// sweep records about it either way. `probe = false` looks for none.
pub fn hardware_timer(probe: bool) -> (Option<Gpu>, GpuStatus) {
    let none = |adapter: Option<String>, reason: String| GpuStatus { hardware: false, adapter, reason: Some(reason) };
    if !probe {
        return (None, none(None, "not probed (--no-gpu)".into()));
    }
    match Gpu::new(AdapterChoice::HighPerformance) {
        Ok(g) if g.is_software() => {
            let reason = format!(
                "only a software adapter ({}): its timings are CPU time of a driver, not GPU figures",
                g.describe()
            );
            (None, none(Some(g.describe()), reason))
        }
        Ok(g) if !g.has_timestamps() => {
            let reason = format!("{} has no timestamp queries", g.describe());
            (None, none(Some(g.describe()), reason))
        }
        Ok(g) => {
            let status = GpuStatus { hardware: true, adapter: Some(g.describe()), reason: None };
            (Some(g), status)
        }
        Err(e) => (None, none(None, format!("no adapter: {e}"))),
    }
}
