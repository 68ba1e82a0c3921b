"""What scripts/official_scratch.py, scripts/torchvision_pretrain.py and
scripts/bench_torch_focusraft.py share about the official FocusFlow code (imported from a
FocusFlow_official checkout, never copied into this repo): importing it (with its
`bilinear_sampler` patched to torch 2.0's result, `import_official`), FocusFlow's
`FlowAugmentor` re-parameterised for the tiny crops (`tiny_augmentor_class`), building the
official networks and torchvision's RAFTs behind one call signature (`build_model`,
`torchvision_raft`), the validation split and the validation (`load_validation`, `evaluate`),
state_dict files and moving means. Nothing here reads a recipe: every value is a parameter.

Validation (`evaluate`, the official `validate_chairs` re-written for CPU): the pairs of
`FlyingChairs_train_val.txt` marked 2, one at a time, `test_mode=True` (the last upsampled
prediction). Overall EPE: per pixel over the split, every pixel (the official `validate_chairs`;
focusflow counts valid pixels, `|u|, |v| < 1000`: the result has both). ORB EPE: the mean over
pairs with at least one key point of each pair's mean EPE at `mask1 > 0` (official `mepe_list`,
`mask1 > 0.5` on the 0/255 PNG; focusflow's `keypoint_epe`, `valid && mask > 0`).
"""
import os
import subprocess
import sys
from argparse import Namespace

import numpy as np

# the networks `build_model` builds for training (besides `focusraft`, for benchmarks)
NETWORKS = ("focusraft-small", "raft-small", "tv-raft-small")


def fail(msg):
    print(f"{os.path.basename(sys.argv[0])}: {msg}", file=sys.stderr)
    sys.exit(2)


def import_official(root):
    """Puts the official `core/` (datasets, augmentor) and `core/models/ff-raft/` (the model,
    losses, common) on the path and imports them."""
    core = os.path.join(root, "core")
    ffraft = os.path.join(core, "models", "ff-raft")
    for p in (os.path.join(ffraft, "FF_RAFT_Core", "ff_raft.py"),
              os.path.join(core, "datasets.py")):
        if not os.path.isfile(p):
            fail(f"{root}: no {os.path.relpath(p, root)}; "
                 "--official must be a FocusFlow_official checkout")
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
    """`given` (--official-commit) if set, else the checkout's HEAD (None if not a git one)."""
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
                def rs(a):
                    return cv2.resize(a, None, fx=scale_x, fy=scale_y,
                                      interpolation=cv2.INTER_LINEAR)
                img1, img2, flow = rs(img1), rs(img2), rs(flow)
                mask1, mask2 = rs(mask1), rs(mask2)
                flow = flow * [scale_x, scale_y]
            if self.do_flip:
                if np.random.rand() < self.h_flip_prob:
                    img1, img2 = img1[:, ::-1], img2[:, ::-1]
                    mask1, mask2 = mask1[:, ::-1], mask2[:, ::-1]
                    flow = flow[:, ::-1] * [-1.0, 1.0]
                if np.random.rand() < self.v_flip_prob:
                    img1, img2 = img1[::-1, :], img2[::-1, :]
                    mask1, mask2 = mask1[::-1, :], mask2[::-1, :]
                    flow = flow[::-1, :] * [1.0, -1.0]
            y0 = x0 = 0
            if img1.shape[0] > self.crop_size[0]:
                y0 = np.random.randint(0, img1.shape[0] - self.crop_size[0])
            if img1.shape[1] > self.crop_size[1]:
                x0 = np.random.randint(0, img1.shape[1] - self.crop_size[1])
            ch, cw = self.crop_size

            def crop(a):
                return a[y0:y0 + ch, x0:x0 + cw]
            return crop(img1), crop(img2), crop(flow), crop(mask1), crop(mask2)

    return TinyFlowAugmentor


def official_cfg(mask_modal="point", mask_channel=3, fusion_type="1x1conv"):
    """The cfg fields `FF_RAFT_FUSION` and its encoders read (defaults: focusflow's
    `MASK_MODAL`, `MASK_CHANNEL` and `FUSION_TYPE`, those of the tiny recipe)."""
    return Namespace(
        TRAIN=Namespace(MASK_MODAL=mask_modal, MASK_CHANNEL=mask_channel,
                        MASK_DILATE=31, KERNEL_SIZE=31, KERNEL_SIGMA=5),
        MODEL=Namespace(FUSION_TYPE=fusion_type, LOAD_MODULE_TO_BRANCH=False),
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

        def forward(self, image1, image2, mask1=None, mask2=None, raft_iters=12,
                    flow_init=None, test_mode=False):
            flows = self.net(2 * (image1 / 255.0) - 1.0, 2 * (image2 / 255.0) - 1.0,
                             num_flow_updates=raft_iters)
            return (None, flows[-1]) if test_mode else flows

    return TorchvisionRaft()


def torchvision_raft_small():
    """torchvision's `raft_small(weights=None)` behind `FF_RAFT_FUSION`'s call signature (a
    check that official_scratch.py's loop and data can train a RAFT-small: not the official
    code)."""
    from torchvision.models.optical_flow import raft_small
    return torchvision_raft(raft_small)


def build_model(FF_RAFT_FUSION, net, cfg=None):
    """`net` of NETWORKS, or `focusraft` (the official full-size FF-RAFT, `SMALL = false`: used
    by scripts/bench_torch_focusraft.py), from random weights. `cfg`: `official_cfg(...)`
    (None: its defaults)."""
    if net == "tv-raft-small":
        return torchvision_raft_small()
    if cfg is None:
        cfg = official_cfg()
    fusion = "parallel" if net.startswith("focusraft") else None
    # as train.py: FF_RAFT_FUSION(pretrain=MODEL.PRETRAIN, load_raft=MODEL.LOAD_MODULE, ...)
    return FF_RAFT_FUSION(pretrain=None, load_raft=None, use_fusion=fusion, fusion_channels=256,
                          raft_small=net != "focusraft", dropout=0.0, alternate_corr=False,
                          abandon_fnet=False, fuse_cnet=True, freeze_flownet=False, cfg=cfg)


def load_validation(datasets, data, mask_type):
    """The official FlyingChairs validation split (pairs marked 2) under `data`, as a list."""
    val = datasets.FlyingChairs(os.path.join(data, "FlyingChairs_release"),
                                os.path.join(data, "mask", "FlyingChairs_release"),
                                split="validation", mask_type=mask_type)
    return [val[i] for i in range(len(val))]


def evaluate(model, pairs, torch, iters, zero=False):
    """The official `validate_chairs` on CPU (`iters` refinements), plus focusflow's
    valid-pixel variants; `zero`: zero flow's instead of the model's (`model` unused)."""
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
                                   raft_iters=iters, test_mode=True)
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
