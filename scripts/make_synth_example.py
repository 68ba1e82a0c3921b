"""Builds docs/img/synth_chairs.png: three synthetic FlyingChairs pairs (frame 1 | frame 2 |
ground-truth flow in the Middlebury colours), written and coloured by the focusflow binary.

    cargo build --release && python3 scripts/make_synth_example.py
"""
import subprocess
import tempfile
from pathlib import Path

from PIL import Image

BIN = "target/release/focusflow"
with tempfile.TemporaryDirectory() as tmp:
    subprocess.run([BIN, "synth", "chairs", "--out", tmp, "--pairs", "3", "--height", "96",
                    "--width", "128", "--seed", "7"], check=True)
    data = Path(tmp) / "FlyingChairs_release" / "data"
    rows = []
    for i in range(1, 4):
        flow_png = Path(tmp) / f"{i:05d}_flow.png"
        subprocess.run([BIN, "viz", str(data / f"{i:05d}_flow.flo"), "--out", str(flow_png)], check=True)
        rows.append([Image.open(data / f"{i:05d}_img1.ppm"), Image.open(data / f"{i:05d}_img2.ppm"),
                     Image.open(flow_png).convert("RGB")])
    w, h = rows[0][0].size
    gap = 4
    out = Image.new("RGB", (3 * w + 2 * gap, 3 * h + 2 * gap), "white")
    for r, row in enumerate(rows):
        for c, im in enumerate(row):
            out.paste(im, (c * (w + gap), r * (h + gap)))
    out = out.resize((out.width * 2, out.height * 2), Image.NEAREST)
    Path("docs/img").mkdir(parents=True, exist_ok=True)
    out.save("docs/img/synth_chairs.png")
