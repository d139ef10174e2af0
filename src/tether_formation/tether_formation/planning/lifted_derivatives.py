"""Exact sparse derivatives of a collocation NLP, assembled point by point.

A Hermite-Simpson NLP is nonlinear only through a few outputs of the model at each
collocation point (the state derivatives, the third tether's length, the integrand of the
cost). With those point outputs ``phi`` and the time scale ``s`` (the free final time, an
NLP parameter or a constant) taken as symbols of their own, the constraints and the cost
have the *lifted* form

    g = A v + a s + (B0 + s B1) phi + g0,      f = c' v + c_s s + (b0 + s b1)' phi + f0,

with ``v`` the decision variables other than ``s`` (the defects and the cost scale their
outputs with the interval length, the path constraints do not). So, with ``D`` the
block-diagonal Jacobian of the point outputs and ``z_p`` the variables of point ``p``,

    dg/dv = A + (B0 + s B1) D,             dg/ds = a + B1 phi,
    d2L/dv2 = sum_p d2(k_p' phi_p)/dz_p2,  d2L/ds dv = k1' D,
    k = k0 + s k1,  k_i = B_i' lam_g + sigma b_i.

CasADi differentiates the whole graph instead, colouring it and sweeping it once per
colour: at 100 intervals of the spin-up its Hessian of the mapped MX graph took 18.5 ms
an evaluation, that of the expanded SX graph 2.0 ms but a second to build. Here each
point's derivatives are small SX functions mapped over the points (2.5 ms, built in
0.08 s), and constant sparse matrices found once from the lifted form scatter them into
place. The form is checked at a random point when it is built: constraints or a cost
outside it are refused, not differentiated wrongly.
"""

from __future__ import annotations

from dataclasses import dataclass
import os

import casadi as ca
import numpy as np
import scipy.sparse as sp

from ..dynamics.compiled import external


@dataclass(frozen=True)
class PointGroup:
    """Collocation points whose outputs one function gives.

    Attributes
    ----------
    function : casadi.Function
        SX function of the point's variables ``z`` (nz,) to its outputs ``phi`` (nphi,);
        with ``parameters``, of ``z`` and those NLP parameters (the same at every point,
        and not differentiated: they are not variables).
    indices : numpy.ndarray
        Integer array (nz, points): where each point's ``z`` lies in the decision vector.
    parameters : numpy.ndarray or None
        Where the function's second input lies in the NLP parameter vector.
    """

    function: ca.Function
    indices: np.ndarray
    parameters: np.ndarray | None = None

    @property
    def points(self) -> int:
        """Number of points."""
        return int(self.indices.shape[1])

    @property
    def size(self) -> int:
        """Number of outputs of all points (``phi`` is laid out point after point)."""
        return int(self.function.numel_out(0)) * self.points


class LiftedFormError(ValueError):
    """The constraints or the cost are not of the lifted form."""


def _sparse(dm: ca.DM) -> sp.csc_matrix:
    """Return a CasADi matrix as a scipy CSC matrix without stored zeros."""
    out = sp.csc_matrix(dm.sparse())
    out.eliminate_zeros()
    return out


def _to_dm(matrix: sp.spmatrix) -> ca.DM:
    """Return a scipy sparse matrix as a CasADi DM of the same sparsity."""
    m = sp.csc_matrix(matrix)
    m.sort_indices()
    pattern = ca.Sparsity(m.shape[0], m.shape[1], m.indptr.tolist(), m.indices.tolist())
    return ca.DM(pattern, m.data)


