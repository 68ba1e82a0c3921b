#!/usr/bin/env python3
"""Coefficients of src/autograd/vmath.rs's f32 `erf`.

- ERF_TAYLOR: erf(x) / x = 2/sqrt(pi) sum_k (-1)^k x^(2k) / (k! (2k+1)), k = 0..=10, used
  for |x| < 1 (truncation below 2e-9 relative).
- ERFC_SCALED: h(a) = exp(a^2) erfc(a) on [1, 4] as a degree-11 polynomial in a - 2.5, a
  least-squares fit at 20000 Chebyshev nodes; erf(a) = 1 - exp(-a^2) h(a) there.

Prints both tables, the fit's relative error on a dense grid, and the worst error in f32 ulp
of the whole `erf` simulated in float32 (numpy) against math.erf.
"""
import math

import numpy as np
from numpy.polynomial import chebyshev as cheb

LO, HI, DEG, NODES = 1.0, 4.0, 11, 20000
MID, HALF = (LO + HI) / 2, (HI - LO) / 2


def h(a):
    return math.exp(a * a) * math.erfc(a)


def main():
    taylor = [2 / math.sqrt(math.pi) * (-1) ** k / (math.factorial(k) * (2 * k + 1))
              for k in range(11)]
    nodes = np.cos(np.pi * (np.arange(NODES) + 0.5) / NODES) * HALF + MID
    fit = cheb.chebfit((nodes - MID) / HALF, [h(a) for a in nodes], DEG)
    mono = [c / HALF ** k for k, c in enumerate(cheb.cheb2poly(fit))]
    grid = np.linspace(LO, HI, 30001)
    rel = max(abs(np.polyval(mono[::-1], a - MID) - h(a)) / h(a) for a in grid)

    f32 = np.float32

    def horner(v, c):
        acc = f32(c[-1])
        for ci in c[-2::-1]:
            acc = f32(f32(ci) + f32(v * acc))
        return acc

    def erf32(x):
        a = f32(min(abs(f32(x)), 4.0))
        s = f32(a * a)
        if a < 1:
            r = f32(a * horner(s, taylor))
        else:
            r = f32(f32(1) - f32(f32(math.exp(-float(s))) * horner(f32(a - f32(MID)), mono)))
        return math.copysign(float(r), x)

    worst = 0.0
    for x in np.concatenate([np.linspace(0, 5, 200001), np.linspace(0.99, 1.01, 2001)]):
        x = float(f32(x))
        exact = math.erf(x)
        ulp = float(np.spacing(f32(abs(exact))))
        worst = max(worst, abs(erf32(x) - exact) / max(ulp, 1.4e-45))
    print("ERF_TAYLOR:", ", ".join(f"{c:.9e}" for c in taylor))
    print("ERFC_SCALED:", ", ".join(f"{c:.9e}" for c in mono))
    print(f"fit relative error {rel:.2e}, f32 erf worst {worst:.2f} ulp")


if __name__ == "__main__":
    main()
