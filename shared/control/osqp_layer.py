"""A DPP CVXPY problem canonicalised once for OSQP, re-solved by updating OSQP's data in place.

The whole-arm MPC (:mod:`arl.shared.control.arm_mpc`) is written in CVXPY, as
eq. (7) reads, and solved at nearly the cost of a raw OSQP call through
:class:`ParametricOSQP`. Nothing here is about arms: any DPP problem works.

How it stays CVXPY and costs what OSQP costs
--------------------------------------------
The problem is written once in CVXPY with ``cp.Parameter`` s and is DPP, so
its canonical data (P, q, A, l, u) is an affine function of the parameter
vector theta; CVXPY keeps that function as sparse tensors in the parametrised
program that ``problem.get_problem_data(cp.OSQP)`` returns. :class:`ParametricOSQP`
reads those tensors once and turns them into one sparse matrix whose product
with theta is OSQP's data in OSQP's own layout (equalities first, inequalities
negated, every entry a parameter can touch kept in the sparsity pattern, and
each two-sided bound that CVXPY writes as two rows merged back into one
``l <= a^T x <= u`` row); it sets up one persistent ``osqp.OSQP`` solver. A
re-solve is one mat-vec, the in-place ``update`` of q, l, u and A, and
``solve`` with OSQP's warm start. ``problem.solve`` re-does the parameter
mapping too, but also rebuilds and compares its data objects and inverts the
solution through its reduction chain every call.

Measured (``python -m arl.bench.bench_mpc``, 3 moving obstacles, H = 10,
one core of the shared 2-core machine): the whole control step (distance
query, data, OSQP, unpacking) 0.60 ms in 2D and 1.22 ms in 3D, against 0.22
and 0.65 ms for raw OSQP's update + solve on the same data (2.7x and 1.9x;
the fast path alone is 1.2x and 1.1x); ``problem.solve`` on the same
parameters takes 1.71 and 2.34 ms.

The formulation matters as much as the interface. Rows are scaled to metres
(or radians) of motion per step, since OSQP's relative tolerance scales with
the largest row; effort and smoothness are one constant quadratic form of the
flat rate variable, which spares CVXPY an auxiliary copy per term (30 % fewer
rows, a quarter of the iterations); the EE speed rows only on the executed
step; one slack per pair.

Why not CVXPYgen (generated C code): it would remove the last mat-vec and
the Python around the call, but it needs a C build of every problem (per
stage, horizon and pair count) at install or first use, a package that is
not in constraints.txt and a compiler on every machine that runs ``make
test``; with the fast path within 1.1-1.2x of the raw OSQP call, what is left
to win is the Python around it. Not measured here. ``tests/test_arm_mpc.py``
checks that the fast path solves exactly the problem ``problem.solve`` solves.

"""

from __future__ import annotations

import copy
import time

import cvxpy as cp
import numpy as np
import osqp
import scipy.sparse as sp

#: what OSQP reads as infinite (OSQP_INFTY)
_OSQP_INFINITY = 1.0e30


def _csc32(matrix) -> sp.csc_matrix:
    """CSC with int32 indices (osqp's OSQPInt), explicit zeros kept (they are the sparsity pattern)."""
    return sp.csc_matrix((np.asarray(matrix.data, dtype=float), np.asarray(matrix.indices, dtype=np.int32),
                          np.asarray(matrix.indptr, dtype=np.int32)), shape=matrix.shape)


def _rows_to_csc(tensor: sp.csr_matrix, rows: np.ndarray, cols: np.ndarray, n_rows: int, n_cols: int,
                 entry: np.ndarray, scale: np.ndarray) -> tuple[sp.csr_matrix, sp.csc_matrix]:
    """The map theta -> data of a sparse matrix whose entry (rows[i], cols[i]) is ``scale[i] * tensor[entry[i]]``.

    Returns the map (one row per stored entry, in CSC order) and the matrix's
    pattern (CSC, data zero): ``pattern.data = map @ theta`` fills it.
    """
    order = np.lexsort((rows, cols))  # CSC: by column, then row
    rows, cols, entry, scale = rows[order], cols[order], entry[order], scale[order]
    mapping = sp.diags(scale) @ tensor[entry]
    indptr = np.zeros(n_cols + 1, dtype=np.int64)
    np.add.at(indptr, cols + 1, 1)
    pattern = sp.csc_matrix((np.zeros(len(rows)), rows, np.cumsum(indptr)), shape=(n_rows, n_cols))
    return sp.csr_matrix(mapping), pattern


