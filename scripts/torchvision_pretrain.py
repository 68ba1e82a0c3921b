#!/usr/bin/env python3
"""torchvision's `raft_large(weights=None)` pre-trained on CPU from random weights with exactly
the pre-training recipe of focusflow's `study --plan paper` (issue 34: "checked against
torchvision's raft_large trained the same way"), validated every `--val-every` steps and at the
end as the official `validate_chairs` (12 iterations): Overall EPE and ORB key-point EPE.

The recipe is read from the study's own record, `RUN/record/pretrain/config.toml` (a copy is
committed in results/pretrain-torchvision/), and checked field by field against what this loop
can do; every value comes from there except the seed (`--seed`; the Rust run's `GLOBAL.SEED`
seeds a different random-number stream anyway). Everything else is reused, by import, from
scripts/official_common.py: the official `core/datasets.py` FlyingChairs with FocusFlow's
`FlowAugmentor` re-parameterised for the 96x128 crop (`tiny_augmentor_class`), the official
`EPELoss` and `common.setup`, the validation (`evaluate`). The training loop is the one of
`official_scratch.train_one`, statement for statement, plus checkpoints: every
`TRAIN.CHECKPOINT_FREQ` steps the model, AdamW, OneCycleLR, the torch / numpy / random states
and the position in the epoch's shuffled order are saved (atomically) to `--checkpoints`, and
`--resume` continues a killed run from there bit for bit (same batches, same augmentation
draws). Without a checkpoint `--resume` starts from step 0, so one command serves both.

Usage (from the crate root; the official code at FocusFlow_official commit dd2a771e):
    nice -n 5 python3 scripts/torchvision_pretrain.py --official /tmp/FocusFlow_official \
        --config results/pretrain-torchvision/paper_pretrain_config.toml \
        --data results/study-paper/data --seed 1 --threads 1 --resume \
        --out results/pretrain-torchvision --checkpoints results/pretrain-torchvision/checkpoints \
        > results/pretrain-torchvision/train.log 2>&1
Writes OUT/metrics.jsonl (one line per step, the fields of focusflow's RUN/metrics.jsonl) and
OUT/torchvision_pretrain.json (rewritten at every validation). `--compare OURS/metrics.jsonl`
adds to that JSON the moving means of both runs' per-step training EPE at every 250 steps;
`--compare-only` just recomputes them from the files (safe while a run is going).
"""
import argparse
import datetime
import json
import os
import platform
import random
import sys
import time
import tomllib

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from official_common import (  # noqa: E402
    evaluate, fail, import_official, load_validation, official_commit, tiny_augmentor_class,
    torchvision_raft, window_mean)

MARK_EVERY = 250
WINDOWS = (50, 250)


