"""A fixture that keeps every matplotlib figure a test saves, so that its content can be checked.

``saved_figures`` wraps ``Figure.savefig`` (the real one still writes the file) and maps each
saved file name to its figure; ``bar_heights`` and ``box_count`` read what was drawn.
"""

from pathlib import Path

import matplotlib.figure
import pytest
from matplotlib.patches import Rectangle


@pytest.fixture
def saved_figures(monkeypatch):
    figures: dict[str, matplotlib.figure.Figure] = {}
    original = matplotlib.figure.Figure.savefig

    def savefig(self, fname, *args, **kwargs):
        figures[Path(fname).name] = self
        return original(self, fname, *args, **kwargs)

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", savefig)
    return figures


def bar_heights(ax) -> list[float]:
    """Heights of the bars (``ax.bar`` rectangles, in drawing order) of ``ax``."""
    return [p.get_height() for c in ax.containers for p in c.patches if isinstance(p, Rectangle)]


def box_count(ax) -> int:
    """Number of box-plot boxes (``patch_artist=True`` draws each as a PathPatch) in ``ax``."""
    return sum(type(p).__name__ == "PathPatch" for p in ax.patches)


def tick_labels(ax) -> list[str]:
    return [t.get_text() for t in ax.get_xticklabels()]


@pytest.fixture
def drawn_figures(monkeypatch):
    """Like ``saved_figures``, but nothing is rendered or written (for fast tests of what is drawn)."""
    figures: dict[str, matplotlib.figure.Figure] = {}

    def savefig(self, fname, *args, **kwargs):
        figures[Path(fname).name] = self

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", savefig)
    return figures
