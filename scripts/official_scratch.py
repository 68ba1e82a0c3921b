#!/usr/bin/env python3
"""The official side of the study's scratch rows (issue 34, item 4): the official FF-RAFT with
`SMALL = true` and `FUSION_TYPE = 1x1conv`, and the official repository's own RAFT-small, trained
on CPU from random weights with the recipe of focusflow's tiny from-scratch runs, then validated
as the official `validate_chairs` (12 iterations): Overall EPE, ORB key-point EPE, and zero flow's.

Get the official code (never copied into this repo; not needed by CI):
    git clone https://github.com/ZhonghuaYi/FocusFlow_official /tmp/FocusFlow_official
    git -C /tmp/FocusFlow_official checkout dd2a771e6c05448f84db41114842e4d3e7059394
Needs torch, torchvision, opencv-python-headless, einops, scipy, numpy (PyPI).

Usage (from the crate root):
    nice -n 10 python3 scripts/official_scratch.py --official /tmp/FocusFlow_official \
        --data results/study-paper/data --steps 600 --seeds 1 2 3 \
        --out results/scratch-official/official_scratch.json

Checks of the initialisation (results/scratch-official/plateau/): `--save-init FILE` writes
each run's initial state_dict (the official names, `flow_net.`-prefixed: focusflow's
`focusflow` layout, which `MODEL.LOAD_MODULE` reads) before the first step; `--init-from FILE`
starts every run from a state_dict instead (safetensors, e.g. a focusflow checkpoint, or a
`.pth`; strict, all names). The model is built (its random numbers drawn) in either case, so the
data order and the augmentation stay those of the seed.

What comes from the official code (imported from `--official`, commit recorded in the JSON):
- the networks: `FF_RAFT_FUSION` of `core/models/ff-raft/FF_RAFT_Core/ff_raft.py`, built as
  `train.py` builds it. FocusRAFT-small: `FUSION = parallel`, `FUSION_TYPE = 1x1conv`,
  `SMALL = true`, `FUSE_CNET = true`, `MASK_MODAL = point`, `MASK_CHANNEL = 3` (both encoders
  are full-width `BasicParallelFusionLayer`s, RAFT-small's update block and 8x bilinear
  upsampling). RAFT-small: `FUSION` empty (the official `ablation/train/raft_start.yaml`), i.e.
  the official repo's own RAFT-small (`RAFT(small=True)`: `SmallEncoder`s), not torchvision's.
  Initialisation is the official one (PyTorch defaults, then the encoders' Kaiming loops; the
  fusion convs included: focusflow's `MODEL.FUSION_INIT = kaiming`).
- the loss: `losses.EPELoss` (the sequence L_p, gamma 0.8, max flow 400);
- the data: `core/datasets.py`'s `FlyingChairs` (sorted glob, `FlyingChairs_train_val.txt`:
  1 = train, 2 = validation, masks `mask/FlyingChairs_release/orb/*.png`) with FocusFlow's
  `FlowAugmentor` (masks resized bilinearly with the frames: focusflow's `MASK_AUG = official`),
  its parameters changed as `AUGMENT` of the tiny recipe changes them (below);
- the seeding: `common.setup(seed)` (torch, numpy and random seeded with `GLOBAL.SEED`).

What is ours: the training loop (here) and the validation loop (`evaluate` of
scripts/official_common.py, which holds the pieces shared with scripts/torchvision_pretrain.py).
The official `train.py` moves every batch with `.cuda()` and reads its data from fixed relative
paths, and `evaluate.validate_chairs` likewise, so both are re-written, statement for statement
for what runs on CPU. The training loop: AdamW over the trainable parameters,
`OneCycleLR(max_lr, NUM_STEPS + EXTRA_STEPS, pct_start=0.05, cycle_momentum=False,
anneal_strategy='linear')`, per step `zero_grad`, forward in train mode with
`raft_iters = MODEL.ITERS`, loss, backward, `clip_grad_norm_(model.parameters(), CLIP)` (its
return value, the norm before clipping, is the logged gradient norm), `optimizer.step()`,
`scheduler.step()`. No GradScaler / autocast (`MIXED_PRECISION: false`, and CUDA-only). The
DataLoader runs in-process (`num_workers = 0`), shuffled, `drop_last = True`, as the official one.

The recipe, from focusflow (src/experiments/tiny.rs `tiny_config` + `from_scratch`,
src/experiments/study_plan.rs `plan_config` with the tiny plan, src/train/config*.rs defaults):
batch 2, 96x128 crops (`TINY_SIZE`), EPELoss, ORB masks, 6 training iterations, 12 validation
iterations (the official `validate_chairs`), AdamW peak lr 1e-3 (`TINY_SCRATCH_LR`), weight decay
1e-4, eps 1e-8, OneCycle pct_start 0.05, linear anneal, `EXTRA_STEPS = 0`, clip 1.0, gamma 0.8,
max flow 400, no noise (`ADD_NOISE = false`); augmentation: log2 scale U(0.0, 0.4),
`MIN_SCALE_PAD = 0` (the official `+ 8` would upscale every 96x128 frame), stretch 2^U(-0.1, 0.1)
(official 0.2), eraser sides [13, 26) px (official [50, 100)), every probability and the colour
jitter official (spatial 0.8, stretch 0.8, h-flip 0.5, v-flip 0.1, eraser 0.5, asymmetric jitter
0.2, jitter 0.4/0.4/0.4/(0.5/3.14)).

Validation: official_common's `evaluate` (the official `validate_chairs`: Overall EPE over
every pixel, ORB EPE over the pairs with key points, and focusflow's valid-pixel variants of
both) over the pairs of `FlyingChairs_train_val.txt` marked 2, at `val_iters`.
"""
import argparse
import datetime
import json
import math
import os
import platform
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from official_common import (  # noqa: E402
    NETWORKS, build_model, evaluate, fail, import_official, load_state_dict_file,
    load_validation, official_cfg, official_commit, save_state_dict, tiny_augmentor_class,
    window_mean)

