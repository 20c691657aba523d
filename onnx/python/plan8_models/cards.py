"""plan8's model cards, encoder_<N>tok.md and world_model_<N>tok.md: the templates in
card_templates/ filled with the metrics of a run (the dict the pipeline writes as
metrics_<N>tok.json), the preset and the world-model config.

Templates use `str.format_map` fields: `{idm_r2_mean:.3f}` (a metric), `{tok_cfg[d]}` (a nested
one), `{pre.train.seed_start}` (the preset), `{cfg.d}` (the world-model config), and the few
values computed here (percentages, provenance lines, the list of missed targets). The prose is
in the templates; what a missed target was traced to is in docs/models.md, which the cards link
to. A value the metrics lack raises `CardError` naming the card and the key.
"""

from importlib.resources import files as package_files
from pathlib import Path

# The cards ship in onnx/models/; the lab findings they link to, from there.
FINDINGS = "../../docs/models.md"
IDM_TRACED = f"What it was traced to: [docs/models.md]({FINDINGS}#what-the-idm-shortfall-was-traced-to)."
INT8_TRACED = f"What it was traced to: [docs/models.md]({FINDINGS}#what-the-int8-shortfalls-were-traced-to)."
FIRST_CUT = "a FIRST CUT on a reduced budget, not the 2-hour training of scripts/train-models.sh"


class CardError(LookupError):
    """A card needs a value that its metrics lack."""

    def __str__(self):
        return self.args[0]


class Metrics(dict):
    """A metrics dict whose missing keys, nested ones included, raise `CardError` naming them."""

    def __init__(self, data, card, path=""):
        super().__init__(data)
        self.card, self.path = card, path

    def __missing__(self, key):
        raise CardError(f"{self.card}: the metrics have no {self.path}{key!r} (see metrics_<N>tok.json)")

    def __getitem__(self, key):
        v = super().__getitem__(key)
        return Metrics(v, self.card, f"{self.path}{key!r} -> ") if isinstance(v, dict) else v


def metrics(m, card):
    """`m` as a `Metrics` of the card named `card`."""
    return m if isinstance(m, Metrics) else Metrics(m, card)


def render(template, card, m, **values):
    """card_templates/<template> filled from the metrics `m` and `values` (which win)."""
    text = (package_files(__package__) / "card_templates" / template).read_text()
    return text.format_map(Metrics({**m, **values}, card))


def _pcts(fractions):
    return " / ".join(f"{100 * v:.1f}" for v in fractions)


def _common(N, pre, m, files):
    """The values both cards use beside the metrics."""
    return dict(N=N, pre=pre, files=", ".join(f"`{f}`" for f in files), total_min=m.get("total_wall_s", 0) / 60)


def _trained_by(pre):
    return (f"Trained by `python -m plan8_models.pipeline --preset {pre.name}` ("
            + (FIRST_CUT if pre.name == "first-cut" else "preset " + pre.name) + ").")


def _shortfalls(items):
    """The card's closing section from (target met, what was missed) pairs."""
    bad = [text for ok, text in items if not ok]
    if not bad:
        return "\n## Targets\nAll targets of the table above are met.\n"
    return "\n## Targets missed (reported, not hidden)\n" + "".join(f"- {t}\n" for t in bad)


