//! Where tract spends a world-model call: runs the optimised graph at a fixed batch several
//! times and prints the time per operator type (and the ten slowest nodes), summed over runs.
//!
//! `cargo run --release -p plan8-onnx --example profile_ops -- WORLD_MODEL.onnx [BATCH] [RUNS]`
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::collections::HashMap;
use std::time::Instant;

use tract_onnx::prelude::*;

fn main() -> TractResult<()> {
    let args: Vec<String> = std::env::args().collect();
    let Some(path) = args.get(1) else {
        eprintln!("usage: profile_ops WORLD_MODEL.onnx [BATCH] [RUNS]");
        std::process::exit(2);
    };
    let batch: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(240);
    let runs: usize = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(20);
    let mut model = tract_onnx::onnx().model_for_path(path)?;
    let (tau, n) = (4usize, 8usize);
    if std::env::var_os("SYMBOLIC").is_some() {
        // As the runtime loads it: one plan for any batch size.
        let b: TDim = model.symbols.sym("B").into();
        model.set_input_fact(
            0,
            InferenceFact::dt_shape(i64::datum_type(), tvec![b.clone(), tau.into(), n.into()]),
        )?;
        model.set_input_fact(
            1,
            InferenceFact::dt_shape(f32::datum_type(), tvec![b.clone(), 3.into()]),
        )?;
        model.set_input_fact(
            2,
            InferenceFact::dt_shape(i64::datum_type(), tvec![b, n.into()]),
        )?;
    } else {
        model.set_input_fact(0, i64::fact([batch, tau, n]).into())?;
        model.set_input_fact(1, f32::fact([batch, 3]).into())?;
        model.set_input_fact(2, i64::fact([batch, n]).into())?;
    }
    let plan = model.into_optimized()?.into_runnable()?;
    let mut state = TypedSimpleState::new(&plan)?;
    let history = Tensor::from_shape(&[batch, tau, n], &vec![7i64; batch * tau * n])?;
    let action = Tensor::from_shape(&[batch, 3], &vec![0.5f32; batch * 3])?;
    let targets = Tensor::from_shape(&[batch, n], &vec![64_000i64; batch * n])?;
    let inputs = || {
        tvec![
            history.clone().into_tvalue(),
            action.clone().into_tvalue(),
            targets.clone().into_tvalue()
        ]
    };
    state.run(inputs())?; // warm-up
    let mut per_node: HashMap<usize, f64> = HashMap::new();
    let t0 = Instant::now();
    for _ in 0..runs {
        state.run_plan_with_eval(inputs(), |ctx, op_state, node, input| {
            let t = Instant::now();
            let r = tract_onnx::tract_core::plan::eval(ctx, op_state, node, input);
            *per_node.entry(node.id).or_default() += t.elapsed().as_secs_f64();
            r
        })?;
    }
    let wall = t0.elapsed().as_secs_f64() / runs as f64 * 1e3;
    let model = plan.model();
    let mut per_op: HashMap<String, (f64, usize)> = HashMap::new();
    for (&id, &t) in &per_node {
        let e = per_op
            .entry(model.node(id).op().name().to_string())
            .or_default();
        e.0 += t;
        e.1 += 1;
    }
    let total: f64 = per_node.values().sum();
    println!(
        "{path}: batch {batch}, {} nodes, {wall:.2} ms per call (wall), {:.2} ms in nodes",
        model.nodes().len(),
        total / runs as f64 * 1e3
    );
    let mut ops: Vec<_> = per_op.into_iter().collect();
    ops.sort_by(|a, b| b.1.0.total_cmp(&a.1.0));
    for (name, (t, count)) in ops {
        println!(
            "  {:>7.3} ms  {:>5.1} %  {count:>3} × {name}",
            t / runs as f64 * 1e3,
            100.0 * t / total
        );
    }
    let mut nodes: Vec<_> = per_node.into_iter().collect();
    nodes.sort_by(|a, b| b.1.total_cmp(&a.1));
    println!("slowest nodes:");
    for (id, t) in nodes.into_iter().take(
        std::env::var("TOP")
            .ok()
            .and_then(|s| s.parse().ok())
            .unwrap_or(12),
    ) {
        let node = model.node(id);
        println!(
            "  {:>7.3} ms  {} {:?}",
            t / runs as f64 * 1e3,
            node,
            model
                .node_output_facts(id)?
                .first()
                .map(|f| f.shape.to_tvec())
        );
    }
    Ok(())
}
