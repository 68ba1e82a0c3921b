#!/usr/bin/env python3
"""Validation of untrained RAFT-small weights in the official model (the plateau study): for each
state_dict file (focusflow's `flow_net.` layout or the official one, safetensors), the official
`validate_chairs` numbers at 12 iterations (scripts/official_scratch.py `evaluate`) and the mean
|flow| of every iteration's upsampled prediction on the first validation pair.

Usage (from the crate root):
    python3 results/scratch-official/plateau/init_eval.py --official /tmp/ffo \
        --data /work/main/results/study-scratch/data INIT.safetensors ...
"""
import argparse
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "..", "scripts"))
import official_scratch as o  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--official", required=True)
    ap.add_argument("--data", required=True)
    ap.add_argument("weights", nargs="+")
    args = ap.parse_args()
    import torch
    from safetensors.torch import load_file
    torch.set_num_threads(1)
    mods = o.import_official(os.path.abspath(args.official))
    pairs = o.load_validation(mods[0], args.data)
    for f in args.weights:
        if not os.path.isfile(f):
            o.fail(f"{f}: no such file")
        m = o.build_model(mods[2], "raft-small")
        m.load_state_dict(load_file(f), strict=True)
        r = o.evaluate(m, pairs, torch)
        img1, img2, _, m1, m2, _ = pairs[0]
        with torch.no_grad():
            m.eval()
            preds = m(img1[None], img2[None], m1[None], m2[None], raft_iters=12)
        mags = " ".join(f"{p.norm(dim=1).mean().item():.2f}" for p in preds)
        print(f"{f}: overall {r['overall_epe']:.3f} ORB {r['orb_epe']:.3f}; mean |flow| per iteration {mags}")


if __name__ == "__main__":
    main()
