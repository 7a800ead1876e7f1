"""Floating-base dynamics in the paper's CoM coordinates (Section III, eq. (4)), from pinocchio.

The paper (following its ref. [23]) describes the base by the CoM position ``x_c`` and the waist
orientation ``R_c``, with velocity ``nu_c = (xdot_c, omega_c)`` (``omega_c`` in the world frame).
With pinocchio's velocity ``v = (v_base_local, omega_base_local, qdot)`` the generalized velocity
``nu = (nu_c, qdot)`` is ``nu = T v`` with

    T = [[R, J_com_w, J_com_q],     xdot_c  = J_com v  (the first block of J_com is R)
         [0, R,       0      ],     omega_c = R omega_base_local
         [0, 0,       I      ]]

so that ``M_nu = T^-T M T^-1`` and ``C_nu = T^-T (C - M T^-1 Tdot) T^-1``. With pinocchio's
Christoffel-consistent ``C`` (``Mdot - 2 C`` skew-symmetric), the transformed ``Mdot_nu - 2 C_nu``
stays skew-symmetric (the extra terms are ``X - X^T``). In these coordinates the CoM decouples:
the top-left block of ``M_nu`` is ``m I``, and the gravity force acts on the CoM rows only,
``(-w_g, 0)`` in eq. (4).

``T - I`` is non-zero only in its first six rows, so every product with ``T^-1`` is an identity
plus a rank-6 update; nothing here forms or inverts a dense 33 x 33 transform.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from toro_gym.constants import FOOT_SITES, ROOT_BODY

_I3 = np.eye(3)


class CentroidalDynamics:
    """Per-tick dynamics quantities in CoM coordinates; call :meth:`update` once per tick.

    Attributes after ``update`` (all preallocated, overwritten each call):

    - ``x_c``, ``xd_c`` (3,): CoM position and velocity, world.
    - ``R_c`` (3, 3): waist (pelvis) orientation, world; ``omega_c`` (3,) its angular velocity, world.
    - ``nu`` (nv,): ``(xd_c, omega_c, qdot)``.
    - the CoM-coordinate matrices are :meth:`mass_matrix` / :meth:`coriolis_matrix` (for analysis
      and tests); the hot path only needs their products with the reference velocities,
      :meth:`feedforward`.
    - ``p_feet`` (2, 3), ``R_feet`` (2, 3, 3): sole-centre positions and orientations, world.
    - ``J_feet`` (2, 6, nv): sole Jacobians (linear; angular), world-aligned, w.r.t. ``nu``.
    - ``nu_feet`` (2, 6): sole twists (linear; angular velocity), world.
    - ``Jdot_nu_feet`` (2, 6): the sole drift accelerations ``Jdot nu`` in CoM coordinates.
    - ``h_g`` (6,): centroidal momentum (linear, angular about the CoM), world.
    """

    def __init__(self, model: pin.Model):
        self.model = model
        self.data = model.createData()
        self.nv = model.nv
        self.mass = float(sum(inert.mass for inert in model.inertias))
        self.foot_frames = [model.getFrameId(s) for s in FOOT_SITES]
        self.root_joint = model.getJointId("root")
        if model.names[self.root_joint] != "root" or model.joints[self.root_joint].nv != 6:
            raise ValueError(f"expected a free-flyer root joint for body {ROOT_BODY!r}")
        nv = self.nv
        self.x_c = np.zeros(3)
        self.xd_c = np.zeros(3)
        self.R_c = np.eye(3)
        self.omega_c = np.zeros(3)
        self.nu = np.zeros(nv)
        self.p_feet = np.zeros((2, 3))
        self.R_feet = np.zeros((2, 3, 3))
        self.J_feet = np.zeros((2, 6, nv))
        self.nu_feet = np.zeros((2, 6))
        self.Jdot_nu_feet = np.zeros((2, 6))
        self.h_g = np.zeros(6)
        self._J_com = np.zeros((3, nv))
        self._skew = np.zeros((3, 3))
        self.Delta = np.zeros((6, nv))  # T^-1 - I, rows 0:6
        self.Tdot = np.zeros((6, nv))  # rows 0:6 of Tdot (the rest is zero)
        self._zero_a = np.zeros(nv)
        self._y = np.zeros(nv)
        self._ya = np.zeros(nv)
        self._z = np.zeros(nv)

    def update(self, q: np.ndarray, v: np.ndarray) -> None:
        """Recompute everything for the state ``(q, v)`` (pinocchio layout)."""
        model, data = self.model, self.data
        # crba + Coriolis + dCCRBA give M, C (with the joint placements and Jacobians), Ag, dAg and
        # the CoM; cheaper than computeAllTerms, which also builds terms this controller never uses
        pin.crba(model, data, q)
        pin.computeCoriolisMatrix(model, data, q, v)
        pin.computeCentroidalMapTimeVariation(model, data, q, v)
        m = self.mass
        R = data.oMi[self.root_joint].rotation
        self.R_c[:] = R
        Ag = data.Ag
        J_com = self._J_com
        np.multiply(Ag[0:3], 1.0 / m, out=J_com)  # the linear rows of Ag are m J_com
        np.matmul(Ag, v, out=self.h_g)
        self.x_c[:] = data.com[0]
        np.multiply(self.h_g[0:3], 1.0 / m, out=self.xd_c)
        np.matmul(R, v[3:6], out=self.omega_c)
        self.nu[0:3] = self.xd_c
        self.nu[3:6] = self.omega_c
        self.nu[6:] = v[6:]

        # T^-1 = I + Delta (rows 0:6): xdot part [R^T, -R^T J_w R^T, -R^T J_q], omega part [0, R^T, 0]
        D = self.Delta  # entries outside the blocks below stay zero
        np.subtract(R.T, _I3, out=D[0:3, 0:3])
        D[0:3, 3:6] = -R.T @ J_com[:, 3:6] @ R.T
        D[0:3, 6:] = -R.T @ J_com[:, 6:]
        D[3:6, 3:6] = D[0:3, 0:3]
        # Tdot rows: d/dt J_com = dAg[0:3] / m;  d/dt R = R [omega_local]x
        np.multiply(data.dAg[0:3], 1.0 / m, out=self.Tdot[0:3])
        wx, wy, wz = v[3:6].tolist()
        S = self._skew
        S[0, 1], S[0, 2], S[1, 0], S[1, 2], S[2, 0], S[2, 1] = -wz, wy, wz, -wx, -wy, wx
        np.matmul(R, S, out=self.Tdot[3:6, 3:6])

        # feet: placements, Jacobians in CoM coordinates, twists and drifts
        pin.updateFramePlacements(model, data)
        pin.forwardKinematics(model, data, q, v, self._zero_a)
        acom_drift = data.dAg[0:3] @ v / m
        for i, fid in enumerate(self.foot_frames):
            oMf = data.oMf[fid]
            self.p_feet[i] = oMf.translation
            self.R_feet[i] = oMf.rotation
            J = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
            self.J_feet[i] = J
            self.J_feet[i] += J[:, 0:6] @ D
            self.nu_feet[i] = J @ v
            a = pin.getFrameClassicalAcceleration(model, data, fid, pin.LOCAL_WORLD_ALIGNED).vector
            # Jdot_nu nu = Jdot v - J_nu Tdot v, and Tdot v = (acom_drift, 0, 0)
            self.Jdot_nu_feet[i] = a
            self.Jdot_nu_feet[i, 0:3] -= acom_drift

    # ------------------------------------------------------------------ CoM-coordinate products
    def _Tinv(self, x: np.ndarray, out: np.ndarray) -> np.ndarray:
        """out = T^-1 x."""
        np.copyto(out, x)
        out[0:6] += self.Delta @ x
        return out

    def _TinvT(self, x: np.ndarray) -> np.ndarray:
        """x <- T^-T x (in place)."""
        x += self.Delta[0:6].T @ x[0:6]
        return x

    def feedforward(self, nudot_d: np.ndarray, nu_d: np.ndarray, out: np.ndarray) -> np.ndarray:
        """``out = M nudot_d + C nu_d`` in CoM coordinates (eqs. (12) and (16) stacked), computed as
        ``T^-T (M_pin (T^-1 nudot_d - T^-1 Tdot T^-1 nu_d) + C_pin T^-1 nu_d)`` without forming the
        transformed matrices."""
        y = self._Tinv(nu_d, self._y)
        ya = self._Tinv(nudot_d, self._ya)
        z = self._z
        z[:] = 0.0
        z[0:6] = self.Tdot @ y
        ya -= self._Tinv(z, z)
        np.matmul(self.data.M, ya, out=out)  # pinocchio 4's crba fills the whole symmetric M
        out += self.data.C @ y
        return self._TinvT(out)

    @property
    def M_pin(self) -> np.ndarray:
        """pinocchio's inertia matrix (crba's, symmetric)."""
        return self.data.M

    def mass_matrix(self) -> np.ndarray:
        """M in CoM coordinates, ``T^-T M_pin T^-1`` (a new array; not for the hot path)."""
        Tinv = np.eye(self.nv)
        Tinv[0:6] += self.Delta
        return Tinv.T @ self.M_pin @ Tinv

    def coriolis_matrix(self) -> np.ndarray:
        """C in CoM coordinates, ``T^-T (C_pin - M_pin T^-1 Tdot) T^-1`` (a new array)."""
        Tinv = np.eye(self.nv)
        Tinv[0:6] += self.Delta
        Tdot = np.zeros((self.nv, self.nv))
        Tdot[0:6] = self.Tdot
        return Tinv.T @ (self.data.C - self.M_pin @ Tinv @ Tdot) @ Tinv
