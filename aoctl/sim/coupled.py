"""The integrator's block path when the DM is not the identity in the measured space.

With the true DM seen through M = CM G S_true (``model_errors.py``) and optical gains og
(``og_curve.py``), the measured residual of the n controlled modes is

    y(j) = og . R (m_ol(j) - M (w0 c[j - n0] + w1 c[j - n0 - 1])),   R = [I | A_n],

and the modal integrator c[j] = k c[j-1] + g y(j) couples the modes. The uncontrolled
ones only leak (their gains are 0), so with c = [c_n, c_r] and P(z) = w0 z^-n0 +
w1 z^-(n0+1):

    c_n[j] = k c_n[j-1] - B P(z) c_n + G u(j),    B = G R M[:, :n],   G = diag(g og),
    u(j) = R (m_ol(j) - M[:, n:] P(z) c_r).

Diagonalising B = V L V^-1 (complex in general) makes z = V^-1 c_n obey one scalar IIR
filter per mode, (1 - k z^-1 + L_i P(z)) z_i = (V^-1 G u)_i, run from the initial
conditions V^-1 c_n[past] (``iir_rows``: chunks of 40 frames, each one batched product
with the filter's impulse response, chained by their last outputs); then c_n = Re(V z).
The measurement follows from the integrator's law, og . y = (c_n[j] - k c_n[j-1]) / g.
Exact (to rounding, amplified by the condition number of V) for a leak that is the same on
every mode (the integrator's); the eigen-decomposition is kept until og changes (the loop
holds og to 5 %, ``loop.OG_HOLD``). A B close to a multiple of the identity (a common DM
gain error alone) has nearly degenerate eigenvalues and an ill-conditioned V: beyond
``MAX_CONDITION`` the loop steps frame by frame instead (``run_coupled_integrator``
returns False).
"""

from __future__ import annotations

import numpy as np

#: the largest 1-norm condition number of V accepted (rounding grows by at most this)
MAX_CONDITION = 1e6


