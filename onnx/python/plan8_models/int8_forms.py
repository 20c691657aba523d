"""Which int8 form of the world model, if any, tract runs faster than f32 (issue 17, point 3).

Writes, from a shipped f32 world model, the forms onnxruntime's quantizer makes:
- `qoperator`: the shipped recipe (static QLinearMatMul, per-tensor weights, activation-only
  MatMuls left in f32);
- `qdq`: the same quantisation as QuantizeLinear/DequantizeLinear pairs around f32 MatMuls,
  the form tract's optimiser is meant to fold into integer kernels;
- `qdq_per_channel`: `qdq` with per-output-channel weight scales;
- `weights_only`: dynamic quantisation (int8 weights, activations quantised per call:
  DynamicQuantizeLinear + MatMulInteger), no calibration.
Each form's greedy-token agreement with f32 is measured with onnxruntime on held-out windows
(worlds 900000.., the pipeline's masks); `plan8-sim bench-plan --models OUT/<form>` or the
`profile_ops` example then times it in tract (scripts/int8-forms.sh runs both).

`python -m plan8_models.int8_forms --out DIR [--tokens 8]`
"""

import argparse
import json
import shutil
from pathlib import Path

import onnx

from . import data as simdata
from . import export
from .pipeline import DEV, activation_matmuls, argmax_agreement, run_encoder, run_wm, wm_config, wm_eval_inputs
from .train_tokenizer import latents_to_ids

# form name -> (export.quantize_int8's form, per-channel weights)
RECIPES = {"qoperator": ("qoperator", False), "qdq": ("qdq", False), "qdq_per_channel": ("qdq", True),
           "weights_only": ("weights_only", False)}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--models", default=str(simdata.repo_root() / "onnx" / "models"),
                    help="folder of the shipped f32 models (default: onnx/models)")
    ap.add_argument("--tokens", type=int, default=8, choices=(8, 16))
    ap.add_argument("--out", required=True, help="writes OUT/<form>/ with a model set per form, and OUT/agreement.json")
    args = ap.parse_args(argv)
    models, out, N = Path(args.models), Path(args.out), args.tokens
    enc, wm = models / f"encoder_{N}tok.onnx", models / f"world_model_{N}tok.onnx"
    cfg = wm_config(models / f"world_model_{N}tok.pt")
    print(f"int8-forms: {wm} ({N} tokens) -> {out}", flush=True)
    # Calibration on training worlds, agreement on development worlds (the pipeline's seeds).
    tr = simdata.load(simdata.make_dataset(simdata.DataSpec(0, 40, 2, 64)))
    ho = simdata.load(simdata.make_dataset(simdata.DataSpec(DEV, DEV + 20, 2, 64)))
    ids_tr = latents_to_ids(run_encoder(enc, tr.frames))
    ids_ho = latents_to_ids(run_encoder(enc, ho.frames))
    ci = wm_eval_inputs(ids_tr, tr, cfg, 8 * 64, seed=1)
    calibration = [{"history": ci[0][i:i + 64], "action": ci[1][i:i + 64], "targets": ci[2][i:i + 64]}
                   for i in range(0, len(ci[0]), 64)]
    ev = wm_eval_inputs(ids_ho, ho, cfg, 960, seed=2)
    l32 = run_wm(wm, *ev[:3])
    report = {}
    for form, (recipe, per_channel) in RECIPES.items():
        d = out / form
        d.mkdir(parents=True, exist_ok=True)
        target = d / f"world_model_{N}tok_int8.onnx"
        export.quantize_int8(wm, target, calibration, per_channel=per_channel, exclude=activation_matmuls(wm),
                             form=recipe)
        # The camera side stays f32: the int8 set of this folder differs from f32 only in the
        # world model, so bench-plan --precision int8 times the world model's form.
        shutil.copy(enc, d / f"encoder_{N}tok_int8.onnx")
        for f in (enc, wm):
            shutil.copy(f, d / f.name)
        masked, every = argmax_agreement(l32, run_wm(target, *ev[:3]), cfg, ev[3])
        nodes = len(onnx.load(str(target)).graph.node)
        report[form] = {"greedy_token_agreement_masked": masked, "greedy_token_agreement_all": every,
                        "nodes": nodes, "bytes": target.stat().st_size}
        print(f"  {form:16s} agreement with f32 {100 * masked:.2f} % (masked), {100 * every:.2f} % (all); "
              f"{nodes} nodes, {target.stat().st_size / 1e3:.0f} kB", flush=True)
    (out / "agreement.json").write_text(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
