#!/usr/bin/env python3
"""PyTorch side of `focusflow bench model --model focusraft|focusraft-small`: the official FF-RAFT.

The network is the official `FF_RAFT_FUSION` (ZhonghuaYi/FocusFlow_official at commit
dd2a771e6c05448f84db41114842e4d3e7059394, `core/models/ff-raft/FF_RAFT_Core/ff_raft.py`),
imported from the `--official` checkout by scripts/official_common.py (`import_official`, with
its `bilinear_sampler` patched to torch 2.0's zeros at the non-finite positions of a 1-pixel
correlation level, which 96x128 frames have) and built there (`build_model`, `official_cfg`) as
the official `train.py` builds it, from random weights (the official init), with the config
`focusflow bench model` uses (`Config::default()`, src/train/config.rs): `FUSION = parallel`,
`FUSION_TYPE = 1x1conv`, `FUSE_CNET = true`, `MASK_MODAL = point`, `MASK_CHANNEL = 3`,
dropout 0, all-pairs correlation; `SMALL = false` for `focusraft`, `true` for
`focusraft-small`. Inputs as src/train/step_probe.rs `ProbeBatch` draws them: frames uniform in
0..255, a key-point mask of frame 1 with 1% of its pixels at 255 (the rest 0; the official
`init_mask` repeats it to 3 channels and sets frame 2's to 255), a flow target uniform in -5..5
px, every pixel valid. Timed as `focusflow bench model` (scripts/torch_timing.py): one warm-up,
then the median of `--runs` calls of
- infer: `model.eval()`, one forward under `torch.no_grad()` with `test_mode=True`, `--iters`
  refinements (the official loop upsamples every iteration's flow even then);
- train: `model.train()`, forward (`--iters` refinements), the official `losses.MixLoss` with
  focusflow's defaults (`LOSS_GAMMA` 0.8, `MAX_FLOW` 400, `LOSS_KERNEL_SIZE` 1, `LOSS_SIGMA`
  0.01, `LOSS_LAMDA` 1: `bench model` trains a mask-reading model with MixLoss) on mask1 as
  the official `train.py` passes it, backward. No optimizer step (nor in `bench model`).

Get the official code (not part of this repo):
    git clone https://github.com/ZhonghuaYi/FocusFlow_official /tmp/FocusFlow_official
    git -C /tmp/FocusFlow_official checkout dd2a771e6c05448f84db41114842e4d3e7059394

Usage: python3 scripts/bench_torch_focusraft.py --official /tmp/FocusFlow_official \
           --model focusraft-small --mode train --batch 2 --height 96 --width 128 \
           [--iters 12] [--runs 5] [--threads 2]
"""
import argparse
import os
import sys

import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from official_common import build_model, import_official  # noqa: E402
from torch_timing import add_bench_args, bench, print_json  # noqa: E402

# `focusflow bench model`'s loss for a mask-reading model: MixLoss with the TRAIN defaults of
# src/train/config.rs (LOSS_GAMMA, MAX_FLOW, LOSS_KERNEL_SIZE, LOSS_SIGMA, LOSS_LAMDA)
MIX_LOSS = {"gamma": 0.8, "max_flow": 400.0, "kernel_size": 1, "sigma": 0.01, "lamda": 1.0}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--official", required=True, help="a FocusFlow_official checkout")
    ap.add_argument("--model", choices=["focusraft", "focusraft-small"], default="focusraft-small")
    add_bench_args(ap)
    a = ap.parse_args()
    if a.batch < 1 or a.runs < 1 or a.iters < 1:
        ap.error("--batch, --runs and --iters must be at least 1")
    if a.height % 8 or a.width % 8 or a.height < 8 or a.width < 8:
        ap.error("--height and --width must be positive multiples of 8 (as focusflow's RAFT)")
    torch.set_num_threads(a.threads)
    _, _, FF_RAFT_FUSION, build_losses, _ = import_official(os.path.abspath(a.official))
    torch.manual_seed(0)
    model = build_model(FF_RAFT_FUSION, a.model)
    # to stderr (the JSON line alone goes to stdout): compare with `focusflow info --model M`
    print(f"official FF_RAFT_FUSION ({a.model}): {sum(p.numel() for p in model.parameters())} "
          "parameters", file=sys.stderr)
    loss_function = build_losses("MixLoss", **MIX_LOSS)
    n, h, w = a.batch, a.height, a.width
    img1 = torch.rand(n, 3, h, w) * 255.0
    img2 = torch.rand(n, 3, h, w) * 255.0
    mask1 = (torch.rand(n, 1, h, w) < 0.01).float() * 255.0
    target = (torch.rand(n, 2, h, w) * 2 - 1) * 5
    valid = torch.ones(n, h, w)

    def once():
        if a.mode == "infer":
            model.eval()
            with torch.no_grad():
                model(img1, img2, mask1, None, raft_iters=a.iters, test_mode=True)
        else:
            model.train()
            model.zero_grad(set_to_none=True)
            preds = model(img1, img2, mask1, None, raft_iters=a.iters)
            loss, _ = loss_function(preds, target, valid, mask1)
            loss.backward()

    times = bench(once, a.runs)
    print_json(f"torch-official-{a.model}", a.mode, n, h, w, a.iters, times)


if __name__ == "__main__":
    main()
