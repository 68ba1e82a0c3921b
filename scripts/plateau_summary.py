#!/usr/bin/env python3
"""Summary of from-scratch RAFT-small runs for the plateau study (issue 34, item 4): focusflow
run folders (`metrics.jsonl` + `validation.json`) and `scripts/official_scratch.py` JSONs side by
side, as one Markdown table and (with --json) one JSON.

Usage:
    python3 scripts/plateau_summary.py --ours LABEL=RUN_DIR ... --official LABEL=JSON ... [--json OUT]

An official JSON may hold several runs (one per seed) and labelled checks: each RAFT-small run
gets its own row (other networks are left out), the label followed by its seed and check. Columns: final validation (Overall / ORB EPE, 12 iterations), the mean training loss
and gradient norm (before clipping) over steps 191-210 and 581-600, and "leaves at": the first
step whose trailing 50-step mean training loss is below 8.5 (the plateau's is 9.3-9.8 on this
data; "-" if never). A missing or malformed file is a one-line error.
"""
import argparse
import json
import os
import sys

import numpy as np

ESCAPE_LOSS = 8.5


def fail(msg):
    print(f"plateau_summary.py: {msg}", file=sys.stderr)
    sys.exit(2)


def leaves_at(loss, width=50):
    c = np.cumsum([0.0] + list(loss))
    for end in range(width, len(loss) + 1):
        if (c[end] - c[end - width]) / width < ESCAPE_LOSS:
            return end
    return None


def row(label, loss, gnorm, overall, orb):
    w = lambda v, a, b: float(np.mean(v[a - 1:b])) if len(v) >= b else None
    return {"label": label, "steps": len(loss), "overall_epe": overall, "orb_epe": orb,
            "loss_191_210": w(loss, 191, 210), "grad_norm_191_210": w(gnorm, 191, 210),
            "loss_581_600": w(loss, 581, 600), "grad_norm_581_600": w(gnorm, 581, 600),
            "leaves_at": leaves_at(loss)}


def ours(label, run):
    mpath, vpath = os.path.join(run, "metrics.jsonl"), os.path.join(run, "validation.json")
    for p in (mpath, vpath):
        if not os.path.isfile(p):
            fail(f"{run}: no {os.path.basename(p)}")
    try:
        m = [json.loads(line) for line in open(mpath) if line.strip()]
        v = json.load(open(vpath))
        return [row(label, [x["loss"] for x in m], [x["grad_norm"] for x in m],
                    v["overall_epe"], v["keypoint_epe"]["orb"])]
    except (KeyError, ValueError) as e:
        fail(f"{run}: unreadable metrics or validation ({e})")


def official(label, path):
    if not os.path.isfile(path):
        fail(f"{path}: no such file")
    try:
        j = json.load(open(path))
        out = []
        for r in j["runs"] + j.get("checks", []):
            if r["network"] != "raft-small":
                continue
            name = f"{label} {r['seed']}" + (f" ({r['check']})" if "check" in r else "")
            out.append(row(name, r["per_step"]["loss"], r["per_step"]["grad_norm"],
                           r["val"]["overall_epe"], r["val"]["orb_epe"]))
        return out
    except (KeyError, ValueError) as e:
        fail(f"{path}: not an official_scratch.py JSON ({e})")


def compare(rows, a, b):
    """Group statistics of the final Overall EPE and the exact permutation test of the means."""
    import itertools
    pick = lambda g: [r["overall_epe"] for r in rows
                      if r["label"].startswith(g + " ") and r["label"][len(g) + 1:].isdigit()]
    va, vb = pick(a), pick(b)
    if not va or not vb:
        fail(f"--groups {a} {b}: no rows labelled `{a} <seed>` or `{b} <seed>`")
    allv = va + vb
    d = abs(np.mean(va) - np.mean(vb))
    hits = total = 0
    for idx in itertools.combinations(range(len(allv)), len(va)):
        sa = sum(allv[i] for i in idx)
        ma, mb = sa / len(va), (sum(allv) - sa) / len(vb)
        total += 1
        hits += abs(ma - mb) >= d - 1e-12
    res = {}
    for g, v in ((a, va), (b, vb)):
        res[g] = {"runs": len(v), "mean": float(np.mean(v)), "median": float(np.median(v)),
                  "below_3.3": sum(x < 3.3 for x in v), "min": min(v), "max": max(v)}
        print(f"{g}: {len(v)} runs, Overall EPE mean {np.mean(v):.3f}, median {np.median(v):.3f}, "
              f"{res[g]['below_3.3']} below 3.3 (min {min(v):.3f}, max {max(v):.3f})")
    res["permutation_p"] = hits / total
    print(f"difference of means {np.mean(va) - np.mean(vb):+.3f}; exact two-sided permutation p = {hits / total:.3f} ({total} splits)")
    return res


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ours", nargs="*", default=[], help="LABEL=RUN_DIR")
    ap.add_argument("--official", nargs="*", default=[], help="LABEL=JSON")
    ap.add_argument("--groups", nargs=2, default=None, metavar=("A", "B"),
                    help="compare the final Overall EPE of the rows labelled `A <seed>` and `B <seed>` "
                         "(mean, median, runs below 3.3, exact two-sided permutation p of the means)")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    rows = []
    for spec, fn in [(s, ours) for s in args.ours] + [(s, official) for s in args.official]:
        if "=" not in spec:
            fail(f"{spec}: expected LABEL=PATH")
        label, path = spec.split("=", 1)
        rows += fn(label, path)
    f = lambda v: "-" if v is None else (f"{v}" if isinstance(v, int) else f"{v:.3f}")
    print("| run | Overall EPE | ORB EPE | loss 191-210 | grad norm 191-210 | loss 581-600 | grad norm 581-600 | leaves at |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['label']} | {f(r['overall_epe'])} | {f(r['orb_epe'])} | {f(r['loss_191_210'])} | "
              f"{f(r['grad_norm_191_210'])} | {f(r['loss_581_600'])} | {f(r['grad_norm_581_600'])} | {f(r['leaves_at'])} |")
    out = {"escape_loss": ESCAPE_LOSS, "rows": rows}
    if args.groups:
        out["comparison"] = compare(rows, *args.groups)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=1)


if __name__ == "__main__":
    main()
