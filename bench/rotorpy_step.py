"""RotorPy's `Multirotor.step` for one 2 ms step, for comparison with the plant's physics.

RotorPy (PyPI `rotorpy`, MIT; bench-only extra `bench` in pyproject.toml) is a Python
multirotor simulator with aerodynamics. Its vehicle model is stepped exactly as its README and
examples do: `Multirotor(quad_params)` with the default Crazyflie parameters
(`rotorpy.vehicles.crazyflie_params.quad_params`), default options (aerodynamic drag on,
`control_abstraction="cmd_motor_speeds"`, scipy `solve_ivp` RK45 per step) and a hover command
(all four motors at √(m g / 4 k_η)), starting at rest. Only `Multirotor.step` is timed: no
sensors, no controller, no encoding — compare it with the plant's "physics" part.

    .venv/bin/python bench/rotorpy_step.py [--steps N] [--repeats R]
"""

from __future__ import annotations

import argparse
import json
import math
import time

from _common import summary

STEP_S = 0.002


def run(steps: int = 1000, repeats: int = 5, warmup: int = 50) -> dict:
    import numpy as np
    import rotorpy
    from rotorpy.vehicles.crazyflie_params import quad_params
    from rotorpy.vehicles.multirotor import Multirotor

    hover = math.sqrt(quad_params["mass"] * 9.81 / (4.0 * quad_params["k_eta"]))
    initial = {
        "x": np.zeros(3), "v": np.zeros(3), "q": np.array([0.0, 0.0, 0.0, 1.0]), "w": np.zeros(3),
        "wind": np.zeros(3), "rotor_speeds": np.full(4, hover),
    }
    vehicle = Multirotor(quad_params, initial_state=initial)
    control = {"cmd_motor_speeds": np.full(4, hover)}
    state = {k: v.copy() for k, v in initial.items()}
    for _ in range(warmup):
        state = vehicle.step(state, control, STEP_S)
    per_step = []
    for _ in range(repeats):
        t0 = time.perf_counter_ns()
        for _ in range(steps):
            state = vehicle.step(state, control, STEP_S)
        per_step.append((time.perf_counter_ns() - t0) / steps / 1000.0)
    return {
        "rotorpy_version": getattr(rotorpy, "__version__", None) or _dist_version("rotorpy"),
        "params": "crazyflie_params.quad_params",
        "integrator": vehicle.integrator_kwargs,
        "aero": vehicle.aero,
        "hover_rad_s": hover,
        "steps_per_repeat": steps,
        "repeats": repeats,
        "us_per_step": summary(per_step),
        "final_z_m": float(state["x"][2]),
    }


def _dist_version(name: str) -> str | None:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(name)
    except PackageNotFoundError:
        return None


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    result = run(args.steps, args.repeats)
    if args.json:
        print(json.dumps(result, indent=2))
        return
    us = result["us_per_step"]
    print(f"RotorPy {result['rotorpy_version']} Multirotor.step (2 ms, hover): "
          f"median {us['median']:.1f} µs, min {us['min']:.1f} µs")


if __name__ == "__main__":
    main()
