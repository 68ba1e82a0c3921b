"""Prints torchvision's PIL colour adjustments on a small image; the numbers are pasted into
src/data/augment/color.rs (test `single_adjustments_match_torchvision`)."""
import numpy as np
import torchvision.transforms.functional as F
from PIL import Image

a = np.array([[[(37 * y + 11 * x + 70 * c) % 256 for c in range(3)] for x in range(5)] for y in range(4)], dtype=np.uint8)
im = Image.fromarray(a)
for name, f in [
    ("brightness 1.3", lambda i: F.adjust_brightness(i, 1.3)),
    ("contrast 0.7", lambda i: F.adjust_contrast(i, 0.7)),
    ("saturation 1.4", lambda i: F.adjust_saturation(i, 1.4)),
    ("hue 0.1", lambda i: F.adjust_hue(i, 0.1)),
    ("hue -0.13", lambda i: F.adjust_hue(i, -0.13)),
]:
    print(name, np.array(f(im)).flatten().tolist())