def _tokenizer_provenance(pre, m):
    """The card's 'trained by', steps and wall-time lines, and the ranking loss's paragraph:
    from this run, or from the train_tokenizer checkpoint the run was given."""
    src = m.get("tokenizer_from")
    tc = m.get("tokenizer_train_config") or {"steps": pre.tok.steps, "batch": pre.tok.batch,
                                             "idm_weight": pre.tok.idm_weight, "rank_weight": pre.tok.rank_weight}
    if src is None:
        by = _trained_by(pre)
        steps = f"MAE {pre.tok.mae_steps} x {pre.tok.mae_batch} frames; resampler {tc['steps']} x {tc['batch']} frame pairs"
        wall = f"MAE {m['mae_wall_s']:.0f} s, resampler {m['tokenizer_wall_s']:.0f} s"
    else:
        by = (f"Resampler trained by `{src['command']}` on the frozen backbone of `{src['backbone_from']}` "
              f"(tokenizer id `{src['backbone_tokenizer_id']}`, itself from the MAE stage of "
              f"`python -m plan8_models.pipeline --preset {pre.name}`); then exported, probed and given its world model by "
              f"`python -m plan8_models.pipeline --preset {pre.name} --tokenizer N=CHECKPOINT` (`scripts/train-models.sh "
              + ("pixrank8`, the second stage of the shipped preset full)." if tc.get("rank_target") == "pixels"
                 else "rank8`)."))
        steps = f"resampler {tc['steps']} x {tc['batch']} frame pairs (backbone: the earlier run's MAE stage)"
        wall = f"resampler {m['tokenizer_wall_s']:.0f} s"
    rank = ""
    if tc.get("rank_weight", 0) > 0:
        pixels = tc.get("rank_target", "pose") == "pixels"
        rank = "\n" + render("ranking_loss.md", "ranking-loss paragraph", {}, rank_weight=tc["rank_weight"],
                             rank_k=tc.get("rank_k", 8), rank_window=tc.get("rank_window", 16),
                             rank_temperature=tc.get("rank_temperature", 0.1),
                             rank_margin=tc.get("rank_margin", 0.005 if pixels else 0.1),
                             target_name="pixel distance (`--rank-target pixels`)" if pixels else "pose",
                             target_def=("pixel distances to the anchor (`metric.pixel_distance`: the mean absolute "
                                         "RGB difference in [0, 1], the image cost that plans best on oracle dynamics)")
                             if pixels else "pose distances to the anchor (||dp|| + 0.5 m/rad |dyaw|)").rstrip("\n")
    if tc.get("spread_weight", 0) > 0 and tc.get("rank_weight", 0) > 0:
        # Training applies the spread term to the ranking groups only.
        rank += (f" A **spread term** (weight {tc['spread_weight']}, `plan8_models.metric.spread_loss`) keeps "
                 "the bounded latents of those groups spread (VICReg's variance hinge).")
    if tc.get("dynamics_weight", 0) > 0:
        rank += (f"\n\nA **forward-dynamics term** (weight {tc['dynamics_weight']}, "
                 "`plan8_models.tokenizer.ForwardDynamicsHead`, training only): the MSE of an MLP's prediction "
                 "of frame t+1's codes from frame t's and the action, so that the codes move as the action says.")
    return by, steps, wall, rank + "\n" if rank else rank


def short_card_prefix(N, pre, m, files):
    """The encoder card without its closing targets section."""
    m = metrics(m, f"encoder_{N}tok.md")
    by, steps, wall, rank = _tokenizer_provenance(pre, m)
    return render("encoder.md", m.card, m, **_common(N, pre, m, files), by=by, steps=steps, wall=wall, rank=rank,
                  bits=16 * N, enc_int8_token_pct=100 * m["enc_int8_token_agreement"],
                  enc_int8_digit_pcts=_pcts(m["enc_int8_digit_agreement"]))


def card_encoder(N, pre, m, files):
    m = metrics(m, f"encoder_{N}tok.md")
    r2, int8 = m["idm_r2_mean"], m["enc_int8_token_agreement"]
    short = _shortfalls([
        (r2 >= 0.8, f"IDM probe R^2 {r2:.3f} < 0.8 (dx {m['idm_r2_dx']:.3f}, dy {m['idm_r2_dy']:.3f}, "
                    f"dyaw {m['idm_r2_dyaw']:.3f}). {IDM_TRACED}"),
        (int8 >= 0.95, f"int8 encoder token agreement {100 * int8:.1f} % < 95 %: "
                       f"use the f32 encoder (it runs once per frame). {INT8_TRACED}"),
    ])
    return short_card_prefix(N, pre, m, files) + short


