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

What is ours: the training loop and the validation loop. The official `train.py` moves every
batch with `.cuda()` and reads its data from fixed relative paths, and `evaluate.validate_chairs`
likewise, so both are re-written here, statement for statement for what runs on CPU: AdamW over
the trainable parameters, `OneCycleLR(max_lr, NUM_STEPS + EXTRA_STEPS, pct_start=0.05,
cycle_momentum=False, anneal_strategy='linear')`, per step `zero_grad`, forward in train mode with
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

Validation: the pairs of `FlyingChairs_train_val.txt` marked 2, one at a time, `test_mode=True`
(the last upsampled prediction). Overall EPE: per pixel over the split, every pixel (the official
`validate_chairs`; focusflow counts valid pixels, `|u|, |v| < 1000`: the JSON has both). ORB EPE:
the mean over pairs with at least one key point of each pair's mean EPE at `mask1 > 0` (official
`mepe_list`, `mask1 > 0.5` on the 0/255 PNG; focusflow's `keypoint_epe`, `valid && mask > 0`).
"""
import argparse
import datetime
import json
import math
import os
import platform
import subprocess
import sys
import time
from argparse import Namespace

import numpy as np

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

NETWORKS = ("focusraft-small", "raft-small", "tv-raft-small")
DEFAULT_NETWORKS = ["focusraft-small", "raft-small"]


def fail(msg):
    print(f"official_scratch.py: {msg}", file=sys.stderr)
    sys.exit(2)


def import_official(root):
    """Puts the official `core/` (datasets, augmentor) and `core/models/ff-raft/` (the model,
    losses, common) on the path and imports them."""
    core = os.path.join(root, "core")
    ffraft = os.path.join(core, "models", "ff-raft")
    for p in (os.path.join(ffraft, "FF_RAFT_Core", "ff_raft.py"), os.path.join(core, "datasets.py")):
        if not os.path.isfile(p):
            fail(f"{root}: no {os.path.relpath(p, root)}; --official must be a FocusFlow_official checkout")
    sys.path.insert(0, ffraft)
    sys.path.insert(0, core)
    import datasets  # core/datasets.py
    from utils.augmentor import FlowAugmentor  # core/utils/augmentor.py
    from FF_RAFT_Core.ff_raft import FF_RAFT_FUSION
    from losses import build_losses
    from common import setup
    import FF_RAFT_Core.corr as corr
    corr.bilinear_sampler = torch20_bilinear_sampler
    return datasets, FlowAugmentor, FF_RAFT_FUSION, build_losses, setup


def torch20_bilinear_sampler(img, coords, mode="bilinear", mask=False):
    """The official `bilinear_sampler` (`FF_RAFT_Core/utils/utils.py`) with the torch 2.0 result
    at non-finite positions. On 96x128 crops RAFT's 4th correlation level is 1x2, so the
    official normalisation `2 * y / (H - 1) - 1` divides by zero: torch 2.0 (the official
    requirements.txt) samples such positions as 0 (focusflow's `src/nets/raft/corr.rs` does the
    same), recent torch's `grid_sample` returns NaN, which would make every loss NaN. Here
    those samples are 0 again; finite positions are sampled exactly as the official code."""
    import torch
    import torch.nn.functional as F
    H, W = img.shape[-2:]
    xgrid, ygrid = coords.split([1, 1], dim=-1)
    xgrid = 2 * xgrid / (W - 1) - 1
    ygrid = 2 * ygrid / (H - 1) - 1
    grid = torch.cat([xgrid, ygrid], dim=-1)
    finite = torch.isfinite(grid).all(dim=-1, keepdim=True)
    grid = torch.where(finite, grid, torch.zeros_like(grid))
    out = F.grid_sample(img, grid, align_corners=True)
    out = out * finite.permute(0, 3, 1, 2).to(out.dtype)
    if mask:
        inside = (xgrid > -1) & (ygrid > -1) & (xgrid < 1) & (ygrid < 1)
        return out, inside.float()
    return out


def official_commit(root, given):
    if given:
        return given
    try:
        return subprocess.run(["git", "-C", root, "rev-parse", "HEAD"], capture_output=True,
                              text=True, check=True).stdout.strip()
    except Exception:
        return None


def tiny_augmentor_class(FlowAugmentor):
    """FocusFlow's dense `FlowAugmentor` with the tiny recipe's `AUGMENT` values. The official
    class hard-codes three of them: `max_stretch` is an attribute (set), the eraser's sides are
    `eraser_transform`'s `bounds` argument (passed), and the `+ 8` pad of the minimum scale sits
    inside `spatial_transform`, which is therefore re-stated here with the pad as a parameter,
    drawing its random numbers in the official order."""

    class TinyFlowAugmentor(FlowAugmentor):
        def __init__(self, crop_size, min_scale, max_scale, max_stretch, eraser, pad):
            super().__init__(crop_size, min_scale=min_scale, max_scale=max_scale, do_flip=True)
            self.max_stretch = max_stretch
            self.eraser_bounds = list(eraser)
            self.min_scale_pad = pad

        def eraser_transform(self, img1, img2, bounds=None):
            return super().eraser_transform(img1, img2, bounds=self.eraser_bounds)

        def spatial_transform(self, img1, img2, flow, mask1, mask2):
            import cv2
            ht, wd = img1.shape[:2]
            pad = self.min_scale_pad
            min_scale = np.maximum((self.crop_size[0] + pad) / float(ht),
                                   (self.crop_size[1] + pad) / float(wd))
            scale = 2 ** np.random.uniform(self.min_scale, self.max_scale)
            scale_x = scale
            scale_y = scale
            if np.random.rand() < self.stretch_prob:
                scale_x *= 2 ** np.random.uniform(-self.max_stretch, self.max_stretch)
                scale_y *= 2 ** np.random.uniform(-self.max_stretch, self.max_stretch)
            scale_x = np.clip(scale_x, min_scale, None)
            scale_y = np.clip(scale_y, min_scale, None)
            if np.random.rand() < self.spatial_aug_prob:
                rs = lambda a: cv2.resize(a, None, fx=scale_x, fy=scale_y, interpolation=cv2.INTER_LINEAR)
                img1, img2, flow, mask1, mask2 = rs(img1), rs(img2), rs(flow), rs(mask1), rs(mask2)
                flow = flow * [scale_x, scale_y]
            if self.do_flip:
                if np.random.rand() < self.h_flip_prob:
                    img1, img2, mask1, mask2 = img1[:, ::-1], img2[:, ::-1], mask1[:, ::-1], mask2[:, ::-1]
                    flow = flow[:, ::-1] * [-1.0, 1.0]
                if np.random.rand() < self.v_flip_prob:
                    img1, img2, mask1, mask2 = img1[::-1, :], img2[::-1, :], mask1[::-1, :], mask2[::-1, :]
                    flow = flow[::-1, :] * [1.0, -1.0]
            y0 = x0 = 0
            if img1.shape[0] > self.crop_size[0]:
                y0 = np.random.randint(0, img1.shape[0] - self.crop_size[0])
            if img1.shape[1] > self.crop_size[1]:
                x0 = np.random.randint(0, img1.shape[1] - self.crop_size[1])
            ch, cw = self.crop_size
            crop = lambda a: a[y0:y0 + ch, x0:x0 + cw]
            return crop(img1), crop(img2), crop(flow), crop(mask1), crop(mask2)

    return TinyFlowAugmentor


def official_cfg():
    """The cfg fields `FF_RAFT_FUSION` and its encoders read."""
    return Namespace(
        TRAIN=Namespace(MASK_MODAL=RECIPE["mask_modal"], MASK_CHANNEL=RECIPE["mask_channel"],
                        MASK_DILATE=31, KERNEL_SIZE=31, KERNEL_SIGMA=5),
        MODEL=Namespace(FUSION_TYPE=RECIPE["fusion_type"], LOAD_MODULE_TO_BRANCH=False),
    )


def torchvision_raft(build):
    """A torchvision RAFT (`build`: `raft_small` or `raft_large`, called with `weights=None`)
    behind `FF_RAFT_FUSION`'s call signature: frames 0..255 mapped to [-1, 1] (official RAFT's
    `2 * (image / 255) - 1`), its 128x128 minimum lifted as in scripts/bench_torch_raft.py."""
    import torch
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from bench_torch_raft import build_pyramid_any_size

    class TorchvisionRaft(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.net = build(weights=None)
            type(self.net.corr_block).build_pyramid = build_pyramid_any_size

        def forward(self, image1, image2, mask1=None, mask2=None, raft_iters=12, flow_init=None, test_mode=False):
            flows = self.net(2 * (image1 / 255.0) - 1.0, 2 * (image2 / 255.0) - 1.0, num_flow_updates=raft_iters)
            return (None, flows[-1]) if test_mode else flows

    return TorchvisionRaft()


def torchvision_raft_small():
    """torchvision's `raft_small(weights=None)` behind `FF_RAFT_FUSION`'s call signature (a
    check that this script's loop and data can train a RAFT-small: not the official code)."""
    from torchvision.models.optical_flow import raft_small
    return torchvision_raft(raft_small)


def build_model(FF_RAFT_FUSION, net):
    """`net` of NETWORKS, or `focusraft` (the official full-size FF-RAFT, `SMALL = false`: used
    by scripts/bench_torch_focusraft.py), from random weights."""
    if net == "tv-raft-small":
        return torchvision_raft_small()
    cfg = official_cfg()
    fusion = "parallel" if net.startswith("focusraft") else None
    # as train.py: FF_RAFT_FUSION(pretrain=MODEL.PRETRAIN, load_raft=MODEL.LOAD_MODULE, ...)
    return FF_RAFT_FUSION(pretrain=None, load_raft=None, use_fusion=fusion, fusion_channels=256,
                          raft_small=net != "focusraft", dropout=0.0, alternate_corr=False,
                          abandon_fnet=False, fuse_cnet=True, freeze_flownet=False, cfg=cfg)


def load_validation(datasets, data):
    val = datasets.FlyingChairs(os.path.join(data, "FlyingChairs_release"),
                                os.path.join(data, "mask", "FlyingChairs_release"),
                                split="validation", mask_type=RECIPE["mask_type"])
    return [val[i] for i in range(len(val))]


def evaluate(model, pairs, torch, zero=False):
    """The official `validate_chairs` on CPU, plus focusflow's valid-pixel variants."""
    if model is not None:
        model.eval()
    all_sum = all_n = valid_sum = valid_n = 0.0
    mepe_official, mepe_ours = [], []
    with torch.no_grad():
        for img1, img2, flow_gt, mask1, mask2, valid in pairs:
            if zero:
                flow_pr = torch.zeros_like(flow_gt)
            else:
                _, flow_pr = model(img1[None], img2[None], mask1[None], mask2[None],
                                   raft_iters=RECIPE["val_iters"], test_mode=True)
                flow_pr = flow_pr[0]
            aepe = torch.sum((flow_pr - flow_gt) ** 2, dim=0).sqrt().double()
            v = valid >= 0.5
            all_sum += aepe.sum().item()
            all_n += aepe.numel()
            valid_sum += aepe[v].sum().item()
            valid_n += v.sum().item()
            m = mask1[0] > 0.5
            if m.any():
                mepe_official.append(aepe[m].mean().item())
            mv = (mask1[0] > 0) & v
            if mv.any():
                mepe_ours.append(aepe[mv].mean().item())
    return {
        "overall_epe": all_sum / all_n,
        "orb_epe": float(np.mean(mepe_official)),
        "overall_epe_valid_pixels": valid_sum / valid_n,
        "orb_epe_valid_pixels": float(np.mean(mepe_ours)),
        "pairs": len(pairs),
        "pairs_with_keypoints": len(mepe_official),
    }


INIT_IO = {"save": None, "load": None}


def save_state_dict(model, path, torch):
    """The model's `state_dict()` (the official names: `flow_net.`-prefixed for FF_RAFT_FUSION,
    focusflow's `focusflow` layout) as safetensors (`.safetensors`) or `torch.save` (else)."""
    sd = {k: v.detach().clone().contiguous() for k, v in model.state_dict().items()}
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    if path.endswith(".safetensors"):
        from safetensors.torch import save_file
        # the official block registers its shortcut norm as `norm3` and `downsample.1`: one
        # tensor under two names, which safetensors refuses to share (hence the clones above)
        save_file(sd, path)
    else:
        torch.save(sd, path)


def load_state_dict_file(model, path, torch):
    """Loads a state_dict file (safetensors, e.g. a focusflow checkpoint, or a `.pth`) with
    `strict=True`; missing or unexpected names fail with one line."""
    if not os.path.isfile(path):
        fail(f"--init-from {path}: no such file")
    if path.endswith(".safetensors"):
        from safetensors.torch import load_file
        sd = load_file(path)
    else:
        sd = torch.load(path, map_location="cpu")
    own = model.state_dict()
    sd = {k: v.to(own[k].dtype) if k in own else v for k, v in sd.items()}
    missing = sorted(set(own) - set(sd))
    unexpected = sorted(set(sd) - set(own))
    if missing or unexpected:
        fail(f"--init-from {path}: {len(missing)} names missing (first {missing[:3]}), "
             f"{len(unexpected)} unexpected (first {unexpected[:3]})")
    model.load_state_dict(sd, strict=True)


def window_mean(values, end, width=20):
    """Mean of the `width` values ending at step `end` (1-based), or None if not trained."""
    if len(values) < end:
        return None
    w = values[end - width:end]
    return float(np.mean(w))


def train_one(mods, net, seed, steps, data, val_pairs, val_every, torch, log):
    datasets, FlowAugmentor, FF_RAFT_FUSION, build_losses, setup = mods
    # train.py's __main__: setup(cfg.GLOBAL.SEED, ...) before the data and the model
    setup(seed, False, False, torch.get_num_threads())
    train_set = datasets.FlyingChairs(os.path.join(data, "FlyingChairs_release"),
                                      os.path.join(data, "mask", "FlyingChairs_release"),
                                      aug_params={"crop_size": RECIPE["image_size"],
                                                  "min_scale": RECIPE["min_scale"],
                                                  "max_scale": RECIPE["max_scale"], "do_flip": True},
                                      split="training", mask_type=RECIPE["mask_type"])
    Aug = tiny_augmentor_class(FlowAugmentor)
    train_set.augmentor = Aug(RECIPE["image_size"], RECIPE["min_scale"], RECIPE["max_scale"],
                              RECIPE["max_stretch"], RECIPE["eraser_size"], RECIPE["min_scale_pad"])
    if not RECIPE["augment"]:
        # whole frames as they are (the frames are the crop size): a departure from the recipe
        train_set.augmentor = None
    loader = torch.utils.data.DataLoader(train_set, batch_size=RECIPE["batch_size"], shuffle=True,
                                         num_workers=0, drop_last=True)
    model = build_model(FF_RAFT_FUSION, net)
    # --save-init / --init-from (checks of the initialisation): the model is built, drawing its
    # random numbers, in either case, so the data order and augmentation stay the same
    if INIT_IO["save"]:
        save_state_dict(model, INIT_IO["save"].format(net=net, seed=seed), torch)
        log(f"  {net} seed {seed}: initial weights written to {INIT_IO['save'].format(net=net, seed=seed)}")
    if INIT_IO["load"]:
        load_state_dict_file(model, INIT_IO["load"], torch)
        log(f"  {net} seed {seed}: initial weights read from {INIT_IO['load']} (strict: every tensor)")
    params = sum(p.numel() for p in model.parameters() if p.requires_grad)
    optimizer = torch.optim.AdamW(filter(lambda p: p.requires_grad, model.parameters()),
                                  lr=RECIPE["lr"], weight_decay=RECIPE["weight_decay"],
                                  eps=RECIPE["epsilon"])
    scheduler = torch.optim.lr_scheduler.OneCycleLR(
        optimizer, RECIPE["lr"], steps + RECIPE["extra_steps"], pct_start=RECIPE["pct_start"],
        cycle_momentum=False, anneal_strategy=RECIPE["anneal_strategy"])
    loss_function = build_losses(RECIPE["loss_type"], gamma=RECIPE["gamma"], max_flow=RECIPE["max_flow"])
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
            flow_predictions = model(image1, image2, mask1, mask2, raft_iters=RECIPE["train_iters"])
            loss, metrics = loss_function(flow_predictions, flow, valid, mask1)
            loss.backward()
            gnorm = torch.nn.utils.clip_grad_norm_(model.parameters(), RECIPE["clip"])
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
                log(f"  {net} seed {seed} step {step}/{steps}: loss {np.mean(losses[-50:]):.3f} "
                    f"grad norm {np.mean(gnorms[-50:]):.2f} train EPE {np.mean(epes[-50:]):.3f} "
                    f"({train_seconds / step:.2f} s/step)")
            if val_every and step % val_every == 0 and step != steps:
                r = evaluate(model, val_pairs, torch)
                checkpoints.append({"step": step, **r})
                log(f"  {net} seed {seed} val at {step}: overall {r['overall_epe']:.3f} ORB {r['orb_epe']:.3f}")
            if step >= steps:
                break
    t0 = time.time()
    final = evaluate(model, val_pairs, torch)
    val_seconds = time.time() - t0
    checkpoints.append({"step": steps, **final})
    log(f"  {net} seed {seed} final: overall {final['overall_epe']:.3f} ORB {final['orb_epe']:.3f}")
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
        "per_step": {"loss": [round(x, 5) for x in losses], "grad_norm": [round(x, 4) for x in gnorms],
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
                    help="tv-raft-small: torchvision's raft_small in the same loop (a check of the loop)")
    ap.add_argument("--val-every", type=int, default=200, help="also validate every N steps (0: only at the end)")
    ap.add_argument("--lr", type=float, default=RECIPE["lr"],
                    help="peak learning rate (a departure from the recipe's 1e-3, for checks)")
    ap.add_argument("--no-augment", action="store_true",
                    help="train on the frames without augmentation (a departure, for checks)")
    ap.add_argument("--threads", type=int, default=1,
                    help="torch CPU threads (1: on a shared 2-core machine 2 threads spin-wait: 8-16 s per FocusRAFT step against 1.6)")
    ap.add_argument("--save-init", default=None,
                    help="write each run's initial state_dict to this file ({net} and {seed} are "
                         "replaced; .safetensors or torch.save) before training")
    ap.add_argument("--init-from", default=None,
                    help="start from this state_dict (safetensors, e.g. a focusflow checkpoint, or "
                         ".pth; strict) instead of the official random init (a departure, for checks)")
    ap.add_argument("--out", default=None, help="JSON to write (rewritten after every run)")
    args = ap.parse_args()
    for p in ("FlyingChairs_release/FlyingChairs_train_val.txt", "mask/FlyingChairs_release/orb"):
        if not os.path.exists(os.path.join(args.data, p)):
            fail(f"{args.data}: no {p}; write the data with `focusflow study` (or `focusflow synth` + `focusflow keypoints`)")
    if args.steps < 40:
        # OneCycleLR's warm-up ends at step pct_start * steps - 1: 0 at 20 steps (it divides by
        # zero), negative below; 40 steps gives a warm-up of one step
        fail("--steps must be at least 40")
    if not args.lr > 0:
        fail("--lr must be positive")
    RECIPE["lr"] = args.lr
    RECIPE["augment"] = not args.no_augment
    INIT_IO["save"] = args.save_init
    INIT_IO["load"] = args.init_from
    if args.init_from:
        if not os.path.isfile(args.init_from):
            fail(f"--init-from {args.init_from}: no such file")
        RECIPE["init_from"] = os.path.abspath(args.init_from)

    import torch
    torch.set_num_threads(args.threads)
    mods = import_official(os.path.abspath(args.official))

    def log(msg):
        print(f"[{datetime.datetime.utcnow():%H:%M:%S}] {msg}", flush=True)

    val_pairs = load_validation(mods[0], args.data)
    zero = evaluate(None, val_pairs, torch, zero=True)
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
        "recipe": {**RECIPE, "steps": args.steps},
        "command": " ".join(sys.argv),
        "zero_flow": zero,
        "runs": [],
    }
    # seed-major, so that a run cut short still has both networks of its first seeds
    for seed in args.seeds:
        for net in args.networks:
            log(f"{net} seed {seed}: {args.steps} steps")
            result["runs"].append(train_one(mods, net, seed, args.steps, args.data, val_pairs,
                                            args.val_every, torch, log))
            if args.out:
                os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
                with open(args.out, "w") as f:
                    json.dump(result, f, indent=1)
    print("| network | seed | Overall EPE | ORB EPE | loss ~200 | grad norm ~200 | loss ~600 | grad norm ~600 | s/step |")
    print("|---|---|---|---|---|---|---|---|---|")
    fmt = lambda v: "-" if v is None else f"{v:.3f}"
    for r in result["runs"]:
        print(f"| {r['network']} | {r['seed']} | {r['val']['overall_epe']:.3f} | {r['val']['orb_epe']:.3f} | "
              f"{fmt(r['train_loss_around_200'])} | {fmt(r['grad_norm_around_200'])} | "
              f"{fmt(r['train_loss_around_600'])} | {fmt(r['grad_norm_around_600'])} | {r['seconds_per_step']:.2f} |")
    print(f"| zero flow | - | {zero['overall_epe']:.3f} | {zero['orb_epe']:.3f} | | | | | |")


if __name__ == "__main__":
    main()
