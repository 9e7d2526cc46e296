"""Row-wise numerics of the domains, whose result for one row never depends on how many rows there are.

Single and batched simulation must agree bit for bit (see :mod:`sb3_xdomain.envs.core`): every function here is
elementwise over rows, and the matrix-vector products of the linear domains are explicit column sums
(:func:`affine_rows`) instead of BLAS calls, whose summation order may depend on the batch size.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import scipy.linalg


def row_norm(x: np.ndarray) -> np.ndarray:
    """Euclidean norm of each row of ``x`` (shape ``(n, d)``): ``hypot`` folded over the columns in order."""
    if x.shape[1] == 1:
        return np.abs(x[:, 0])
    norm = np.hypot(x[:, 0], x[:, 1])
    for j in range(2, x.shape[1]):
        norm = np.hypot(norm, x[:, j], out=norm)
    return norm


def sin_cos(angle: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(sin θ, cos θ)`` elementwise from one tangent of the half angle, ``t = tan(θ/2)``:
    ``sin θ = 2t / (1 + t²)``, ``cos θ = (1 - t²) / (1 + t²)``.

    Why: numpy (2.x, x86-64) runs float64 ``tan`` through SIMD kernels but ``sin`` and ``cos`` through scalar
    code — one ``tan`` of 900 values costs about a third of one ``sin`` where measured (``python -m
    sb3_xdomain.benchmarks curves`` prints the comparison) — and the RK4 stages of the cart-poles need both for
    every row 16 times a step. Within 2 ulp of ``np.sin``/``np.cos`` (tested); at ``θ = ±π`` too, where ``t`` is
    large but finite.
    """
    t = np.tan(0.5 * angle)
    cos = t * t
    inverse = cos + 1.0
    np.divide(1.0, inverse, out=inverse)  # 1 / (1 + t²); in place: the arrays are small, the calls are the cost
    np.subtract(1.0, cos, out=cos)
    cos *= inverse
    t += t
    t *= inverse
    return t, cos


def affine_rows(x: np.ndarray, u: np.ndarray, columns: Sequence[tuple[int, int, np.ndarray]]) -> np.ndarray:
    """``x @ A.T + u @ B.T`` for each row, as an explicit sum over the columns of ``A`` and ``B``.

    :param x: states, shape ``(n, d)``; ``A`` is ``d x d``.
    :param u: actions, shape ``(n, m)``.
    :param columns: the nonzero columns, as ``(0, j, A[:, j:j+1])`` for state column ``j`` and
        ``(1, j, B[:, j:j+1])`` for action column ``j``, in summation order (see :func:`matrix_columns`).
    :return: shape ``(n, k)`` (a transposed view: the sums run along contiguous rows of length ``n``).

    Each entry is ``A[k, 0] x[i, 0] + A[k, 1] x[i, 1] + ...`` summed in the same order whatever ``n`` is,
    which a BLAS product does not promise.
    """
    sources = (x, u)
    acc: np.ndarray | None = None
    for source, j, coefficients in columns:
        term = coefficients * sources[source][:, j]
        if acc is None:
            acc = term
        else:
            acc += term
    if acc is None:  # A = 0 and B = 0
        return np.zeros_like(x)
    return acc.T


def matrix_columns(a: np.ndarray, b: np.ndarray) -> list[tuple[int, int, np.ndarray]]:
    """The nonzero columns of ``A`` then ``B``, in the form :func:`affine_rows` takes."""
    columns = [(0, j, a[:, j : j + 1].copy()) for j in range(a.shape[1]) if np.any(a[:, j])]
    columns += [(1, j, b[:, j : j + 1].copy()) for j in range(b.shape[1]) if np.any(b[:, j])]
    return columns


def discretize(a: np.ndarray, b: np.ndarray, dt: float, integrator: str) -> tuple[np.ndarray, np.ndarray]:
    """One-step matrices ``(A_d, B_d)`` of ``ẋ = A x + B u`` with ``u`` held constant over ``dt``.

    ``"exact"`` is the zero-order-hold solution ``[[A_d, B_d], [0, I]] = expm(dt [[A, B], [0, 0]])``
    (Van Loan's block trick); ``"rk4"`` is one classical Runge-Kutta step, i.e. the degree-4 Taylor polynomial
    of the exact map; ``"euler"`` is ``(I + dt A, dt B)``, the scheme of the authors' MATLAB code.
    """
    n, m = b.shape
    if integrator == "exact":
        block = np.zeros((n + m, n + m))
        block[:n, :n] = a * dt
        block[:n, n:] = b * dt
        expm = scipy.linalg.expm(block)
        return expm[:n, :n].copy(), expm[:n, n:].copy()
    if integrator == "euler":
        return np.eye(n) + dt * a, dt * b
    if integrator == "rk4":
        ad = np.eye(n)
        term = np.eye(n)
        bd = np.zeros((n, m))
        for k in range(1, 5):
            # term = (dt A)^(k-1) / (k-1)!; B_d collects dt (dt A)^(k-1) B / k!
            bd = bd + dt * term @ b / k
            term = term @ a * dt / k
            ad = ad + term
        return ad, bd
    raise ValueError(f"unknown integrator {integrator!r}; allowed: 'exact', 'rk4', 'euler'")


