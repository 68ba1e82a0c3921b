#!/usr/bin/env python3
"""The README's performance table: focusflow and PyTorch side by side, measured in turns.

Each round runs, for every case, `focusflow bench model ...` and then the PyTorch script with
the same arguments, so slow spells of a shared machine hit both sides alike; the table gives
each side's median over the rounds of the per-invocation medians (seconds) and of the peak
RSS (MB). Run by hand (PyTorch must be importable by `--python`; ptlflow for the
`pwcnet-ptlflow` column, FlowFormer-Official checked out at `--official` for the FlowFormer
rows and FocusFlow_official at `--focusflow-official` for the FocusRAFT rows, each skipped
without its checkout):

    cargo build --release
    python3 scripts/bench_table.py [--rounds 3] [--only raft] [--python python3] \
        [--official /path/to/FlowFormer-Official] [--focusflow-official /path/to/FocusFlow_official]
"""
import argparse
import json
import os
import statistics
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)

# (model, mode, batch, height, width, PyTorch script, its extra arguments)
CASES = [
    ("raft-small", "train", 2, 96, 128, "bench_torch_raft.py", ["--model", "raft-small"]),
    ("raft", "train", 2, 96, 128, "bench_torch_raft.py", ["--model", "raft"]),
    ("raft", "infer", 1, 368, 496, "bench_torch_raft.py", ["--model", "raft"]),
    ("raft", "train", 1, 368, 496, "bench_torch_raft.py", ["--model", "raft"]),
    ("focusraft-small", "train", 2, 96, 128, "bench_torch_focusraft.py",
     ["--model", "focusraft-small"]),
    ("focusraft", "train", 2, 96, 128, "bench_torch_focusraft.py", ["--model", "focusraft"]),
    ("pwcnet", "infer", 1, 96, 128, "bench_torch_pwc.py", []),
    ("pwcnet", "infer", 1, 96, 128, "bench_torch_pwc.py", ["--impl", "ptlflow"]),
    ("pwcnet", "train", 2, 96, 128, "bench_torch_pwc.py", []),
    ("pwcnet", "train", 2, 96, 128, "bench_torch_pwc.py", ["--impl", "ptlflow"]),
    ("flowformer-lite", "infer", 1, 96, 128, "bench_torch_flowformer.py",
     ["--model", "flowformer-lite"]),
    ("flowformer-lite", "train", 2, 96, 128, "bench_torch_flowformer.py",
     ["--model", "flowformer-lite"]),
    ("flowformer", "infer", 1, 96, 128, "bench_torch_flowformer.py", ["--model", "flowformer"]),
    ("flowformer", "train", 2, 96, 128, "bench_torch_flowformer.py", ["--model", "flowformer"]),
]


def run_json(cmd):
    """The last JSON line a command prints (echoed to stderr), or None if it failed."""
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    lines = [line for line in done.stdout.splitlines() if line.startswith("{")]
    if done.returncode != 0 or not lines:
        print(f"failed ({done.returncode}): {' '.join(cmd)}\n{done.stderr[-2000:]}",
              file=sys.stderr)
        return None
    print(lines[-1], file=sys.stderr)
    return json.loads(lines[-1])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--only", default="", help="only cases whose model name contains this")
    ap.add_argument("--python", default=sys.executable)
    ap.add_argument("--official", help="FlowFormer-Official checkout (FlowFormer rows)")
    ap.add_argument("--focusflow-official", help="FocusFlow_official checkout (FocusRAFT rows)")
    ap.add_argument("--focusflow", default=os.path.join(ROOT, "target/release/focusflow"))
    a = ap.parse_args()
    cases = [c for c in CASES if a.only in c[0]]
    if not a.official:
        cases = [c for c in cases if not c[0].startswith("flowformer")]
    if not a.focusflow_official:
        cases = [c for c in cases if not c[0].startswith("focusraft")]
    results = {i: ([], []) for i in range(len(cases))}
    for r in range(a.rounds):
        for i, (model, mode, b, h, w, script, extra) in enumerate(cases):
            shape = ["--mode", mode, "--batch", str(b), "--height", str(h), "--width", str(w)]
            ours = [a.focusflow, "bench", "model", "--model", model] + shape
            torch = [a.python, os.path.join(HERE, script)] + shape + extra
            if script == "bench_torch_flowformer.py":
                torch += ["--official", a.official]
            if script == "bench_torch_focusraft.py":
                torch += ["--official", a.focusflow_official]
            print(f"round {r + 1}: {model} {mode} {' '.join(extra)}", file=sys.stderr)
            for side, cmd in enumerate([ours, torch]):
                run = run_json(cmd)
                if run is not None:
                    results[i][side].append(run)
    print("| model | mode | B x H x W | PyTorch | focusflow s | PyTorch s | ratio "
          "| focusflow MB | PyTorch MB |")
    print("|---|---|---|---|---|---|---|---|---|")
    for i, (model, mode, b, h, w, script, extra) in enumerate(cases):
        med = lambda runs, key: statistics.median(run[key] for run in runs)  # noqa: E731
        ours, torch = results[i]
        if not ours or not torch:
            continue
        impl = {"bench_torch_raft.py": "torchvision", "bench_torch_flowformer.py": "official",
                "bench_torch_focusraft.py": "official",
                "bench_torch_pwc.py": "ptlflow" if "ptlflow" in extra else "sniklaus"}[script]
        ts, tt = med(ours, "median_s"), med(torch, "median_s")
        print(f"| {model} | {mode} | {b}x{h}x{w} | {impl} | {ts:.3f} | {tt:.3f} | {ts / tt:.2f} "
              f"| {med(ours, 'peak_rss_mb'):.0f} | {med(torch, 'peak_rss_mb'):.0f} |")


if __name__ == "__main__":
    main()
