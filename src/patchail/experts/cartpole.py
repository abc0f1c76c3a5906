"""A scripted expert for ``cartpole_swingup``: energy-based swing-up, then LQR balancing.

The pole's hinge angle is 0 upright and pi hanging down. Far from upright the controller pumps
energy into the pole (Astrom-Furuta): push along ``-sign(theta_dot * cos(theta))`` in proportion
to the missing energy, with a weak pull of the cart towards the centre. Near upright it switches
to a discrete-time LQR whose gains come from a finite-difference linearisation of the MuJoCo
model at the upright equilibrium, so no constant is copied from anywhere.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import mujoco
import numpy as np
import scipy.linalg


@dataclass(frozen=True)
class SwingUpParams:
    energy_gain: float = 200.0  # saturates: nearly bang-bang pumping
    energy_target: float = 0.15  # J above the upright rest energy: arrive with some speed (0.2 overshoots)
    centre_gain: float = 0.6  # cart position pull during swing-up (velocity gets half)
    catch_cos: float = 0.6  # switch to LQR when cos(theta) exceeds this
    q_diag: tuple[float, float, float, float] = (1.0, 10.0, 0.1, 0.1)  # LQR state cost (x, th, xd, thd)
    r: float = 3.0  # LQR control cost (the reward also pays for small controls)


def lqr_gain(model: mujoco.MjModel, q_diag, r: float) -> np.ndarray:
    """Discrete LQR gain ``K`` (``u = -K x``) at the state ``qpos = qvel = 0``, ctrl 0."""
    data = mujoco.MjData(model)
    nq, nv, nu = model.nq, model.nv, model.nu

    def step(x: np.ndarray, u: np.ndarray) -> np.ndarray:
        mujoco.mj_resetData(model, data)
        data.qpos[:], data.qvel[:], data.ctrl[:] = x[:nq], x[nq:], u
        mujoco.mj_step(model, data)
        return np.concatenate([data.qpos, data.qvel])

    eps = 1e-6
    x0, u0 = np.zeros(nq + nv), np.zeros(nu)
    a = np.stack([(step(x0 + e, u0) - step(x0 - e, u0)) / (2 * eps) for e in np.eye(nq + nv) * eps], axis=1)
    b = np.stack([(step(x0, u0 + e) - step(x0, u0 - e)) / (2 * eps) for e in np.eye(nu) * eps], axis=1)
    q, rr = np.diag(q_diag), np.eye(nu) * r
    p = scipy.linalg.solve_discrete_are(a, b, q, rr)
    return np.linalg.solve(rr + b.T @ p @ b, b.T @ p @ a)


class CartpoleSwingUpExpert:
    """Acts once per physics control step from the simulator state; actions in [-1, 1]."""

    kind = "scripted-cartpole"

    def __init__(self, physics, params: SwingUpParams = SwingUpParams()) -> None:
        self.params = params
        model = physics.model.ptr
        self.gain = lqr_gain(model, params.q_diag, params.r)
        pole = model.body("pole_1")
        self.pole_mass = float(model.body_mass[pole.id])
        self.pole_com = float(np.linalg.norm(model.body_ipos[pole.id]))  # hinge -> centre of mass
        self.pole_inertia = float(model.body_inertia[pole.id][1]) + self.pole_mass * self.pole_com**2
        self.gravity = float(-model.opt.gravity[2])

    def reset(self, physics) -> None:
        pass

    def energy(self, theta: float, theta_dot: float) -> float:
        """Pole energy about the hinge relative to resting upright (0 upright, negative below)."""
        return (0.5 * self.pole_inertia * theta_dot**2
                + self.pole_mass * self.gravity * self.pole_com * (np.cos(theta) - 1.0))

    def act(self, physics, observation=None) -> np.ndarray:
        p = self.params
        x, theta = physics.data.qpos[:2]
        x_dot, theta_dot = physics.data.qvel[:2]
        theta = (theta + np.pi) % (2 * np.pi) - np.pi
        if np.cos(theta) > p.catch_cos:
            u = -(self.gain @ np.array([x, theta, x_dot, theta_dot]))[0]
        else:
            missing = p.energy_target - self.energy(theta, theta_dot)
            u = (-p.energy_gain * missing * np.sign(theta_dot * np.cos(theta))
                 - p.centre_gain * (x + 0.5 * x_dot))
        return np.clip(np.array([u]), -1.0, 1.0)

    def describe(self) -> dict:
        return {"kind": self.kind, "params": asdict(self.params)}

    @classmethod
    def describe_default(cls) -> dict:
        return {"kind": cls.kind, "params": asdict(SwingUpParams())}
