"""Serial chains of 2 to 12 joints: forward dynamics per call, compiled chain against Pinocchio (a benchmark).

Run:  python -m bench.chain_scaling [--calls 20000]      (needs the bench extra: pip install -e '.[bench]')

For each joint count a 3-D chain (twisted axes, offsets, full inertia tensors; the same for both libraries)
is built as a :class:`app.dynamics.serial_chain.SerialChain` and as a Pinocchio model (each joint's
placement the modified DH transform of eq. 3.6 at q = 0, a revolute joint about its Z). At random states
the accelerations of the three implementations must agree to 1e-10 (relative to their size), then each
is timed per call from Python:

* ``compiled``: the fast engine's kernels, M, V, G by Newton-Euler (``app.sim.fast.kernels.terms``, code
  11) and the LDL^T solve of M qdd = tau - V - G the loop uses;
* ``pinocchio``: ``pinocchio.aba`` (the articulated-body algorithm, O(n));
* ``plain``: :meth:`SerialChain.forward_dynamics` (NumPy, the reference).

The issue's goal (21): compiled within 3x of Pinocchio's ABA for 2-12 joints.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


def chain_links(n: int, rng: np.random.Generator) -> list[dict]:
    links = []
    for k in range(n):
        rot, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        inertia = rot @ np.diag(rng.uniform(0.01, 0.02, 3)) @ rot.T
        links.append({"alpha": float(rng.uniform(-1.5, 1.5)) if k else 0.0, "a": float(rng.uniform(0.1, 0.3)) if k else 0.0,
                      "d": float(rng.uniform(-0.1, 0.1)), "theta": float(rng.uniform(-0.5, 0.5)),
                      "mass": float(rng.uniform(0.5, 2.0)), "com": tuple(rng.uniform(-0.1, 0.1, 3).tolist()),
                      "inertia": tuple(tuple(r) for r in inertia.tolist())})
    return links


def pinocchio_chain(links: list[dict], gravity: np.ndarray):
    """The same chain in Pinocchio: joint i placed by ^{i-1}_i T at q = 0 (eq. 3.6), rotating about its Z."""
    import pinocchio as pin

    model = pin.Model()
    model.gravity.linear = gravity
    parent = 0
    for i, link in enumerate(links):
        ca, sa, ct, st = np.cos(link["alpha"]), np.sin(link["alpha"]), np.cos(link["theta"]), np.sin(link["theta"])
        rot = np.array([[ct, -st, 0.0], [st * ca, ct * ca, -sa], [st * sa, ct * sa, ca]])
        origin = np.array([link["a"], -sa * link["d"], ca * link["d"]])
        jid = model.addJoint(parent, pin.JointModelRZ(), pin.SE3(rot, origin), f"j{i + 1}")
        model.appendBodyToJoint(jid, pin.Inertia(link["mass"], np.array(link["com"]), np.array(link["inertia"])),
                                pin.SE3.Identity())
        parent = jid
    return model


def measure(calls: int) -> list[dict]:
    import pinocchio as pin
    from numba import njit

    from app.dynamics.serial_chain import SerialChain
    from app.sim.fast.kernels import solve_mass, terms
    from app.sim.fast.models import pack_model

    @njit(cache=False)
    def compiled_fd(p, q, qd, tau, M, V, G, S, rhs, out, W):
        terms(11, p, q, qd, M, V, G, S)
        for i in range(q.shape[0]):
            rhs[i] = tau[i] - V[i] - G[i] - S[i]
        solve_mass(M, rhs, out, W)

    rows = []
    rng = np.random.default_rng(21)
    for n in (2, 3, 6, 9, 12):
        links = chain_links(n, rng)
        gravity = np.array([0.0, -9.81, 0.0])
        chain = SerialChain({"links": links, "gravity": tuple(gravity)})
        model = pinocchio_chain(links, gravity)
        data = model.createData()
        p, _ = pack_model(chain)
        M, V, G, S = np.empty((n, n)), np.empty(n), np.empty(n), np.empty(n)
        rhs, out, W = np.empty(n), np.empty(n), np.empty((n, n + 1))
        worst = 0.0
        for _ in range(20):
            q, qd, tau = rng.uniform(-2, 2, n), rng.uniform(-2, 2, n), rng.uniform(-5, 5, n)
            compiled_fd(p, q, qd, tau, M, V, G, S, rhs, out, W)
            ref = pin.aba(model, data, q, qd, tau)
            plain = chain.forward_dynamics(q, qd, tau)
            scale = max(1.0, float(np.max(np.abs(ref))))
            worst = max(worst, float(np.max(np.abs(out - ref))) / scale, float(np.max(np.abs(plain - ref))) / scale)
        assert worst < 1e-10, (n, worst)

        def per_call(fn, k: int) -> float:
            t0 = time.perf_counter()
            for _ in range(k):
                fn()
            return (time.perf_counter() - t0) / k

        t_c = per_call(lambda: compiled_fd(p, q, qd, tau, M, V, G, S, rhs, out, W), calls)
        t_p = per_call(lambda: pin.aba(model, data, q, qd, tau), calls)
        t_n = per_call(lambda: chain.forward_dynamics(q, qd, tau), max(50, calls // 200))
        rows.append({"n": n, "compiled_us": t_c * 1e6, "pinocchio_us": t_p * 1e6, "plain_us": t_n * 1e6,
                     "agree": worst})
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=20000, help="timed calls per implementation and joint count")
    args = ap.parse_args(argv)
    rows = measure(args.calls)
    print("| joints | compiled [us] | Pinocchio ABA [us] | compiled / Pinocchio | plain NumPy [us] | largest difference |")
    print("|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        print(f"| {r['n']} | {r['compiled_us']:.2f} | {r['pinocchio_us']:.2f} | {r['compiled_us'] / r['pinocchio_us']:.2f}x "
              f"| {r['plain_us']:.0f} | {r['agree']:.1e} |")
    worst = max(r["compiled_us"] / r["pinocchio_us"] for r in rows)
    print(f"goal: compiled within 3x of Pinocchio's ABA for 2-12 joints: {'met' if worst <= 3 else 'NOT met'} "
          f"(worst {worst:.2f}x)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
