"""Trains the tokenizer in two stages on simulator frames (training seeds only):
1. MAE pretraining of the ViT backbone (pixel-normalised masked-patch loss);
2. backbone frozen; resampler + FSQ trained through a pixel decoder (reconstruction MSE from the
   N quantised tokens) plus an auxiliary inverse-dynamics loss (codes of frames t, t+1 -> the
   action between them), which pushes pose information into the tokens.
"""

import time
from dataclasses import dataclass, replace

import numpy as np
import torch

from . import fsq, metric
from .goal_locator import loss_fn as pose_loss_fn, relative_pose
from .schedule import cosine_lr
from .tokenizer import MAE, ForwardDynamicsHead, RelativePoseHead, Tokenizer, TokenizerConfig


@dataclass
class TokenizerTrainConfig:
    mae_steps: int = 2000
    mae_batch: int = 64
    mae_lr: float = 1.5e-3
    steps: int = 3000
    batch: int = 64       # frame pairs per step
    lr: float = 1e-3
    idm_weight: float = 1.0
    margin_weight: float = 0.0   # pull the bounded latents to their FSQ levels (int8 robustness); 0 = off
    rounding: bool = True        # False: train on unrounded latents (diagnose resampler --no-rounding)
    # Planning-cost ranking (metric.rank_loss): groups of an anchor and rank_k frames of its
    # trajectory within rank_window steps, whose latent L1 order should follow pose distance.
    rank_weight: float = 0.0     # 0 = off
    rank_groups: int = 32
    rank_k: int = 8
    rank_window: int = 16
    rank_temperature: float = 0.1
    spread_weight: float = 0.0   # metric.spread_loss on the rank groups' latents; 0 = off
    # What the ranking follows: "pose" (the pose oracle's distance to the anchor) or "pixels"
    # (the mean absolute RGB difference to the anchor frame, the image cost that plans best on
    # oracle dynamics); rank_margin is in the target's units.
    rank_target: str = "pose"
    rank_margin: float = 0.1
    # Forward dynamics (tokenizer.ForwardDynamicsHead): frame t+1's codes predicted from frame
    # t's and the action, so that the codes change as the action says; 0 = off.
    dynamics_weight: float = 0.0
    dynamics_hidden: int = 256
    # Relative pose (tokenizer.RelativePoseHead): the pose of each rank-group member in its
    # anchor's robot frame (and back) predicted from the two frames' codes, the goal locator's
    # task, so that the codes carry where a view lies from another; 0 = off. Uses the rank
    # groups (rank_groups x rank_k pairs a step), with or without the ranking term.
    pose_weight: float = 0.0
    pose_hidden: int = 256
    bf16: bool = False           # bf16 autocast for the resampler stage (AMX on this CPU)
    seed: int = 0
    log_every: int = 100


