"""Speed benchmarks of the simulation core (issue 9). A benchmark, not a test.

Run:  python -m bench [--out bench/results.md] [--quick]
  or: python bench/run.py [...]

The task: the three-link planar arm of the programming exercise under
computed torque (Kp = 100 I, Kv = 20 I), the sinusoidal reference of
exercises/programming_exercise/scenario.json, 1 kHz servo with the torque
held over each tick, one RK4 step per tick, 5 s (5 000 ticks, 4
forward-dynamics evaluations per tick). Measured in the same process:

(a) our compiled loop (app.sim.fast.simulate_fast),
(b) our plain NumPy loop (app.sim.simulator.simulate),
(c) MuJoCo: the arm as MJCF, mj_inverse for the computed torque, mj_step
    with its RK4 integrator, in a Python loop (skipped if not installed),
(d) Pinocchio: rnea for the computed torque, aba inside a Python RK4 loop
    (skipped if not installed),
(e) our hybrid engine: the compiled plant, the control law called from
    Python every tick (what a student's controller gets, minus the sandbox).

Plus: POST /api/simulations for the task through the real server, with
its ratio to (c) timed between the requests (bench/api.py), sweep throughput for a 1 000-run gain x payload grid in one
process and through the server's worker pool with 1 and 2 workers
(bench/sweep.py), grading copies of the programming exercise's reference
solution 2 at a time with the projection to a class of 200
(bench/grading.py), the sandbox's per-call overhead
(bench/sandbox_overhead.py, if present), the plain path's cost per
forward-dynamics call for serial chains of 2..12 links, and the fast path's
cost against the servo rate. Times are the best of several repetitions
(the minimum is the least disturbed by other load on the machine); CPU
times (``time.thread_time``) are given next to wall times because the
machine may be shared.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from app.control import get_controller  # noqa: E402
from app.dynamics import get_model  # noqa: E402
from app.sim.fast import simulate_fast, warm_up  # noqa: E402
from app.sim.simulator import simulate  # noqa: E402
from app.sim.trajectories import parse_trajectory  # noqa: E402

SCENARIO = json.loads((ROOT / "exercises/programming_exercise/scenario.json").read_text())
TRAJ = parse_trajectory(SCENARIO["trajectory"])
DURATION, RATE = float(SCENARIO["duration"]), float(SCENARIO["servo_rate"])
KP, KV = 100.0, 20.0
Q0 = np.array(SCENARIO["initial_state"]["q"], dtype=float)
QD0 = np.array(SCENARIO["initial_state"]["qd"], dtype=float)


CPU_TIMES: dict[int, float] = {}  # id(fn) -> best CPU time of the last best_of(fn)


def best_of(fn, repeat: int) -> tuple[float, object]:
    """Minimum wall time of ``repeat`` calls, and the last result.

    The minimum CPU time of this thread (``time.thread_time``, which does not
    count time the process waits for a core on a loaded machine) is kept in
    ``CPU_TIMES[id(fn)]``.
    """
    best, cpu, out = math.inf, math.inf, None
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.thread_time()
        out = fn()
        best = min(best, time.perf_counter() - t0)
        cpu = min(cpu, time.thread_time() - c0)
    CPU_TIMES[id(fn)] = cpu
    return best, out


# -- (a), (b): ours ---------------------------------------------------------------------
def ours(engine, rate: float = RATE, payload: float = 0.0, kp: float = KP):
    arm = get_model("three_link_arm", {"payload_mass": payload})
    ctl = get_controller("computed_torque", arm.with_params(payload_mass=0.0), {"kp": kp, "kv": KV}, dt=1.0 / rate)
    return engine(arm, ctl, TRAJ, Q0, QD0, DURATION, rate)


# -- (c): MuJoCo -------------------------------------------------------------------------
def three_link_mjcf() -> str:
    """The arm of app.arms.three_link as MJCF: hinges about z, links along x, gravity -y.

    Point masses get a tiny positive principal inertia (MuJoCo rejects zero);
    link 3 is a sphere-like body of inertia izz3 about its centre (only the z
    moment matters for planar motion; equal x, y moments keep the triangle
    inequality MuJoCo checks).
    """
    p = get_model("three_link_arm").params
    eps = 1e-9
    return f"""
