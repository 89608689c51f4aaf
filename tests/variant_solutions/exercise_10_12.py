# on top of the reference solution: only the gains depend on this exercise's variant numbers
"""The law's gains for the variant whose numbers fill the placeholders (tests/test_variants.py)."""

import numpy as np

KP = np.array([{{kp1}}, {{kp2}}])
KV = {{kv}}
