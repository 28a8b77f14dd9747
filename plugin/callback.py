"""The plugin's fluid wrench in Python, through ``mujoco.set_mjcb_passive``: a readable
reference for the native ``clebsch.kirchhoff`` (CONVENTIONS.md sec. 4).

Frame E: origin the centre of the ellipsoid, axes its semi-axes. Twists
``nu = (v, w)`` and wrenches are (linear, angular) in E, about the centre. With the
body's own 6x6 inertia ``Mb`` about the centre and the added mass ``Ma`` (diagonal
in E), Kirchhoff's equations for body and fluid,

    (Mb + Ma) dnu/dt = gyro((Mb + Ma) nu, nu) + W_known + W_buoyancy,
    gyro(P, nu) = (P_lin x w, P_ang x w + P_lin x v),

give the acceleration from the state; the fluid's share of the wrench is then
``W_buoyancy + gyro(Ma nu, nu) - Ma dnu/dt``. ``W_known`` is what acts on the body
and is known before the passive stage: gravity, ``xfrc_applied``, ``qfrc_applied``.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass
from functools import cached_property

import mujoco
import numpy as np

from models.ellipsoid import added_mass
from plugin import PLUGIN_NAME, _kirchhoff

#: the plugin's config keys, in the order MuJoCo stores their values
ATTRIBUTES = ("density", "buoyancy", "mass", "inertia")


def _skew(c):
    return np.array([[0.0, -c[2], c[1]], [c[2], 0.0, -c[0]], [-c[1], c[0], 0.0]])


def _quat_mat(q) -> np.ndarray:
    out = np.zeros(9)
    mujoco.mju_quat2Mat(out, np.asarray(q, dtype=float))
    return out.reshape(3, 3)


@dataclass(frozen=True)
class FluidBody:
    """One body moved by the plugin, read from a compiled model."""

    name: str
    body: int
    geom: int
    dof: int
    qpos: int
    instance: int
    density: float
    buoyancy: bool
    semi_axes: np.ndarray   # (3,)
    centre: np.ndarray      # centre of the ellipsoid in the body frame
    rot: np.ndarray         # (3, 3) E -> body frame
    com: np.ndarray         # centre of mass in E
    mass: float
    volume: float
    added: np.ndarray       # (6,) diagonal added mass (mu, lambda)
    rigid: np.ndarray       # (6, 6) body inertia about the centre in E

    @cached_property
    def total(self) -> np.ndarray:
        return self.rigid + np.diag(self.added)

    @property
    def diagonal(self) -> bool:
        """Body and fluid have a diagonal mass matrix in E (Kirchhoff's diagonal case:
        centre of mass at the centre, principal axes along the ellipsoid's)."""
        t = self.total
        return bool(np.all(t == np.diag(np.diag(t))))


def plugin_instances(model: mujoco.MjModel) -> list[int]:
    slot = _kirchhoff.plugin_slot()
    return [i for i in range(model.nplugin) if model.plugin[i] == slot]


def instance_config(model: mujoco.MjModel, instance: int) -> dict[str, str]:
    start = model.plugin_attradr[instance]
    raw = bytes(model.plugin_attr[start:]).split(b"\0")[:len(ATTRIBUTES)]
    return {k: v.decode() for k, v in zip(ATTRIBUTES, raw)}


def _name(model, obj, i) -> str:
    return mujoco.mj_id2name(model, obj, i) or str(i)


def fluid_bodies(model: mujoco.MjModel) -> list[FluidBody]:
    """Every body of every ``clebsch.kirchhoff`` instance. The model compiled, so the
    native plugin already accepted its configuration."""
    out = []
    for inst in plugin_instances(model):
        cfg = instance_config(model, inst)
        density = float(cfg["density"])
        buoyancy = cfg["buoyancy"] == "true"
        explicit = {k: np.array(cfg[k].split(), dtype=float) for k in ("mass", "inertia")
                    if cfg.get(k)}
        for b in np.flatnonzero(model.body_plugin == inst):
            geom = next(g for g in range(model.body_geomadr[b],
                                         model.body_geomadr[b] + model.body_geomnum[b])
                        if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_ELLIPSOID)
            r = model.geom_size[geom].copy()
            mu, lam = added_mass(r, density)
            mu, lam = explicit.get("mass", mu), explicit.get("inertia", lam)
            rot = _quat_mat(model.geom_quat[geom])
            centre = model.geom_pos[geom].copy()
            com = rot.T @ (model.body_ipos[b] - centre)
            r_ei = rot.T @ _quat_mat(model.body_iquat[b])
            m = float(model.body_mass[b])
            inertia = r_ei @ np.diag(model.body_inertia[b]) @ r_ei.T
            cx = _skew(com)
            rigid = np.block([[m * np.eye(3), -m * cx], [m * cx, inertia - m * cx @ cx]])
            jnt = model.body_jntadr[b]
            out.append(FluidBody(
                name=_name(model, mujoco.mjtObj.mjOBJ_BODY, b), body=int(b), geom=int(geom),
                dof=int(model.jnt_dofadr[jnt]), qpos=int(model.jnt_qposadr[jnt]),
                instance=inst, density=density, buoyancy=buoyancy, semi_axes=r,
                centre=centre, rot=rot, com=com, mass=m, volume=4 / 3 * np.pi * np.prod(r),
                added=np.concatenate([mu, lam]), rigid=rigid))
    return out


def twist(fb: FluidBody, xmat, qvel) -> np.ndarray:
    """``nu = (v, w)`` of the centre in E from the body's ``xmat`` and its free joint's
    ``qvel`` (linear part world-frame, angular part body-frame)."""
    R = np.asarray(xmat).reshape(3, 3)
    w_body = qvel[3:6]
    v_centre = R.T @ qvel[0:3] + np.cross(w_body, fb.centre)
    return np.concatenate([fb.rot.T @ v_centre, fb.rot.T @ w_body])


def gyro(impulse, nu) -> np.ndarray:
    P, L, v, w = impulse[:3], impulse[3:], nu[:3], nu[3:]
    return np.concatenate([np.cross(P, w), np.cross(L, w) + np.cross(P, v)])


def gravity(model: mujoco.MjModel) -> np.ndarray:
    if model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_GRAVITY:
        return np.zeros(3)
    return model.opt.gravity.copy()


def fluid_wrench(fb: FluidBody, model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """The fluid's generalized force on the body's free joint (6,)."""
    R = data.xmat[fb.body].reshape(3, 3)
    qvel = data.qvel[fb.dof:fb.dof + 6]
    nu = twist(fb, R, qvel)
    R_we = R @ fb.rot
    g = R_we.T @ gravity(model)

    # known wrench in E about the centre
    weight = fb.mass * (1 - model.body_gravcomp[fb.body])
    force = weight * g + R_we.T @ data.xfrc_applied[fb.body, :3]
    torque = np.cross(fb.com, force) + R_we.T @ data.xfrc_applied[fb.body, 3:]
    qfa = data.qfrc_applied[fb.dof:fb.dof + 6]
    f_applied = R.T @ qfa[:3]
    force = force + fb.rot.T @ f_applied
    torque = torque + fb.rot.T @ (qfa[3:] - np.cross(fb.centre, f_applied))
    buoyancy = -fb.density * fb.volume * g if fb.buoyancy else np.zeros(3)

    rhs = gyro(fb.total @ nu, nu) + np.concatenate([force + buoyancy, torque])
    acc = np.linalg.solve(fb.total, rhs)
    wrench = gyro(fb.added * nu, nu) - fb.added * acc
    wrench[:3] += buoyancy

    # to the free joint: world force, body-frame torque about the body origin
    f_body = fb.rot @ wrench[:3]
    t_body = fb.rot @ wrench[3:] + np.cross(fb.centre, f_body)
    return np.concatenate([R @ f_body, t_body])


def make_callback(bodies: list[FluidBody]):
    """A ``mjcb_passive`` adding the fluid wrench of these bodies to ``qfrc_passive``."""

    def passive(model, data):
        for fb in bodies:
            data.qfrc_passive[fb.dof:fb.dof + 6] += fluid_wrench(fb, model, data)

    return passive


@contextlib.contextmanager
def installed(bodies: list[FluidBody]):
    """Install the Python wrench as MuJoCo's passive callback for the block (MuJoCo's
    callback is process-wide: use it with a model that has no plugin instance)."""
    mujoco.set_mjcb_passive(make_callback(bodies))
    try:
        yield
    finally:
        mujoco.set_mjcb_passive(None)


__all__ = ["PLUGIN_NAME", "FluidBody", "fluid_bodies", "fluid_wrench", "installed", "twist"]
