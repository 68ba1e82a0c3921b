#!/usr/bin/env python3
"""Turns of one case of the performance table: `focusflow bench model` then the PyTorch
script with the same arguments, ROUNDS times, each turn started only when no `rustc` is
running on the machine (waits up to 90 s, then runs anyway and says so). Prints each turn's
medians and ratio, and the median ratio; for shared machines where a compiler comes and goes.

    python3 scripts/bench_turns.py ROUNDS MODEL MODE BATCH HEIGHT WIDTH SCRIPT [SCRIPT ARGS...]
    e.g. python3 scripts/bench_turns.py 4 raft-small train 2 96 128 bench_torch_raft.py \\
             --model raft-small
An `--encoder E` among the script's arguments is passed to `focusflow bench` too.
Set FOCUSFLOW to use another binary than target/release/focusflow.
"""
import json
import os
import statistics
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)


def compiler_running():
    return subprocess.run(["pgrep", "-x", "rustc"], capture_output=True).returncode == 0


def last_json(cmd):
    out = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, check=True).stdout
    return json.loads([line for line in out.splitlines() if line.startswith("{")][-1])


def main():
    rounds, model, mode, batch, height, width, script = sys.argv[1:8]
    extra = sys.argv[8:]
    binary = os.environ.get("FOCUSFLOW", os.path.join(ROOT, "target/release/focusflow"))
    shape = ["--mode", mode, "--batch", batch, "--height", height, "--width", width]
    ours_extra = []
    if "--encoder" in extra:
        i = extra.index("--encoder")
        ours_extra = extra[i:i + 2]
    ratios = []
    for turn in range(int(rounds)):
        start = time.time()
        while compiler_running() and time.time() - start < 90:
            time.sleep(2)
        before = compiler_running()
        ours = last_json([binary, "bench", "model", "--model", model] + shape + ours_extra)
        torch = last_json([sys.executable, os.path.join(HERE, script)] + shape + extra)
        after = compiler_running()
        ratio = ours["median_s"] / torch["median_s"]
        ratios.append(ratio)
        print(f"turn {turn + 1}: focusflow {ours['median_s']:.4f} s, PyTorch "
              f"{torch['median_s']:.4f} s, ratio {ratio:.3f}, rustc running at start/end: "
              f"{before}/{after}", flush=True)
    print(f"median ratio {statistics.median(ratios):.3f}")


if __name__ == "__main__":
    main()
