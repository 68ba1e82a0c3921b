#!/usr/bin/env python3
"""PyTorch side of `focusflow bench model --model raft|raft-small`: torchvision's RAFT.

torchvision's `raft_large` / `raft_small` with random weights (the same architectures as
focusflow's `raft` / `raft-small`, checked by tests/integration/raft_parity.rs), random 0..255 images
normalised to [-1, 1] as RAFT does, timed as `focusflow bench model` (scripts/torch_timing.py):
torchvision refuses images under 128x128; the script lifts that check (as princeton-vl/RAFT,
which has none) so 96x128 runs, with the same pooled pyramid.
- infer: one forward under `torch.no_grad()` in eval mode, `--iters` refinements;
- train: forward in train mode, RAFT's sequence loss (gamma 0.8, L1) over every prediction,
  backward.

Usage: python3 scripts/bench_torch_raft.py --model raft-small --mode train --batch 2 \
           --height 96 --width 128 [--iters 12] [--runs 5] [--threads 2]
"""
import argparse
import os
import sys

import torch
from torchvision.models.optical_flow import raft_large, raft_small

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from torch_timing import add_bench_args, bench, print_json  # noqa: E402


def build_pyramid_any_size(self, fmap1, fmap2):
    """torchvision's `CorrBlock.build_pyramid` without its 128x128 minimum (princeton-vl/RAFT
    has none either): the all-pairs volume / sqrt(C), avg-pooled `num_levels - 1` times."""
    corr = self._compute_corr_volume(fmap1, fmap2)
    n, h, w = corr.shape[:3]
    corr = corr.reshape(n * h * w, 1, h, w)
    self.corr_pyramid = [corr]
    for _ in range(self.num_levels - 1):
        corr = torch.nn.functional.avg_pool2d(corr, kernel_size=2, stride=2)
        self.corr_pyramid.append(corr)


def sequence_loss(predictions, target, gamma=0.8):
    n = len(predictions)
    return sum(gamma ** (n - i - 1) * (p - target).abs().mean()
               for i, p in enumerate(predictions))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--model", choices=["raft", "raft-small"], default="raft-small")
    add_bench_args(ap)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    net = (raft_large if a.model == "raft" else raft_small)(weights=None)
    type(net.corr_block).build_pyramid = build_pyramid_any_size
    n, h, w = a.batch, a.height, a.width
    img1 = torch.rand(n, 3, h, w) * 2 - 1
    img2 = torch.rand(n, 3, h, w) * 2 - 1
    target = (torch.rand(n, 2, h, w) * 2 - 1) * 5

    def once():
        if a.mode == "infer":
            net.eval()
            with torch.no_grad():
                net(img1, img2, num_flow_updates=a.iters)
        else:
            net.train()
            net.zero_grad(set_to_none=True)
            sequence_loss(net(img1, img2, num_flow_updates=a.iters), target).backward()

    times = bench(once, a.runs)
    print_json(a.model + "-torch", a.mode, n, h, w, a.iters, times)


if __name__ == "__main__":
    main()
