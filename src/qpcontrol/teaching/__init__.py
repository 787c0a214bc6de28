"""Helpers of the teaching notebooks (``notebooks/``): checks, drawing, interactive figures, exercises.

* :mod:`qpcontrol.teaching.checks` -- round-off and Monte-Carlo comparisons, a dense KKT ground truth;
* :mod:`qpcontrol.teaching.figures` -- Gaussian ellipses, planar arms, PNG rendering (matplotlib imported lazily);
* :mod:`qpcontrol.teaching.sliders` -- a figure over one parameter, as an ipywidgets slider in Jupyter and as
  precomputed frames behind an HTML range control in the static book;
* :mod:`qpcontrol.teaching.exercises` -- answers, feedback and the comparisons the checkers use;
* :mod:`qpcontrol.teaching.checkers` -- the exercises at the end of each notebook (:func:`check`, :data:`EXERCISES`).
"""

from .checks import Z, close, fast_mode, kkt_solve, mc_check, mc_moments, spd
from .figures import draw_arm, ellipse, joint_positions, new_figure, png_bytes, png_data_uri
from .sliders import Interactive, display_mode, interactive

__all__ = [
    "Interactive", "Z", "close", "display_mode", "draw_arm", "ellipse", "fast_mode", "interactive", "joint_positions",
    "kkt_solve", "mc_check", "mc_moments", "new_figure", "png_bytes", "png_data_uri", "spd",
]
