"""``clebsch bench --only plugin``: the cost of a step with the native plugin, with the
Python callback and with MuJoCo's built-in ellipsoid fluid model, on the same model and
integrator (RK4), stepped by ``mujoco.rollout`` so that no Python runs per step (except
inside the Python callback, which is what it measures)."""

from __future__ import annotations

import time

import mujoco
import numpy as np
from mujoco import rollout

from plugin import callback
from plugin import models as pm

MODEL = "clebsch_ellipsoid"
_STATE = mujoco.mjtState.mjSTATE_FULLPHYSICS


def _us_per_step(model, nstep: int, repeats: int) -> float:
    model.opt.integrator = mujoco.mjtIntegrator.mjINT_RK4
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, 0)
    state = np.empty(mujoco.mj_stateSize(model, _STATE))
    mujoco.mj_getState(model, data, state, _STATE)
    out = np.empty((1, nstep, state.size))
    rollout.rollout(model, data, state[None], nstep=min(nstep, 100))  # warm up
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        rollout.rollout(model, data, state[None], nstep=nstep, state=out)
        best = min(best, time.perf_counter() - t0)
    return best / nstep * 1e6


def run(args) -> dict:
    quick = getattr(args, "quick", False)
    nstep, repeats = (2000, 2) if quick else (20000, 5)
    path = pm.resolve(MODEL)
    native = pm.compile_spec(pm.load_spec(path), path)
    bodies = callback.fluid_bodies(native)
    density = bodies[0].density

    bare = pm.compile_spec(pm.without_plugin(pm.load_spec(path)), path)
    builtin = pm.compile_spec(pm.builtin_variant(pm.load_spec(path), density,
                                                 [fb.name for fb in bodies]), path)
    native_us = _us_per_step(native, nstep, repeats)
    builtin_us = _us_per_step(builtin, nstep, repeats)
    with callback.installed(bodies):
        python_us = _us_per_step(bare, max(200, nstep // 10), max(1, repeats // 2))
    return {"plugin": {"native_us_per_step": native_us, "python_us_per_step": python_us,
                       "builtin_us_per_step": builtin_us,
                       "native_over_builtin": native_us / builtin_us}}


def table(result) -> str:
    r = result["plugin"]
    return "\n".join([
        f"plugin ({MODEL}, RK4, mujoco.rollout): microseconds per step",
        f"  native plugin    {r['native_us_per_step']:9.3f}",
        f"  python callback  {r['python_us_per_step']:9.3f}",
        f"  mujoco built-in  {r['builtin_us_per_step']:9.3f}",
        f"  native / built-in {r['native_over_builtin']:8.3f}   (target <= 1.3)",
    ])
