"""The one learning-rate schedule of plan8's training: linear warm-up, then cosine decay to 0."""

import numpy as np


def cosine_lr(opt, base, step, total, warmup=1):
    """Sets every parameter group of `opt` to base * min(1, (step+1)/warmup) * 0.5 *
    (1 + cos(pi * min(1, step/total))) and returns that rate. warmup=1 is no warm-up."""
    lr = base * min(1.0, (step + 1) / warmup) * 0.5 * (1 + np.cos(np.pi * min(1.0, step / total)))
    for g in opt.param_groups:
        g["lr"] = lr
    return lr