def _ragged_columns(matrix: sp.csc_matrix, columns: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return (which entry of ``columns``, row, value) of every nonzero in those columns."""
    starts, stops = matrix.indptr[columns], matrix.indptr[columns + 1]
    counts = stops - starts
    owner = np.repeat(np.arange(columns.size), counts)
    within = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    taken = np.repeat(starts, counts) + within
    return owner, matrix.indices[taken], matrix.data[taken]


def _per_point(points: int, rows: np.ndarray, cols: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return a point's entries' local rows and columns repeated over the points.

    With them, each entry's flat index in the mapped output (point after point).
    """
    return np.tile(rows, points), np.tile(cols, points), np.arange(points * rows.size)


class _Pattern:
    """A sparsity pattern gathered from (row, col) contributions, summed where they meet."""

    def __init__(self, rows: int, cols: int, parts: list[tuple[np.ndarray, np.ndarray]]
                 ) -> None:
        self.rows = rows
        keys = [c.astype(np.int64) * rows + r for r, c in parts]
        self.keys = np.unique(np.concatenate(keys)) if keys else np.zeros(0, np.int64)
        counts = np.bincount(self.keys // rows, minlength=cols)
        colind = np.concatenate([[0], np.cumsum(counts)])
        self.sparsity = ca.Sparsity(rows, cols, colind.tolist(),
                                    (self.keys % rows).tolist())

    @property
    def nnz(self) -> int:
        """Number of nonzeros."""
        return int(self.keys.size)

    def position(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """Return where the entries (rows, cols) lie among the nonzeros (CSC order)."""
        return np.searchsorted(self.keys, cols.astype(np.int64) * self.rows + rows)

    def scatter(self, rows: np.ndarray, cols: np.ndarray, source: np.ndarray,
                values: np.ndarray, size: int) -> ca.DM:
        """Return the matrix taking ``size`` source values to the nonzeros.

        Entry ``source[i]`` of the source adds ``values[i]`` times itself to the nonzero
        at (rows[i], cols[i]).
        """
        m = sp.coo_matrix((values, (self.position(rows, cols), source)),
                          shape=(self.nnz, size))
        return _to_dm(m)


@dataclass
class _GroupDerivatives:
    """The SX derivatives of one point group and where their nonzeros go."""

    group: PointGroup
    outputs: ca.Function  # z -> phi
    jac: ca.Function      # z -> nonzeros of dphi/dz
    jac_rows: np.ndarray  # output row of each of those nonzeros
    jac_cols: np.ndarray  # local column (variable) of each
    hess: ca.Function     # z, k -> nonzeros of triu d2(k' phi)/dz2
    hess_rows: np.ndarray
    hess_cols: np.ndarray
    grad: ca.Function     # z, k -> d(k' phi)/dz (dense)

    @classmethod
    def of(cls, group: PointGroup) -> '_GroupDerivatives':
        # Every NLP of a problem kind (each grid, each refinement round) has the same
        # point functions: derive and compile them once per process (with or without the
        # compiler, which TF_NO_COMPILE can switch off).
        key = (group.function.serialize(), os.environ.get('TF_NO_COMPILE') == '1')
        if key not in _POINT_DERIVATIVES:
            _POINT_DERIVATIVES[key] = _point_derivatives(group.function)
        return cls(group, *_POINT_DERIVATIVES[key])


_POINT_DERIVATIVES: dict[tuple[str, bool], tuple] = {}


def _point_derivatives(phi_fn: ca.Function) -> tuple:
    """Return a point function and its derivatives, in the order of _GroupDerivatives.

    A second input of ``phi_fn`` (parameters) is the last input of each derivative.
    """
    z = ca.SX.sym('z', phi_fn.size1_in(0))
    k = ca.SX.sym('k', phi_fn.size1_out(0))
    q = [ca.SX.sym('q', phi_fn.size1_in(1))] if phi_fn.n_in() > 1 else []
    phi = phi_fn(z, *q)
    jac = ca.jacobian(phi, z)
    weighted = ca.dot(k, phi)
    hess = ca.triu(ca.hessian(weighted, z)[0])
    jr, jc = (np.asarray(a) for a in jac.sparsity().get_triplet())
    hr, hc = (np.asarray(a) for a in hess.sparsity().get_triplet())
    # Compiled to C (when a compiler is there): evaluated at every point of every
    # iteration, they are most of an iteration's work on CasADi's virtual machine.
    return (external(phi_fn),
            external(ca.Function('point_jac', [z, *q], [ca.vertcat(*jac.nonzeros())])),
            jr, jc,
            external(ca.Function('point_hess', [z, k, *q], [ca.vertcat(*hess.nonzeros())])),
            hr, hc,
            external(ca.Function('point_grad', [z, k, *q], [ca.gradient(weighted, z)])))


class LiftedDerivatives:
    """The Jacobian of the constraints and the Hessian of the Lagrangian of a lifted NLP.

    Parameters
    ----------
    lifted : casadi.Function
        SX function ``(v, s, phi) -> (g, f)``: the constraints and the cost in terms of
        the decision variables ``v`` other than ``s``, the time scale ``s`` and the point
        outputs ``phi`` (the groups' outputs one after the other, point after point).
    groups : list of PointGroup
        The collocation points and their output functions.
    n_w : int
        Size of the decision vector: ``v``, then ``s`` when it is a decision variable.
    scale : str or float
        Where ``s`` comes from: 'decision' (the last decision variable), 'parameter' (the
        first NLP parameter) or its constant value.
    n_p : int
        Size of the NLP parameter vector.

    Raises
    ------
    LiftedFormError
        When ``lifted`` is not of the lifted form (affine in ``v`` and ``phi``, with ``s``
        entering only as ``a s + s B1 phi``), checked at a random point.
    """

    def __init__(self, lifted: ca.Function, groups: list[PointGroup], n_w: int,
                 scale: str | float, n_p: int = 0) -> None:
        self.groups = groups
        self.n_w, self.n_p, self.scale = n_w, n_p, scale
        n_v = lifted.numel_in(0)
        n_phi = sum(g.size for g in groups)
        if lifted.numel_in(2) != n_phi:
            raise ValueError(f'the lifted function takes {lifted.numel_in(2)} point outputs, '
                             f'the groups give {n_phi}')
        if n_v != n_w - (scale == 'decision'):
            raise ValueError(f'{n_v} lifted variables do not fit {n_w} decision variables')
        self.n_v, self.n_phi = n_v, n_phi
        self._extract(lifted)
        self._parts = [_GroupDerivatives.of(g) for g in groups]
        self._build_jacobian()
        self._build_hessian()

    # ------------------------------------------------------------------ lifted form
    def _extract(self, lifted: ca.Function) -> None:
        """Find the matrices of the lifted form from ``lifted``, and check the form."""
        n_v, n_phi = self.n_v, self.n_phi
        v, s, phi = ca.SX.sym('v', n_v), ca.SX.sym('s'), ca.SX.sym('phi', n_phi)
        g, f = lifted(v, s, phi)
        inputs = ca.vertcat(v, s, phi)
        terms = ca.Function('terms', [inputs], [g, ca.jacobian(g, inputs), f,
                                                ca.jacobian(f, inputs)])

        def at(s_value: float) -> tuple:
            point = np.zeros(n_v + 1 + n_phi)
            point[n_v] = s_value
            g_at, jg, f_at, jf = terms(point)
            return np.asarray(g_at).ravel(), _sparse(jg), float(f_at), _sparse(jf)

        # At v = 0, phi = 0: dg/dv = A, dg/ds = a, dg/dphi = B0 + s B1, g = a s + g0.
        g_0, jg_0, f_0, jf_0 = at(0.0)
        _, jg_1, _, jf_1 = at(1.0)
        self.A, self.a = jg_0[:, :n_v], jg_0[:, n_v].toarray().ravel()
        self.B0 = jg_0[:, n_v + 1:]
        self.B1 = jg_1[:, n_v + 1:] - self.B0
        self.B1.eliminate_zeros()
        self.c, self.c_s = jf_0[:, :n_v].toarray().ravel(), float(jf_0[0, n_v])
        self.b0 = jf_0[:, n_v + 1:].toarray().ravel()
        self.b1 = jf_1[:, n_v + 1:].toarray().ravel() - self.b0
        self.g0, self.f0 = g_0, f_0
        self.n_g = self.A.shape[0]
        rng = np.random.default_rng(12345)
        vr, pr = rng.standard_normal(n_v), rng.standard_normal(n_phi)
        sr = 1.0 + rng.random()
        g_r, _, f_r, _ = terms(np.concatenate([vr, [sr], pr]))
        g_r, f_r = np.asarray(g_r).ravel(), float(f_r)
        g_lin = self.A @ vr + self.a * sr + (self.B0 + sr * self.B1) @ pr + self.g0
        f_lin = self.c @ vr + self.c_s * sr + (self.b0 + sr * self.b1) @ pr + self.f0
        scale = 1.0 + np.abs(g_r)
        if not (np.all(np.abs(g_r - g_lin) <= 1e-9 * scale)
                and abs(f_r - f_lin) <= 1e-9 * (1.0 + abs(f_r))):
            worst = int(np.argmax(np.abs(g_r - g_lin) / scale))
            raise LiftedFormError(
                'the constraints or the cost are not affine in the variables and the point '
                'outputs, with the time scale a factor of the outputs only (constraint '
                f'{worst}: {g_r[worst]:.6g} against {g_lin[worst]:.6g}; cost {f_r:.6g} '
                f'against {f_lin:.6g})')

    # ------------------------------------------------------------------ patterns
    def _build_jacobian(self) -> None:
        A = sp.coo_matrix(self.A)
        parts_rc = [(A.row, A.col)]
        # Per matrix B0, B1 and group: (global rows, global cols, d index, B value).
        contrib: dict[int, list] = {0: [], 1: []}
        phi_offset = d_offset = 0
        for part in self._parts:
            group = part.group
            n_out = group.function.size1_out(0)
            out_row, local_col, flat = _per_point(group.points, part.jac_rows, part.jac_cols)
            point = flat // part.jac_rows.size
            q = phi_offset + point * n_out + out_row          # global output index
            col = group.indices[local_col, point]             # global variable
            for which, b in enumerate((self.B0, self.B1)):
                owner, g_row, value = _ragged_columns(b, q)
                contrib[which].append((g_row, col[owner], d_offset + flat[owner], value))
                parts_rc.append((g_row, col[owner]))
            phi_offset += group.size
            d_offset += flat.size
        self._n_d = d_offset
        # Every point's variables, point after point: where a per-point gradient goes.
        self._point_vars = np.concatenate([g.indices.ravel(order='F') for g in self.groups])
        free = self.scale == 'decision'
        if free:
            used = np.flatnonzero((self.a != 0.0) | (np.diff(self.B1.tocsr().indptr) > 0))
            self._tf_rows = used
            parts_rc.append((used, np.full(used.size, self.n_w - 1)))
        pattern = _Pattern(self.n_g, self.n_w, parts_rc)
        j0 = np.zeros(pattern.nnz)
        np.add.at(j0, pattern.position(A.row, A.col), A.data)
        self._jac_pattern, self._j0 = pattern, ca.DM(j0)
        self._jac_scatter = []
        for which in (0, 1):
            rows, cols, src, val = (np.concatenate(x) for x in zip(*contrib[which]))
            self._jac_scatter.append(pattern.scatter(rows, cols, src, val, self._n_d))
        if free:
            self._tf_scatter = pattern.scatter(
                self._tf_rows, np.full(self._tf_rows.size, self.n_w - 1),
                self._tf_rows, np.ones(self._tf_rows.size), self.n_g)

    def _build_hessian(self) -> None:
        parts_rc, hess_src = [], []
        h_offset = 0
        free = self.scale == 'decision'
        for part in self._parts:
            group = part.group
            lr, lc, flat = _per_point(group.points, part.hess_rows, part.hess_cols)
            point = flat // part.hess_rows.size
            r, c = group.indices[lr, point], group.indices[lc, point]
            lo, hi = np.minimum(r, c), np.maximum(r, c)
            parts_rc.append((lo, hi))
            hess_src.append((lo, hi, h_offset + flat))
            h_offset += flat.size
        var = self._point_vars
        tf_col = np.full(var.size, self.n_w - 1)
        if free:
            # d2L/ds dz: the gradients of k1_p' phi_p, an entry per variable of each point.
            parts_rc.append((var, tf_col))
        pattern = _Pattern(self.n_w, self.n_w, parts_rc)
        self._hess_pattern = pattern
        rows, cols, src = (np.concatenate(x) for x in zip(*hess_src))
        self._hess_scatter = pattern.scatter(rows, cols, src, np.ones(src.size), h_offset)
        ones, sources = np.ones(var.size), np.arange(var.size)
        if free:
            self._grad_scatter = pattern.scatter(var, tf_col, sources, ones, var.size)
        self._to_v = _to_dm(sp.coo_matrix((ones, (var, sources)), shape=(self.n_v, var.size)))
        # k = k0 + s k1, k_i = B_i' lam_g + sigma b_i: the weight of every point output in
        # the Lagrangian.
        self._weights = [_to_dm(sp.hstack([b.T, sp.csc_matrix(c[:, None])]))
                         for b, c in ((self.B0, self.b0), (self.B1, self.b1))]

    # ------------------------------------------------------------------ functions
    def _symbols(self) -> tuple[ca.MX, ca.MX, ca.MX, list[tuple[ca.MX, ...]]]:
        """Return the decision vector, the parameters, the time scale, each group's inputs.

        A group's inputs are its points' variables (one column per point) and, when it
        has parameters, those (one column: the same at every point).
        """
        w = ca.MX.sym('w', self.n_w)
        p = ca.MX.sym('p', self.n_p)
        if self.scale == 'decision':
            s = w[self.n_w - 1]
        elif self.scale == 'parameter':
            s = p[0]
        else:
            s = ca.MX(float(self.scale))
        z = []
        for g in self.groups:
            zg = ca.reshape(w[g.indices.ravel(order='F').tolist()], g.indices.shape[0],
                            g.points)
            z.append((zg,) if g.parameters is None else (zg, p[g.parameters.tolist()]))
        return w, p, s, z

    def _outputs(self, z: list[tuple[ca.MX, ...]]) -> ca.MX:
        """Return the point outputs ``phi`` of every group, point after point."""
        return ca.vertcat(*[ca.vec(part.outputs.map(part.group.points)(*zg))
                            for part, zg in zip(self._parts, z)])

    def jacobian_function(self) -> ca.Function:
        """Return ``(w, p) -> (g, dg/dw)`` (the ``jac_g`` option of ``nlpsol``)."""
        w, p, s, z = self._symbols()
        d = ca.vertcat(*[ca.vec(part.jac.map(part.group.points)(*zg))
                         for part, zg in zip(self._parts, z)])
        phi = self._outputs(z)
        v = w[:self.n_v]
        b1_phi = ca.mtimes(_to_dm(self.B1), phi)
        g = (ca.mtimes(_to_dm(self.A), v) + ca.mtimes(_to_dm(self.B0), phi)
             + s * (self.a + b1_phi) + self.g0)
        nz = (self._j0 + ca.mtimes(self._jac_scatter[0], d)
              + s * ca.mtimes(self._jac_scatter[1], d))
        if self.scale == 'decision':
            nz += ca.mtimes(self._tf_scatter, self.a + b1_phi)
        return ca.Function('lifted_jac_g', [w, p], [g, ca.MX(self._jac_pattern.sparsity, nz)],
                           ['x', 'p'], ['g', 'jac_g_x'])

    def _by_group(self, z: list[tuple[ca.MX, ...]], k: ca.MX
                  ) -> list[tuple[_GroupDerivatives, tuple[ca.MX, ...], ca.MX]]:
        """Cut weights of every point output into (outputs, points) blocks per group."""
        out, offset = [], 0
        for part, zg in zip(self._parts, z):
            g = part.group
            out.append((part, zg, ca.reshape(k[offset:offset + g.size],
                                             g.function.size1_out(0), g.points)))
            offset += g.size
        return out

    def _point_gradients(self, z: list[tuple[ca.MX, ...]], k: ca.MX) -> ca.MX:
        """Return the gradients of ``k_p' phi_p`` of every point, point after point."""
        return ca.vertcat(*[ca.vec(part.grad.map(part.group.points)(zg[0], kg, *zg[1:]))
                            for part, zg, kg in self._by_group(z, k)])

    def gradient_function(self) -> ca.Function:
        """Return ``(w, p) -> (f, df/dw)`` (the ``grad_f`` option of ``nlpsol``)."""
        w, p, s, z = self._symbols()
        v = w[:self.n_v]
        f = ca.dot(self.c, v) + self.c_s * s + self.f0
        grad_v = ca.MX(self.c)
        if np.any(self.b0) or np.any(self.b1):
            phi = self._outputs(z)
            f += ca.dot(self.b0, phi) + s * ca.dot(self.b1, phi)
            k = ca.MX(self.b0) + s * self.b1
            grad_v += ca.mtimes(self._to_v, self._point_gradients(z, k))
            b1_phi = ca.dot(self.b1, phi)
        else:
            b1_phi = 0.0
        grad = ca.vertcat(grad_v, *([self.c_s + b1_phi] if self.scale == 'decision' else []))
        return ca.Function('lifted_grad_f', [w, p], [f, grad], ['x', 'p'], ['f', 'grad_f_x'])

    def hessian_function(self) -> ca.Function:
        """Return ``(w, p, sigma, lam_g) -> triu d2L/dw2`` (the ``hess_lag`` option)."""
        w, p, s, z = self._symbols()
        sigma = ca.MX.sym('lam_f')
        lam_g = ca.MX.sym('lam_g', self.n_g)
        duals = ca.vertcat(lam_g, sigma)
        k0, k1 = (ca.mtimes(m, duals) for m in self._weights)
        k = k0 + s * k1
        hess = [ca.vec(part.hess.map(part.group.points)(zg[0], kg, *zg[1:]))
                for part, zg, kg in self._by_group(z, k)]
        nz = ca.mtimes(self._hess_scatter, ca.vertcat(*hess))
        if self.scale == 'decision':
            nz += ca.mtimes(self._grad_scatter, self._point_gradients(z, k1))
        return ca.Function('lifted_hess_lag', [w, p, sigma, lam_g],
                           [ca.MX(self._hess_pattern.sparsity, nz)],
                           ['x', 'p', 'lam_f', 'lam_g'], ['triu_hess_gamma_x_x'])
