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

from toro_gym._jit import kernel
from toro_gym.constants import FOOT_SITES, ROOT_BODY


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

    They are views of one buffer, ``packed`` (:func:`packed_views`), which the kernels take instead:
    in the loop (caches cold after ``mj_step``) a kernel call costs about 0.3 µs per array argument.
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
        self.packed = np.zeros(_PACKED_HEAD + 25 * nv)
        (self.x_c, self.xd_c, self.omega_c, self.h_g, self.R_c, self.p_feet, self.R_feet, self.nu_feet,
         self.Jdot_nu_feet, self.nu, self.Delta, self.Tdot, self.J_feet) = packed_views(self.packed, nv)
        # Delta: T^-1 - I, rows 0:6; Tdot: its rows 0:6 (the rest is zero)
        self.R_c[:] = np.eye(3)
        self._zero_a = np.zeros(nv)
        data = self.data
        self.M_pin = data.M
        """pinocchio's inertia matrix (crba's, symmetric; a view of ``data.M``, set by :meth:`update`)."""
        self.C_pin = data.C
        """pinocchio's Coriolis matrix (a view of ``data.C``)."""
        # views of the pinocchio results the kernel reads (eigenpy maps data's fixed-size storage, so
        # they stay valid and current; fetching them costs ~1 us each per tick)
        self._pin_views = (data.oMi[self.root_joint].rotation, data.Ag, data.dAg, data.com[0],
                           *(data.oMf[f].translation for f in self.foot_frames),
                           *(data.oMf[f].rotation for f in self.foot_frames))

    def update(self, q: np.ndarray, v: np.ndarray) -> None:
        """Recompute everything for the state ``(q, v)`` (pinocchio layout)."""
        model, data = self.model, self.data
        # crba + Coriolis + dCCRBA give M, C (with the joint placements and Jacobians), Ag, dAg and
        # the CoM; cheaper than computeAllTerms, which also builds terms this controller never uses.
        # No updateFramePlacements: getFrameJacobian sets the placement of its frame, data.oMf[frame]
        # (the only frames read here)
        pin.crba(model, data, q)
        pin.computeCoriolisMatrix(model, data, q, v)
        pin.computeCentroidalMapTimeVariation(model, data, q, v)
        pin.forwardKinematics(model, data, q, v, self._zero_a)  # the feet's classical accelerations
        left, right = self.foot_frames
        J_left = pin.getFrameJacobian(model, data, left, pin.LOCAL_WORLD_ALIGNED)
        a_left = pin.getFrameClassicalAcceleration(model, data, left, pin.LOCAL_WORLD_ALIGNED)
        J_right = pin.getFrameJacobian(model, data, right, pin.LOCAL_WORLD_ALIGNED)
        a_right = pin.getFrameClassicalAcceleration(model, data, right, pin.LOCAL_WORLD_ALIGNED)
        _com_coordinates(*self._pin_views, v, self.mass, J_left, J_right, a_left.vector, a_right.vector,
                         self.packed)

    # ------------------------------------------------------------------ CoM-coordinate products
    def feedforward(self, nudot_d: np.ndarray, nu_d: np.ndarray, out: np.ndarray) -> np.ndarray:
        """``out = M nudot_d + C nu_d`` in CoM coordinates (eqs. (12) and (16) stacked)."""
        feedforward(self.Delta, self.Tdot, self.M_pin, self.C_pin, nudot_d, nu_d, out)
        return out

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
        return Tinv.T @ (self.C_pin - self.M_pin @ Tinv @ Tdot) @ Tinv


_PACKED_HEAD = 72
"""Size of the fixed-size part of ``CentroidalDynamics.packed`` (:func:`packed_views`)."""


@kernel
def packed_views(packed, nv):  # pragma: no cover
    """The arrays of :class:`CentroidalDynamics` as views of its buffer ``packed``: ``x_c``, ``xd_c``,
    ``omega_c`` (3,), ``h_g`` (6,), ``R_c`` (3, 3), ``p_feet`` (2, 3), ``R_feet`` (2, 3, 3), ``nu_feet``,
    ``Jdot_nu_feet`` (2, 6) (``_PACKED_HEAD`` values), then ``nu`` (nv,), ``Delta``, ``Tdot`` (6, nv),
    ``J_feet`` (2, 6, nv)."""
    o = _PACKED_HEAD + nv
    return (packed[0:3], packed[3:6], packed[6:9], packed[9:15], packed[15:24].reshape(3, 3),
            packed[24:30].reshape(2, 3), packed[30:48].reshape(2, 3, 3), packed[48:60].reshape(2, 6),
            packed[60:72].reshape(2, 6), packed[72:o], packed[o:o + 6 * nv].reshape(6, nv),
            packed[o + 6 * nv:o + 12 * nv].reshape(6, nv), packed[o + 12 * nv:o + 24 * nv].reshape(2, 6, nv))