def read_recipe(path):
    """The paper plan's pre-training config (focusflow's TOML) as official_scratch's RECIPE
    keys, plus steps and checkpoint frequency. Fails on any value this loop does not do."""
    try:
        with open(path, "rb") as f:
            c = tomllib.load(f)
    except (OSError, tomllib.TOMLDecodeError) as e:
        fail(f"{path}: {e}")
    try:
        t, m, o, s, a, cr = (c["TRAIN"], c["MODEL"], c["OPTIMIZER"], c["SCHEDULER"],
                             c["AUGMENT"], c["CRITERION"])
        checks = {
            "MODEL.NAME": (m["NAME"], "raft"), "MODEL.SMALL": (m["SMALL"], False),
            "MODEL.DROPOUT": (m["DROPOUT"], 0.0),
            "MODEL.ALTERNATE_CORR": (m["ALTERNATE_CORR"], False),
            "MODEL.LOAD_MODULE": (m["LOAD_MODULE"], ""), "TRAIN.STAGE": (t["STAGE"], "chairs"),
            "TRAIN.LOSS_TYPE": (t["LOSS_TYPE"], "EPELoss"),
            "TRAIN.ADD_NOISE": (t["ADD_NOISE"], False),
            "TRAIN.MASK_AUG": (t["MASK_AUG"], "official"), "SCHEDULER.LR": (s["LR"], o["LR"]),
            "CRITERION.VAL_DATASET": (cr["VAL_DATASET"], ["chairs"]),
        }
        for key, (got, want) in checks.items():
            if got != want:
                fail(f"{path}: {key} = {got!r}; this script trains only {want!r}")
        recipe = {
            "batch_size": t["BATCH_SIZE"], "image_size": list(t["IMAGE_SIZE"]),
            "loss_type": t["LOSS_TYPE"], "mask_type": t["MASK_TYPE"], "train_iters": m["ITERS"],
            "val_iters": cr["VAL_ITERS"], "lr": o["LR"], "weight_decay": o["WEIGHT_DECAY"],
            "epsilon": o["EPSILON"], "pct_start": s["PCT_START"],
            "anneal_strategy": s["ANNEAL_STRATEGY"], "extra_steps": s["EXTRA_STEPS"],
            "clip": t["CLIP"], "gamma": t["LOSS_GAMMA"],
            "max_flow": t["MAX_FLOW"], "add_noise": t["ADD_NOISE"], "min_scale": a["MIN_SCALE"],
            "max_scale": a["MAX_SCALE"], "min_scale_pad": a["MIN_SCALE_PAD"],
            "max_stretch": a["MAX_STRETCH"], "eraser_size": list(a["ERASER_SIZE"]),
            "mask_aug": "official (bilinear, FocusFlow's FlowAugmentor)", "augment": True,
            "on_nonfinite": t["ON_NONFINITE"],
        }
        steps, ckpt = t["NUM_STEPS"], t["CHECKPOINT_FREQ"]
        config_seed = c["GLOBAL"]["SEED"]
    except KeyError as e:
        fail(f"{path}: no {e.args[0]}; expected a focusflow RUN/config.toml")
    if recipe["on_nonfinite"] != "skip":
        fail(f"{path}: TRAIN.ON_NONFINITE = {recipe['on_nonfinite']!r}; this script does 'skip'")
    if steps < 40 or ckpt <= 0:
        fail(f"{path}: NUM_STEPS must be at least 40 and CHECKPOINT_FREQ positive")
    return recipe, steps, ckpt, config_seed


def torchvision_raft_large():
    """torchvision's `raft_large(weights=None)` behind `FF_RAFT_FUSION`'s call signature
    (`official_common.torchvision_raft`, shared with raft_small).
    torchvision's own corr lookup is kept: on the 1x2 fourth level (96x128 crops) its
    `grid_sample` leaves y unnormalised (`if h > 1`), so every y samples the single row,
    where the official code at torch 2.0 (and focusflow) sample 0 (README)."""
    from torchvision.models.optical_flow import raft_large
    return torchvision_raft(raft_large)


def resumable_sampler_class(torch):
    """`torch.utils.data.RandomSampler` (no generator, no replacement) drawing exactly as it does
    (a seed from the global torch generator when the epoch's iteration starts, then `randperm`),
    which also remembers the epoch's order, so a resumed run can start inside an epoch."""

    class ResumableRandomSampler(torch.utils.data.Sampler):
        def __init__(self, n):
            self.n = n
            self.perm = None
            self.resume_at = None  # (perm, position) for the first epoch after a resume

        def __len__(self):
            return self.n

        def __iter__(self):
            if self.resume_at is not None:
                self.perm, start = self.resume_at
                self.resume_at = None
                yield from self.perm[start:]
                return
            seed = int(torch.empty((), dtype=torch.int64).random_().item())
            generator = torch.Generator()
            generator.manual_seed(seed)
            self.perm = torch.randperm(self.n, generator=generator).tolist()
            yield from self.perm

    return ResumableRandomSampler


def moving_means(epes, end_steps):
    """For each 250-step mark: the mean training EPE of the 50 and 250 steps ending there."""
    out = []
    for s in end_steps:
        row = {"step": s}
        for w in WINDOWS:
            row[f"mean_{w}"] = window_mean(epes, s, w) if len(epes) >= s else None
        out.append(row)
    return out


