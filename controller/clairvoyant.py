"""The clairvoyant bound: one convex program over a whole run, the road known in advance.

Not a controller: it needs the true vehicle and the whole road before the run starts, so it is
an offline lower bound on what any causal design can reach under the same limits (wired into
``bench simulate --controller clairvoyant`` by :mod:`tools.limits`). It takes arrays only.

Model: the 15-state full car of :mod:`fullcar` (the static warp mode included: it is part of
the tyre loads and deflections the plant records), exact ZOH at ``dt``, from rest, with the
plant's timeline ``x_k+1 = A x_k + Bq q_k + Bf F_k`` and performance outputs
``z_k = Cz x_k + Dz F_k`` for ``k = 0 .. N-1``. Variables: the states ``x_1 .. x_N-1`` and the
forces ``F_0 .. F_N-1`` (in kN, for the solver's scaling), the dynamics as equality
constraints (the sparse formulation: the KKT system is banded, so a run of thousands of ticks
solves in seconds). Hard bounds: ``|F_i| <= force_limit`` and ``|x_i| <= zmax`` (rattle space,
suspension deflections 1-4) at every tick.

Objectives:

* ``"lqr"``: the LQR's weighted mean square ``(1/N) sum_k z_k' W z_k + F_k' Rf F_k`` (a QP), the
  cost :func:`objective_cost` evaluates on any trajectory, so a causal design that respects the
  same bounds can never score below it;
* ``"minimax"``: the largest of the 7 scaled RMS rows (heave at the IMU, pitch, roll, tyre loads
  1-4) times given scales, e.g. ``1 / (passive RMS * paper ratio)`` (worst / paper; a
  second-order-cone program, one cone per row).

Solver: Clarabel (interior point; an accurate optimum matters for a bound). Written by hand:
the assembly of the sparse program only.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import clarabel
import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from fullcar import (
    FullCarParams,
    body_acceleration_output,
    continuous_model,
    discretize_zoh,
)

FloatArray = NDArray[np.float64]
#: Names of the performance outputs of :func:`qp_model` (CG accelerations, eta_i, mu_i).
Z_NAMES = ("zdd", "thdd", "phdd", "eta1", "eta2", "eta3", "eta4", "mu1", "mu2", "mu3", "mu4")
#: The 7 rows of the minimax objective (heave at the IMU, pitch, roll, tyre loads 1-4).
ROW_NAMES = ("heave", "pitch", "roll", "eta1", "eta2", "eta3", "eta4")
_KN = 1000.0


@dataclass(frozen=True)
class QpModel:
    """The 15-state discrete full car and its outputs (SI units, forces in N).

    Attributes
    ----------
    A, Bq, Bf : ndarray, shapes (15, 15), (15, 4), (15, 4)
    Cz, Dz : ndarray, shapes (11, 15), (11, 4)
        Outputs :data:`Z_NAMES` (CG accelerations m/s^2, rad/s^2; eta_i; mu_i).
    Cm, Dm : ndarray, shapes (7, 15), (7, 4)
        Report rows :data:`ROW_NAMES` (heave at the IMU position, as the metrics take it).
    zmax : float
        Rattle space, m.
    dt : float
        Sample time, s.
    """

    A: FloatArray
    Bq: FloatArray
    Bf: FloatArray
    Cz: FloatArray
    Dz: FloatArray
    Cm: FloatArray
    Dm: FloatArray
    zmax: float
    dt: float


def qp_model(p: FullCarParams, dt: float) -> QpModel:
    """The full car ``p`` at sample time ``dt`` s for :func:`solve_clairvoyant`."""
    A, B = continuous_model(p)
    Ad, Bd = discretize_zoh(A, B, dt)
    Cb, Db = body_acceleration_output(p)
    loads = np.asarray(p.static_wheel_loads())
    Cz = np.zeros((11, 15))
    Dz = np.zeros((11, 4))
    Cz[0:3], Dz[0:3] = Cb, Db[:, 4:]
    for i in range(4):
        Cz[3 + i, 4 + i] = p.kt / loads[i]
        Cz[7 + i, i] = 1.0 / p.zmax
    lever = np.array([1.0, -p.ex, p.ey])
    Cm, Dm = Cz[:7].copy(), Dz[:7].copy()
    Cm[0], Dm[0] = lever @ Cb, lever @ Db[:, 4:]
    return QpModel(A=Ad, Bq=Bd[:, :4], Bf=Bd[:, 4:], Cz=Cz, Dz=Dz, Cm=Cm, Dm=Dm,
                   zmax=float(p.zmax), dt=float(dt))


@dataclass(frozen=True)
class ClairvoyantResult:
    """The optimal open-loop forces over the run and how the solve went.

    Attributes
    ----------
    forces : ndarray, shape (N, 4)
        ``F_0 .. F_N-1``, N.
    objective : float
        The optimum (mean weighted square for ``"lqr"``, the largest scaled RMS for
        ``"minimax"``).
    status : str
        Clarabel's status (``"Solved"`` when optimal).
    solve_time_s : float
        Assembly and solve, s (wall clock).
    solve_cpu_s : float
        The same, CPU time of the process, s (what a loaded host does not inflate).
    iterations : int
    n_variables : int
    """

    forces: FloatArray
    objective: float
    status: str
    solve_time_s: float
    solve_cpu_s: float
    iterations: int
    n_variables: int


def objective_cost(z: FloatArray, F: FloatArray, W: FloatArray, Rf: FloatArray) -> float:
    """``(1/N) sum_k z_k' diag(W) z_k + F_k' diag(Rf) F_k``.

    Parameters
    ----------
    z : ndarray, shape (N, 11)
        Performance outputs :data:`Z_NAMES`.
    F : ndarray, shape (N, 4)
        Forces, N.
    W : ndarray, shape (11,)
    Rf : ndarray, shape (4,)
        Per N^2.
    """
    return float(np.mean(np.square(z) @ W + np.square(F) @ Rf))


def solve_clairvoyant(model: QpModel, q: FloatArray, *, objective: str = "lqr",
                      W: FloatArray | None = None, Rf: FloatArray | None = None,
                      row_scale: FloatArray | None = None, force_limit: float | None = 5000.0,
                      rattle: bool = True) -> ClairvoyantResult:
    """Solve the whole-run program on ``model`` over road velocities ``q``.

    Parameters
    ----------
    model : QpModel
    q : ndarray, shape (N, 4)
        Road vertical velocities FL FR RL RR held over each tick, m/s.
    objective : {"lqr", "minimax"}
    W : ndarray, shape (11,)
        ``"lqr"``: output weights (:data:`Z_NAMES`).
    Rf : ndarray, shape (4,)
        ``"lqr"``: force weights per N^2.
    row_scale : ndarray, shape (7,)
        ``"minimax"``: scale of each RMS row (:data:`ROW_NAMES`); the objective is
        ``max_j row_scale_j * RMS_j``.
    force_limit : float or None
        ``|F_i| <= force_limit`` N; None: unbounded.
    rattle : bool
        Whether ``|x_i| <= zmax`` is imposed.
    """
    t0, c0 = time.perf_counter(), time.process_time()
    q = np.asarray(q, dtype=float)
    if q.ndim != 2 or q.shape[1] != 4 or q.shape[0] < 2:
        raise ValueError(f"road velocities shape {q.shape}: expected (N >= 2, 4)")
    if objective not in ("lqr", "minimax"):
        raise ValueError(f"objective {objective!r}: expected 'lqr' or 'minimax'")
    N = q.shape[0]
    nx, nu = 15, 4
    nX = (N - 1) * nx  # x_1 .. x_N-1
    nU = N * nu  # u_0 .. u_N-1 (kN)
    n = nX + nU + (1 if objective == "minimax" else 0)
    Bf = model.Bf * _KN
    # z_k = Cz x_k + Dz u_k as a sparse map of the variables, rows k*r + j
    def output_map(C: FloatArray, D: FloatArray) -> sp.csc_matrix:
        r = C.shape[0]
        Sx = sp.kron(sp.eye(N, N - 1, k=-1), sp.csr_matrix(C))  # x_0 = 0: no block at k = 0
        Su = sp.kron(sp.eye(N), sp.csr_matrix(D * _KN))
        extra = sp.csr_matrix((N * r, n - nX - nU))
        return sp.hstack([Sx, Su, extra]).tocsc()

    # dynamics x_k+1 - A x_k - Bf u_k = Bq q_k, k = 0 .. N-2
    Ax = sp.kron(sp.eye(N - 1), sp.eye(nx)) - sp.kron(sp.eye(N - 1, k=-1), sp.csr_matrix(model.A))
    Au = -sp.kron(sp.eye(N - 1, N), sp.csr_matrix(Bf))
    Aeq = sp.hstack([Ax, Au, sp.csr_matrix(((N - 1) * nx, n - nX - nU))])
    beq = (q[:-1] @ model.Bq.T).ravel()
    rows: list[sp.spmatrix] = [Aeq]
    rhs: list[FloatArray] = [beq]
    cones: list[object] = [clarabel.ZeroConeT((N - 1) * nx)]
    n_ineq = 0
    if force_limit is not None:
        if not force_limit > 0:
            raise ValueError(f"force_limit={force_limit!r}: expected a force > 0 N or None")
        Iu = sp.hstack([sp.csr_matrix((nU, nX)), sp.eye(nU), sp.csr_matrix((nU, n - nX - nU))])
        rows += [Iu, -Iu]
        rhs += [np.full(2 * nU, force_limit / _KN)]
        n_ineq += 2 * nU
    if rattle:
        sel = sp.kron(sp.eye(N - 1), sp.eye(4, nx))
        Ix = sp.hstack([sel, sp.csr_matrix((sel.shape[0], n - nX))])
        rows += [Ix, -Ix]
        rhs += [np.full(2 * sel.shape[0], model.zmax)]
        n_ineq += 2 * sel.shape[0]
    if n_ineq:
        cones.append(clarabel.NonnegativeConeT(n_ineq))
    if objective == "lqr":
        if W is None or Rf is None:
            raise ValueError("objective 'lqr': expected the weights W (11,) and Rf (4,)")
        Z = output_map(model.Cz, model.Dz)
        Wd = sp.kron(sp.eye(N), sp.diags(np.asarray(W, dtype=float)))
        Ru = sp.diags(np.concatenate([np.zeros(nX), np.tile(np.asarray(Rf) * _KN**2, N)]))
        P = (2.0 / N) * (Z.T @ Wd @ Z + Ru)
        c = np.zeros(n)
    else:
        if row_scale is None or np.shape(row_scale) != (7,):
            raise ValueError("objective 'minimax': expected row_scale of shape (7,)")
        P = sp.csc_matrix((n, n))
        c = np.zeros(n)
        c[-1] = 1.0
        M = output_map(model.Cm, model.Dm)
        scale = np.asarray(row_scale, dtype=float) / np.sqrt(N)
        et = sp.csr_matrix(([-1.0], ([0], [n - 1])), shape=(1, n))
        for j in range(7):
            Mj = M[j::7] * scale[j]  # row j at every tick
            rows.append(sp.vstack([et, -Mj]))
            rhs.append(np.zeros(N + 1))
            cones.append(clarabel.SecondOrderConeT(N + 1))
    A = sp.vstack(rows).tocsc()
    b = np.concatenate(rhs)
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    solver = clarabel.DefaultSolver(sp.triu(P).tocsc(), c, A, b, cones, settings)
    sol = solver.solve()
    x = np.asarray(sol.x, dtype=float)
    forces = x[nX:nX + nU].reshape(N, nu) * _KN
    if force_limit is not None:  # the interior point stops a hair inside or outside
        forces = np.clip(forces, -force_limit, force_limit)
    obj = float(sol.obj_val)
    return ClairvoyantResult(forces=forces, objective=obj, status=str(sol.status),
                             solve_time_s=time.perf_counter() - t0,
                             solve_cpu_s=time.process_time() - c0,
                             iterations=int(sol.iterations), n_variables=n)
