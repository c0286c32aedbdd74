"""Modes of the coupled linear model with names: which states dominate each pole.

The full coupled linear model (Eqs. 19-27, :mod:`reliefvalve_lti.linear_model`) has one
pole per mode; this module says *what moves* in each mode, with the participation
factors of modal analysis (Perez-Arriaga, Verghese & Schweppe, IEEE Trans. PAS-101, 1982;
Kundur, *Power System Stability and Control*, Sec. 12.2):

    p_ki = v_ki w_ik,

where ``v_i`` is the right eigenvector of pole ``lambda_i`` (``A v_i = lambda_i v_i``) and
``w_i`` the matching row of ``V^-1`` (the left eigenvector scaled so that ``w_i v_i = 1``).
``p_ki`` is dimensionless and independent of the states' units; it is also the sensitivity
of the pole to the diagonal entry of its state, ``p_ki = d lambda_i / d a_kk``; and the
factors of one mode sum to 1 over the states (``sum_k p_ki = w_i v_i = 1``).

The states are grouped into the valve's five parts, and a mode is named after the part
with the largest share ``|p_ki| / sum_k |p_ki|``, joined by the second part when that has
at least :data:`SECOND_PART_SHARE` of the total (the two in the order of :data:`PARTS`):

==========================  ==================  ========================================
part                        states              physical meaning
==========================  ==================  ========================================
``main poppet``             ``y, dy/dt``        main stage mass-spring
``pilot poppet``            ``x, dx/dt``        pilot stage mass-spring
``chamber A``               ``p_s``             inlet pressure, volume ``V_A``
``R2 with chamber B``       ``p_b``             main spring chamber, charged through R2
``chamber C``               ``p_c``             pilot chamber
==========================  ==================  ========================================

At Table 3 and 90 L/min this gives (original valve): ``main poppet + chamber A`` for the
slow pair (-350 +/- 325j rad/s: the pressure-regulation mode, chamber A's capacitance
``V_A/E`` against the main poppet's flow gain; ``omega_3`` of the reconstructed Table 2 is
its open-loop break), ``pilot poppet`` (-604 +/- 5584j), ``main poppet + R2 with chamber B``
(-2138 +/- 17254j: the main poppet on the hydraulic spring of chamber B, ``omega_h1``) and
``chamber C`` for the fast real pole (-1.29e6).  Where chamber A has a real pole of its
own (a smaller valve), that pole is close to ``-E / (V_A dp_s/dQ)``: the volume drained
through the valve's static conductance (a test checks it within 5 %).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .linear_model import STATE_NAMES, state_matrices
from .parameters import resolve_params
from .steady_state import resolve_flow

__all__ = ["PARTS", "SECOND_PART_SHARE", "Modes", "modes", "participation_factors"]

PARTS = {
    "main poppet": ("y", "dy/dt"),
    "pilot poppet": ("x", "dx/dt"),
    "chamber A": ("p_s",),
    "R2 with chamber B": ("p_b",),
    "chamber C": ("p_c",),
}
"""The valve's parts and the states of the linear model that belong to each; two parts
named together are written in this order (so a near tie does not swap the name)."""

SECOND_PART_SHARE = 0.25
"""Share of the participation [-] from which a second part is named with the first."""


def _damping_ratio(poles):
    """``zeta = -Re(p)/|p|``, 0.0 for a pole at the origin (the toolkit's convention)."""
    poles = np.asarray(poles, dtype=complex)
    mag = np.abs(poles)
    with np.errstate(invalid="ignore", divide="ignore"):
        z = np.where(mag > 0, -poles.real / np.where(mag > 0, mag, 1.0), 0.0)
    return z


def participation_factors(A):
    """Poles and participation factors of state matrices ``A`` (batched over leading axes).

    Parameters
    ----------
    A : array_like
        State matrices, shape ``(..., n, n)``.

    Returns
    -------
    poles : ndarray
        Shape ``(..., n)``, complex [rad/s], sorted as :func:`reliefvalve_lti.linear_model.poles`
        sorts them (by ``|p|``, the negative imaginary part first in a pair).
    participation : ndarray
        Shape ``(..., n_states, n_modes)``, complex, dimensionless: ``P[..., k, i] = v_ki w_ik``;
        every column sums to 1.

    Examples
    --------
    >>> import numpy as np
    >>> lam, P = participation_factors(np.array([[-1.0, 0.0], [1.0, -5.0]]))
    >>> lam.real.tolist(), (np.round(P.real, 6) + 0.0).tolist()
    ([-1.0, -5.0], [[1.0, 0.0], [0.0, 1.0]])
    """
    A = np.asarray(A, dtype=float)
    ev, V = np.linalg.eig(A)
    W = np.linalg.inv(V)                       # rows: left eigenvectors with w_i v_i = 1
    P = V * np.swapaxes(W, -1, -2)             # P[k, i] = V[k, i] W[i, k]
    order = np.argsort(np.abs(ev) + 1e-9 * ev.imag, axis=-1)
    ev = np.take_along_axis(ev, order, axis=-1)
    P = np.take_along_axis(P, order[..., None, :], axis=-1)
    return ev, P


@dataclass(frozen=True)
class Modes:
    """Poles of the coupled linear model with the parts of the valve that move in each.

    Attributes
    ----------
    poles : ndarray
        Complex poles [rad/s], shape ``(..., n)``, in the order of
        :func:`reliefvalve_lti.linear_model.poles`.
    participation : ndarray
        Complex participation factors, shape ``(..., n_states, n)``; columns sum to 1.
    states : list of str
        State names (rows of ``participation``).
    model : str
        ``"original"`` or ``"contrast"``.
    flow : float or ndarray
        Flow [m^3/s].
    """

    poles: np.ndarray
    participation: np.ndarray
    states: list
    model: str
    flow: object

    @property
    def share(self) -> np.ndarray:
        """``|p_ki| / sum_k |p_ki|`` [-], shape ``(..., n_states, n)``; columns sum to 1."""
        mag = np.abs(self.participation)
        return mag / np.sum(mag, axis=-2, keepdims=True)

    @property
    def part_share(self) -> dict:
        """``{part: share of that part in each mode}`` [-], each of shape ``(..., n)``."""
        s = self.share
        out = {}
        for part, states in PARTS.items():
            rows = [self.states.index(n) for n in states if n in self.states]
            if rows:
                out[part] = np.sum(s[..., rows, :], axis=-2)
        return out

    @property
    def names(self):
        """Name of each mode (a list for one model, nested lists for a batch)."""
        ps = self.part_share
        parts = list(ps)
        stack = np.stack([ps[k] for k in parts], axis=-1)          # (..., n, n_parts)
        order = np.argsort(-stack, axis=-1)
        first = order[..., 0]
        second = order[..., 1]
        second_share = np.take_along_axis(stack, second[..., None], axis=-1)[..., 0]
        names = np.empty(first.shape, dtype=object)
        for idx in np.ndindex(first.shape):
            name = parts[first[idx]]
            if second_share[idx] >= SECOND_PART_SHARE:
                a, b = sorted((first[idx], second[idx]))
                name = f"{parts[a]} + {parts[b]}"
            names[idx] = name
        return names.tolist()

    @property
    def damping_ratio(self) -> np.ndarray:
        """``-Re(p)/|p|`` [-] of each mode (0.0 at the origin)."""
        return _damping_ratio(self.poles)

    @property
    def natural_frequency(self) -> np.ndarray:
        """``|p|`` [rad/s] of each mode."""
        return np.abs(self.poles)

    @property
    def stable(self):
        """Whether every pole lies in the open left half-plane."""
        return np.all(self.poles.real < 0, axis=-1)

    def least_damped(self) -> int:
        """Index of the least damped mode (one model only)."""
        self._require_single("least_damped()")
        return int(np.argmin(self.damping_ratio))

    def verdict(self) -> str:
        """One sentence: stable or not, and the least damped mode (one model only)."""
        self._require_single("verdict()")
        i = self.least_damped()
        zeta = float(self.damping_ratio[i])
        z = self.poles[i]
        where = f"{self.names[i]}, {abs(z):.4g} rad/s = {abs(z.imag) / (2 * np.pi):.4g} Hz"
        if bool(self.stable):
            return f"stable: every pole in the left half-plane; least damping ratio {zeta:.3f} ({where})"
        n_bad = int(np.sum(self.poles.real >= 0))
        return (f"UNSTABLE: {n_bad} pole(s) in the closed right half-plane; least damping ratio "
                f"{zeta:.3f} ({where})")

    def _require_single(self, what):
        if self.poles.ndim != 1:
            raise ValueError(f"Modes.{what} takes one model; index the batch first")

    def to_list(self) -> list:
        """One dict per mode (one model only): pole [rad/s], name, damping ratio, natural
        frequency [rad/s] and the share of every state [-], for JSON export."""
        self._require_single("to_list()")
        share = self.share
        names = self.names
        return [{"pole": [float(z.real), float(z.imag)], "name": names[i],
                 "damping_ratio": float(self.damping_ratio[i]),
                 "natural_frequency": float(abs(z)),
                 "participation": {s: float(share[k, i]) for k, s in enumerate(self.states)}}
                for i, z in enumerate(self.poles)]


def modes(params=None, *, flow=None, model: str = "original", op=None) -> Modes:
    """Poles of the full coupled linear model named by the parts that dominate them.

    Parameters
    ----------
    params : ValveParameters or ParameterBatch, optional
        The valve, default Table 3; a batch gives every design at once.
    flow : float or array_like, optional
        Flow [m^3/s], default the valve's rated flow.
    model : {"original", "contrast"}
        The valve with R2 or the contrast valve without it.
    op : OperatingPoint, optional
        A precomputed operating point (``flow`` is then ignored).

    Returns
    -------
    Modes

    Examples
    --------
    >>> m = modes()                                 # Table 3 at 90 L/min
    >>> m.names[0], m.names[2]
    ('main poppet + chamber A', 'pilot poppet')
    >>> m.verdict()
    'stable: every pole in the left half-plane; least damping ratio 0.108 (pilot poppet, 5616 rad/s = 888.6 Hz)'
    """
    p = resolve_params(params)
    mats = state_matrices(p, flow=resolve_flow(p, flow), model=model, op=op)
    ev, P = participation_factors(mats.A)
    return Modes(poles=ev, participation=P, states=list(STATE_NAMES[model]), model=model,
                 flow=mats.op.flow)