@kernel
def _com_coordinates(R_root, Ag, dAg, com, p_left, p_right, R_left, R_right, v, m, J_left, J_right, a_left,
                     a_right, packed):  # pragma: no cover
    """The CoM-coordinate quantities of :meth:`CentroidalDynamics.update` from pinocchio's (see the
    module docstring) into ``packed``: ``J_com = Ag[0:3] / m``, ``h_g = Ag v``, ``T^-1 - I``
    (``Delta``, rows 0:6), ``Tdot`` rows 0:6, sole Jacobians ``J_nu = J T^-1`` (from pinocchio's ``J``
    w.r.t. ``v``), twists ``J v`` and drifts ``Jdot_nu nu = a - J_nu Tdot v`` with
    ``Tdot v = (dAg[0:3] v / m, 0, 0)`` (``a``: the classical accelerations at zero joint
    acceleration); also copies the waist and sole poses."""
    x_c, xd_c, omega_c, h_g, R, p_feet, R_feet, nu_feet, Jdot_nu_feet, nu, Delta, Tdot, J_feet = packed_views(
        packed, v.shape[0])
    for i in range(3):
        p_feet[0, i] = p_left[i]
        p_feet[1, i] = p_right[i]
        for j in range(3):
            R[i, j] = R_root[i, j]
            R_feet[0, i, j] = R_left[i, j]
            R_feet[1, i, j] = R_right[i, j]
    nv = v.shape[0]
    inv_m = 1.0 / m
    for r in range(6):
        s = 0.0
        for c in range(nv):
            s += Ag[r, c] * v[c]
        h_g[r] = s
    for k in range(3):
        x_c[k] = com[k]
        xd_c[k] = h_g[k] * inv_m
        omega_c[k] = R[k, 0] * v[3] + R[k, 1] * v[4] + R[k, 2] * v[5]
        nu[k] = xd_c[k]
        nu[3 + k] = omega_c[k]
    for c in range(6, nv):
        nu[c] = v[c]
    # T^-1 = I + Delta: xdot part [R^T, -R^T J_w R^T, -R^T J_q], omega part [0, R^T, 0]
    for i in range(3):
        for j in range(3):
            Delta[i, j] = R[j, i] - (1.0 if i == j else 0.0)
            Delta[3 + i, 3 + j] = Delta[i, j]
    for i in range(3):  # -R^T J_com[:, 6:]
        for c in range(6, nv):
            Delta[i, c] = -(R[0, i] * Ag[0, c] + R[1, i] * Ag[1, c] + R[2, i] * Ag[2, c]) * inv_m
    for i in range(3):  # -R^T J_w R^T with J_w = J_com[:, 3:6]
        for j in range(3):
            s = 0.0
            for a in range(3):
                rtj = 0.0  # (R^T J_w)[i, a]
                for b in range(3):
                    rtj += R[b, i] * Ag[b, 3 + a]
                s += rtj * R[j, a]
            Delta[i, 3 + j] = -s * inv_m
    # Tdot rows: d/dt J_com = dAg[0:3] / m;  d/dt R = R [omega_local]x
    acom = np.zeros(3)
    for i in range(3):
        s = 0.0
        for c in range(nv):
            Tdot[i, c] = dAg[i, c] * inv_m
            s += dAg[i, c] * v[c]
        acom[i] = s * inv_m
    wx, wy, wz = v[3], v[4], v[5]
    for i in range(3):
        Tdot[3 + i, 3] = R[i, 1] * wz - R[i, 2] * wy
        Tdot[3 + i, 4] = -R[i, 0] * wz + R[i, 2] * wx
        Tdot[3 + i, 5] = R[i, 0] * wy - R[i, 1] * wx
    for f in range(2):
        J_raw = J_left if f == 0 else J_right
        a_raw = a_left if f == 0 else a_right
        for r in range(6):
            s = 0.0
            for c in range(nv):
                s += J_raw[r, c] * v[c]
            nu_feet[f, r] = s
            for c in range(nv):
                s = J_raw[r, c]
                for k in range(6):
                    s += J_raw[r, k] * Delta[k, c]
                J_feet[f, r, c] = s
            Jdot_nu_feet[f, r] = a_raw[r] - (acom[r] if r < 3 else 0.0)


@kernel
def feedforward(Delta, Tdot, M, C, nudot_d, nu_d, out):  # pragma: no cover
    """``out = M_nu nudot_d + C_nu nu_d`` in CoM coordinates without forming them:
    ``T^-T (M (T^-1 nudot_d - T^-1 Tdot T^-1 nu_d) + C T^-1 nu_d)``, with ``T^-1 = I + Delta`` and
    ``Tdot`` non-zero in rows 0:6 only (pinocchio 4's crba fills the whole symmetric ``M``)."""
    nv = nu_d.shape[0]
    y = nu_d.copy()  # T^-1 nu_d
    ya = nudot_d.copy()  # T^-1 nudot_d, then minus T^-1 Tdot y
    for r in range(6):
        sy = 0.0
        sa = 0.0
        for c in range(nv):
            sy += Delta[r, c] * nu_d[c]
            sa += Delta[r, c] * nudot_d[c]
        y[r] += sy
        ya[r] += sa
    z = np.zeros(6)  # Tdot y (rows 0:6); T^-1 z = z + Delta[:, 0:6] z
    for r in range(6):
        s = 0.0
        for c in range(nv):
            s += Tdot[r, c] * y[c]
        z[r] = s
    for r in range(6):
        s = z[r]
        for c in range(6):
            s += Delta[r, c] * z[c]
        ya[r] -= s
    for r in range(nv):
        s = 0.0
        for c in range(nv):
            s += M[r, c] * ya[c] + C[r, c] * y[c]
        out[r] = s
    head = out[0:6].copy()  # T^-T: out += Delta^T out[0:6]
    for c in range(nv):
        s = 0.0
        for r in range(6):
            s += Delta[r, c] * head[r]
        out[c] += s
