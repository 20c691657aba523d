"""The CompACT-style tokenizer on 64x64 simulator frames.

Backbone: a small ViT (patch 8 -> 64 patch tokens) pretrained as a masked autoencoder on
simulator frames, then frozen (stands in for the paper's frozen DINOv3).
Resampler: N learnable queries, transformer decoder layers that cross-attend to the frozen
patch tokens, LayerNorm + Linear to len(LEVELS)=6 dims; FSQ [8,8,8,5,5,5] quantises them.
Training heads (not exported): a pixel decoder from the N quantised tokens (64 patch queries
cross-attending to the tokens) and an inverse-dynamics head on two consecutive frames' codes.
"""

from dataclasses import dataclass

import torch
import torch.nn as nn
import torch.nn.functional as F

from . import fsq
from .layers import DecoderBlock, EncoderBlock, Linear

MEAN = (0.5, 0.5, 0.5)
STD = (0.25, 0.25, 0.25)


@dataclass
class TokenizerConfig:
    image: int = 64
    patch: int = 8
    d: int = 128           # backbone and resampler width
    depth: int = 4         # backbone blocks
    heads: int = 4
    resampler_depth: int = 2
    tokens: int = 8
    levels: tuple = fsq.LEVELS
    mae_d: int = 96        # MAE pixel decoder (pretraining only)
    mae_depth: int = 2
    mae_mask: float = 0.75
    dec_d: int = 128       # token -> pixel decoder (tokenizer training only)
    dec_depth: int = 2
    dec_patch: int = 16    # the decoder predicts 16x16 patches: 16 queries, cheap on 2 cores
    idm_hidden: int = 256

    @property
    def grid(self):
        return self.image // self.patch


