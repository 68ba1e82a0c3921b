"""The timing harness shared by the scripts/bench_torch_*.py scripts.

It measures the PyTorch side exactly as `focusflow bench model` measures ours: one warm-up
call, then `runs` timed calls, the median / min / max seconds, and the process's peak
resident memory (ru_maxrss), printed as one JSON line with the same keys.
"""
import json
import resource
import statistics
import time


def add_bench_args(ap, height=96, width=128, iters=True):
    """The arguments every `bench_torch_*.py` shares with `focusflow bench model`: --mode,
    --batch, --height, --width, --iters (unless `iters` is False), --runs, --threads."""
    ap.add_argument("--mode", choices=["infer", "train"], default="infer")
    ap.add_argument("--batch", type=int, default=1)
    ap.add_argument("--height", type=int, default=height)
    ap.add_argument("--width", type=int, default=width)
    if iters:
        ap.add_argument("--iters", type=int, default=12)
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--threads", type=int, default=2)


def bench(once, runs):
    """Calls `once()` 1 + `runs` times; returns the sorted timings of the last `runs`."""
    once()
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        once()
        times.append(time.perf_counter() - start)
    return sorted(times)


def print_json(model, mode, batch, height, width, iters, times):
    """One line with the keys of `focusflow bench model`."""
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    print(json.dumps({
        "model": model, "mode": mode, "batch": batch, "height": height, "width": width,
        "iters": iters, "median_s": round(statistics.median(times), 4),
        "min_s": round(times[0], 4), "max_s": round(times[-1], 4),
        "peak_rss_mb": round(peak_mb),
    }))