def pretrain_backbone(cfg: TokenizerConfig, tc: TokenizerTrainConfig, frames, log=print):
    torch.manual_seed(tc.seed)
    rng = np.random.default_rng(tc.seed)
    mae = MAE(cfg)
    opt = torch.optim.AdamW(mae.parameters(), lr=tc.mae_lr, betas=(0.9, 0.95), weight_decay=0.05)
    t0 = time.time()
    for step in range(tc.mae_steps):
        cosine_lr(opt, tc.mae_lr, step, tc.mae_steps, max(1, tc.mae_steps // 20))
        idx = rng.integers(0, len(frames), tc.mae_batch)
        loss = mae(torch.from_numpy(frames[idx]))
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if step % tc.log_every == 0 or step == tc.mae_steps - 1:
            log(f"  mae step {step:5d}/{tc.mae_steps} loss {loss.item():.4f} ({time.time() - t0:.0f} s)")
    return mae.backbone, {"mae_final_loss": float(loss.item()), "mae_wall_s": time.time() - t0}


@torch.no_grad()
def backbone_features(backbone, frames, batch=256):
    backbone.eval()
    out = np.empty((len(frames), backbone.cfg.grid ** 2, backbone.cfg.d), np.float16)
    for i in range(0, len(frames), batch):
        out[i:i + batch] = backbone(torch.from_numpy(frames[i:i + batch])).numpy()
    return out


def train_resampler(cfg: TokenizerConfig, tc: TokenizerTrainConfig, backbone, data, log=print, feats=None):
    """data: a data.Trajectories of training frames; feats: their backbone features if already
    computed (`backbone_features`). Returns the Tokenizer and its stats."""
    torch.manual_seed(tc.seed + 1)
    rng = np.random.default_rng(tc.seed + 1)
    tok = Tokenizer(cfg)
    tok.encoder.backbone.load_state_dict(backbone.state_dict())
    tok.encoder.backbone.requires_grad_(False)
    t0 = time.time()
    if feats is None:
        feats = backbone_features(tok.encoder.backbone, data.frames)
        log(f"  backbone features of {len(feats)} frames in {time.time() - t0:.0f} s")
    pairs = data.windows(2)
    a_mean, a_std = data.actions[pairs].mean(0), data.actions[pairs].std(0) + 1e-6
    params = [p for p in tok.parameters() if p.requires_grad]
    dynamics = None
    if tc.dynamics_weight > 0:
        # Made after the tokenizer, so that every run without the term initialises as before.
        dynamics = ForwardDynamicsHead(cfg.tokens, len(cfg.levels), tc.dynamics_hidden)
        params += list(dynamics.parameters())
    pose_head = None
    if tc.pose_weight > 0:
        # Made after the others, so that every run without the term initialises as before.
        pose_head = RelativePoseHead(cfg.tokens, len(cfg.levels), tc.pose_hidden)
        params += list(pose_head.parameters())
    aux = {}
    opt = torch.optim.AdamW(params, lr=tc.lr, betas=(0.9, 0.95), weight_decay=0.01)
    for step in range(tc.steps):
        cosine_lr(opt, tc.lr, step, tc.steps, max(1, tc.steps // 20))
        i = pairs[rng.integers(0, len(pairs), tc.batch)]
        act = torch.from_numpy((data.actions[i] - a_mean) / a_std).float()
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=tc.bf16):
            loss, rec, idm = tok.loss(torch.from_numpy(feats[i]), torch.from_numpy(feats[i + 1]),
                                      torch.from_numpy(data.frames[i]), torch.from_numpy(data.frames[i + 1]),
                                      act, tc.idm_weight, tc.margin_weight, tc.rounding,
                                      dynamics=dynamics, dynamics_weight=tc.dynamics_weight, aux=aux)
            rank = torch.zeros(())
            pose = torch.zeros(())
            if tc.rank_weight > 0 or pose_head is not None:
                g = metric.group_indices(data, tc.rank_groups, tc.rank_k, tc.rank_window, rng)
                z = tok.encoder.resampler(torch.from_numpy(feats[g.reshape(-1)]).float())
                codes = fsq.quantize(z.float(), cfg.levels).reshape(*g.shape, cfg.tokens, len(cfg.levels))
                if tc.spread_weight > 0:
                    loss = loss + tc.spread_weight * metric.spread_loss(z.float(), cfg.levels)
                if tc.rank_weight > 0:
                    target = metric.group_targets(data, g, tc.rank_target)
                    rank = metric.rank_loss(codes, target, margin=tc.rank_margin,
                                            temperature=tc.rank_temperature)
                    loss = loss + tc.rank_weight * rank
                if pose_head is not None:
                    pose = relative_pose_loss(pose_head, codes, data.poses[g])
                    loss = loss + tc.pose_weight * pose
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if step % tc.log_every == 0 or step == tc.steps - 1:
            dyn = f" dynamics {aux['dynamics'].item():.5f}" if "dynamics" in aux else ""
            log(f"  tokenizer step {step:5d}/{tc.steps} recon {rec.item():.4f} idm {idm.item():.3f} "
                f"rank {rank.item():.3f} pose {pose.item():.3f}{dyn} ({time.time() - t0:.0f} s)")
    tok.eval()
    stats = {"recon_mse_train": float(rec.item()), "idm_aux_train": float(idm.item()),
             "rank_aux_train": float(rank.item()), "tokenizer_wall_s": time.time() - t0}
    if pose_head is not None:
        stats["pose_aux_train"] = float(pose.item())
    if "dynamics" in aux:
        stats["dynamics_aux_train"] = float(aux["dynamics"].item())
    return tok, stats


def relative_pose_loss(head, codes, poses):
    """codes [G, K+1, N, D] (anchor first) and their frames' poses [G, K+1, 3]: the goal
    locator's loss (plan8_models.goal_locator.loss_fn) of `head` on every member's pose in its
    anchor's frame and the anchor's in the member's."""
    g, k1 = codes.shape[:2]
    anchor = codes[:, :1].expand(-1, k1 - 1, -1, -1).reshape(g * (k1 - 1), *codes.shape[2:])
    member = codes[:, 1:].reshape(g * (k1 - 1), *codes.shape[2:])
    pa = np.repeat(poses[:, 0], k1 - 1, 0)
    pm = poses[:, 1:].reshape(-1, 3)
    target = torch.from_numpy(np.concatenate([relative_pose(pa, pm), relative_pose(pm, pa)]))
    out = torch.cat([head(anchor, member), head(member, anchor)])
    return pose_loss_fn(out.float(), target)


@torch.no_grad()
def encode(encoder, frames, batch=256):
    """uint8 frames [F,H,W,3] -> latents [F,N,6] float32 (the exported graph's output)."""
    encoder.eval()
    return np.concatenate([encoder(torch.from_numpy(frames[i:i + batch])).numpy()
                           for i in range(0, len(frames), batch)])


def latents_to_ids(latents, levels=fsq.LEVELS):
    return fsq.latents_to_indices(torch.from_numpy(latents), levels).numpy()


def backbone_from_onnx(path, cfg: TokenizerConfig):
    """The frozen backbone of an exported plan8 encoder (its `backbone.*` initializers), so that
    a new resampler can be trained on the backbone a shipped tokenizer already uses."""
    import onnx
    from onnx import numpy_helper

    from .tokenizer import Backbone
    weights = {i.name[len("backbone."):]: torch.from_numpy(numpy_helper.to_array(i).copy())
               for i in onnx.load(str(path)).graph.initializer if i.name.startswith("backbone.")}
    backbone = Backbone(cfg)
    missing, unexpected = backbone.load_state_dict(weights, strict=False)
    if missing or unexpected:
        raise SystemExit(f"{path}: not a plan8 encoder with this backbone config "
                         f"(missing {missing[:3]}, unexpected {unexpected[:3]})")
    return backbone


def save_tokenizer(path, tok, cfg: TokenizerConfig, tc: TokenizerTrainConfig, stats, provenance):
    """A tokenizer checkpoint that `pipeline --tokenizer N=PATH` picks up."""
    from dataclasses import asdict
    torch.save({"config": asdict(cfg), "train_config": asdict(tc), "state_dict": tok.state_dict(),
                "stats": stats, "provenance": provenance}, str(path))


def load_tokenizer(path):
    """(Tokenizer, stats, provenance) from a `save_tokenizer` checkpoint."""
    from .tokenizer import Tokenizer
    try:
        ck = torch.load(str(path), map_location="cpu", weights_only=False)
        keys = {"config", "state_dict", "stats", "provenance", "train_config"}
        if not isinstance(ck, dict) or not keys <= set(ck):
            raise ValueError(f"expected the keys {sorted(keys)}")
    except Exception as e:  # a torch pickle error, a truncated file, another checkpoint
        raise SystemExit(f"{path}: not a checkpoint of python -m plan8_models.train_tokenizer ({e})") from e
    cfg = TokenizerConfig(**{**ck["config"], "levels": tuple(ck["config"]["levels"])})
    tok = Tokenizer(cfg)
    tok.load_state_dict(ck["state_dict"])
    tok.eval()
    return tok, ck["stats"], ck["provenance"], ck["train_config"]


def main(argv=None):
    """python -m plan8_models.train_tokenizer: trains a resampler (stage 2) on the frozen
    backbone of an exported encoder and saves a checkpoint for `pipeline --tokenizer`."""
    import argparse
    from pathlib import Path

    from . import data as simdata
    from .pipeline import PRESETS
    ap = argparse.ArgumentParser(
        description="Train plan8's resampler + FSQ on the frozen backbone of an exported encoder "
                    "(the backbone's MAE stage runs in `python -m plan8_models.pipeline`). The data, "
                    "steps and batch are the preset's; the checkpoint goes to --out, for "
                    "`python -m plan8_models.pipeline --tokenizer N=OUT`.")
    ap.add_argument("--backbone-from", required=True, help="an exported plan8 encoder (.onnx) whose backbone to use")
    ap.add_argument("--tokens", type=int, default=8, help="tokens per frame N (default 8)")
    ap.add_argument("--preset", choices=sorted(PRESETS), default="full", help="data and step budget (default full)")
    ap.add_argument("--steps", type=int, help="resampler steps (default: the preset's)")
    ap.add_argument("--rank-weight", type=float, default=0.0,
                    help="weight of the planning-cost ranking loss (plan8_models.metric.rank_loss); 0 = off")
    ap.add_argument("--rank-target", choices=("pose", "pixels"), default="pose",
                    help="what the ranking loss orders frames by: their pose distance to the anchor (default) "
                         "or their mean absolute RGB difference to it (the pixel cost)")
    ap.add_argument("--rank-margin", type=float,
                    help="pairs closer than this in the target are not ranked (default 0.1 for pose, in m; "
                         "0.005 for pixels, in [0, 1] RGB: 4-6 %% of either's median over the groups)")
    ap.add_argument("--idm-weight", type=float, help="weight of the inverse-dynamics loss (default: the preset's)")
    ap.add_argument("--spread-weight", type=float, default=0.0,
                    help="weight of the term that keeps the codes spread (plan8_models.metric.spread_loss; with "
                    "--rank-weight); 0 = off")
    ap.add_argument("--dynamics-weight", type=float, default=0.0,
                    help="weight of the forward-dynamics term: frame t+1's codes predicted from frame t's and "
                         "the action by a training-only MLP (tokenizer.ForwardDynamicsHead); 0 = off")
    ap.add_argument("--pose-weight", type=float, default=0.0,
                    help="weight of the relative-pose term: each rank-group frame's pose in its anchor's "
                         "frame predicted from the two frames' codes by a training-only MLP "
                         "(tokenizer.RelativePoseHead), the goal locator's task; 0 = off")
    ap.add_argument("--bf16", action="store_true",
                    help="bf16 autocast (measured slower here: 1.3 s against 0.55 s per step at these sizes)")
    ap.add_argument("--out", required=True, help="checkpoint to write (.pt)")
    args = ap.parse_args(argv)
    torch.set_num_threads(2)
    preset = PRESETS[args.preset]
    cfg = TokenizerConfig(**{**preset.tok_cfg, "tokens": args.tokens})
    if not args.pose_weight >= 0:
        raise SystemExit(f"--pose-weight must be 0 or above, got {args.pose_weight}")
    if args.dynamics_weight < 0:
        raise SystemExit(f"--dynamics-weight must be 0 or above, got {args.dynamics_weight}")
    margin = args.rank_margin if args.rank_margin is not None else (0.1 if args.rank_target == "pose" else 0.005)
    if not margin >= 0:
        raise SystemExit(f"--rank-margin must be 0 or above, got {args.rank_margin}")
    tc = replace(preset.tok, rank_weight=args.rank_weight, bf16=args.bf16, spread_weight=args.spread_weight,
                 dynamics_weight=args.dynamics_weight, pose_weight=args.pose_weight, rank_target=args.rank_target, rank_margin=margin,
                 **({"steps": args.steps} if args.steps else {}),
                 **({"idm_weight": args.idm_weight} if args.idm_weight is not None else {}))
    print(tc, flush=True)
    backbone = backbone_from_onnx(args.backbone_from, cfg)
    data = simdata.load(simdata.make_dataset(preset.train))
    tok, stats = train_resampler(cfg, tc, backbone, data, log=lambda s: print(s, flush=True))
    from . import export
    import onnx
    provenance = {"backbone_from": Path(args.backbone_from).name,
                  "backbone_tokenizer_id": export.metadata(onnx.load(args.backbone_from))["plan8.tokenizer_id"],
                  "command": "python -m plan8_models.train_tokenizer " + " ".join(
                      a if not a.startswith("/") else Path(a).name for a in (argv or __import__("sys").argv[1:]))}
    save_tokenizer(args.out, tok, cfg, tc, stats, provenance)
    print(f"wrote {args.out}", flush=True)


if __name__ == "__main__":
    main()
