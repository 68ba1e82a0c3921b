#!/usr/bin/env python3
"""PyTorch side of `focusflow bench model --model pwcnet`: the same network, timed the same way.

The network is scripts/fixtures/make_pwc_fixtures.py's plain-PyTorch PWC-Net (sniklaus/
pytorch-pwc `run.py` layout, 9,374,274 parameters; the cost volume as the mean over channels
of 81 shifted products, as ptlflow's pure-PyTorch path). Like `focusflow bench model`:
random 0..255 images, converted to the reference's BGR / 255, resized bilinearly to multiples
of 64 (`estimate`), one warm-up then `--runs` timed runs, median reported, peak RSS.
- infer: one forward pass under `torch.no_grad()`, then `20 x` the upsampled flow.
- train: forward, the official multi-scale EPE (`pretrain` mode: L2, weights [0.005, 0.01,
  0.02, 0.08, 0.32], target / 20 area-downsampled to each level, sum / batch), backward.

`--impl ptlflow` times ptlflow's `pwcnet` instead (the network the issue's figures come from:
`pip install ptlflow`; its pure-PyTorch correlation when spatial_correlation_sampler is not
installed), with the same inputs and the same loss on its five `flow_preds`.

Usage: python3 scripts/bench_torch_pwc.py --mode infer --batch 1 --height 96 --width 128
       [--impl sniklaus|ptlflow] [--threads 2] [--runs 5]
Prints one JSON line with the keys of `focusflow bench model` (model "pwcnet-torch" or
"pwcnet-ptlflow").
"""
import argparse
import math
import os
import sys

import torch
import torch.nn.functional as F

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "fixtures"))
sys.path.insert(0, HERE)
from make_pwc_fixtures import Network  # noqa: E402
from torch_timing import add_bench_args, bench, print_json  # noqa: E402

WEIGHTS = [0.005, 0.01, 0.02, 0.08, 0.32]


def multiscale_epe(flows, target):
    loss = 0.0
    for f, w in zip(flows, WEIGHTS):
        t = F.interpolate(target / 20.0, f.shape[2:], mode="area")
        loss = loss + w * torch.norm(t - f, 2, 1).sum() / f.shape[0]
    return loss


def ptlflow_step(mode, img1, img2, target):
    """One call of ptlflow's pwcnet (it resizes to multiples of 64 and back itself)."""
    import ptlflow

    net = ptlflow.get_model("pwcnet")
    images = torch.stack([img1, img2], 1) / 255.0

    def once():
        if mode == "infer":
            net.eval()
            with torch.no_grad():
                net({"images": images})
        else:
            net.train()
            net.zero_grad(set_to_none=True)
            flows = net({"images": images})["flow_preds"]
            multiscale_epe(flows, target).backward()

    return once


def main():
    ap = argparse.ArgumentParser()
    add_bench_args(ap, iters=False)
    ap.add_argument("--impl", choices=["sniklaus", "ptlflow"], default="sniklaus")
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    net = Network(False)
    n, h, w = a.batch, a.height, a.width
    h64, w64 = math.ceil(h / 64) * 64, math.ceil(w / 64) * 64
    img1, img2 = torch.rand(n, 3, h, w) * 255, torch.rand(n, 3, h, w) * 255
    target = (torch.rand(n, 2, h, w) * 2 - 1) * 5

    def prep(x):
        x = x.flip(1) / 255.0
        if (h, w) != (h64, w64):
            x = F.interpolate(x, (h64, w64), mode="bilinear", align_corners=False)
        return x

    def once():
        if a.mode == "infer":
            net.eval()
            with torch.no_grad():
                flows = net(prep(img1), prep(img2))
                out = 20.0 * F.interpolate(flows[0], (h, w), mode="bilinear",
                                           align_corners=False)
                out[:, 0] *= w / w64
                out[:, 1] *= h / h64
        else:
            net.train()
            net.zero_grad(set_to_none=True)
            flows = net(prep(img1), prep(img2))
            multiscale_epe(flows, target).backward()

    if a.impl == "ptlflow":
        once = ptlflow_step(a.mode, img1, img2, target)
    print_json("pwcnet-torch" if a.impl == "sniklaus" else "pwcnet-ptlflow", a.mode, n, h, w, 1, bench(once, a.runs))


if __name__ == "__main__":
    main()
