//! The machine's matmul peak as tract reaches it: a large f32 MatMul (a 1024×256 activation
//! times a 256×256 weight, the shape of a batched linear layer) run by one tract state per
//! thread for a while. Benchmarks divide a model's multiply-adds by this to say what fraction
//! of the machine a plan uses.

use std::time::{Duration, Instant};

use tract_onnx::pb::{GraphProto, tensor_proto::DataType};
use tract_onnx::prelude::*;

use crate::error::{ModelError, Result};
use crate::proto::{floats, model, node, vi};

/// Rows, inner size and columns of the probe's MatMul.
pub const PROBE_SHAPE: (usize, usize, usize) = (1024, 256, 256);

/// What the probe measured.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MatmulPeak {
    /// Threads that ran the probe at the same time, one tract state each.
    pub threads: usize,
    /// Multiply-adds per second summed over the threads, in 10⁹ (GFMA/s; GFLOP/s is twice it).
    pub gfma_per_s: f64,
}

fn probe_err(reason: String) -> ModelError {
    ModelError::Run {
        model: "matmul probe".into(),
        reason,
    }
}

/// Runs the probe on `threads` threads for about `duration` and returns the aggregate rate.
pub fn matmul_peak(threads: usize, duration: Duration) -> Result<MatmulPeak> {
    let (m, k, n) = PROBE_SHAPE;
    let w: Vec<f32> = (0..k * n)
        .map(|i| ((i % 97) as f32 - 48.0) / 97.0)
        .collect();
    let g = GraphProto {
        name: "matmul_probe".into(),
        node: vec![node("MatMul", &["a", "w"], "y", vec![])],
        initializer: vec![floats("w", &[k as i64, n as i64], w)],
        input: vec![vi("a", DataType::Float, &[&m.to_string(), &k.to_string()])],
        output: vec![vi("y", DataType::Float, &[&m.to_string(), &n.to_string()])],
        ..Default::default()
    };
    let proto = model(g, vec![]);
    let tract = |e: TractError| probe_err(format!("{e:#}"));
    let plan = tract_onnx::onnx()
        .model_for_proto_model(&proto)
        .map_err(tract)?
        .into_optimized()
        .map_err(tract)?
        .into_runnable()
        .map_err(tract)?;
    let a = Tensor::from_shape(&[m, k], &vec![0.5f32; m * k]).map_err(tract)?;
    let threads = threads.max(1);
    let runs: Vec<Result<(u64, Duration)>> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..threads)
            .map(|_| {
                let (plan, a) = (&plan, &a);
                s.spawn(move || -> Result<(u64, Duration)> {
                    let mut state = TypedSimpleState::new(plan).map_err(tract)?;
                    state.run(tvec![a.clone().into_tvalue()]).map_err(tract)?; // warm-up
                    let t0 = Instant::now();
                    let mut count = 0u64;
                    while t0.elapsed() < duration || count < 3 {
                        state.run(tvec![a.clone().into_tvalue()]).map_err(tract)?;
                        count += 1;
                    }
                    Ok((count, t0.elapsed()))
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| {
                h.join()
                    .unwrap_or_else(|_| Err(probe_err("a probe thread panicked".into())))
            })
            .collect()
    });
    let mut gfma = 0.0;
    for r in runs {
        let (count, t) = r?;
        gfma += (count as f64 * (m * k * n) as f64) / t.as_secs_f64() / 1e9;
    }
    Ok(MatmulPeak {
        threads,
        gfma_per_s: gfma,
    })
}