def short_card_wm(N, pre, m, files, cfg):
    """The world-model card without its closing targets section."""
    m = metrics(m, f"world_model_{N}tok.md")
    acc, acc20 = m["wm_acc"], m["wm_acc_hm20"]
    retrained = m.get("world_model_retrained")
    retrained = f"Retrained alone with `--world-model-only` on the shipped tokenizer: {retrained}." if retrained else ""
    by = _trained_by(pre)
    if m.get("tokenizer_from"):
        by = (f"Trained by `python -m plan8_models.pipeline --preset {pre.name} --tokenizer {N}=CHECKPOINT` "
              f"on the tokens of that tokenizer checkpoint (the encoder's card says how it was trained).")
    return render("world_model.md", m.card, m, **_common(N, pre, m, files), cfg=cfg, by=by,
                  retrained=retrained, wm_steps=m.get("wm_steps", pre.wm.steps),
                  acc_pcts=_pcts(acc[f"acc_dim{i}"] for i in range(6)),
                  acc20_pcts=_pcts(acc20[f"acc_dim{i}"] for i in range(6)),
                  copy_pcts=_pcts(acc[f"copy_acc_dim{i}"] for i in range(6)),
                  acc_token_pct=100 * acc["acc_token"], acc20_token_pct=100 * acc20["acc_token"],
                  copy_token_pct=100 * acc["copy_acc_token"],
                  int8_masked_pct=100 * m["wm_int8_argmax_agreement_masked"],
                  int8_all_pct=100 * m["wm_int8_argmax_agreement_all"],
                  int8_digit_pcts=_pcts(m.get("wm_int8_digit_agreement_masked", [])),
                  maskgit_steps=4 if N <= 8 else 8, plan_calls=32 if N <= 8 else 64,
                  **_jump_texts(cfg, m))


def _jump_texts(cfg, m):
    """What the card says of the training windows and the accuracy: one step, or jumps."""
    k = cfg.jump_steps
    if not k:
        return dict(window_text="4 history frames, action, next frame", jump_text="",
                    acc_text="Next-frame accuracy: the whole next frame predicted in one greedy pass from "
                             "all-masked targets.")
    one = m.get("wm_acc_1step")
    one = (f" One step ahead (how the NWM protocol's step-by-step rollouts use it): "
           f"{100 * one['acc_token']:.1f} % of whole tokens (copying {100 * one['copy_acc_token']:.1f} %), "
           f"{100 * one['acc_changed_digits']:.1f} % of the digits that change." if one else "")
    return dict(
        window_text=f"4 history frames, the actions of the next k = 1..{k} steps composed into one "
                    "displacement, the frame k steps ahead; every k alike",
        jump_text=f"\n**A jump model** (`plan8.jump_steps` = {k}): the action is the robot's displacement over "
                  f"1 to {k} steps in the frame of the newest history frame (`plan8_core::Action::then`), the "
                  "target the frame that many steps ahead, so that the closed-loop planner "
                  f"(`Rollout::Jump`) predicts the final frame of a candidate of up to {k} steps in one "
                  f"MaskGIT pass of {4 if cfg.tokens <= 8 else 8} calls instead of one pass per step; with "
                  "one step's action it is also an ordinary one-step model.\n",
        acc_text=f"Accuracy {k} steps ahead: the whole frame {k} steps past the newest history frame predicted "
                 "in one greedy pass from all-masked targets, given the composed displacement." + one)


def card_wm(N, pre, m, files, cfg):
    m = metrics(m, f"world_model_{N}tok.md")
    digits = min(m.get("wm_int8_digit_agreement_masked", [0]))
    whole, acc = m["wm_int8_argmax_agreement_masked"], m["wm_acc"]
    short = _shortfalls([
        (digits >= 0.95, "int8 vs f32 per-dimension argmax agreement below 95 % on some dimension"),
        (whole >= 0.95, f"int8 vs f32 whole-token agreement (all 6 argmaxes equal) {100 * whole:.1f} % < 95 % "
                        f"(per dimension it is {digits * 100:.1f} % or better). {INT8_TRACED}"),
        (acc["acc_token"] > acc["copy_acc_token"],
         f"whole-token next-frame accuracy {100 * acc['acc_token']:.1f} % does not beat copying the newest "
         f"history frame ({100 * acc['copy_acc_token']:.1f} %)"),
    ])
    return short_card_wm(N, pre, m, files, cfg) + short


def card_files(N):
    """The files the encoder card and the world-model card of the N-token models describe."""
    return ([f"encoder_{N}tok.onnx", f"encoder_{N}tok_int8.onnx"],
            [f"world_model_{N}tok.onnx", f"world_model_{N}tok_int8.onnx", f"world_model_{N}tok.pt"])


def write_cards(preset, N, m, out: Path, wcfg):
    """encoder_<N>tok.md and world_model_<N>tok.md in `out` from the metrics `m`."""
    files_e, files_w = card_files(N)
    (out / f"encoder_{N}tok.md").write_text(card_encoder(N, preset, m, files_e))
    (out / f"world_model_{N}tok.md").write_text(card_wm(N, preset, m, files_w, wcfg))
