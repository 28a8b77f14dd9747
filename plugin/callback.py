"""The plugin's design in Python, through ``mujoco.set_mjcb_passive``: a readable
reference for the native ``clebsch.kirchhoff`` (docs/conventions.md, "The passive stage").

Frame E: origin the centre of the ellipsoid, axes its semi-axes. Twists ``nu = (v, w)``
and wrenches are (linear, angular) in E, about the centre; ``J`` (6 x nv) maps ``qvel``
to ``nu``. The fluid's kinetic energy is ``1/2 nu^T Ma nu`` with ``Ma = diag(mu, lambda)``,
so Lagrange's equations of body plus fluid read

    (M + sum J^T Ma J) qacc = (MuJoCo's forces) + sum J^T (gyro(Ma nu, nu) - Ma a_bias),
    gyro(P, nu) = (P_lin x w, P_ang x w + P_lin x v),   a_bias = dJ/dt qvel.

In the passive stage the fluid's inertia goes into MuJoCo's mass matrix (which is then
refactored) and only its velocity-dependent part into ``qfrc_passive``. Everything after
(actuators, contacts, joints, the constraint solver, every integrator) sees body and fluid
together. This module computes ``J`` with ``mj_jac`` and ``a_bias`` with ``mj_jacDot``;
the native plugin sums MuJoCo's ``cdof`` and ``cdof_dot`` itself.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass
from functools import cached_property

import mujoco
import numpy as np

from clebsch.models.ellipsoid import added_mass
from clebsch.plugin import PLUGIN_NAME, _kirchhoff

#: the plugin's config keys, in the order MuJoCo stores their values
ATTRIBUTES = ("density", "buoyancy", "mass", "inertia")


def _skew(c):
    return np.array([[0.0, -c[2], c[1]], [c[2], 0.0, -c[0]], [-c[1], c[0], 0.0]])


def _quat_mat(q) -> np.ndarray:
    out = np.zeros(9)
    mujoco.mju_quat2Mat(out, np.asarray(q, dtype=float))
    return out.reshape(3, 3)


def moving_dofs(model: mujoco.MjModel, body: int) -> np.ndarray:
    """The dofs that move ``body`` (its own and its ancestors'), ascending."""
    mover = body
    while mover > 0 and model.body_dofnum[mover] == 0:
        mover = model.body_parentid[mover]
    dofs = []
    k = model.body_dofadr[mover] + model.body_dofnum[mover] - 1 if mover > 0 else -1
    while k >= 0:
        dofs.append(int(k))
        k = model.dof_parentid[k]
    return np.array(dofs[::-1], dtype=int)


@dataclass(frozen=True)
class FluidBody:
    """One body the fluid acts on, read from a compiled model."""

    name: str
    body: int
    geom: int
    dofs: np.ndarray        # the dofs that move the body, ascending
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
    joint_type: int = -1    # the body's own joint when it has exactly one, else -1
    dof: int = -1           # its first dof
    qpos: int = -1          # its first qpos address

    @cached_property
    def total(self) -> np.ndarray:
        return self.rigid + np.diag(self.added)

    @property
    def free(self) -> bool:
        """A lone free body: a free joint, no parent that moves, nothing else in its chain."""
        return len(self.dofs) == 6 and self.joint_type == mujoco.mjtJoint.mjJNT_FREE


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
            one_joint = model.body_jntnum[b] == 1
            jnt = model.body_jntadr[b]
            out.append(FluidBody(
                name=_name(model, mujoco.mjtObj.mjOBJ_BODY, b), body=int(b), geom=int(geom),
                dofs=moving_dofs(model, int(b)), instance=inst, density=density,
                buoyancy=buoyancy, semi_axes=r, centre=centre, rot=rot, com=com, mass=m,
                volume=4 / 3 * np.pi * np.prod(r), added=np.concatenate([mu, lam]),
                rigid=rigid, joint_type=int(model.jnt_type[jnt]) if one_joint else -1,
                dof=int(model.jnt_dofadr[jnt]) if one_joint else -1,
                qpos=int(model.jnt_qposadr[jnt]) if one_joint else -1))
    return out


def twist(fb: FluidBody, xmat, qvel) -> np.ndarray:
    """``nu = (v, w)`` of the centre in E from a free body's ``xmat`` and its free joint's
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


def _frame(fb: FluidBody, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
    """E -> world rotation and the world centre."""
    R = data.xmat[fb.body].reshape(3, 3)
    return R @ fb.rot, data.xpos[fb.body] + R @ fb.centre


def jacobian(fb: FluidBody, model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """``J`` (6, nv): ``nu = J qvel``."""
    R_we, centre = _frame(fb, data)
    jacp, jacr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    mujoco.mj_jac(model, data, jacp, jacr, centre, fb.body)
    return np.vstack([R_we.T @ jacp, R_we.T @ jacr])


def bias_acceleration(fb: FluidBody, model: mujoco.MjModel, data: mujoco.MjData,
                      nu: np.ndarray) -> np.ndarray:
    """``a_bias = dJ/dt qvel``: ``d nu/dt`` at zero ``qacc``. With ``R`` (E to world) and
    the world velocity ``u`` of the centre, ``d(R^T u)/dt = R^T du/dt - w x (R^T u)``."""
    R_we, centre = _frame(fb, data)
    jacp, jacr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    mujoco.mj_jacDot(model, data, jacp, jacr, centre, fb.body)
    return np.concatenate([R_we.T @ (jacp @ data.qvel) - np.cross(nu[3:], nu[:3]),
                           R_we.T @ (jacr @ data.qvel)])


def fluid_terms(fb: FluidBody, model: mujoco.MjModel, data: mujoco.MjData
                ) -> tuple[np.ndarray, np.ndarray]:
    """The fluid of one body: its inertia ``J^T Ma J`` (nv, nv) and its velocity-dependent
    generalized force ``J^T (gyro(Ma nu, nu) - Ma a_bias + buoyancy)`` (nv,)."""
    J = jacobian(fb, model, data)
    nu = J @ data.qvel
    wrench = gyro(fb.added * nu, nu) - fb.added * bias_acceleration(fb, model, data, nu)
    if fb.buoyancy:
        R_we, _ = _frame(fb, data)
        wrench[:3] -= fb.density * fb.volume * (R_we.T @ gravity(model))
    return J.T @ (fb.added[:, None] * J), J.T @ wrench


def mass_matrix_index(model: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray]:
    """Row and column of each entry of MuJoCo's sparse (reduced) mass matrix ``d.M``."""
    rows = np.repeat(np.arange(model.nv), model.M_rownnz)
    return rows, model.M_colind.copy()


def add_fluid(bodies: list[FluidBody], model: mujoco.MjModel, data: mujoco.MjData,
              index=None) -> None:
    """The passive stage of the design: the rigid mass matrix remade (so that running the
    stage twice adds the fluid once), the fluid's inertia added and factored, the dual
    solvers' projected constraints remade, and the velocity-dependent forces added."""
    rows, cols = index if index is not None else mass_matrix_index(model)
    mujoco.mj_makeM(model, data)
    forces = np.zeros(model.nv)
    for fb in bodies:
        inertia, force = fluid_terms(fb, model, data)
        data.M[:] += inertia[rows, cols]
        forces += force
    mujoco.mj_factorM(model, data)
    if data.nefc:
        mujoco.mj_projectConstraint(model, data)
    data.qfrc_passive[:] += forces


def make_callback(bodies: list[FluidBody], model: mujoco.MjModel):
    """A ``mjcb_passive`` doing the plugin's work for these bodies of ``model``."""
    index = mass_matrix_index(model)

    def passive(m, d):
        add_fluid(bodies, m, d, index)

    return passive


@contextlib.contextmanager
def installed(bodies: list[FluidBody], model: mujoco.MjModel):
    """Install the Python design as MuJoCo's passive callback for the block (MuJoCo's
    callback is process-wide: use it with a model that has no plugin instance)."""
    mujoco.set_mjcb_passive(make_callback(bodies, model))
    try:
        yield
    finally:
        mujoco.set_mjcb_passive(None)


def invweight0(bodies: list[FluidBody], model: mujoco.MjModel) -> dict[str, np.ndarray]:
    """``body_invweight0``, ``dof_invweight0`` and ``tendon_invweight0`` of body and fluid
    at ``qpos0``, as MuJoCo's ``mj_setConst`` computes them for rigid bodies. ``model``
    has no plugin instance (the values the native plugin sets in a model that has)."""
    data = mujoco.MjData(model)
    data.qpos[:] = model.qpos0
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    mujoco.mj_tendon(model, data)
    rows, cols = mass_matrix_index(model)
    mujoco.mj_makeM(model, data)
    for fb in bodies:
        data.M[:] += fluid_terms(fb, model, data)[0][rows, cols]
    mujoco.mj_factorM(model, data)

    def inverse(jac):
        sol = np.zeros_like(jac)
        mujoco.mj_solveM(model, data, sol, jac)
        return jac @ sol.T

    nv = model.nv
    body = model.body_invweight0.copy()
    for b in range(1, model.nbody):
        if model.body_dofnum[model.body_weldid[b]] == 0 or model.body_simple[b] == 2:
            continue
        jac = np.zeros((6, nv))
        mujoco.mj_jacBodyCom(model, data, jac[:3], jac[3:], b)
        A = np.diag(inverse(jac))
        body[b] = A[:3].mean(), A[3:].mean()
    dof = model.dof_invweight0.copy()
    for j in range(model.njnt):
        if model.body_simple[model.jnt_bodyid[j]] == 2:
            continue
        adr, kind = model.jnt_dofadr[j], model.jnt_type[j]
        num = 6 if kind == mujoco.mjtJoint.mjJNT_FREE else \
            3 if kind == mujoco.mjtJoint.mjJNT_BALL else 1
        A = np.diag(inverse(np.eye(nv)[adr:adr + num]))
        if num == 6:
            dof[adr:adr + 3], dof[adr + 3:adr + 6] = A[:3].mean(), A[3:].mean()
        else:
            dof[adr:adr + num] = A.mean()
    ten_J = np.zeros((model.ntendon, nv))
    if model.ntendon:
        mujoco.mju_sparse2dense(ten_J, data.ten_J, model.ten_J_rownnz, model.ten_J_rowadr,
                                model.ten_J_colind)
    tendon = np.array([inverse(ten_J[t][None])[0, 0] for t in range(model.ntendon)])
    return {"body_invweight0": body, "dof_invweight0": dof, "tendon_invweight0": tendon}


__all__ = ["PLUGIN_NAME", "FluidBody", "add_fluid", "fluid_bodies", "fluid_terms",
           "installed", "invweight0", "twist"]