def read_epes(path):
    epes = []
    with open(path) as f:
        for i, line in enumerate(f):
            r = json.loads(line)
            if r["step"] != i + 1:
                fail(f"{path}: line {i + 1} is step {r['step']}")
            epes.append(float(r["epe"]))
    return epes


def comparison(ours_path, tv_path, steps):
    marks = list(range(MARK_EVERY, steps + 1, MARK_EVERY))
    return {
        "windows": list(WINDOWS),
        "ours_metrics": os.path.abspath(ours_path),
        "ours": moving_means(read_epes(ours_path), marks),
        "torchvision": moving_means(read_epes(tv_path) if os.path.exists(tv_path) else [], marks),
    }


def print_tables(result):
    """The comparison and the validations as Markdown (for the README)."""
    def fmt(v):
        return "-" if v is None else f"{v:.3f}"
    mm = result["training_epe_moving_means"]
    print("| step | ours, mean of 50 | torchvision, mean of 50 | ours, mean of 250 "
          "| torchvision, mean of 250 |")
    print("|---|---|---|---|---|")
    for o, t in zip(mm["ours"], mm["torchvision"]):
        print(f"| {o['step']} | {fmt(o['mean_50'])} | {fmt(t['mean_50'])} "
              f"| {fmt(o['mean_250'])} | {fmt(t['mean_250'])} |")
    print()
    print("| step | Overall EPE | ORB EPE | Overall EPE, valid pixels | ORB EPE, valid pixels |")
    print("|---|---|---|---|---|")
    for v in result["val_checkpoints"]:
        print(f"| {v['step']} | {v['overall_epe']:.3f} | {v['orb_epe']:.3f} | "
              f"{v['overall_epe_valid_pixels']:.3f} | {v['orb_epe_valid_pixels']:.3f} |")
    z = result["zero_flow"]
    print(f"| zero flow | {z['overall_epe']:.3f} | {z['orb_epe']:.3f} | "
          f"{z['overall_epe_valid_pixels']:.3f} | {z['orb_epe_valid_pixels']:.3f} |")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--official", required=True, help="a FocusFlow_official checkout")
    ap.add_argument("--official-commit", default=None,
                    help="its commit, if --official is not a git checkout")
    ap.add_argument("--config", required=True,
                    help="the paper plan's RUN/record/pretrain/config.toml (or a copy)")
    ap.add_argument("--data", default="results/study-paper/data",
                    help="synthetic chairs (read only)")
    ap.add_argument("--seed", type=int, default=None, help="default: the config's GLOBAL.SEED")
    ap.add_argument("--val-every", type=int, default=500,
                    help="validate every N steps (and at the end)")
    ap.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    ap.add_argument("--out", required=True,
                    help="folder for metrics.jsonl and torchvision_pretrain.json")
    ap.add_argument("--checkpoints", required=True, help="folder for latest.pt (not committed)")
    ap.add_argument("--resume", action="store_true",
                    help="continue from CHECKPOINTS/latest.pt if there is one")
    ap.add_argument("--compare", default=None,
                    help="focusflow's RUN/metrics.jsonl of the same recipe")
    ap.add_argument("--compare-only", action="store_true",
                    help="only recompute the comparison into the JSON")
    ap.add_argument("--zero-flow-batches", action="store_true",
                    help="only write OUT/train_zero_flow.json: zero flow's training EPE on "
                         "exactly the batches the run trains on (the plateau's level on the "
                         "training curve)")
    args = ap.parse_args()

    recipe, steps, ckpt_every, config_seed = read_recipe(args.config)
    seed = config_seed if args.seed is None else args.seed
    os.makedirs(args.out, exist_ok=True)
    metrics_path = os.path.join(args.out, "metrics.jsonl")
    json_path = os.path.join(args.out, "torchvision_pretrain.json")
    if args.compare and not os.path.isfile(args.compare):
        fail(f"{args.compare}: no such file (--compare wants focusflow's RUN/metrics.jsonl)")
    if args.compare_only:
        if not args.compare:
            fail("--compare-only needs --compare")
        if not os.path.isfile(json_path):
            fail(f"{json_path}: not written yet (start the run first)")
        with open(json_path) as f:
            result = json.load(f)
        result["training_epe_moving_means"] = comparison(args.compare, metrics_path, steps)
        with open(json_path + ".tmp", "w") as f:
            json.dump(result, f, indent=1)
        os.replace(json_path + ".tmp", json_path)
        print_tables(result)
        return
    for p in ("FlyingChairs_release/FlyingChairs_train_val.txt", "mask/FlyingChairs_release/orb"):
        if not os.path.exists(os.path.join(args.data, p)):
            fail(f"{args.data}: no {p}; write the data with `focusflow study`")
    ckpt_path = os.path.join(args.checkpoints, "latest.pt")
    if os.path.exists(ckpt_path) and not args.resume and not args.zero_flow_batches:
        fail(f"{ckpt_path} exists: pass --resume to continue it, or remove it to start over")

    import torch
    torch.set_num_threads(args.threads)
    mods = import_official(os.path.abspath(args.official))
    datasets, FlowAugmentor, _, build_losses, setup = mods

    def log(msg):
        print(f"[{datetime.datetime.now(datetime.timezone.utc):%H:%M:%S}] {msg}", flush=True)

    val_pairs = load_validation(datasets, args.data, recipe["mask_type"])
    zero = evaluate(None, val_pairs, torch, recipe["val_iters"], zero=True)
    log(f"zero flow: overall {zero['overall_epe']:.3f} ORB {zero['orb_epe']:.3f} "
        f"({zero['pairs']} pairs, {zero['pairs_with_keypoints']} with key points)")

    # as official_scratch.train_one (train.py's order: seed, data, model, optimizer, scheduler)
    setup(seed, False, False, torch.get_num_threads())
    train_set = datasets.FlyingChairs(os.path.join(args.data, "FlyingChairs_release"),
                                      os.path.join(args.data, "mask", "FlyingChairs_release"),
                                      aug_params={"crop_size": recipe["image_size"],
                                                  "min_scale": recipe["min_scale"],
                                                  "max_scale": recipe["max_scale"],
                                                  "do_flip": True},
                                      split="training", mask_type=recipe["mask_type"])
    Aug = tiny_augmentor_class(FlowAugmentor)
    train_set.augmentor = Aug(recipe["image_size"], recipe["min_scale"], recipe["max_scale"],
                              recipe["max_stretch"], recipe["eraser_size"],
                              recipe["min_scale_pad"])
    sampler = resumable_sampler_class(torch)(len(train_set))
    loader = torch.utils.data.DataLoader(train_set, batch_size=recipe["batch_size"],
                                         sampler=sampler, num_workers=0, drop_last=True)
    model = torchvision_raft_large()
    params = sum(p.numel() for p in model.parameters() if p.requires_grad)
    optimizer = torch.optim.AdamW(filter(lambda p: p.requires_grad, model.parameters()),
                                  lr=recipe["lr"], weight_decay=recipe["weight_decay"],
                                  eps=recipe["epsilon"])
    scheduler = torch.optim.lr_scheduler.OneCycleLR(
        optimizer, recipe["lr"], steps + recipe["extra_steps"], pct_start=recipe["pct_start"],
        cycle_momentum=False, anneal_strategy=recipe["anneal_strategy"])
    loss_function = build_losses(recipe["loss_type"], gamma=recipe["gamma"],
                                 max_flow=recipe["max_flow"])

    if args.zero_flow_batches:
        # the same draws as the run (the forward and backward passes draw no random numbers)
        zero_epes = []
        while len(zero_epes) < steps:
            for blob in loader:
                _, _, flow, _, _, valid = blob
                mag = torch.sum(flow ** 2, dim=1).sqrt()
                v = (valid >= 0.5) & (mag < recipe["max_flow"])  # EPELoss's pixels
                zero_epes.append(float(mag[v].mean()))
                if len(zero_epes) >= steps:
                    break
        marks = list(range(MARK_EVERY, steps + 1, MARK_EVERY))
        with open(os.path.join(args.out, "train_zero_flow.json"), "w") as f:
            json.dump({"what": "zero flow's training EPE on the run's own batches (seed "
                               f"{seed}), per step and as moving means", "seed": seed,
                       "mean": float(np.mean(zero_epes)),
                       "moving_means": moving_means(zero_epes, marks),
                       "per_step": [round(x, 5) for x in zero_epes]}, f, indent=1)
        log(f"zero flow on the training batches: mean {np.mean(zero_epes):.3f} over {steps} steps")
        return

    step, in_epoch, train_seconds, val_checkpoints, resumes = 0, 0, 0.0, [], []
    rng = None
    if args.resume and os.path.exists(ckpt_path):
        try:
            ck = torch.load(ckpt_path, map_location="cpu", weights_only=False)
        except Exception as e:
            fail(f"{ckpt_path}: cannot be read ({e}); remove it to start over")
        if ck["recipe"] != recipe or ck["seed"] != seed or ck["steps"] != steps:
            fail(f"{ckpt_path}: written for another recipe or seed (seed {ck['seed']}); "
                 "remove it to start over")
        model.load_state_dict(ck["model"])
        optimizer.load_state_dict(ck["optimizer"])
        scheduler.load_state_dict(ck["scheduler"])
        step, in_epoch, train_seconds = ck["step"], ck["in_epoch"], ck["train_seconds"]
        val_checkpoints, resumes = ck["val_checkpoints"], ck["resumes"] + [ck["step"]]
        sampler.resume_at = (ck["perm"], in_epoch * recipe["batch_size"])
        rng = ck["rng"]
        log(f"resumed at step {step} from {ckpt_path}")
    # the per-step log keeps exactly the steps the model has seen
    # (lines past the checkpoint, a last one cut short by the kill included, are dropped)
    kept = []
    if step > 0 and os.path.exists(metrics_path):
        with open(metrics_path) as f:
            kept = f.readlines()[:step]
        if len(kept) != step or any(json.loads(line)["step"] != i + 1
                                    for i, line in enumerate(kept)):
            fail(f"{metrics_path}: does not hold the checkpoint's {step} steps in order")
    with open(metrics_path, "w") as f:
        f.writelines(kept)
    epes = [json.loads(line)["epe"] for line in kept]
    metrics_file = open(metrics_path, "a")

    import torchvision
    result = {
        "what": "torchvision raft_large(weights=None) pre-trained from random weights with the "
                "paper plan's pre-training recipe (issue 34)",
        "network": "torchvision raft_large", "parameters": params, "seed": seed,
        "config": os.path.abspath(args.config), "config_seed": config_seed,
        "official_commit": official_commit(args.official, args.official_commit),
        "torch": torch.__version__, "torchvision": torchvision.__version__,
        "numpy": np.__version__,
        "opencv": __import__("cv2").__version__, "python": platform.python_version(),
        "threads": args.threads, "data": os.path.abspath(args.data),
        "recipe": {**recipe, "steps": steps, "checkpoint_every": ckpt_every},
        "command": " ".join(sys.argv),
        "zero_flow": zero,
    }

    def write_json(final=None):
        result.update({"steps_done": step, "resumed_at": resumes,
                       "val_checkpoints": val_checkpoints, "val": final,
                       "seconds_per_step": train_seconds / step if step else None})
        if args.compare:
            metrics_file.flush()
            result["training_epe_moving_means"] = comparison(args.compare, metrics_path, steps)
        with open(json_path + ".tmp", "w") as f:
            json.dump(result, f, indent=1)
        os.replace(json_path + ".tmp", json_path)

    def save_checkpoint():
        # the per-step lines of every step the checkpoint holds are on disk before it is
        metrics_file.flush()
        os.fsync(metrics_file.fileno())
        os.makedirs(args.checkpoints, exist_ok=True)
        torch.save({"step": step, "in_epoch": in_epoch, "perm": sampler.perm, "seed": seed,
                    "steps": steps, "recipe": recipe, "model": model.state_dict(),
                    "optimizer": optimizer.state_dict(),
                    "scheduler": scheduler.state_dict(), "train_seconds": train_seconds,
                    "val_checkpoints": val_checkpoints, "resumes": resumes,
                    "rng": {"torch": torch.get_rng_state(), "numpy": np.random.get_state(),
                            "random": random.getstate()}}, ckpt_path + ".tmp")
        os.replace(ckpt_path + ".tmp", ckpt_path)

    log(f"torchvision raft_large ({params} parameters), seed {seed}: steps {step + 1}..{steps}, "
        f"lr {recipe['lr']}, batch {recipe['batch_size']}, {recipe['image_size']} crops")
    write_json()
    while step < steps:
        batches = iter(loader)  # draws the DataLoader's base seed from the torch generator
        if rng is not None:
            # after that draw, as at the checkpoint (it was drawn before it in the killed run)
            torch.set_rng_state(rng["torch"])
            np.random.set_state(rng["numpy"])
            random.setstate(rng["random"])
            rng = None
        else:
            in_epoch = 0
        for blob in batches:
            t0 = time.time()
            model.train()
            optimizer.zero_grad()
            image1, image2, flow, mask1, mask2, valid = blob
            flow_predictions = model(image1, image2, mask1, mask2,
                                     raft_iters=recipe["train_iters"])
            loss, metrics = loss_function(flow_predictions, flow, valid, mask1)
            lr = optimizer.param_groups[0]["lr"]
            skipped = not np.isfinite(float(metrics["loss"]))
            gnorm = float("nan")
            if not skipped:
                loss.backward()
                skipped = not all(bool(torch.isfinite(p.grad).all())
                                  for p in model.parameters() if p.grad is not None)
            if not skipped:
                gnorm = float(torch.nn.utils.clip_grad_norm_(model.parameters(), recipe["clip"]))
                optimizer.step()
            else:
                # TRAIN.ON_NONFINITE = skip (focusflow's trainer): no update, the schedule goes on
                log(f"step {step + 1}: non-finite loss or gradient; step skipped")
            scheduler.step()
            train_seconds += time.time() - t0
            step += 1
            in_epoch += 1
            epes.append(float(metrics["epe"]))
            metrics_file.write(json.dumps({"step": step, "loss": float(metrics["loss"]),
                                           "epe": epes[-1], "lr": lr,
                                           "grad_norm": None if np.isnan(gnorm) else gnorm,
                                           "skipped": skipped}) + "\n")
            if step % 50 == 0 or step == steps:
                metrics_file.flush()
                log(f"step {step}/{steps}: train EPE {np.mean(epes[-50:]):.3f} (50-step mean), "
                    f"lr {lr:.2e}, {train_seconds / step:.2f} s/step")
            if step % args.val_every == 0 or step == steps:
                t1 = time.time()
                r = evaluate(model, val_pairs, torch, recipe["val_iters"])
                val_checkpoints.append({"step": step, **r, "seconds": time.time() - t1})
                log(f"val at {step}: overall {r['overall_epe']:.3f} ORB {r['orb_epe']:.3f} "
                    f"(zero flow {zero['overall_epe']:.3f} / {zero['orb_epe']:.3f})")
            if step % ckpt_every == 0 or step == steps:
                save_checkpoint()
            if step % args.val_every == 0 or step == steps:
                write_json(val_checkpoints[-1] if step == steps else None)
            if step >= steps:
                break
    write_json(val_checkpoints[-1])
    metrics_file.close()
    last = val_checkpoints[-1]
    log(f"final: overall {last['overall_epe']:.3f} ORB {last['orb_epe']:.3f}")


if __name__ == "__main__":
    main()
