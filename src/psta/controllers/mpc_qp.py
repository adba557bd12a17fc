"""The linear MPC's quadratic program, solved by OSQP on the host.

Part of the mav_control_rw baseline (:mod:`psta.controllers.mpc`, whose docstring
has the sources, the frames and the deviations from the original code).

**QP** (solved every control step, ``N = 20`` prediction points ``x_0 ..
x_{19}`` 0.1 s apart, i.e. ``M = N - 1 = 19`` moves, the dimensions of the
original's CVXGEN solver):

.. math::

    \\min_{u_0..u_{M-1}} \\sum_{k=1}^{M-1} \\|x_k - x_{ss,k}\\|_Q^2
      + \\|x_M - x_{ss,M}\\|_P^2
      + \\sum_{k=0}^{M-1} \\|u_k - u_{ss}\\|_R^2 + \\|u_k - u_{k-1}\\|_{R_\\Delta}^2

subject to ``x_{k+1} = A x_k + B u_k + B_d \\hat d``, ``x_0`` the measured state,
``u_{-1}`` the command of the previous *control* step (0.01 s earlier), and
``|phi_cmd|, |theta_cmd| <= 25 deg``, ``a_z in [5, 20] m/s^2``.
``Q = diag(40, 40, 60, 20, 20, 25, 20, 20)``, ``R = diag(35, 35, 2)``,
``R_Delta = diag(0.3, 0.3, 0.0025)`` (the original scales it by
``1/T * T = 1``, an operator-precedence slip we keep: the weight is used as
printed), ``P`` solves the discrete algebraic Riccati equation of
``(A, B, Q, R)`` and ``K_LQR = (B^T P B + R)^{-1} B^T P A``.
"""

from __future__ import annotations

import numpy as np

from psta.controllers.mpc_model import NU, NX, MPCModel


class QPSolver:
    """The MPC's QP in OSQP, built once, warm-started, vectors updated each step.

    Decision variables ``z = [u_0 .. u_{M-1}, x_1 .. x_M]`` (``M = N - 1``), cost
    ``1/2 z^T W z - c^T z`` (half the module docstring's cost), constraints
    ``x_{k+1} - A x_k - B u_k = B_d d`` (``A x_0`` moved to the right-hand side
    for ``k = 0``) and the input box.  Only ``q = -c`` and the equality bounds
    change between steps.
    """

    def __init__(self, model: MPCModel, settings: dict):
        import scipy.sparse as sp  # here: listing the controllers imports no SciPy

        self.model = model
        M = model.n_points - 1
        if M < 1:
            raise ValueError("the MPC needs at least 2 prediction points")
        self.M = M
        nu, nx = NU * M, NX * M
        self.nu, self.nx = nu, nx
        # Hessian W
        Ruu = sp.kron(sp.eye(M), model.R + 2.0 * model.R_delta).tolil()
        Ruu[nu - NU:, nu - NU:] = model.R + model.R_delta
        off = sp.kron(sp.eye(M, k=-1) + sp.eye(M, k=1), -model.R_delta)
        Wu = (Ruu.tocsc() + off).tocsc()
        Wx = sp.block_diag([sp.kron(sp.eye(M - 1), model.Q), model.P]).tocsc() if M > 1 \
            else sp.csc_matrix(model.P)
        W = sp.block_diag([Wu, Wx], format="csc")
        # equality constraints
        Aeq_u = sp.kron(sp.eye(M), -model.B)
        Aeq_x = sp.eye(nx) - sp.kron(sp.eye(M, k=-1), model.A)
        Aeq = sp.hstack([Aeq_u, Aeq_x])
        Abox = sp.hstack([sp.eye(nu), sp.csc_matrix((nu, nx))])
        Acon = sp.vstack([Aeq, Abox], format="csc")
        self._l = np.concatenate([np.zeros(nx), np.tile(model.u_min, M)])
        self._u = np.concatenate([np.zeros(nx), np.tile(model.u_max, M)])
        from psta._extras import require

        osqp = require("osqp", "the MPC controller")
        self._osqp = osqp
        self.solver = osqp.OSQP()
        self.solver.setup(sp.triu(W, format="csc"), np.zeros(nu + nx), Acon, self._l.copy(),
                          self._u.copy(), **settings)

    def vectors(self, x0, x_ss, u_ss, u_prev, d):
        """Linear cost ``q`` and equality right-hand side for the current data.

        ``x_ss`` is ``(N, 8)`` (row 0 unused: ``x_0`` is fixed), ``u_ss`` ``(3,)``.
        """
        m = self.model
        M = self.M
        c_u = np.tile(m.R @ u_ss, M)
        c_u[:NU] += m.R_delta @ u_prev
        c_x = np.empty(NX * M)
        c_x[: NX * (M - 1)] = (x_ss[1:M] @ m.Q).ravel()  # Q symmetric
        c_x[NX * (M - 1):] = m.P @ x_ss[M]
        q = -np.concatenate([c_u, c_x])
        bd = m.Bd @ d
        beq = np.tile(bd, M)
        beq[:NX] += m.A @ x0
        return q, beq

    def solve(self, x0, x_ss, u_ss, u_prev, d):
        """Solve from the current data.

        Returns
        -------
        u : (M, 3) ndarray or None
            The input sequence, None when OSQP did not solve the problem.
        status : str
            OSQP's status text.
        """
        q, beq = self.vectors(x0, x_ss, u_ss, u_prev, d)
        self._l[: self.nx] = beq
        self._u[: self.nx] = beq
        self.solver.update(q=q, l=self._l, u=self._u)
        res = self.solver.solve(raise_error=False)
        status = self._osqp.SolverStatus
        ok = res.info.status_val in (status.OSQP_SOLVED, status.OSQP_SOLVED_INACCURATE)
        x = res.x
        if not ok or x is None or not np.all(np.isfinite(x[: self.nu])):
            return None, str(res.info.status)
        return x[: self.nu].reshape(self.M, NU).copy(), str(res.info.status)

