"""Interactive figures: one parameter, a slider, the same drawing code in Jupyter and in the static book.

:func:`interactive` takes a function ``draw(fig, value)`` that draws the figure for one value of the parameter a
section is about, and the values the control runs over.  How it is shown depends on where it runs:

* **in the book and in every headless run** (``nbclient``, the tests): the figure is rendered for each value ahead
  of time (Agg, PNG) and emitted as self-contained HTML -- ``<div class="qpc-interactive">`` holding a labelled
  ``<input type="range">``, one ``<img>`` with the default frame as a base64 data URI, and a small inline script
  that swaps the image's ``src`` when the range moves.  Nothing is loaded from elsewhere, so it works offline and
  without a kernel.  The PNG of the default frame is in the same output, for renderers without HTML.  With
  ``QPCONTROL_FAST=1`` only the default and the two end values are rendered;
* **in a live Jupyter server** (the kernel has ``JPY_SESSION_NAME``, which the server sets) with ``ipywidgets``
  installed: an ipywidgets slider redraws the figure with the same ``draw`` for any value of the range.

``QPCONTROL_INTERACTIVE=html`` or ``=widget`` chooses explicitly.
"""

from __future__ import annotations

import html
import itertools
import json
import os
from collections.abc import Callable, Sequence
from typing import Any

from ..exceptions import InputError
from .checks import fast_mode
from .figures import png_bytes, png_data_uri

__all__ = ["Interactive", "display_mode", "interactive"]

_COUNTER = itertools.count(1)
_MODES = ("html", "widget")


def display_mode() -> str:
    """``"widget"`` in a live Jupyter server with ipywidgets (not in fast mode), else ``"html"``.

    ``QPCONTROL_INTERACTIVE`` (``html`` or ``widget``) overrides the choice.

    Returns
    -------
    str
        ``"html"`` or ``"widget"``.

    Raises
    ------
    InputError
        If ``QPCONTROL_INTERACTIVE`` is set to something else.
    """
    forced = os.environ.get("QPCONTROL_INTERACTIVE")
    if forced:
        if forced not in _MODES:
            raise InputError(f"QPCONTROL_INTERACTIVE must be one of {_MODES}, got {forced!r}")
        return forced
    if "JPY_SESSION_NAME" not in os.environ or fast_mode():
        return "html"
    try:
        import ipywidgets  # noqa: F401
    except ImportError:
        return "html"
    return "widget"


