#!/usr/bin/env python3
"""Times the official FlowFormer (drinkingcoder/FlowFormer-Official, basicencoder, or with
`--encoder twins` timm's Twins-SVT-large built with `pretrained=False`) at the
configurations of focusflow's `flowformer` (GMA on) / `flowformer-lite` (GMA off), on CPU, and prints the JSON
line of `focusflow bench model` (median / min / max seconds of `--runs` runs after one
warm-up; peak RSS of the process in MB).

Usage:
    python3 scripts/bench_torch_flowformer.py --official /path/to/FlowFormer-Official \
        --model flowformer-lite --mode infer --batch 1 --height 96 --width 128 --iters 12
        [--encoder twins]

infer: one forward pass under `torch.no_grad()` in eval mode. train: train mode, forward,
RAFT's sequence loss (gamma 0.8, L1, all pixels valid) and backward. Inputs: uniform random
images in 0..255 and a uniform random flow target in -5..5 (as `focusflow bench model`).
Threads: `--threads` (default 2, this machine's cores).
"""
import argparse
import os
import sys

import torch

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "fixtures"))
sys.path.insert(0, HERE)
from make_flowformer_fixtures import LITE, import_official, make_cfg  # noqa: E402
from torch_timing import add_bench_args, bench, print_json  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--official", required=True)
    ap.add_argument("--model", choices=["flowformer", "flowformer-lite"], required=True)
    add_bench_args(ap, height=368, width=496)
    ap.add_argument("--encoder", choices=["basic", "twins"], default="basic")
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    FlowFormer = import_official(os.path.abspath(a.official))
    dims = dict(LITE) if a.model == "flowformer-lite" else {}  # flowformer: GMA on
    dims["decoder_depth"] = a.iters
    if a.encoder == "twins":
        from make_flowformer_twins_fixtures import no_download  # noqa: E402

        no_download()
        dims.update(cnet="twins", fnet="twins")
    torch.manual_seed(0)
    model = FlowFormer(make_cfg(**dims))
    n, h, w = a.batch, a.height, a.width
    img1 = torch.rand(n, 3, h, w) * 255.0
    img2 = torch.rand(n, 3, h, w) * 255.0
    gt = torch.rand(n, 2, h, w) * 10.0 - 5.0

    def once():
        if a.mode == "infer":
            model.eval()
            with torch.no_grad():
                model(img1, img2)
        else:
            model.train()
            preds = model(img1, img2)
            k = len(preds)
            loss = sum(0.8 ** (k - i - 1) * (p - gt).abs().mean() for i, p in enumerate(preds))
            model.zero_grad(set_to_none=True)
            loss.backward()

    name = f"torch-official-{a.model}" + ("-twins" if a.encoder == "twins" else "")
    print_json(name, a.mode, n, h, w, a.iters, bench(once, a.runs))


if __name__ == "__main__":
    main()
