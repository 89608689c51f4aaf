"""Plant-model codes and parameter packing for the compiled kernels (:mod:`app.sim.fast.kernels`).

Each built-in model gets an integer code, and :func:`pack_model` turns its
``Params`` into the flat float64 array the kernel reads, derived exactly as
the class's ``_setup`` does (same constants, same operation order), so the
compiled terms of eq. 10.12 equal the NumPy ones bit for bit.
"""

from __future__ import annotations

import numpy as np

from app.arms.base import Model
from app.dynamics.block import MassSpringBlock
from app.dynamics.exercise_systems import (Exercise10_1, Exercise10_2, Exercise10_5, Exercise10_10,
                                           Exercise10_17, Exercise10_18)
from app.arms.one_link import OneLinkArm
from app.arms.three_link import ThreeLinkArm
from app.arms.two_link import TwoLinkArm
from app.dynamics.puma560 import Puma560
from app.dynamics.serial_chain import SerialChain
from app.dynamics.two_mass import TwoMassSystem

__all__ = ["MODEL_CODES", "model_code", "pack_model"]

#: Model class -> integer code used by the compiled dispatch. Exact classes only:
#: a subclass may override a term, so it takes the plain path.
MODEL_CODES: dict[type[Model], int] = {
    OneLinkArm: 0, TwoLinkArm: 1, ThreeLinkArm: 2, MassSpringBlock: 3, TwoMassSystem: 4,
    Exercise10_1: 5, Exercise10_2: 6, Exercise10_5: 7, Exercise10_10: 8, Exercise10_17: 9, Exercise10_18: 10,
    SerialChain: 11, Puma560: 11,
}


def model_code(model: Model) -> int | None:
    """The kernel code of ``model``, or None if it has no compiled kernel."""
    return MODEL_CODES.get(type(model))


def pack_model(model: Model) -> tuple[np.ndarray, np.ndarray]:
    """(parameter array, Coulomb levels) of a supported model, derived as in its ``_setup``."""
    p = model.params
    code = MODEL_CODES[type(model)]
    if code == 0:
        vals = [model._m, p.l, p.g, p.v]
    elif code == 1:
        vals = [model._h, model._a22, model._a11, model._m2, p.l1, p.l2, p.g, p.m1, *p.viscous]
    elif code == 2:
        vals = [model._s, model._I, model._mu, p.l1, p.l2, p.m1, p.g, *p.viscous]
    elif code == 3:
        vals = [p.m, p.b, p.k, p.q_cubic]
    elif code == 4:
        vals = [p.m1, p.m2, *model._K.ravel(), *model._B.ravel()]
    elif code == 5:
        vals = [p.m_sqrt, p.m0, p.v_sq, p.g_sin]
    elif code == 6:
        vals = [p.m, p.v_cross, p.v_cube, p.g0]
    elif code == 7:
        vals = [p.m1 * p.l1**2, p.m2 * p.l2**2, p.m1 * p.l1 * p.l2, p.v2]
    elif code == 8:
        vals = [p.m, p.v_cross, p.g0]
    elif code == 9:
        vals = [p.a, p.b, p.c]
    elif code == 11:
        return _pack_chain(model), np.asarray(model.coulomb_level(), dtype=np.float64).copy()
    else:
        vals = [p.m, p.b, p.c]
    return np.array(vals, dtype=np.float64), np.asarray(model.coulomb_level(), dtype=np.float64).copy()


def _pack_chain(chain: SerialChain) -> np.ndarray:
    """A serial chain's links as :data:`~app.sim.fast.kernels.CHAIN_LINK` floats each, from the values its
    ``_setup`` derived (cos and sin of alpha, the payload folded into the last link), then the scratch the
    kernel writes: each packed array belongs to one plant or one estimate of one run."""
    from app.sim.fast.kernels import CHAIN_HEAD, CHAIN_LINK, chain_scratch

    n = chain.n
    out = np.zeros(CHAIN_HEAD + CHAIN_LINK * n + chain_scratch(n))
    out[0] = n
    out[1:4] = chain._gravity
    for k in range(n):
        b = CHAIN_HEAD + CHAIN_LINK * k
        out[b:b + 6] = [1.0 if chain._revolute[k] else 0.0, chain._a[k], chain._ca[k], chain._sa[k],
                        chain._d0[k], chain._theta0[k]]
        out[b + 6] = chain._mass[k]
        out[b + 7:b + 10] = chain._com[k]
        out[b + 10:b + 19] = np.asarray(chain._inertia[k], dtype=float).ravel()
        out[b + 19] = chain._viscous[k]
    return out


