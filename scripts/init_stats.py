#!/usr/bin/env python3
"""Per-tensor statistics (mean, std, min, max) of two state_dicts side by side, e.g. focusflow's
initial RAFT-small weights against the official code's (issue 34, item 4: the plateau study).

Usage:
    python3 scripts/init_stats.py A.safetensors B.safetensors [--labels ours official] [--json OUT]

Each file is a safetensors file or a `.pth` (`torch.save`d state_dict). The names are compared as
they are; names in only one file are listed. A tensor's line shows both files' std and mean and
the ratio of the stds (A / B); a ratio far from 1 (beyond the sampling error of the tensor's
size) marks a different initialisation rule. Exit status 0; a missing file is a one-line error.
"""
import argparse
import json
import math
import os
import sys


def load(path):
    if not os.path.isfile(path):
        print(f"init_stats.py: {path}: no such file", file=sys.stderr)
        sys.exit(2)
    if path.endswith(".safetensors"):
        from safetensors.torch import load_file
        return load_file(path)
    import torch
    return torch.load(path, map_location="cpu")


def stats(t):
    t = t.double().flatten()
    n = t.numel()
    mean = t.mean().item()
    std = t.std(unbiased=False).item() if n > 1 else 0.0
    return {"n": n, "mean": mean, "std": std, "min": t.min().item(), "max": t.max().item()}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("a")
    ap.add_argument("b")
    ap.add_argument("--labels", nargs=2, default=["A", "B"])
    ap.add_argument("--json", default=None, help="write every tensor's statistics here")
    args = ap.parse_args()
    a, b = load(args.a), load(args.b)
    la, lb = args.labels
    only_a = sorted(set(a) - set(b))
    only_b = sorted(set(b) - set(a))
    rows = []
    print(f"| tensor | shape | {la} std | {lb} std | std ratio | {la} mean | {lb} mean |")
    print("|---|---|---|---|---|---|---|")
    for k in sorted(set(a) & set(b)):
        if a[k].shape != b[k].shape:
            print(f"| {k} | {tuple(a[k].shape)} vs {tuple(b[k].shape)} | shape differs | | | | |")
            continue
        if not a[k].is_floating_point():
            continue
        sa, sb = stats(a[k]), stats(b[k])
        ratio = sa["std"] / sb["std"] if sb["std"] > 0 else (1.0 if sa["std"] == 0 else math.inf)
        # std of a sample std of n values: about std / sqrt(2n) (normal), so flag beyond 5 of them
        tol = 5.0 / math.sqrt(2 * max(sa["n"], 1))
        flag = " **" if abs(ratio - 1) > max(tol, 0.02) else ""
        rows.append({"name": k, "shape": list(a[k].shape), la: sa, lb: sb, "std_ratio": ratio,
                     "flagged": bool(flag)})
        print(f"| {k} | {tuple(a[k].shape)} | {sa['std']:.5f} | {sb['std']:.5f} | {ratio:.3f}{flag} | "
              f"{sa['mean']:+.5f} | {sb['mean']:+.5f} |")
    flagged = [r["name"] for r in rows if r["flagged"]]
    print(f"\n{len(rows)} tensors compared; {len(flagged)} with a std ratio beyond sampling error "
          f"(**); only in {la}: {only_a[:5]} ({len(only_a)}); only in {lb}: {only_b[:5]} ({len(only_b)})")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"a": os.path.abspath(args.a), "b": os.path.abspath(args.b), "labels": [la, lb],
                       "only_a": only_a, "only_b": only_b, "tensors": rows, "flagged": flagged}, f, indent=1)


if __name__ == "__main__":
    main()