class ModalCoupling:
    """B = G R M_n and its eigen-decomposition, cached per (modes, gains).

    B is real, so its complex eigenvalues come in conjugate pairs whose z are conjugate for a
    real input: only one of each pair is filtered (Im L >= 0) and counts twice in
    c = Re(V z). The transforms are kept as real matrices so that both products are single
    real GEMMs: [Re; Im] of V^-1 (rows of the kept eigenvalues) and the matching weighted
    V (2 for a pair, 1 for a real eigenvalue).
    """

    def __init__(self) -> None:
        self._key: tuple | None = None
        self._eig: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._rm: dict[int, np.ndarray] = {}
        self._plan_key: bytes | None = None
        self._in_key: tuple | None = None
        self._in = np.zeros((0, 0))
        self._plan: tuple[np.ndarray, np.ndarray] | None = None

    def reduced(self, M: np.ndarray, A_n: np.ndarray | None) -> np.ndarray:
        """R M (n x n_max), R = [I | A_n]: the measured controlled modes per commanded mode,
        kept per n."""
        n = M.shape[0] if A_n is None else A_n.shape[0]
        if n not in self._rm:
            self._rm[n] = M if A_n is None else M[:n] + A_n @ M[n:]
        return self._rm[n]

    def input_map(self, key: tuple, g: np.ndarray, to_z: np.ndarray, A_n: np.ndarray | None,
                  RM_rest: np.ndarray) -> np.ndarray:
        """(2 k, inputs): [Re; Im] V^-1 G [I | A_n | -R M_r], applied to [m | P(z) c_r] it
        gives V^-1 G u; kept with the decomposition (``key``)."""
        if self._in_key != key:
            G = to_z.T * g
            self._in = G if A_n is None else np.ascontiguousarray(
                np.hstack([G, G @ A_n, -(G @ RM_rest)]))
            self._in_key = key
        return self._in

    def plan(self, acl: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``iir_plan(acl)``, kept until the closed-loop filters change."""
        key = acl.tobytes()
        if self._plan_key != key:
            self._plan, self._plan_key = iir_plan(acl), key
        return self._plan

    def decomposition(self, B: np.ndarray, key: tuple
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """(L_kept, to_z, from_z) of B, recomputed only when ``key`` changes; None if V is
        ill-conditioned (see ``MAX_CONDITION``).

        ``to_z`` (n, 2 k): x @ to_z = [Re, Im] of V^-1 x for the k kept eigenvalues;
        ``from_z`` (2 k, n): [Re z, Im z] @ from_z = Re(V z) summed over all eigenvalues.
        """
        if key != self._key:
            L, V = np.linalg.eig(B)
            Vi = np.linalg.inv(V)
            self._key = key
            if np.linalg.norm(V, 1) * np.linalg.norm(Vi, 1) >= MAX_CONDITION:
                self._eig = None
                return None
            tol = 1e-12 * max(1.0, float(np.abs(L).max()))
            keep = L.imag >= -tol
            # a pair's partner has Im < 0; a real eigenvalue (|Im| <= tol) is kept alone
            weight = np.where(np.abs(L.imag[keep]) > tol, 2.0, 1.0)
            Vi_k, V_k = Vi[keep], V[:, keep] * weight
            to_z = np.hstack([Vi_k.real.T, Vi_k.imag.T])
            from_z = np.vstack([V_k.real.T, -V_k.imag.T])
            self._eig = (L[keep], np.ascontiguousarray(to_z), np.ascontiguousarray(from_z))
        return self._eig


#: frames per chunk of the block IIR (``iir_columns``): the within-chunk response is one
#: batched product, the chunks are chained by their last outputs
SCAN_FRAMES = 40


def iir_plan(acl: np.ndarray, c: int = SCAN_FRAMES) -> tuple[np.ndarray, np.ndarray]:
    """The filters x_i = u_i / acl_i(z) (acl[:, 0] == 1) over ``c`` frames.

    Returns H^T (k, c, c), the zero-state response of a chunk (H lower-triangular
    Toeplitz of the impulse response), and Phi (k, c, N), the response to unit initial
    values x[-1], ..., x[-N]; both from the recursion itself, run once per filter set.
    """
    k, N = acl.shape[0], acl.shape[1] - 1
    a = acl[:, 1:]
    # columns 0..N-1: x[-1-m] = 1 and no input; column N: the impulse from rest
    x = np.zeros((N + c, k, N + 1), dtype=np.result_type(acl, float))
    for m in range(N):
        x[N - 1 - m, :, m] = 1.0
    x[N, :, N] = 1.0
    for t in range(c):
        for d in range(1, N + 1):
            x[N + t] -= a[:, d - 1, None] * x[N + t - d]
    h = x[N:, :, N].T  # (k, c)
    lag = np.arange(c)[:, None] - np.arange(c)[None, :]  # t - s
    H = np.where(lag[None] >= 0, h[:, np.clip(lag, 0, None)], 0.0)  # (k, t, s)
    return np.ascontiguousarray(np.swapaxes(H, 1, 2)), np.ascontiguousarray(
        x[N:, :, :N].transpose(1, 0, 2))


def iir_columns(u: np.ndarray, acl: np.ndarray, past: np.ndarray,
                plan: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """Column i: acl_i(z) x_i = u_i (numerator 1), from x[-1], x[-2], ... in ``past`` rows."""
    return iir_rows(np.ascontiguousarray(u.T), past, iir_plan(acl) if plan is None else plan).T


def iir_rows(u: np.ndarray, past: np.ndarray, plan: tuple[np.ndarray, np.ndarray]
             ) -> np.ndarray:
    """Row i of ``u`` (k, T) through the filter i of ``plan = iir_plan(acl)``; ``past`` rows
    x[-1], x[-2], ... (N, k).

    Chunks of ``SCAN_FRAMES``: x = (zero-state response, one batched product over all
    chunks) + Phi (the chunk's start values, the previous chunk's last N outputs), the
    chunks chained in order. The same sums as the recursion, in another order (to
    rounding).
    """
    Ht, Phi = plan
    k, T = u.shape
    c, N = Ht.shape[1], Phi.shape[2]
    n_chunks = -(-T // c)
    dtype = np.result_type(u, Ht)
    if n_chunks * c == T and u.dtype == dtype and u.flags.c_contiguous:
        X = u
    else:
        X = np.zeros((k, n_chunks * c), dtype=dtype)
        X[:, :T] = u
    Z = np.matmul(X.reshape(k, n_chunks, c), Ht)  # (k, chunk, frame in chunk)
    s = np.ascontiguousarray(past.T[:, :, None], dtype=Z.dtype)  # (k, N, 1): x[-1], x[-2], ...
    for q in range(n_chunks):
        Z[:, q] += np.matmul(Phi, s)[:, :, 0]
        s = np.ascontiguousarray(Z[:, q, : -N - 1 : -1, None])
    return Z.reshape(k, n_chunks * c)[:, :T]


def run_coupled_integrator(
    m: np.ndarray, C: np.ndarray, Y: np.ndarray, lo: int, hi: int, delay: tuple[int, float, float],
    gains: np.ndarray, leak_poly: np.ndarray, M: np.ndarray, A_n: np.ndarray | None,
    og: np.ndarray | None, cache: ModalCoupling, key: tuple,
) -> bool:
    """Frames lo..hi-1 of a modal integrator under M (and og): fills C and Y in place.

    Returns False, having written nothing, when B cannot be diagonalised safely.

    ``C`` rows are c[start - n0 - 1 + row] as in ``ClosedLoop._block``; ``gains`` (n,) the
    controlled modes' g_i, ``leak_poly`` the common A(z) = [1, -k] of every mode; ``A_n``
    the reduction of the uncontrolled modes' measurements (None when all are controlled).
    """
    n0, w0, w1 = delay
    n = gains.size
    nm = C.shape[1]
    T = hi - lo
    past = C[lo : lo + n0 + 1][::-1]
    new = slice(n0 + 1 + lo, n0 + 1 + hi)
    leak = -leak_poly[1] if leak_poly.size > 1 else 0.0
    RM = cache.reduced(M, A_n)  # (n, nm)
    g = gains if og is None else gains * og[:n]
    eig = cache.decomposition(g[:, None] * RM[:, :n], key)
    if eig is None:
        return False
    L, to_z, from_z = eig
    k = L.size
    if n < nm:  # uncontrolled modes only leak
        r_prev = C[n0 + lo, n:]
        C[new, n:] = r_prev[None, :] * leak ** np.arange(1, T + 1)[:, None]
        p_rest = w0 * C[lo + 1 : hi + 1, n:] + w1 * C[lo:hi, n:]
        # u = inputs @ [I | A_n | -R M_r]^T; uncontrolled modes never commanded (at rest:
        # the integrator's own) add nothing, so their columns are left out
        inputs = np.hstack([m[lo:hi], p_rest]) if p_rest.any() else m[lo:hi]
    else:
        inputs = m[lo:hi]
    acl = np.zeros((k, max(leak_poly.size, n0 + 2)), dtype=complex)
    acl[:, : leak_poly.size] = leak_poly
    acl[:, n0] += L * w0
    acl[:, n0 + 1] += L * w1
    # (2 k, T): [Re; Im] of V^-1 G u, frames along rows, in one product from the inputs
    in_map = cache.input_map(key, g, to_z, A_n, RM[:, n:])
    uz = np.dot(in_map[:, : inputs.shape[1]], inputs.T)
    pz = past[:, :n] @ to_z
    z = iir_rows(uz[:k] + 1j * uz[k:], pz[:, :k] + 1j * pz[:, k:], cache.plan(acl))
    C[new, :n] = np.concatenate([z.real, z.imag]).T @ from_z
    if np.all(gains != 0) and leak_poly.size <= n0 + 2:
        # the integrator's own law A(z) c = g Y gives the measurement without the product
        # u - R M P(z) c (the same number to rounding: no n x n product per frame)
        law = leak_poly[0] * C[new, :n]
        for d in range(1, leak_poly.size):
            law += leak_poly[d] * C[n0 + 1 + lo - d : n0 + 1 + hi - d, :n]
        law /= gains
        Y[lo:hi, :n] = law
        return True
    u = m[lo:hi, :n] + (m[lo:hi, n:] @ A_n.T - p_rest @ RM[:, n:].T if n < nm else 0.0)
    p_n = w0 * C[lo + 1 : hi + 1, :n] + w1 * C[lo:hi, :n]
    y = u - p_n @ RM[:, :n].T
    Y[lo:hi, :n] = y if og is None else y * og[:n]
    return True