class Interactive:
    """A figure over one parameter; see :func:`interactive`.

    Attributes
    ----------
    name : str
        The parameter's name as shown beside the control (may contain Unicode such as ``ε``).
    values : tuple
        The values the control runs over.
    default : object
        The value drawn first (and the only one in a static rendering).
    """

    def __init__(self, draw: Callable[[Any, Any], None], values: tuple, name: str, default: Any,
                 label: Callable[[Any], str], figsize: tuple, dpi: float, alt: str | None) -> None:
        self.draw, self.values, self.name, self.default = draw, values, name, default
        self._label, self._figsize, self._dpi, self._alt = label, figsize, dpi, alt
        self._cache: dict[int, bytes] = {}

    def label(self, value) -> str:
        """The text shown for ``value`` beside the control.

        Parameters
        ----------
        value : object
            One of :attr:`values`.

        Returns
        -------
        str
            ``name = formatted value``.
        """
        return self._label(value)

    def render(self, value) -> bytes:
        """The PNG of the figure at ``value`` (drawn once per value of :attr:`values`, then cached).

        Parameters
        ----------
        value : object
            Any value ``draw`` accepts.

        Returns
        -------
        bytes
            A PNG file.
        """
        from matplotlib.figure import Figure

        key = self.values.index(value) if value in self.values else None
        if key is not None and key in self._cache:
            return self._cache[key]
        fig = Figure(figsize=self._figsize, dpi=self._dpi, layout="constrained")
        self.draw(fig, value)
        png = png_bytes(fig)
        if key is not None:
            self._cache[key] = png
        return png

    def frame_values(self) -> tuple:
        """The values rendered ahead of time: all of them, or in fast mode the default and the two ends.

        Returns
        -------
        tuple
            A sub-sequence of :attr:`values`, in their order.
        """
        if not fast_mode():
            return self.values
        keep = {0, len(self.values) - 1, self.values.index(self.default)}
        return tuple(v for i, v in enumerate(self.values) if i in keep)

    def html(self) -> str:
        """The self-contained HTML control (the markup contract of the book's browser test).

        Returns
        -------
        str
            ``<div class="qpc-interactive">`` with a ``<label>``, an ``<input type="range">``, one ``<img>`` and an
            inline script holding every frame as a data URI.
        """
        values = self.frame_values()
        frames = [png_data_uri(self.render(v)) for v in values]
        labels = [self.label(v) for v in values]
        start = values.index(self.default)
        uid = f"qpc-interactive-{next(_COUNTER)}"
        script = (
            "(function(){var d=document.getElementById(%s);var r=d.querySelector('input[type=range]');"
            "var im=d.querySelector('img');var t=d.querySelector('.qpc-value');var F=%s,L=%s;"
            "function show(){var i=parseInt(r.value,10);im.src=F[i];t.textContent=L[i];"
            "r.setAttribute('aria-valuetext',L[i]);}r.addEventListener('input',show);"
            "r.addEventListener('change',show);})();"
        ) % (json.dumps(uid), json.dumps(frames), json.dumps(labels, ensure_ascii=False))
        alt = html.escape(self._alt or f"figure for {self.name}", quote=True)
        return (
            f'<div class="qpc-interactive" id="{uid}">'
            f'<label for="{uid}-range" style="display:block;font-family:sans-serif">'
            f'<span class="qpc-value">{html.escape(labels[start])}</span></label>'
            f'<input type="range" id="{uid}-range" min="0" max="{len(values) - 1}" step="1" value="{start}" '
            f'aria-label="{html.escape(self.name, quote=True)}" aria-valuetext="{html.escape(labels[start], quote=True)}"'
            ' style="width:min(100%,480px)">'
            f'<br><img src="{frames[start]}" alt="{alt}" style="max-width:100%">'
            f"<script>{script}</script></div>"
        )

    def widget(self):
        """An ipywidgets control: a selection slider over :attr:`values` and an image redrawn by ``draw``.

        Returns
        -------
        ipywidgets.VBox
            The slider above the image.
        """
        import ipywidgets as widgets

        image = widgets.Image(value=self.render(self.default), format="png")
        slider = widgets.SelectionSlider(options=[(self.label(v), v) for v in self.values], value=self.default,
                                         description=self.name, continuous_update=False,
                                         layout=widgets.Layout(width="480px"))
        slider.observe(lambda change: setattr(image, "value", self.render(change["new"])), names="value")
        return widgets.VBox([slider, image])

    def _repr_mimebundle_(self, include=None, exclude=None) -> dict[str, Any]:
        if display_mode() == "widget":
            return self.widget()._repr_mimebundle_(include=include, exclude=exclude)
        png = self.render(self.default)
        return {"text/html": self.html(), "image/png": png_data_uri(png).split(",", 1)[1],
                "text/plain": f"<interactive figure over {self.name}: {len(self.values)} values>"}


def interactive(draw: Callable[[Any, Any], None], values: Sequence, *, name: str, default=None,
                fmt: str | Callable[[Any], str] = "{:g}", figsize=(6.4, 4.0), dpi: float = 72.0,
                alt: str | None = None) -> Interactive:
    """A figure with a slider over one parameter, for Jupyter (ipywidgets) and for the static book (HTML frames).

    Display the returned object (leave it last in a cell).  See the module's docstring for where which form is used.

    Parameters
    ----------
    draw : callable
        ``draw(fig, value)`` draws into an empty :class:`matplotlib.figure.Figure` (constrained layout), for
        instance ``ax = fig.subplots()`` and then plots.  It must not use ``pyplot``.
    values : sequence
        The values of the control, in order (numbers, or strings for a toggle); at least two.
    name : str
        The parameter, shown beside the control, e.g. ``"ε"``.
    default : object, optional
        The value shown first; the middle value if omitted.
    fmt : str or callable
        How a value is written: a format string (``"{:g}"``) or a function of the value.
    figsize : tuple of float
        Size of each frame [in].
    dpi : float
        Resolution of each frame.
    alt : str, optional
        Text alternative of the image.

    Returns
    -------
    Interactive
        Displays itself.

    Raises
    ------
    InputError
        If ``values`` has fewer than two entries or ``default`` is not one of them.
    """
    values = tuple(values)
    if len(values) < 2:
        raise InputError(f"interactive: values must hold at least two values, got {len(values)}")
    if default is None:
        default = values[len(values) // 2]
    if default not in values:
        raise InputError(f"interactive: default {default!r} is not one of values {values!r}")
    text = fmt if callable(fmt) else (lambda v: fmt.format(v) if not isinstance(v, str) else v)
    return Interactive(draw, values, name, default, lambda v: f"{name} = {text(v)}", tuple(figsize), dpi, alt)
