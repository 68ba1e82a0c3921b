"""Inputs of the example pictures in docs/img/ (written to a scratch folder DIR):

  DIR/wheel.flo          the Middlebury colour wheel as a flow field, (u, v) = (x - c, y - c)
                         inside a disc, unknown flow (1e10) outside it;
  DIR/img1.ppm, img2.ppm a procedural texture and its image under a small rotation + shift;
  DIR/gt.flo, pred.flo   the exact flow of that motion, and a noisy "prediction" of it;
  DIR/mask.png           a key-point mask of frame 1 (255 at 40 random points).

Run: python3 scripts/make_viz_example.py /tmp/vizex
     focusflow viz /tmp/vizex/wheel.flo --out docs/img/flow_wheel.png
     focusflow viz /tmp/vizex/pred.flo --frames /tmp/vizex/img1.ppm /tmp/vizex/img2.ppm \
         --mask /tmp/vizex/mask.png --gt /tmp/vizex/gt.flo --out docs/img/matches.png
"""
import os
import sys

import numpy as np
from PIL import Image


def write_flo(path, flow):
    h, w, _ = flow.shape
    with open(path, "wb") as f:
        np.array([202021.25], "<f4").tofile(f)
        np.array([w, h], "<i4").tofile(f)
        flow.astype("<f4").tofile(f)


def write_ppm(path, rgb):
    h, w, _ = rgb.shape
    with open(path, "wb") as f:
        f.write(b"P6\n%d %d\n255\n" % (w, h))
        f.write(np.ascontiguousarray(rgb, np.uint8).tobytes())


def texture(x, y):
    """A muted gray texture (checker + waves), so green and blue marks stand out."""
    t = 70 * np.sin(x / 5.0) * np.cos(y / 7.0) + 50 * ((x // 16 + y // 16) % 2)
    t = 110 + t + 30 * np.cos(np.hypot(x - 60, y - 50) / 6.0)
    return np.repeat(np.clip(t, 0, 255)[..., None], 3, axis=2).astype(np.uint8)


def main(out):
    os.makedirs(out, exist_ok=True)
    n = 161
    c = (n - 1) / 2
    y, x = np.mgrid[0:n, 0:n].astype(np.float32)
    u, v = x - c, y - c
    outside = np.hypot(u, v) > c
    u[outside] = 1e10
    v[outside] = 1e10
    write_flo(os.path.join(out, "wheel.flo"), np.stack([u, v], axis=2))

    h, w = 120, 160
    y, x = np.mgrid[0:h, 0:w].astype(np.float64)
    theta, tx, ty, cx, cy = np.deg2rad(6.0), 9.0, 4.0, w / 2, h / 2
    cos, sin = np.cos(theta), np.sin(theta)
    # Frame-1 point p moves to A p: rotation by theta about the centre, then (tx, ty).
    x2 = cos * (x - cx) - sin * (y - cy) + cx + tx
    y2 = sin * (x - cx) + cos * (y - cy) + cy + ty
    gt = np.stack([x2 - x, y2 - y], axis=2)
    # Frame 2 at q shows frame 1 at A^-1 q.
    xs, ys = x - cx - tx, y - cy - ty
    write_ppm(os.path.join(out, "img1.ppm"), texture(x, y))
    write_ppm(os.path.join(out, "img2.ppm"), texture(cos * xs + sin * ys + cx, -sin * xs + cos * ys + cy))
    rng = np.random.default_rng(7)
    write_flo(os.path.join(out, "gt.flo"), gt)
    write_flo(os.path.join(out, "pred.flo"), gt + rng.normal(0, 1.5, gt.shape))
    mask = np.zeros((h, w), np.uint8)
    mask[rng.integers(5, h - 5, 40), rng.integers(5, w - 5, 40)] = 255
    Image.fromarray(mask).save(os.path.join(out, "mask.png"))


if __name__ == "__main__":
    main(sys.argv[1])
