#!/usr/bin/env python3
"""Two focusflow binaries and PyTorch in turns: issue 33's cases (docs/performance.md).

Each round runs, for every case, binary A, binary B (e.g. a branch's build) and then the PyTorch
script with the same shape, so slow spells of a shared machine hit all three alike; it prints
each case's ratios per round (A / PyTorch and B / A) and their medians. Train rows: 2x96x128,
6 iterations (FlowFormer 12); inference: 12 iterations. The case names are the rows of
docs/performance.md's table ("raft train", "raft infer 1x368x496", "flowformer (Twins) train",
...); `--only S` keeps the cases whose name contains S, ignoring case (`--only train`,
`--only infer`, `--only twins`).

    python3 scripts/bench_three_way.py --a target/release/focusflow --b ../wt/target/release/focusflow \
        --focusflow-official /path/to/FocusFlow_official --official /path/to/FlowFormer-Official \
        [--rounds 3] [--only train]
"""
import argparse
import os
import statistics
import sys

from bench_table import run_json

HERE = os.path.dirname(os.path.abspath(__file__))


def shape(mode, b, h, w, iters):
    return ["--mode", mode, "--batch", str(b), "--height", str(h), "--width", str(w),
            "--iters", str(iters)]


def cases(a):
    """(name, focusflow bench model arguments, PyTorch script and arguments)."""
    out = []
    for m in ["raft-small", "raft"]:
        s = shape("train", 2, 96, 128, 6)
        out.append((f"{m} train", ["--model", m] + s, ["bench_torch_raft.py", "--model", m] + s))
    for m in ["focusraft-small", "focusraft"]:
        s = shape("train", 2, 96, 128, 6)
        out.append((f"{m} train", ["--model", m] + s, ["bench_torch_focusraft.py", "--model", m,
                                                      "--official", a.focusflow_official] + s))
    def flowformer(name, enc, s):
        out.append((name, ["--model", "flowformer", "--encoder", enc] + s,
                    ["bench_torch_flowformer.py", "--model", "flowformer", "--encoder", enc,
                     "--official", a.official] + s))

    flowformer("flowformer train", "basic", shape("train", 2, 96, 128, 12))
    flowformer("flowformer (Twins) train", "twins", shape("train", 2, 96, 128, 12))
    s = shape("infer", 1, 368, 496, 12)
    out.append(("raft infer 1x368x496", ["--model", "raft"] + s,
                ["bench_torch_raft.py", "--model", "raft"] + s))
    flowformer("flowformer infer 1x96x128", "basic", shape("infer", 1, 96, 128, 12))
    flowformer("flowformer (Twins) infer", "twins", shape("infer", 1, 96, 128, 12))
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--a", required=True, help="focusflow binary A (the reference)")
    ap.add_argument("--b", required=True, help="focusflow binary B (compared with A)")
    ap.add_argument("--focusflow-official", required=True, help="FocusFlow_official checkout")
    ap.add_argument("--official", required=True, help="FlowFormer-Official checkout")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--only", default="",
                    help="only cases whose name contains this (ignoring case)")
    a = ap.parse_args()
    todo = [c for c in cases(a) if a.only.lower() in c[0].lower()]
    res = {name: {"A": [], "B": [], "T": []} for name, _, _ in todo}
    for r in range(a.rounds):
        for name, ours, torch in todo:
            print(f"round {r + 1}: {name}", file=sys.stderr, flush=True)
            sides = [("A", [a.a, "bench", "model"] + ours), ("B", [a.b, "bench", "model"] + ours),
                     ("T", [sys.executable, os.path.join(HERE, torch[0])] + torch[1:])]
            runs = {side: run_json(cmd) for side, cmd in sides}
            if all(runs.values()):  # a round counts only with all three sides
                for side, run in runs.items():
                    res[name][side].append(run["median_s"])
    print("| case | A / PyTorch, per round | median | B / A, per round | median |")
    print("|---|---|---|---|---|")
    for name, d in res.items():
        if not d["A"]:
            continue
        at = [x / t for x, t in zip(d["A"], d["T"])]
        ba = [y / x for x, y in zip(d["A"], d["B"])]
        fmt = lambda v: ", ".join(f"{x:.2f}" for x in v)  # noqa: E731
        print(f"| {name} | {fmt(at)} | {statistics.median(at):.2f} | {fmt(ba)} "
              f"| {statistics.median(ba):.2f} |")


if __name__ == "__main__":
    main()