def patchify(x, p):
    """[B,H,W,C] -> [B,(H/p)(W/p),p*p*C], row-major over patches."""
    H, W, C = (int(s) for s in x.shape[1:])
    x = x.reshape(-1, H // p, p, W // p, p, C).permute(0, 1, 3, 2, 4, 5)
    return x.reshape(-1, (H // p) * (W // p), p * p * C)


def unpatchify(x, p, grid, C=3):
    x = x.reshape(-1, grid, grid, p, p, C).permute(0, 1, 3, 2, 4, 5)
    return x.reshape(-1, grid * p, grid * p, C)


class Backbone(nn.Module):
    """ViT on uint8 NHWC images; normalisation is inside the module (and so inside the graph)."""

    def __init__(self, cfg: TokenizerConfig):
        super().__init__()
        self.cfg = cfg
        self.register_buffer("mean", torch.tensor(MEAN) * 255)
        self.register_buffer("inv_std", 1 / (torch.tensor(STD) * 255))
        self.embed = Linear(cfg.patch * cfg.patch * 3, cfg.d)
        self.pos = nn.Parameter(torch.randn(1, cfg.grid ** 2, cfg.d) * 0.02)
        self.blocks = nn.ModuleList(EncoderBlock(cfg.d, cfg.heads) for _ in range(cfg.depth))
        self.ln = nn.LayerNorm(cfg.d)

    def patches(self, image):
        x = (image.float() - self.mean) * self.inv_std
        return patchify(x, self.cfg.patch)

    def forward(self, image, keep=None):
        """image uint8 [B,H,W,3] -> patch tokens [B,P,d]; `keep` [B,k] selects visible patches."""
        x = self.embed(self.patches(image)) + self.pos
        if keep is not None:
            x = torch.gather(x, 1, keep[..., None].expand(-1, -1, x.shape[-1]))
        for b in self.blocks:
            x = b(x)
        return self.ln(x)


class MAE(nn.Module):
    """Masked autoencoder pretraining of the backbone (He et al. 2022), pixel-normalised loss."""

    def __init__(self, cfg: TokenizerConfig):
        super().__init__()
        self.cfg = cfg
        self.backbone = Backbone(cfg)
        P = cfg.grid ** 2
        self.to_dec = Linear(cfg.d, cfg.mae_d)
        self.mask_token = nn.Parameter(torch.zeros(1, 1, cfg.mae_d))
        self.dec_pos = nn.Parameter(torch.randn(1, P, cfg.mae_d) * 0.02)
        self.dec = nn.ModuleList(EncoderBlock(cfg.mae_d, cfg.heads) for _ in range(cfg.mae_depth))
        self.dec_ln = nn.LayerNorm(cfg.mae_d)
        self.head = Linear(cfg.mae_d, cfg.patch * cfg.patch * 3)

    def forward(self, image):
        B = image.shape[0]
        P = self.cfg.grid ** 2
        n_keep = int(P * (1 - self.cfg.mae_mask))
        order = torch.rand(B, P, device=image.device).argsort(1)
        keep = order[:, :n_keep]
        z = self.to_dec(self.backbone(image, keep))
        x = self.mask_token.expand(B, P, -1).clone()
        x.scatter_(1, keep[..., None].expand(-1, -1, z.shape[-1]), z)
        x = x + self.dec_pos
        for b in self.dec:
            x = b(x)
        pred = self.head(self.dec_ln(x))
        target = self.backbone.patches(image)
        target = (target - target.mean(-1, keepdim=True)) / (target.var(-1, keepdim=True) + 1e-6).sqrt()
        masked = torch.ones(B, P, device=image.device)
        masked.scatter_(1, keep, 0.0)
        return (((pred - target) ** 2).mean(-1) * masked).sum() / masked.sum()


class Resampler(nn.Module):
    """N learnable queries -> decoder blocks over the patch tokens -> LayerNorm -> Linear(d, 6)."""

    def __init__(self, cfg: TokenizerConfig):
        super().__init__()
        self.queries = nn.Parameter(torch.randn(1, cfg.tokens, cfg.d) * 0.02)
        self.blocks = nn.ModuleList(DecoderBlock(cfg.d, cfg.heads) for _ in range(cfg.resampler_depth))
        self.ln = nn.LayerNorm(cfg.d)
        self.proj = Linear(cfg.d, len(cfg.levels))

    def forward(self, patch_tokens):
        x = self.queries.expand(patch_tokens.shape[0], -1, -1)
        for b in self.blocks:
            x = b(x, patch_tokens)
        return self.proj(self.ln(x))


class Encoder(nn.Module):
    """The exported graph: uint8 image [B,H,W,3] -> pre-quantisation latents [B,N,6]."""

    def __init__(self, cfg: TokenizerConfig):
        super().__init__()
        self.cfg = cfg
        self.backbone = Backbone(cfg)
        self.resampler = Resampler(cfg)

    def forward(self, image):
        return self.resampler(self.backbone(image))


class PixelDecoder(nn.Module):
    """N normalised FSQ codes -> 64x64x3 image in [0,1] (patch queries cross-attend to tokens)."""

    def __init__(self, cfg: TokenizerConfig):
        super().__init__()
        self.cfg = cfg
        self.inp = Linear(len(cfg.levels), cfg.dec_d)
        self.tok_pos = nn.Parameter(torch.randn(1, cfg.tokens, cfg.dec_d) * 0.02)
        self.grid = cfg.image // cfg.dec_patch
        self.queries = nn.Parameter(torch.randn(1, self.grid ** 2, cfg.dec_d) * 0.02)
        self.blocks = nn.ModuleList(DecoderBlock(cfg.dec_d, cfg.heads) for _ in range(cfg.dec_depth))
        self.ln = nn.LayerNorm(cfg.dec_d)
        self.out = Linear(cfg.dec_d, cfg.dec_patch * cfg.dec_patch * 3)

    def forward(self, codes):
        mem = self.inp(codes) + self.tok_pos
        x = self.queries.expand(codes.shape[0], -1, -1)
        for b in self.blocks:
            x = b(x, mem)
        x = torch.sigmoid(self.out(self.ln(x)))
        return unpatchify(x, self.cfg.dec_patch, self.grid)


class IDMHead(nn.Module):
    """Codes of frames t and t+1 -> standardised action (dx, dy, dyaw). Also the probe's shape."""

    def __init__(self, tokens, dims, hidden):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(2 * tokens * dims, hidden), nn.GELU(),
                                 nn.Linear(hidden, hidden), nn.GELU(), nn.Linear(hidden, 3))

    def forward(self, codes_a, codes_b):
        return self.net(torch.cat([codes_a.flatten(1), codes_b.flatten(1)], 1))


class ForwardDynamicsHead(nn.Module):
    """Codes of frame t and the standardised action -> codes of frame t+1, as a residual on
    frame t's: the training-only predictor of the tokenizer's forward-dynamics term
    (`TokenizerTrainConfig.dynamics_weight`), which asks the codes to move as the action says."""

    def __init__(self, tokens, dims, hidden):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(tokens * dims + 3, hidden), nn.GELU(),
                                 nn.Linear(hidden, hidden), nn.GELU(), nn.Linear(hidden, tokens * dims))

    def forward(self, codes_a, action_std):
        return codes_a + self.net(torch.cat([codes_a.flatten(1), action_std], 1)).view_as(codes_a)


class RelativePoseHead(nn.Module):
    """Codes of two frames -> the second's pose in the first's robot frame, (x, y, cos, sin) as
    the goal locator's output: the training-only predictor of the tokenizer's relative-pose term
    (`TokenizerTrainConfig.pose_weight`), which asks the codes to say where one view lies from
    another."""

    def __init__(self, tokens, dims, hidden):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(2 * tokens * dims, hidden), nn.ReLU(),
                                 nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, 4))

    def forward(self, codes_a, codes_b):
        return self.net(torch.cat([codes_a.flatten(1), codes_b.flatten(1)], 1))