RECIPE = {
    "batch_size": 2,
    "image_size": [96, 128],
    "loss_type": "EPELoss",
    "mask_type": "orb",
    "train_iters": 6,
    "val_iters": 12,
    "lr": 1e-3,
    "weight_decay": 1e-4,
    "epsilon": 1e-8,
    "pct_start": 0.05,
    "anneal_strategy": "linear",
    "extra_steps": 0,
    "clip": 1.0,
    "gamma": 0.8,
    "max_flow": 400.0,
    "add_noise": False,
    "min_scale": 0.0,
    "max_scale": 0.4,
    "min_scale_pad": 0,
    "max_stretch": 0.1,
    "eraser_size": [13, 26],
    "mask_modal": "point",
    "mask_channel": 3,
    "fusion_type": "1x1conv",
    "mask_aug": "official (bilinear, FocusFlow's FlowAugmentor)",
    "augment": True,
}

DEFAULT_NETWORKS = ["focusraft-small", "raft-small"]


def train_one(mods, recipe, net, seed, steps, data, val_pairs, val_every, torch, log,
              save_init=None, init_from=None):
    """One run: `net` trained `steps` steps with `recipe` (RECIPE's keys) from `seed`'s
    official init (or, with `init_from`, a state_dict file), validated every `val_every` steps
    and at the end. `save_init`: a file name ({net} and {seed} replaced) for the initial
    state_dict."""
    datasets, FlowAugmentor, FF_RAFT_FUSION, build_losses, setup = mods
    # train.py's __main__: setup(cfg.GLOBAL.SEED, ...) before the data and the model
    setup(seed, False, False, torch.get_num_threads())
    train_set = datasets.FlyingChairs(os.path.join(data, "FlyingChairs_release"),
                                      os.path.join(data, "mask", "FlyingChairs_release"),
                                      aug_params={"crop_size": recipe["image_size"],
                                                  "min_scale": recipe["min_scale"],
                                                  "max_scale": recipe["max_scale"],
                                                  "do_flip": True},
                                      split="training", mask_type=recipe["mask_type"])
    Aug = tiny_augmentor_class(FlowAugmentor)
    train_set.augmentor = Aug(recipe["image_size"], recipe["min_scale"], recipe["max_scale"],
                              recipe["max_stretch"], recipe["eraser_size"],
                              recipe["min_scale_pad"])
    if not recipe["augment"]:
        # whole frames as they are (the frames are the crop size): a departure from the recipe
        train_set.augmentor = None
    loader = torch.utils.data.DataLoader(train_set, batch_size=recipe["batch_size"],
                                         shuffle=True, num_workers=0, drop_last=True)
    cfg = official_cfg(recipe["mask_modal"], recipe["mask_channel"], recipe["fusion_type"])
    model = build_model(FF_RAFT_FUSION, net, cfg)
    # --save-init / --init-from (checks of the initialisation): the model is built, drawing its
    # random numbers, in either case, so the data order and augmentation stay the same
    if save_init:
        path = save_init.format(net=net, seed=seed)
        save_state_dict(model, path, torch)
        log(f"  {net} seed {seed}: initial weights written to {path}")
    if init_from:
        load_state_dict_file(model, init_from, torch)
        log(f"  {net} seed {seed}: initial weights read from {init_from} "
            "(strict: every tensor)")
    params = sum(p.numel() for p in model.parameters() if p.requires_grad)
    optimizer = torch.optim.AdamW(filter(lambda p: p.requires_grad, model.parameters()),
                                  lr=recipe["lr"], weight_decay=recipe["weight_decay"],
                                  eps=recipe["epsilon"])
    scheduler = torch.optim.lr_scheduler.OneCycleLR(
        optimizer, recipe["lr"], steps + recipe["extra_steps"], pct_start=recipe["pct_start"],
        cycle_momentum=False, anneal_strategy=recipe["anneal_strategy"])
    loss_function = build_losses(recipe["loss_type"], gamma=recipe["gamma"],
                                 max_flow=recipe["max_flow"])
    losses, gnorms, epes, lrs = [], [], [], []
    checkpoints = []
    train_seconds = 0.0
    step = 0
    while step < steps:
        for blob in loader:
            t0 = time.time()
            model.train()
            optimizer.zero_grad()
            image1, image2, flow, mask1, mask2, valid = blob
            flow_predictions = model(image1, image2, mask1, mask2,
                                     raft_iters=recipe["train_iters"])
            loss, metrics = loss_function(flow_predictions, flow, valid, mask1)
            loss.backward()
            gnorm = torch.nn.utils.clip_grad_norm_(model.parameters(), recipe["clip"])
            lrs.append(optimizer.param_groups[0]["lr"])
            optimizer.step()
            scheduler.step()
            train_seconds += time.time() - t0
            step += 1
            losses.append(float(metrics["loss"]))
            gnorms.append(float(gnorm))
            epes.append(float(metrics["epe"]))
            if not all(math.isfinite(x) for x in (losses[-1], gnorms[-1])):
                log(f"  {net} seed {seed}: non-finite loss or gradient at step {step}")
            if step % 50 == 0 or step == steps:
                log(f"  {net} seed {seed} step {step}/{steps}: "
                    f"loss {np.mean(losses[-50:]):.3f} grad norm {np.mean(gnorms[-50:]):.2f} "
                    f"train EPE {np.mean(epes[-50:]):.3f} ({train_seconds / step:.2f} s/step)")
            if val_every and step % val_every == 0 and step != steps:
                r = evaluate(model, val_pairs, torch, recipe["val_iters"])
                checkpoints.append({"step": step, **r})
                log(f"  {net} seed {seed} val at {step}: "
                    f"overall {r['overall_epe']:.3f} ORB {r['orb_epe']:.3f}")
            if step >= steps:
                break
    t0 = time.time()
    final = evaluate(model, val_pairs, torch, recipe["val_iters"])
    val_seconds = time.time() - t0
    checkpoints.append({"step": steps, **final})
    log(f"  {net} seed {seed} final: "
        f"overall {final['overall_epe']:.3f} ORB {final['orb_epe']:.3f}")
    return {
        "network": net,
        "seed": seed,
        "steps": steps,
        "parameters": params,
        "val": final,
        "val_checkpoints": checkpoints,
        "train_loss_final_20": window_mean(losses, steps),
        "train_loss_around_200": window_mean(losses, 210) if steps >= 210 else None,
        "train_loss_around_600": window_mean(losses, 600),
        "grad_norm_around_200": window_mean(gnorms, 210) if steps >= 210 else None,
        "grad_norm_around_600": window_mean(gnorms, 600),
        "grad_norm_final_20": window_mean(gnorms, steps),
        "seconds_per_step": train_seconds / steps,
        "validation_seconds": val_seconds,
        "per_step": {"loss": [round(x, 5) for x in losses],
                     "grad_norm": [round(x, 4) for x in gnorms],
                     "lr": lrs},
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--official", required=True, help="a FocusFlow_official checkout")
    ap.add_argument("--official-commit", default=None,
                    help="its commit, if --official is not a git checkout (e.g. a `git archive`)")
    ap.add_argument("--data", default="results/study-paper/data",
                    help="synthetic chairs written by focusflow (read only)")
    ap.add_argument("--steps", type=int, default=600)
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--networks", nargs="+", default=DEFAULT_NETWORKS, choices=NETWORKS,
                    help="tv-raft-small: torchvision's raft_small in the same loop "
                         "(a check of the loop)")
    ap.add_argument("--val-every", type=int, default=200,
                    help="also validate every N steps (0: only at the end)")
    ap.add_argument("--lr", type=float, default=RECIPE["lr"],
                    help="peak learning rate (a departure from the recipe's 1e-3, for checks)")
    ap.add_argument("--no-augment", action="store_true",
                    help="train on the frames without augmentation (a departure, for checks)")
    ap.add_argument("--threads", type=int, default=1,
                    help="torch CPU threads (1: on a shared 2-core machine 2 threads spin-wait: "
                         "8-16 s per FocusRAFT step against 1.6)")
    ap.add_argument("--save-init", default=None,
                    help="write each run's initial state_dict to this file ({net} and {seed} are "
                         "replaced; .safetensors or torch.save) before training")
    ap.add_argument("--init-from", default=None,
                    help="start from this state_dict (safetensors, e.g. a focusflow checkpoint, "
                         "or .pth; strict) instead of the official random init (a departure, "
                         "for checks)")
    ap.add_argument("--out", default=None, help="JSON to write (rewritten after every run)")
    args = ap.parse_args()
    for p in ("FlyingChairs_release/FlyingChairs_train_val.txt", "mask/FlyingChairs_release/orb"):
        if not os.path.exists(os.path.join(args.data, p)):
            fail(f"{args.data}: no {p}; write the data with `focusflow study` "
                 "(or `focusflow synth` + `focusflow keypoints`)")
    if args.steps < 40:
        # OneCycleLR's warm-up ends at step pct_start * steps - 1: 0 at 20 steps (it divides by
        # zero), negative below; 40 steps gives a warm-up of one step
        fail("--steps must be at least 40")
    if not args.lr > 0:
        fail("--lr must be positive")
    recipe = dict(RECIPE)
    recipe["lr"] = args.lr
    recipe["augment"] = not args.no_augment
    if args.init_from:
        if not os.path.isfile(args.init_from):
            fail(f"--init-from {args.init_from}: no such file")
        recipe["init_from"] = os.path.abspath(args.init_from)

    import torch
    torch.set_num_threads(args.threads)
    mods = import_official(os.path.abspath(args.official))

    def log(msg):
        print(f"[{datetime.datetime.utcnow():%H:%M:%S}] {msg}", flush=True)

    val_pairs = load_validation(mods[0], args.data, recipe["mask_type"])
    zero = evaluate(None, val_pairs, torch, recipe["val_iters"], zero=True)
    log(f"zero flow: overall {zero['overall_epe']:.3f} ORB {zero['orb_epe']:.3f} "
        f"({zero['pairs']} pairs, {zero['pairs_with_keypoints']} with key points)")
    result = {
        "what": "official FF-RAFT-small (1x1conv) and the official RAFT-small trained from random "
                "weights with focusflow's tiny from-scratch recipe (issue 34, item 4)",
        "official_commit": official_commit(args.official, args.official_commit),
        "torch": torch.__version__,
        "torchvision": __import__("torchvision").__version__,
        "numpy": np.__version__,
        "opencv": __import__("cv2").__version__,
        "python": platform.python_version(),
        "threads": args.threads,
        "data": os.path.abspath(args.data),
        "recipe": {**recipe, "steps": args.steps},
        "command": " ".join(sys.argv),
        "zero_flow": zero,
        "runs": [],
    }
    # seed-major, so that a run cut short still has both networks of its first seeds
    for seed in args.seeds:
        for net in args.networks:
            log(f"{net} seed {seed}: {args.steps} steps")
            result["runs"].append(train_one(mods, recipe, net, seed, args.steps, args.data,
                                            val_pairs, args.val_every, torch, log,
                                            save_init=args.save_init, init_from=args.init_from))
            if args.out:
                os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
                with open(args.out, "w") as f:
                    json.dump(result, f, indent=1)
    print("| network | seed | Overall EPE | ORB EPE | loss ~200 | grad norm ~200 | loss ~600 "
          "| grad norm ~600 | s/step |")
    print("|---|---|---|---|---|---|---|---|---|")

    def fmt(v):
        return "-" if v is None else f"{v:.3f}"
    for r in result["runs"]:
        print(f"| {r['network']} | {r['seed']} | {r['val']['overall_epe']:.3f} "
              f"| {r['val']['orb_epe']:.3f} "
              f"| {fmt(r['train_loss_around_200'])} | {fmt(r['grad_norm_around_200'])} "
              f"| {fmt(r['train_loss_around_600'])} | {fmt(r['grad_norm_around_600'])} "
              f"| {r['seconds_per_step']:.2f} |")
    print(f"| zero flow | - | {zero['overall_epe']:.3f} | {zero['orb_epe']:.3f} | | | | | |")


if __name__ == "__main__":
    main()
