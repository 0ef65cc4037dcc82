#!/usr/bin/env python3
"""Fits the pieces of erf used by the field's f32 erf level weight (`erf_f32` in crates/field/src/backend/cpu/mip.rs).

On each interval [a, b) of z: g(z) = ln(z e^{z^2} erfc(z)) (smooth, between -0.7 and -0.6) is fitted by a
Chebyshev series in x = (2 z - a - b) / (b - a); erf(z) = 1 - exp(g - z^2) / z.
The series is converted to monomials in x (for Estrin's scheme). Prints the Rust constants and the largest absolute
error in erf over a dense sweep (needs numpy and scipy).
"""
import numpy as np
from numpy.polynomial import chebyshev as C
from numpy.polynomial import polynomial as P
from scipy.special import erfc, erfcx

NODES = np.cos(np.pi * (np.arange(4000) + 0.5) / 4000)


def show(name, mono, err):
    print(f"// {name}: degree {len(mono) - 1}, max |error| in erf {err:.2e}")
    print("[" + ", ".join(f"{v:.17e}" for v in mono) + "]")


for a, b, deg in [(1.25, 2.25, 10), (2.25, 4.0, 8)]:
    z = a + (b - a) * (NODES + 1) / 2
    mono = C.cheb2poly(C.chebfit(NODES, np.log(z * erfcx(z)), deg))
    zz = np.linspace(a, b, 1_000_001)
    g = P.polyval((2 * zz - a - b) / (b - a), mono)
    show(f"tail [{a}, {b})", mono, np.max(np.abs(np.exp(g - zz * zz) / zz - erfc(zz))))