class Tokenizer(nn.Module):
    """Encoder (frozen backbone + trainable resampler) with its training-only heads."""

    def __init__(self, cfg: TokenizerConfig):
        super().__init__()
        self.cfg = cfg
        self.encoder = Encoder(cfg)
        self.decoder = PixelDecoder(cfg)
        self.idm = IDMHead(cfg.tokens, len(cfg.levels), cfg.idm_hidden)

    def loss(self, feats_a, feats_b, img_a, img_b, action_std, idm_weight, margin_weight=0.0, rounding=True,
             dynamics=None, dynamics_weight=0.0, aux=None):
        """Reconstruction MSE of both frames + idm_weight * IDM MSE on standardised actions
        (+ margin_weight * the mean squared distance of the bounded latents from their FSQ
        levels, which keeps them away from the rounding boundaries). feats_* are the frozen
        backbone's patch tokens (precomputed once, the backbone never changes), img_* the
        uint8 frames they came from. `rounding` False trains on the unrounded bounded latents
        (a diagnostic: what the resampler carries without the quantiser). With a
        `ForwardDynamicsHead` as `dynamics` and `dynamics_weight` > 0, + dynamics_weight * the MSE
        of its prediction of frame b's codes from frame a's and the action (gradients reach both
        frames' codes); its value goes to `aux["dynamics"]` when `aux` is a dict."""
        B = img_a.shape[0]
        feats = torch.cat([feats_a.float(), feats_b.float()])
        z = self.encoder.resampler(feats)
        if rounding:
            codes = fsq.quantize(z, self.cfg.levels)
        else:
            codes = fsq.bound(z, self.cfg.levels) / fsq.half_width(self.cfg.levels, z)
        recon = self.decoder(codes)
        target = torch.cat([img_a, img_b]).float() / 255
        rec = F.mse_loss(recon, target)
        idm = F.mse_loss(self.idm(codes[:B], codes[B:]), action_std)
        total = rec + idm_weight * idm
        if dynamics is not None and dynamics_weight > 0:
            dyn = F.mse_loss(dynamics(codes[:B], action_std), codes[B:])
            total = total + dynamics_weight * dyn
            if aux is not None:
                aux["dynamics"] = dyn
        if margin_weight > 0:
            b = fsq.bound(z, self.cfg.levels)
            total = total + margin_weight * ((b - torch.round(b).detach()) ** 2).mean()
        return total, rec, idm
