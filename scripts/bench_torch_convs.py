#!/usr/bin/env python3
"""PyTorch side of `focusflow bench ops`' conv cases: the same shapes, names and GFLOP/s.

Each case runs `F.conv2d` (with bias) forward only (`_fwd`) or forward + backward to the
input, the weights and the bias with a ones gradient (`_fwd_bwd`, counted as 3 passes, as
focusflow counts it): one warm-up, then `--runs` timed calls; the median (and best) GFLOP/s.
Run it in turns with `focusflow bench ops` (both print one JSON line per case):

    python3 scripts/bench_torch_convs.py [--threads 2] [--runs 15] [--only 1x46x62]
"""
import argparse
import json
import os
import statistics
import sys

import torch
import torch.nn.functional as F

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from torch_timing import bench  # noqa: E402

# name, input [N, C, H, W], weight [O, C, kh, kw], stride, padding: as src/cli/bench.rs
CASES = [
    ("conv3x3_64_64_96x128", (1, 64, 96, 128), (64, 64, 3, 3), 1, (1, 1), True),
    ("conv1x5_384_128_2x12x16", (2, 384, 12, 16), (128, 384, 1, 5), 1, (0, 2), True),
    ("conv3x3_256_192_2x12x16", (2, 256, 12, 16), (192, 256, 3, 3), 1, (1, 1), True),
    ("conv1x1_324_256_2x12x16", (2, 324, 12, 16), (256, 324, 1, 1), 1, (0, 0), True),
    ("conv1x5_384_256_1x46x62", (1, 384, 46, 62), (256, 384, 1, 5), 1, (0, 2), False),
    ("conv3x3_256_192_1x46x62", (1, 256, 46, 62), (192, 256, 3, 3), 1, (1, 1), False),
    ("conv3x3_64_64_1x184x248", (1, 64, 184, 248), (64, 64, 3, 3), 1, (1, 1), False),
    ("conv7x7s2_3_64_368x496", (2, 3, 368, 496), (64, 3, 7, 7), 2, (3, 3), False),
]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--runs", type=int, default=7)
    ap.add_argument("--only", default="")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    for name, xs, ws, stride, pad, with_backward in CASES:
        x, w, b = torch.randn(xs), torch.randn(ws), torch.randn(ws[0])
        y = F.conv2d(x, w, b, stride=stride, padding=pad)
        flops = 2.0 * y.numel() * ws[1] * ws[2] * ws[3]

        def forward():
            with torch.no_grad():
                F.conv2d(x, w, b, stride=stride, padding=pad)

        def forward_backward():
            xg, wg, bg = (t.clone().requires_grad_() for t in (x, w, b))
            out = F.conv2d(xg, wg, bg, stride=stride, padding=pad)
            out.backward(torch.ones_like(out))

        cases = [(f"{name}_fwd", forward, 1.0)]
        if with_backward:
            cases.append((f"{name}_fwd_bwd", forward_backward, 3.0))
        for case, once, passes in cases:
            if args.only not in case:
                continue
            times = bench(once, args.runs)
            median, best = statistics.median(times), times[0]
            print(json.dumps({
                "case": case, "gflops": passes * flops / median / 1e9,
                "best_gflops": passes * flops / best / 1e9, "median_s": median,
            }))


if __name__ == "__main__":
    main()