<mujoco model="three_link">
  <option timestep="{1.0 / RATE}" integrator="RK4" gravity="0 {-p.g} 0"/>
  <worldbody>
    <body name="link1">
      <joint name="j1" type="hinge" axis="0 0 1"/>
      <inertial pos="{p.l1} 0 0" mass="{p.m1}" diaginertia="{eps} {eps} {eps}"/>
      <body name="link2" pos="{p.l1} 0 0">
        <joint name="j2" type="hinge" axis="0 0 1"/>
        <inertial pos="{p.l2} 0 0" mass="{p.m2}" diaginertia="{eps} {eps} {eps}"/>
        <body name="link3" pos="{p.l2} 0 0">
          <joint name="j3" type="hinge" axis="0 0 1"/>
          <inertial pos="{p.r3} 0 0" mass="{p.m3}" diaginertia="{p.izz3} {p.izz3} {p.izz3}"/>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>"""


def mujoco_run():
    import mujoco

    model = mujoco.MjModel.from_xml_string(three_link_mjcf())
    data = mujoco.MjData(model)
    n_ticks = int(round(DURATION * RATE))
    t = np.arange(n_ticks + 1) / RATE
    qd_, vd_, ad_ = TRAJ.evaluate_many(t)
    data.qpos[:] = Q0
    data.qvel[:] = QD0
    qs = np.empty((n_ticks + 1, 3))
    inv = mujoco.MjData(model)
    for k in range(n_ticks + 1):
        q, v = data.qpos.copy(), data.qvel.copy()
        qs[k] = q
        if k == n_ticks:
            break
        inv.qpos[:] = q
        inv.qvel[:] = v
        inv.qacc[:] = ad_[k] + KV * (vd_[k] - v) + KP * (qd_[k] - q)  # tau' of eq. 10.15
        mujoco.mj_inverse(model, inv)  # M tau' + bias: the computed torque
        data.qfrc_applied[:] = inv.qfrc_inverse
        mujoco.mj_step(model, data)
    return qs


# -- (d): Pinocchio ----------------------------------------------------------------------
def pinocchio_model():
    import pinocchio as pin

    p = get_model("three_link_arm").params
    model = pin.Model()
    model.gravity.linear = np.array([0.0, -p.g, 0.0])
    parent, offset = 0, np.zeros(3)
    bodies = [(p.m1, np.array([p.l1, 0, 0]), np.zeros((3, 3))), (p.m2, np.array([p.l2, 0, 0]), np.zeros((3, 3))),
              (p.m3, np.array([p.r3, 0, 0]), np.diag([0.0, 0.0, p.izz3]))]
    for i, (m, com, inertia) in enumerate(bodies):
        jid = model.addJoint(parent, pin.JointModelRZ(), pin.SE3(np.eye(3), offset), f"j{i + 1}")
        model.appendBodyToJoint(jid, pin.Inertia(m, com, inertia), pin.SE3.Identity())
        parent, offset = jid, np.array([[p.l1, p.l2, 0.0][i], 0.0, 0.0])
    return model


def pinocchio_run():
    import pinocchio as pin

    model = pinocchio_model()
    data = model.createData()
    n_ticks = int(round(DURATION * RATE))
    h = 1.0 / RATE
    t = np.arange(n_ticks + 1) * h
    qd_, vd_, ad_ = TRAJ.evaluate_many(t)
    q, v = Q0.copy(), QD0.copy()
    qs = np.empty((n_ticks + 1, 3))
    for k in range(n_ticks + 1):
        qs[k] = q
        if k == n_ticks:
            break
        tau = pin.rnea(model, data, q, v, ad_[k] + KV * (vd_[k] - v) + KP * (qd_[k] - q)).copy()
        a1 = pin.aba(model, data, q, v, tau).copy()
        a2 = pin.aba(model, data, q + 0.5 * h * v, v + 0.5 * h * a1, tau).copy()
        a3 = pin.aba(model, data, q + 0.5 * h * (v + 0.5 * h * a1), v + 0.5 * h * a2, tau).copy()
        a4 = pin.aba(model, data, q + h * (v + 0.5 * h * a2), v + h * a3, tau).copy()
        q, v = (q + (h / 6.0) * (v + 2.0 * (v + 0.5 * h * a1) + 2.0 * (v + 0.5 * h * a2) + (v + h * a3)),
                v + (h / 6.0) * (a1 + 2.0 * a2 + 2.0 * a3 + a4))
    return qs


def chain(n_links: int):
    from app.dynamics.serial_chain import SerialChain

    links = [{"a": 0.0 if i == 0 else 0.3, "mass": 1.0, "com": (0.3, 0.0, 0.0),
              "inertia": ((0.01, 0, 0), (0, 0.01, 0), (0, 0, 0.01))} for i in range(n_links)]
    return SerialChain({"links": links, "tool": (0.3, 0.0, 0.0)})


def per_fd_call(model, calls: int) -> float:
    rng = np.random.default_rng(0)
    q, qd, tau = rng.normal(size=(3, model.n))
    best, _ = best_of(lambda: [model.forward_dynamics(q, qd, tau) for _ in range(calls)], 3)
    return best / calls


# -- report ----------------------------------------------------------------------------------
def main(argv: list[str] | None = None) -> str:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(ROOT / "bench" / "results.md"), help="markdown file to write")
    ap.add_argument("--quick", action="store_true", help="fewer repetitions, a 200-run sweep, 2 gradings")
    ap.add_argument("--skip", nargs="*", default=[], choices=["api", "sweep", "grading", "sandbox", "chain", "rate"],
                    help="sections to leave out")
    args = ap.parse_args(argv)
    rep = 3 if args.quick else 7
    lines: list[str] = []

    def out(s: str = "") -> None:
        print(s, flush=True)
        lines.append(s)

    out("# Benchmark results")
    out()
    out(f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
        f"Python {platform.python_version()}, NumPy {np.__version__}; "
        f"load average at start {os.getloadavg()[0]:.2f}. Best of {rep} runs.")
    out()
    spent = warm_up(["three_link_arm"])
    out(f"warm_up(['three_link_arm']) (numba compile, or load from the disk cache if present): "
        f"{spent['three_link_arm']:.2f} s.")
    out()

    # -- the task
    f_fast, f_plain = (lambda: ours(simulate_fast)), (lambda: ours(simulate))
    fast_s, fast_res = best_of(f_fast, rep)
    cpu = {"(a)": CPU_TIMES[id(f_fast)]}
    plain_s, plain_res = best_of(f_plain, max(1, rep // 3))
    cpu["(b)"] = CPU_TIMES[id(f_plain)]
    from app.sim.fast.hybrid import simulate_hybrid

    f_hyb = lambda: ours(simulate_hybrid)  # noqa: E731
    ours(simulate_hybrid)
    hyb_s, hyb_res = best_of(f_hyb, max(1, rep // 2))
    cpu["(e)"] = CPU_TIMES[id(f_hyb)]
    rows = [("(a) ours, compiled (app.sim.fast)", fast_s, fast_res.q),
            ("(b) ours, plain NumPy loop", plain_s, plain_res.q),
            ("(e) ours, hybrid: compiled plant, the law in Python (app.sim.fast.hybrid)", hyb_s, hyb_res.q)]
    notes = []
    try:
        import mujoco  # noqa: F401

        mj_s, mj_q = best_of(mujoco_run, rep)
        cpu["(c)"] = CPU_TIMES[id(mujoco_run)]
        rows.append((f"(c) MuJoCo {mujoco.__version__} (mj_inverse + mj_step RK4)", mj_s, mj_q))
    except ImportError:
        notes.append("MuJoCo not installed (pip install mujoco): row (c) skipped.")
    try:
        import pinocchio  # noqa: F401

        pin_s, pin_q = best_of(pinocchio_run, rep)
        cpu["(d)"] = CPU_TIMES[id(pinocchio_run)]
        rows.append((f"(d) Pinocchio {pinocchio.__version__} (rnea + aba, Python RK4)", pin_s, pin_q))
    except ImportError:
        notes.append("Pinocchio not installed (pip install pin): row (d) skipped.")
    ref = {name: s for name, s, _ in rows}
    mj = next((s for name, s, _ in rows if name.startswith("(c)")), None)
    out("## The programming-exercise task (three-link arm, computed torque, 5 s at 1 kHz, RK4)")
    out()
    out("| engine | wall [ms] | CPU [ms] | CPU per tick [us] | wall vs (a) | CPU vs (a) | wall vs MuJoCo "
        "| max abs q diff vs (b) [rad] | final error abs(e(5 s)) [rad] |")
    out("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    e_ref = plain_res.q
    for name, s, q in rows:
        c = cpu[name[:3]]
        err = float(np.abs(TRAJ.evaluate(DURATION)[0] - q[-1]).max())
        out(f"| {name} | {s * 1e3:.2f} | {c * 1e3:.2f} | {c / 5000 * 1e6:.2f} | {s / fast_s:.1f}x | "
            f"{c / cpu['(a)']:.1f}x | {(s / mj) if mj else float('nan'):.2f} | "
            f"{float(np.abs(q - e_ref).max()):.2e} | {err:.2e} |")
    out()
    if mj:
        out(f"Fast path vs MuJoCo in this run: {mj / fast_s:.1f}x faster in wall time, "
            f"{cpu['(c)'] / cpu['(a)']:.1f}x in CPU time (goal: >= 5x and < 10 ms).")
    out(f"Fast path vs plain: {plain_s / fast_s:.0f}x faster; "
        f"max |q_fast - q_plain| = {float(np.abs(fast_res.q - plain_res.q).max()):.1e} rad, "
        f"max |tau_fast - tau_plain| = {float(np.abs(fast_res.tau - plain_res.tau).max()):.1e} N m.")
    for note in notes:
        out(note)
    out()

    # -- the server
    if "api" not in args.skip:
        from bench import api

        out("## The server: POST /api/simulations for the task (bench/api.py)")
        out()
        api.main(["--requests", "15" if args.quick else "31"], out=out)
        out()

    # -- sweeps
    if "sweep" not in args.skip:
        from bench import sweep

        n_runs = 200 if args.quick else 1000
        out(f"## Sweep throughput: {n_runs}-run kp x payload grid (bench/sweep.py)")
        out()
        sweep.main(["--runs", str(n_runs)], out=out)
        out()

    # -- grading
    if "grading" not in args.skip:
        from bench import grading

        out("## Grading the programming exercise (bench/grading.py)")
        out()
        grading.main(["--submissions", "2" if args.quick else "6"], out=out)
        out()

    # -- sandbox
    script = ROOT / "bench" / "sandbox_overhead.py"
    if "sandbox" not in args.skip:
        out("## Sandbox per-call overhead")
        out()
    if "sandbox" in args.skip:
        pass
    elif script.exists():
        try:
            proc = subprocess.run([sys.executable, str(script), "--calls", "2000"], capture_output=True, text=True,
                                  timeout=300, cwd=ROOT)
            out("Output of bench/sandbox_overhead.py --calls 2000:")
            out()
            out("```")
            for ln in (proc.stdout or proc.stderr).strip().splitlines()[-15:]:
                out(ln)
            out("```")
        except (subprocess.TimeoutExpired, OSError) as exc:
            out(f"bench/sandbox_overhead.py did not finish: {exc}")
    else:
        out("(placeholder: bench/sandbox_overhead.py not present)")
    if "sandbox" not in args.skip:
        out()

    # -- cost vs joints (plain)
    if "chain" not in args.skip:
        out("## Plain path: cost per forward-dynamics call vs number of joints (serial chain, RNEA-based)")
        out()
        out("| joints | per call [us] | est. 5 s @ 1 kHz closed loop [s] |")
        out("|---:|---:|---:|")
        for n in range(2, 13):
            c = per_fd_call(chain(n), 50 if args.quick else 200)
            out(f"| {n} | {c * 1e6:.0f} | {c * 4 * 5000:.1f} |")
        three = per_fd_call(get_model("three_link_arm"), 2000)
        out()
        out(f"For comparison the closed-form three-link model: {three * 1e6:.1f} us per forward_dynamics call (plain).")
        out()

    # -- cost vs servo rate (fast)
    if "rate" not in args.skip:
        out("## Fast path: cost vs servo rate (the task, 5 s)")
        out()
        out("| servo rate [Hz] | ticks | wall [ms] | CPU [ms] | CPU per tick [us] |")
        out("|---:|---:|---:|---:|---:|")
        for rate in (250.0, 500.0, 1000.0, 2000.0, 4000.0, 8000.0):
            fn = lambda: ours(simulate_fast, rate=rate)  # noqa: E731
            s, _ = best_of(fn, rep)
            c = CPU_TIMES[id(fn)]
            ticks = int(DURATION * rate)
            out(f"| {rate:.0f} | {ticks} | {s * 1e3:.2f} | {c * 1e3:.2f} | {c / ticks * 1e6:.2f} |")
        out()
    Path(args.out).write_text("\n".join(lines) + "\n")
    print(f"written to {args.out}")
    return "\n".join(lines)


if __name__ == "__main__":
    main()
