"""Compare `focusflow keypoints` with OpenCV 4.7 on a folder of images (run by hand, not by CI).

    pip install opencv-python-headless==4.7.0.72 "numpy<2"
    cargo build --release
    python3 scripts/compare_opencv.py IMAGE_DIR [--detectors orb,gftt,sift] [--gray imread|cvtcolor]
                                      [--bin target/release/focusflow]

For every detector and image prints both point counts and the precision / recall of our points
against OpenCV's within r = 0, 1, 2 px, with one-to-one matching (pairs taken greedily in order
of increasing distance; a point is matched at most once). Then the totals over all images.
OpenCV is called as FocusFlow's scripts/maskGenerate.py calls it, on cv.imread(path, 0)
(or cvtColor(imread(path)) with --gray cvtcolor).
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile

import cv2 as cv
import numpy as np

EXTS = (".png", ".ppm", ".pgm", ".pnm", ".jpg", ".jpeg")
RADII = (0, 1, 2)


def opencv_points(det, gray):
    if det == "orb":
        kps, _ = cv.ORB_create().detectAndCompute(gray, None)
        return np.array([k.pt for k in kps], np.float64).reshape(-1, 2)
    if det == "sift":
        kps, _ = cv.SIFT_create().detectAndCompute(gray, None)
        return np.array([k.pt for k in kps], np.float64).reshape(-1, 2)
    c = cv.goodFeaturesToTrack(gray, 500, 0.01, 10)
    return np.zeros((0, 2)) if c is None else c.reshape(-1, 2).astype(np.float64)


def matches(ours, ref, r):
    """Number of one-to-one pairs with distance <= r (greedy by increasing distance)."""
    if len(ours) == 0 or len(ref) == 0:
        return 0
    diff = ours[:, None, :].astype(np.float64) - ref[None, :, :].astype(np.float64)
    d = np.sqrt((diff ** 2).sum(-1))
    i, j = np.nonzero(d <= r)
    order = np.argsort(d[i, j], kind="stable")
    used_o, used_r, n = set(), set(), 0
    for k in order:
        a, b = i[k], j[k]
        if a not in used_o and b not in used_r:
            used_o.add(a)
            used_r.add(b)
            n += 1
    return n


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("images")
    ap.add_argument("--detectors", default="orb,gftt")
    ap.add_argument("--gray", default="imread", choices=["imread", "cvtcolor"])
    ap.add_argument("--bin", default=os.path.join("target", "release", "focusflow"))
    args = ap.parse_args()
    files = sorted(f for f in os.listdir(args.images) if f.lower().endswith(EXTS))
    if not files:
        sys.exit(f"no images in {args.images}")
    print(f"opencv {cv.__version__}, {len(files)} images, gray={args.gray}")
    for det in args.detectors.split(","):
        with tempfile.TemporaryDirectory() as out:
            subprocess.run([args.bin, "keypoints", "--detector", det, "--input", args.images,
                            "--out", out, "--json", "--gray", args.gray], check=True)
            tot = {"ours": 0, "ref": 0, **{r: 0 for r in RADII}}
            print(f"\n{det}: image  ours  opencv  " + "  ".join(f"P@{r}   R@{r} " for r in RADII))
            for f in files:
                path = os.path.join(args.images, f)
                gray = cv.imread(path, 0) if args.gray == "imread" else \
                    cv.cvtColor(cv.imread(path), cv.COLOR_BGR2GRAY)
                ref = opencv_points(det, gray)
                stem = os.path.splitext(f)[0]
                with open(os.path.join(out, stem + ".json")) as fh:
                    # Both sides are float32 (JSON holds their shortest decimal forms).
                    ours = np.array(json.load(fh), np.float32).reshape(-1, 4)[:, :2]
                ref = ref.astype(np.float32)
                cols = []
                for r in RADII:
                    m = matches(ours, ref, r)
                    tot[r] += m
                    cols.append(f"{m / max(len(ours), 1):.3f} {m / max(len(ref), 1):.3f}")
                tot["ours"] += len(ours)
                tot["ref"] += len(ref)
                print(f"  {stem:28s} {len(ours):5d} {len(ref):6d}  " + "  ".join(cols))
            cols = [f"{tot[r] / max(tot['ours'], 1):.3f} {tot[r] / max(tot['ref'], 1):.3f}"
                    for r in RADII]
            print(f"  {'TOTAL':28s} {tot['ours']:5d} {tot['ref']:6d}  " + "  ".join(cols))


if __name__ == "__main__":
    main()
