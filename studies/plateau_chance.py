#!/usr/bin/env python3
"""How often do unclipped readings put K or more returns on their highest digit? The
diagnosis searches a ceiling only where at least 5 do (lib/fitmat/diagnose/effects/saturation.cpp).
Readings are normal in digits with synth's speckle, 5 % of power, ln(1.05) / ln(1.00422) =
11.6 digits, rounded to whole digits; 1000 seeded draws per sample size.
  .venv/bin/python3 studies/plateau_chance.py"""
import math

import numpy as np

spread = math.log(1.05) / math.log(1.00422)
rng = np.random.default_rng(1)
for n in (1000, 20000, 200000):
    top = []
    for _ in range(1000):
        x = np.round(rng.normal(1900, spread, n))
        top.append(int((x == x.max()).sum()))
    top = np.array(top)
    print(f"{n:7d} readings: " + ", ".join(f">= {k} on the top digit {100 * (top >= k).mean():.1f} %" for k in (2, 3, 4, 5)))