def _pair_two_sided_rows(tensor, row, col, entry, sign, n_eq: int, n_con: int):
    """Pairs of inequality rows whose coefficients are each other's negatives for every theta.

    Returns the rows to keep (the first of each pair, every other row) and, per
    original row, its partner's index (-1 if none).
    """
    signatures: dict[int, list] = {i: [] for i in range(n_eq, n_con)}
    coefficients = tensor[entry]
    for k in np.flatnonzero(row >= n_eq):
        start, stop = coefficients.indptr[k], coefficients.indptr[k + 1]
        signatures[row[k]].append((int(col[k]), tuple(coefficients.indices[start:stop].tolist()),
                                   tuple(np.round(sign[k] * coefficients.data[start:stop], 12).tolist())))
    first: dict[tuple, int] = {}
    partner = np.full(n_con, -1)
    for i in range(n_eq, n_con):
        key = tuple(sorted(signatures[i]))
        negated = tuple(sorted((c, t, tuple(-v for v in values)) for c, t, values in signatures[i]))
        j = first.pop(negated, None) if key else None
        if j is not None:
            partner[j], partner[i] = i, j
        else:
            first.setdefault(key, i)
    keep = np.array([i for i in range(n_con) if partner[i] < 0 or partner[i] > i])
    return keep, partner


