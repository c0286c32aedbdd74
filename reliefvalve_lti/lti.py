"""Generic LTI and numeric helpers: frequency responses, phase wrapping, damping ratio,
bisection and the batched modal form.

Nothing here knows about valves.  The module imports only numpy; python-control is
imported inside the one function that needs it.  Every other module of the toolkit uses
these helpers instead of writing its own, so that one concept has one implementation:

========================  ===================================================================
helper                    what it is
========================  ===================================================================
:func:`frequency_response`  ``G(j w)`` of a SISO python-control system (complex ndarray)
:func:`wrap_phase_deg`      phase wrapped into (-180, 180] [deg]
:func:`damping_ratio`       ``zeta = -Re p / |p|``, ``0.0`` for a pole at the origin
:func:`bisect`              bracket the change of a boolean predicate, arithmetic midpoints
:func:`log_bisect`          the same with geometric midpoints (positive brackets)
:func:`modal_form`          poles and residues of ``C (sI - A)^-1 B``, batched over designs
========================  ===================================================================

Conventions
-----------
Damping ratio: ``zeta = -Re(p)/|p|`` [-]; a pole at the origin is marginally stable and has
``zeta = 0.0`` (not 1, not NaN).  A stable real pole has ``zeta = 1``, an unstable one
``zeta = -1``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["frequency_response", "wrap_phase_deg", "damping_ratio", "bisect", "log_bisect", "auto_levels",
           "ModalForm", "modal_form"]


def frequency_response(sys, omega) -> np.ndarray:
    """Complex frequency response ``G(j omega)`` of a SISO system.

    Evaluated by :func:`control.frequency_response` (Horner's rule on the polynomials of a
    transfer function, ``C (sI - A)^-1 B + D`` for a state-space system).

    Parameters
    ----------
    sys : control.TransferFunction or control.StateSpace
        SISO continuous-time system.
    omega : float or array_like
        Frequencies [rad/s], any order (python-control sorts them; the result follows
        the order given). ``0`` gives the DC gain.

    Returns
    -------
    ndarray
        Complex, shape ``(len(omega),)`` (a scalar ``omega`` gives shape ``(1,)``), in the
        unit of ``sys``.

    Examples
    --------
    >>> import control
    >>> G = control.tf([1.0], [1.0, 1.0])
    >>> H = frequency_response(G, [0.0, 1.0])
    >>> [complex(round(h.real, 12), round(h.imag, 12)) for h in H]
    [(1+0j), (0.5-0.5j)]
    """
    import control
    w = np.atleast_1d(np.asarray(omega, dtype=float)).ravel()
    if w.size == 0:
        return np.zeros(0, dtype=complex)
    order = np.argsort(w, kind="stable")
    resp = control.frequency_response(sys, w[order])
    data = np.asarray(resp.frdata, dtype=complex)
    if data.shape[:2] != (1, 1):
        raise ValueError(f"frequency_response: the system has {data.shape[0]} outputs and "
                         f"{data.shape[1]} inputs; a SISO system is needed")
    out = np.empty(w.size, dtype=complex)
    out[order] = data[0, 0]
    return out


def wrap_phase_deg(phase):
    """Wrap angles into (-180, 180] [deg].

    Parameters
    ----------
    phase : float or array_like
        Angles [deg].

    Returns
    -------
    ndarray
        ``180 - mod(180 - phase, 360)`` [deg].

    Examples
    --------
    >>> wrap_phase_deg([-180.0, 180.0, 190.0, -540.0]).tolist()
    [180.0, 180.0, -170.0, 180.0]
    """
    return 180.0 - np.mod(180.0 - np.asarray(phase), 360.0)


def damping_ratio(poles) -> np.ndarray:
    """Damping ratio of each pole, ``zeta = -Re(p)/|p|`` [-].

    A pole at the origin has ``zeta = 0.0`` (marginally stable); a stable real pole 1,
    an unstable real pole -1; negative means unstable.

    Parameters
    ----------
    poles : complex or array_like of complex
        Poles [rad/s].

    Returns
    -------
    ndarray
        Float, the shape of ``poles`` [-].

    Examples
    --------
    >>> damping_ratio([-3 + 4j, -2.0, 0.0, 1.0]).tolist()
    [0.6, 1.0, 0.0, -1.0]
    """
    p = np.asarray(poles, dtype=complex)
    wn = np.abs(p)
    nonzero = wn > 0
    return np.where(nonzero, -p.real / np.where(nonzero, wn, 1), 0.0)


def _bisect(f, lo, hi, n, at_lo, midpoint, until_resolution=False, levels=1, tol=None):
    if np.ndim(lo) == 0 and np.ndim(hi) == 0 and not until_resolution and levels == 1:
        f_lo = bool(f(lo)) if at_lo is None else bool(at_lo)
        for _ in range(int(n)):
            if tol is not None and not abs(hi - lo) > tol:
                break
            mid = midpoint(lo, hi)
            if bool(f(mid)) == f_lo:
                lo = mid
            else:
                hi = mid
        return lo, hi
    lo, hi = np.broadcast_arrays(np.asarray(lo, dtype=float), np.asarray(hi, dtype=float))
    f_lo = np.asarray(f(lo) if at_lo is None else at_lo, dtype=bool)
    if levels == "auto":     # the walk down runs in plain Python: worth it for a few brackets only
        levels = auto_levels(lo.size) if lo.size <= SPECULATION_MAX_BRACKETS else 1
    levels = int(levels)
    if levels < 1:
        raise ValueError(f"levels: {levels!r} must be at least 1")
    if levels == 1:
        for _ in range(int(n)):
            if tol is not None and np.all(~(np.abs(hi - lo) > tol)):
                break            # every bracket is within the tolerance
            mid = midpoint(lo, hi)
            if until_resolution and np.all((mid == lo) | (mid == hi)):
                break            # every bracket is down to adjacent floating-point numbers
            same = np.asarray(f(mid), dtype=bool) == f_lo
            lo = np.where(same, mid, lo)
            hi = np.where(same, hi, mid)
        return lo, hi
    scalar = lo.ndim == 0
    shape = lo.shape
    lo, hi, f_lo = lo.ravel(), hi.ravel(), np.broadcast_to(f_lo, shape).ravel()
    done = 0
    while done < int(n):
        k = min(levels, int(n) - done)
        edges = _midpoint_tree(lo, hi, k, midpoint)
        mids = np.concatenate([edges[1 << (k - j - 1)::1 << (k - j)] for j in range(k)], axis=0)
        same = np.asarray(f(mids.reshape((-1,) + shape)), dtype=bool).reshape(mids.shape) == f_lo
        # the walk down, in plain Python (a few brackets): level j's midpoints start at 2^j - 1
        E, S = edges.T.tolist(), same.T.tolist()
        paths, resolved, within = [], [until_resolution] * k, [tol is not None] * k
        for e, sm in zip(E, S):
            p, path = 0, []
            for j in range(k):
                path.append(p)
                a, b = e[p << (k - j)], e[(p + 1) << (k - j)]
                if resolved[j]:
                    m = e[(2 * p + 1) << (k - j - 1)]
                    resolved[j] = m == a or m == b
                if within[j]:
                    within[j] = not abs(b - a) > tol
                p = 2 * p + sm[(1 << j) - 1 + p]    # upper half when lo moves to the midpoint
            path.append(p)
            paths.append(path)
        # the first level where one halving per call would have stopped (every bracket done)
        stop = next((j for j in range(k) if resolved[j] or within[j]), k)
        sh = k - stop                                # level ``stop``: brackets of 2^(k - stop) cells
        lo = np.array([e[path[stop] << sh] for e, path in zip(E, paths)])
        hi = np.array([e[(path[stop] + 1) << sh] for e, path in zip(E, paths)])
        done += stop
        if stop < k:
            break             # every bracket is down to adjacent floats, or within the tolerance
    lo, hi = lo.reshape(shape), hi.reshape(shape)
    if scalar and not until_resolution:
        return float(lo), float(hi)       # as the one-halving scalar path
    return lo, hi


def _midpoint_tree(lo, hi, k, midpoint):
    """The ends of every bracket ``k`` halvings of ``[lo, hi]`` can reach, ``(2^k + 1, size)``:
    each halving puts the midpoint of every pair of neighbouring ends between them, the same
    arithmetic as ``k`` sequential halvings (so a walk down picks the same numbers)."""
    edges = np.stack([lo, hi])
    for _ in range(k):
        m = midpoint(edges[:-1], edges[1:])
        e = np.empty((2 * edges.shape[0] - 1,) + lo.shape)
        e[0::2] = edges
        e[1::2] = m
        edges = e
    return edges


SPECULATION_BUDGET = 256
"""Points per call of a speculative bisection with ``levels="auto"`` (:func:`auto_levels`)."""

SPECULATION_MAX_BRACKETS = 16
"""Most brackets bisected at once for which ``levels="auto"`` takes several halvings per call (the
walk down the midpoints runs in plain Python; for more brackets it would cost more than the calls
it saves)."""


def auto_levels(size: int, budget: int = SPECULATION_BUDGET) -> int:
    """Halvings per predicate call for ``size`` brackets bisected at once: the most ``k`` with
    ``(2^k - 1) size <= budget`` (at least 1).  A vectorised predicate costs about the same for a
    few points as for one (its fixed cost dominates), so small problems take several halvings per
    call; large ones one.

    Parameters
    ----------
    size : int
        Number of brackets (or of points per midpoint) [-].
    budget : int
        Points per call [-].

    Examples
    --------
    >>> auto_levels(1), auto_levels(12), auto_levels(1000)
    (8, 4, 1)
    """
    k = 1
    while (2 ** (k + 1) - 1) * max(int(size), 1) <= budget:
        k += 1
    return k


def bisect(f, lo, hi, *, n: int, at_lo=None, until_resolution: bool = False, levels=1, tol=None):
    """Bracket the change of a boolean predicate by ``n`` halvings (arithmetic midpoints).

    ``f`` is true at one end of ``[lo, hi]`` and false at the other.  Each step evaluates
    ``f`` at ``mid = 0.5 (lo + hi)`` and moves the end whose value ``mid`` shares; the
    change stays between the returned ends.  Scalars run in plain Python (``f`` gets the
    scalar type given); arrays are bisected element by element, vectorised (``f`` gets an
    array and returns a boolean array of that shape).  To bisect in ``log x``, pass
    ``log`` ends and ``lambda u: f(exp(u))``.

    Parameters
    ----------
    f : callable
        Predicate ``f(x) -> bool`` (or boolean array).
    lo, hi : float or array_like
        Ends of the bracket [unit of x].
    n : int
        Number of halvings.
    at_lo : bool or array_like of bool, optional
        ``f(lo)`` when it is known (saves that evaluation); evaluated when omitted.
    until_resolution : bool
        Stop before ``n`` halvings once every bracket is down to adjacent floating-point
        numbers (the midpoint equals an end); further halvings could not move it.
    levels : int or "auto"
        Halvings per call of ``f`` (speculative bisection): ``f`` is then called with the
        ``2^levels - 1`` midpoints the next ``levels`` halvings can reach, stacked along a new
        first axis (shape ``(2^levels - 1,) + shape``; it must broadcast over it), and the walk
        down picks the same midpoints as one halving per call: the same result in fewer,
        larger calls, for a predicate whose cost is mostly fixed per call.  ``"auto"``:
        :func:`auto_levels` of the number of brackets up to ``SPECULATION_MAX_BRACKETS`` (16)
        of them, one halving per call beyond.  Default 1.
    tol : float, optional
        Stop before ``n`` halvings once every bracket is no wider than ``tol`` [unit of x]
        (checked before each halving).

    Returns
    -------
    (lo, hi)
        The final bracket (a midpoint is ``0.5 * (lo + hi)``).

    Examples
    --------
    >>> lo, hi = bisect(lambda x: x * x > 2.0, 1.0, 2.0, n=60)
    >>> round(0.5 * (lo + hi), 12)
    1.414213562373
    """
    return _bisect(f, lo, hi, n, at_lo, lambda a, b: 0.5 * (a + b), until_resolution, levels, tol)


def log_bisect(f, lo, hi, *, n: int, at_lo=None, levels=1):
    """:func:`bisect` with geometric midpoints ``sqrt(lo hi)`` (positive ends).

    Parameters
    ----------
    f : callable
        Predicate ``f(x) -> bool`` (or boolean array).
    lo, hi : float or array_like
        Positive ends of the bracket [unit of x].
    n : int
        Number of halvings (each halves the bracket in ``log x``).
    at_lo : bool or array_like of bool, optional
        ``f(lo)`` when known.
    levels : int or "auto"
        Halvings per call of ``f``, as :func:`bisect`.

    Returns
    -------
    (lo, hi)
        The final bracket (its geometric midpoint is ``sqrt(lo * hi)``).

    Examples
    --------
    >>> import numpy as np
    >>> lo, hi = log_bisect(lambda w: 1.0 / np.hypot(1.0, w) < np.sqrt(0.5), 1e-2, 1e2, n=60)
    >>> round(float(np.sqrt(lo * hi)), 12)
    1.0
    """
    return _bisect(f, lo, hi, n, at_lo, lambda a, b: np.sqrt(a * b), levels=levels)


@dataclass(frozen=True)
class ModalForm:
    """Modal (partial-fraction) form ``H(s) = sum_k r_k / (s - p_k)`` of ``C (sI - A)^-1 B``.

    Batched: every array has the leading batch axes of the matrices it came from.

    Attributes
    ----------
    poles : ndarray
        Complex, shape ``batch + (n,)``: eigenvalues of ``A`` [rad/s].
    residues : ndarray
        Complex, shape ``batch + (n,)``: ``r_k = (C V)_k (V^-1 B)_k`` [unit of H rad/s].
    dc : ndarray
        Real, shape ``batch``: ``H(0) = -C A^-1 B`` solved directly (not from the modes)
        [unit of H].
    """

    poles: np.ndarray
    residues: np.ndarray
    dc: np.ndarray

    def terms(self, omega) -> np.ndarray:
        """The partial fractions ``r_k / (j omega - p_k)``, shape ``broadcast(omega, batch + (k,)) + (n,)``.

        Parameters
        ----------
        omega : float or array_like
            Frequencies [rad/s]: a scalar, a common grid of shape ``(k,)``, or per-design
            frequencies of shape ``batch + (k,)``.
        """
        s = 1j * np.asarray(omega, dtype=float)
        return self.residues[..., None, :] / (s[..., None] - self.poles[..., None, :])

    def response(self, omega) -> np.ndarray:
        """``H(j omega)`` summed over the modes, shape ``batch + (k,)`` (``batch`` for a scalar omega).

        Parameters
        ----------
        omega : float or array_like
            Frequencies [rad/s]: a scalar, a common grid of shape ``(k,)``, or per-design
            frequencies of shape ``batch + (k,)``.

        Returns
        -------
        ndarray
            Complex [unit of H].
        """
        out = np.sum(self.terms(omega), axis=-1)
        return out[..., 0] if np.ndim(omega) == 0 else out


def modal_form(A, B, C, *, method: str = "inv") -> ModalForm:
    """Modal decomposition of the SISO response ``C (sI - A)^-1 B``, batched over leading axes.

    With ``A = V diag(p) V^-1`` (``numpy.linalg.eig`` on stacked matrices) the response is
    ``sum_k r_k / (s - p_k)`` with ``r_k = (C V)_k (V^-1 B)_k``; evaluating it costs
    ``O(batch x n)`` per frequency.  ``A`` must be diagonalisable (distinct poles).

    Parameters
    ----------
    A : array_like
        State matrices, shape ``batch + (n, n)`` [1/s].
    B : array_like
        Input columns, shape ``batch + (n, 1)``.
    C : array_like
        Output row, shape ``(n,)`` (one row for every design), ``batch + (n,)`` or
        ``batch + (1, n)``.
    method : {"inv", "solve"}
        ``V^-1 B`` by ``inv(V) @ B`` or by ``solve(V, B)`` (the two agree to rounding).

    Returns
    -------
    ModalForm

    Examples
    --------
    >>> import numpy as np
    >>> m = modal_form([[0.0, 1.0], [-4.0, -2.0]], [[0.0], [4.0]], [1.0, 0.0])
    >>> round(float(m.dc), 12), round(float(abs(m.response(2.0))), 12)
    (1.0, 1.0)
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    C = np.asarray(C, dtype=float)
    if C.ndim >= 2 and C.shape[-2] == 1:
        C = C[..., 0, :]
    ev, V = np.linalg.eig(A)
    if method == "inv":
        vb = (np.linalg.inv(V) @ B)[..., 0]
    elif method == "solve":
        vb = np.linalg.solve(V, B.astype(complex))[..., 0]
    else:
        raise ValueError(f"method: {method!r} is not 'inv' or 'solve'")
    x = -np.linalg.solve(A, B)[..., 0]
    if C.ndim == 1:
        cv = C @ V
        dc = x @ C
    else:
        cv = (C[..., None, :] @ V)[..., 0, :]
        dc = np.sum(x * C, axis=-1)
    return ModalForm(ev, cv * vb, dc)
