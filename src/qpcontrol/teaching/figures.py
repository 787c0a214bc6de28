"""Shared drawing helpers of the notebooks: Gaussian ellipses, planar arms, PNG rendering.

matplotlib is imported inside the functions that need it (the ``plot`` extra), so importing
:mod:`qpcontrol.teaching` costs nothing without it.
"""

from __future__ import annotations

import base64
import io

import numpy as np

__all__ = ["draw_arm", "ellipse", "joint_positions", "new_figure", "png_bytes", "png_data_uri"]


def ellipse(ax, g, color, label, k: float = 2.0, **kw) -> None:
    r"""Draw the ``k``-sigma ellipse and the mean of a 2-D Gaussian.

    The ellipse is :math:`\{x : (x - \mu)^\top\Sigma^{-1}(x - \mu) = k^2\}`, its axes along the eigenvectors of
    :math:`\Sigma` with half-lengths :math:`k\sqrt{\lambda_i}`.

    Parameters
    ----------
    ax : matplotlib.axes.Axes
        Where to draw.
    g : Gaussian or CanonicalGaussian
        Anything with ``to_moment()`` giving ``mean`` and ``cov`` of shape (2,) and (2, 2).
    color : str
        Line colour of the ellipse and of the mean's cross.
    label : str
        Legend entry of the ellipse.
    k : float
        How many standard deviations (2 by default: about 86 % of the mass in 2-D).
    **kw
        Passed to :class:`matplotlib.patches.Ellipse`.
    """
    from matplotlib.patches import Ellipse

    m = g.to_moment()
    w, U = np.linalg.eigh(m.cov)
    angle = np.degrees(np.arctan2(U[1, 1], U[0, 1]))
    ax.add_patch(Ellipse(m.mean, 2 * k * np.sqrt(w[1]), 2 * k * np.sqrt(w[0]), angle=angle,
                         fill=False, color=color, lw=2, label=label, **kw))
    ax.plot(*m.mean, "+", color=color, ms=10)


def joint_positions(q, lengths) -> np.ndarray:
    r"""The base, every joint and the hand of a planar serial arm at posture ``q``.

    Absolute link angles are the cumulative sums :math:`\theta_k = \sum_{j \le k} q_j`; joint :math:`k+1` sits at
    :math:`\sum_{j \le k} \ell_j(\cos\theta_j, \sin\theta_j)`.

    Parameters
    ----------
    q : array_like, shape (n,)
        Joint angles [rad].
    lengths : array_like, shape (n,)
        Link lengths [m].

    Returns
    -------
    numpy.ndarray, shape (n + 1, 2)
        The base (origin) first, the hand last [m].
    """
    theta = np.cumsum(np.asarray(q, dtype=float))
    steps = np.column_stack([np.cos(theta), np.sin(theta)]) * np.asarray(lengths, dtype=float)[:, None]
    return np.vstack([np.zeros(2), np.cumsum(steps, axis=0)])


def draw_arm(ax, qs, lengths, color="tab:blue", label=None, every: int = 1, hand_path: bool = False) -> None:
    """Draw one posture or a sequence of postures of a planar arm, later ones more opaque.

    Sets equal aspect and labels the axes in metres: arms are never drawn with unequal scales.

    Parameters
    ----------
    ax : matplotlib.axes.Axes
        Where to draw.
    qs : array_like, shape (n,) or (T, n)
        One posture or a trajectory [rad].
    lengths : array_like, shape (n,)
        Link lengths [m].
    color : str
        Colour of the links.
    label : str, optional
        Legend entry (on the first posture drawn).
    every : int
        Draw every ``every``-th posture of a trajectory.
    hand_path : bool
        Also draw the hand's path through all postures, dotted.
    """
    qs = np.atleast_2d(np.asarray(qs, dtype=float))
    shown = qs[::every]
    for k, q in enumerate(shown):
        P = joint_positions(q, lengths)
        alpha = 1.0 if len(shown) == 1 else 0.15 + 0.85 * k / (len(shown) - 1)
        ax.plot(P[:, 0], P[:, 1], "-o", color=color, ms=3, lw=1.5, alpha=alpha, label=label if k == 0 else None)
    if hand_path:
        hand = np.array([joint_positions(q, lengths)[-1] for q in qs])
        ax.plot(hand[:, 0], hand[:, 1], ":", color="k", lw=1, label="hand path")
    ax.plot(0, 0, "ks", ms=7)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")


def new_figure(figsize=(6.0, 4.0), dpi: float = 80.0, **subplots):
    """A matplotlib figure detached from pyplot (no window, no inline display), with its axes.

    Parameters
    ----------
    figsize : tuple of float
        Width and height [in].
    dpi : float
        Resolution of the rendered PNG.
    **subplots
        Passed to :meth:`matplotlib.figure.Figure.subplots` (``nrows``, ``ncols``, ``gridspec_kw``, ...).

    Returns
    -------
    fig : matplotlib.figure.Figure
    axes : matplotlib.axes.Axes or numpy.ndarray of them
    """
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, dpi=dpi, layout="constrained")
    return fig, fig.subplots(**subplots)


def png_bytes(fig) -> bytes:
    """Render a matplotlib figure to PNG bytes with the Agg renderer (no display needed).

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure.

    Returns
    -------
    bytes
        The PNG file.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


def png_data_uri(png: bytes) -> str:
    """A ``data:image/png;base64,...`` URI, so that a page needs no image file.

    Parameters
    ----------
    png : bytes
        A PNG file.

    Returns
    -------
    str
        The data URI.
    """
    return "data:image/png;base64," + base64.b64encode(png).decode("ascii")