class ParametricOSQP:
    """A DPP CVXPY problem canonicalised once for OSQP, re-solved by updating OSQP's data in place.

    Usage::

        fast = ParametricOSQP(problem, eps_abs=1e-3, ...)   # any osqp setting
        fast.set(parameter, value)                          # instead of parameter.value = value
        status = fast.solve()                               # osqp's status string, "solved" when solved
        x = fast.value(variable)

    The values written with :meth:`set` live in theta, the parameter vector of
    CVXPY's parametrised program (constant 1 last); :meth:`sync` copies them
    into the ``cp.Parameter`` s, so that ``problem.solve`` can check the result.
    """

    def __init__(self, problem: cp.Problem, **settings):
        if not problem.is_dpp():
            raise ValueError("the problem is not DPP: its data would not be an affine map of the parameters")
        data, _, _ = problem.get_problem_data(cp.OSQP, enforce_dpp=True, canon_backend=cp.SCIPY_CANON_BACKEND)
        program = data[cp.settings.PARAM_PROB]
        dims = program.cone_dims
        if dims.exp or dims.soc or dims.psd or getattr(dims, "p3d", None) or getattr(dims, "pnd", None):
            raise ValueError("only equality and inequality constraints map onto OSQP")
        self.problem = problem
        self.n_var = n_var = program.x.size
        n_eq, n_ineq = dims.zero, dims.nonneg
        self.n_con = n_con = n_eq + n_ineq

        self.theta = np.zeros(program.total_param_size + 1)
        self.theta[-1] = 1.0  # the constant column of every tensor
        self._slices: dict[int, tuple[slice, tuple[int, ...]]] = {}
        for parameter in program.parameters:
            col = program.param_id_to_col[parameter.id]
            self._slices[parameter.id] = (slice(col, col + parameter.size), parameter.shape)
            if parameter.value is not None:
                self.set(parameter, parameter.value)
        self._parameters = list(program.parameters)
        self._variables = {v.id: (program.var_id_to_col[v.id], v.size, v.shape) for v in problem.variables()}

        # Constraints: CVXPY stores [A | b] column-major, A x + b in the cone, Zero rows first:
        # equalities  A_eq x + b_eq = 0   -> l = u = -b_eq
        # inequalities A_in x + b_in >= 0 -> -A_in x <= b_in, l = -inf
        tensor = sp.csr_matrix(program.A)
        tensor.eliminate_zeros()
        nonzero = np.flatnonzero(np.diff(tensor.indptr))
        row, col = nonzero % n_con, nonzero // n_con
        in_matrix = col < n_var
        row, col, entry = row[in_matrix], col[in_matrix], nonzero[in_matrix]
        sign = np.where(row < n_eq, 1.0, -1.0)
        offset_rows = n_var * n_con + np.arange(n_con)
        b_map = sp.csr_matrix(sp.diags(np.where(np.arange(n_con) < n_eq, -1.0, 1.0)) @ tensor[offset_rows])
        # CVXPY writes a two-sided bound lo <= a^T x <= hi as two rows, a^T x <= hi and -a^T x <= -lo;
        # OSQP takes l <= a^T x <= u in one row, so the pair becomes one (same solution, fewer rows).
        keep, partner = _pair_two_sided_rows(tensor, row, col, entry, sign, n_eq, n_con)
        new_index = np.full(n_con, -1)
        new_index[keep] = np.arange(len(keep))
        self.n_con = n_rows = len(keep)
        used = new_index[row] >= 0
        self._a_map, self.a_pattern = _rows_to_csc(tensor, new_index[row[used]], col[used], n_rows, n_var,
                                                   entry[used], sign[used])
        self._u_map = b_map[keep]
        paired = partner[keep] >= 0
        self._l_rows = np.flatnonzero(paired)
        self._l_map = -b_map[partner[keep][paired]]
        self._is_eq = keep < n_eq
        self.rows_merged = int(paired.sum())

        q_tensor = sp.csr_matrix(program.q)
        self._q_map = q_tensor[:n_var]
        # Objective 1/2 x^T P x: OSQP takes the upper triangle.
        p_tensor = sp.csr_matrix(program.P) if program.P is not None else sp.csr_matrix((n_var * n_var, 1))
        p_tensor.eliminate_zeros()
        nonzero = np.flatnonzero(np.diff(p_tensor.indptr))
        row, col = nonzero % n_var, nonzero // n_var
        upper = row <= col
        self._p_map, self.p_pattern = _rows_to_csc(p_tensor, row[upper], col[upper], n_var, n_var,
                                                   nonzero[upper], np.ones(int(upper.sum())))
        # a P no parameter touches is set once
        self._p_varies = self._p_map[:, :-1].nnz > 0
        # one mat-vec gives everything: [Px; Ax; q; u; l of the two-sided rows] = map @ theta
        blocks = [self._p_map, self._a_map, self._q_map, self._u_map, self._l_map]
        ends = np.cumsum([b.shape[0] for b in blocks])
        self._map = sp.csr_matrix(sp.vstack(blocks))
        self._cuts = [slice(start, end) for start, end in zip(np.r_[0, ends[:-1]], ends)]

        self.settings = dict(verbose=False, **settings)
        self._initial_theta = self.theta.copy()
        self._setup_solver()

    def _setup_solver(self) -> None:
        """A new OSQP workspace on the data at the initial theta (the parameters' values at construction)."""
        self.theta = self._initial_theta.copy()
        px, ax, q, lower, upper_bound = self._data()
        self.solver = osqp.OSQP()
        self.solver.setup(_csc32(self._with(self.p_pattern, px)), q, _csc32(self._with(self.a_pattern, ax)),
                          lower, upper_bound, **self.settings)
        self.status = "unsolved"
        self.x = np.zeros(self.n_var)
        self.y = np.zeros(self.n_con)
        self.iterations = 0
        self.update_ms = 0.0
        self.solve_ms = 0.0

    def clone(self) -> ParametricOSQP:
        """A second solver of the same problem, as if newly built: the canonical maps shared (they are
        read-only), its own theta, OSQP workspace and solution. Costs one OSQP setup, not the
        canonicalisation (a few ms against 0.2-0.3 s)."""
        twin = copy.copy(self)
        twin._setup_solver()
        return twin

    @staticmethod
    def _with(pattern: sp.csc_matrix, data: np.ndarray) -> sp.csc_matrix:
        out = pattern.copy()
        out.data = data
        return out

    def set(self, parameter: cp.Parameter, value) -> None:
        """Write a parameter's value into theta (column-major, as CVXPY flattens it)."""
        where, shape = self._slices[parameter.id]
        value = np.asarray(value, dtype=float)
        if value.shape != shape:
            raise ValueError(f"parameter {parameter.name()} has shape {shape}, got {value.shape}")
        self.theta[where] = value.reshape(-1, order="F")

    def put(self, parameter: cp.Parameter, value: np.ndarray) -> None:
        """:meth:`set` without the checks, for a float array of the parameter's shape (the hot path)."""
        self.theta[self._slices[parameter.id][0]] = value.ravel(order="F")

    def sync(self) -> None:
        """Copy theta into the problem's ``cp.Parameter`` s (for a ``problem.solve`` on the same data)."""
        for parameter in self._parameters:
            where, shape = self._slices[parameter.id]
            parameter.value = self.theta[where].reshape(shape, order="F")

    def _data(self):
        values = self._map @ self.theta
        p, a, q, u, l_two_sided = (values[cut] for cut in self._cuts)
        lower = np.where(self._is_eq, u, -_OSQP_INFINITY)
        lower[self._l_rows] = l_two_sided
        return p, a, q, lower, np.minimum(u, _OSQP_INFINITY)

    def data(self) -> dict[str, sp.csc_matrix | np.ndarray]:
        """OSQP's data at the current theta: P (upper triangle), q, A, l, u."""
        px, ax, q, lower, upper = self._data()
        return {"P": self._with(self.p_pattern, px), "q": q, "A": self._with(self.a_pattern, ax),
                "l": lower, "u": upper}

    def reset_warm_start(self) -> None:
        """Start the next solve from zero (OSQP otherwise starts from its last solution)."""
        self.solver.warm_start(x=np.zeros(self.n_var), y=np.zeros(self.n_con))

    def fresh(self) -> None:
        """A new OSQP workspace, as built: no solution and no step size (rho) adapted by earlier solves, so
        what comes next does not depend on what was solved before. The parameters go back to their values
        at construction too: put this step's before the next :meth:`solve`."""
        self._setup_solver()

    def solve(self) -> str:
        """Update OSQP's data from theta, solve, and return its status ("solved" on success).

        Calls the osqp extension object behind ``osqp.OSQP`` (``update_data_vec``,
        ``update_data_mat``, ``solve``) as ``OSQP.update`` and ``OSQP.solve`` do,
        without their per-call bookkeeping (derivative caches, an info namespace):
        this is the raw OSQP call the benchmark's floor times as well.
        """
        start = time.perf_counter()
        px, ax, q, lower, upper = self._data()
        raw = self.solver._solver
        raw.update_data_vec(q=q, l=lower, u=upper)
        raw.update_data_mat(P_x=px if self._p_varies else None, P_i=None, A_x=ax, A_i=None)
        middle = time.perf_counter()
        raw.solve()
        end = time.perf_counter()
        self.update_ms, self.solve_ms = 1e3 * (middle - start), 1e3 * (end - middle)
        info = raw.info
        self.status = str(info.status)
        self.iterations = int(info.iter)
        if self.status == "solved":
            self.x, self.y = raw.solution.x, raw.solution.y
        return self.status

    def solve_with(self, solver: str) -> str:
        """Solve the same data (this theta) with another CVXPY solver (e.g. ``"CLARABEL"``) through the
        problem itself, and take its solution as the last one (:meth:`value` reads it). Returns "solved",
        or the other solver's status or error (the last solution is then unchanged)."""
        self.sync()
        try:
            self.problem.solve(solver=solver)
        except cp.error.SolverError as error:
            return f"{solver} failed: {error}"
        if self.problem.status != cp.OPTIMAL:
            return f"{solver} {self.problem.status}"
        x = np.zeros(self.n_var)
        for variable in self.problem.variables():
            col, size, _ = self._variables[variable.id]
            x[col:col + size] = np.asarray(variable.value, dtype=float).reshape(-1, order="F")
        self.x, self.y = x, np.zeros(self.n_con)
        return "solved"

    def value(self, variable: cp.Variable) -> np.ndarray:
        """A variable's value in the last solution, shaped like the variable."""
        col, size, shape = self._variables[variable.id]
        return self.x[col:col + size].reshape(shape, order="F")


# -- eq. (7) in joint space ---------------------------------------------------------------------
