"""qpcontrol.teaching: the notebooks' checks, drawing helpers and interactive figures (the markup the book's browser
test drives: ``<div class="qpc-interactive">`` with a labelled range input, one ``<img>`` and an inline script)."""

from __future__ import annotations

import base64
import json
import re

import numpy as np
import pytest
import scipy.linalg as sla

from qpcontrol import InputError
from qpcontrol.teaching import (
    close, display_mode, interactive, joint_positions, kkt_solve, mc_check, mc_moments, png_data_uri, spd,
)
from qpcontrol.tolerances import EXACT

pytest.importorskip("matplotlib", reason="the figures need matplotlib (plot extra)")

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _draw(fig, a):
    ax = fig.subplots()
    x = np.linspace(0.0, 1.0, 20)
    ax.plot(x, x**a)
    ax.set(xlabel="x", ylabel="y", title=f"a = {a}")


@pytest.fixture
def full_mode(monkeypatch):
    monkeypatch.delenv("QPCONTROL_FAST", raising=False)
    monkeypatch.delenv("QPCONTROL_INTERACTIVE", raising=False)
    monkeypatch.delenv("JPY_SESSION_NAME", raising=False)


def _frames(html):
    script = re.search(r"<script>(.*?)</script>", html, flags=re.S).group(1)
    frames = json.loads(re.search(r"var F=(\[.*?\]),L=", script).group(1))
    labels = json.loads(re.search(r",L=(\[.*?\]);", script).group(1))
    return frames, labels


def test_markup_contract(full_mode):
    fig = interactive(_draw, (0.5, 1.0, 2.0, 4.0), name="a", default=2.0)
    html = fig.html()
    assert html.startswith('<div class="qpc-interactive"') and html.endswith("</div>")
    assert html.count("<img ") == 1 and html.count('<input type="range"') == 1
    rng = re.search(r'<input type="range"[^>]*>', html).group(0)
    assert 'min="0"' in rng and 'max="3"' in rng and 'value="2"' in rng
    assert re.search(r"<label[^>]*>.*a = 2.*</label>", html), "the label names the parameter and its value"
    assert "http" not in html and "<link" not in html and " src=\"data:image/png;base64," in html  # offline
    frames, labels = _frames(html)
    assert labels == ["a = 0.5", "a = 1", "a = 2", "a = 4"]
    pngs = [base64.b64decode(f.split(",", 1)[1]) for f in frames]
    assert all(p.startswith(PNG_MAGIC) for p in pngs)
    assert len(set(pngs)) == 4, "each value draws a different frame"
    img_src = re.search(r'<img src="([^"]+)"', html).group(1)
    assert img_src == frames[2], "the image starts at the default frame"


def test_mimebundle_has_static_default(full_mode):
    bundle = interactive(_draw, (1.0, 2.0), name="a", default=1.0)._repr_mimebundle_()
    assert set(bundle) == {"text/html", "image/png", "text/plain"}
    assert base64.b64decode(bundle["image/png"]).startswith(PNG_MAGIC)


def test_fast_mode_keeps_default_and_ends(monkeypatch, full_mode):
    monkeypatch.setenv("QPCONTROL_FAST", "1")
    fig = interactive(_draw, (0.5, 1.0, 2.0, 3.0, 4.0), name="a", default=2.0)
    assert fig.frame_values() == (0.5, 2.0, 4.0)
    frames, labels = _frames(fig.html())
    assert len(frames) == 3 and labels[1] == "a = 2"


def test_string_values_and_formatter(full_mode):
    fig = interactive(lambda f, v: _draw(f, 1.0 if v == "one" else 2.0), ("one", "two"), name="schedule")
    assert fig.default == "two" and fig.label("one") == "schedule = one"
    assert interactive(_draw, (1.0, 2.0), name="e", fmt=lambda v: f"2^{v:.0f}").label(2.0) == "e = 2^2"


@pytest.mark.parametrize("values, default", [((1.0,), None), ((1.0, 2.0), 3.0)])
def test_bad_values_raise(values, default):
    with pytest.raises(InputError, match="values"):
        interactive(_draw, values, name="a", default=default)


def test_display_mode(monkeypatch, full_mode):
    assert display_mode() == "html"
    monkeypatch.setenv("JPY_SESSION_NAME", "/some/notebook.ipynb")  # a live Jupyter server's kernel
    pytest.importorskip("ipywidgets")
    assert display_mode() == "widget"
    monkeypatch.setenv("QPCONTROL_FAST", "1")
    assert display_mode() == "html"
    monkeypatch.setenv("QPCONTROL_INTERACTIVE", "widget")
    assert display_mode() == "widget"
    monkeypatch.setenv("QPCONTROL_INTERACTIVE", "slider")
    with pytest.raises(InputError, match="QPCONTROL_INTERACTIVE"):
        display_mode()


def test_widget_redraws_on_change(full_mode):
    pytest.importorskip("ipywidgets")
    fig = interactive(_draw, (1.0, 2.0, 3.0), name="a", default=1.0)
    box = fig.widget()
    slider, image = box.children
    first = image.value
    slider.value = 3.0
    assert image.value != first and image.value == fig.render(3.0)


def test_png_data_uri_roundtrip():
    assert base64.b64decode(png_data_uri(PNG_MAGIC).split(",", 1)[1]) == PNG_MAGIC


def test_kkt_solve_against_null_space_method():
    rng = np.random.default_rng(0)
    P, c, A, b = spd(5, rng), rng.standard_normal(5), rng.standard_normal((2, 5)), rng.standard_normal(2)
    x0 = np.linalg.lstsq(A, b, rcond=None)[0]
    Z = sla.null_space(A)
    x = x0 + Z @ np.linalg.solve(Z.T @ P @ Z, -Z.T @ (P @ x0 + c))  # minimise over x0 + Z z
    close(kkt_solve(P, c, A, b), x)


def test_spd_is_positive_definite():
    assert np.linalg.eigvalsh(spd(6, np.random.default_rng(1))).min() >= 1.0 - EXACT.rtol


def test_mc_checks_accept_and_reject():
    rng = np.random.default_rng(2)
    X = rng.standard_normal((20_000, 2)) @ np.array([[1.0, 0.0], [0.5, 0.8]]).T
    mc_moments(X, np.zeros(2), np.array([[1.0, 0.5], [0.5, 0.89]]), "right claim")
    with pytest.raises(AssertionError, match="wrong mean"):
        mc_check(X, np.array([0.1, 0.0]), "wrong mean")


def test_joint_positions_by_hand():
    P = joint_positions([np.pi / 2, -np.pi / 2], [1.0, 2.0])
    close(P, np.array([[0.0, 0.0], [0.0, 1.0], [2.0, 1.0]]), scale=10)
