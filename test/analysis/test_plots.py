"""The analysis plots' line marks: an endless line's period tiled over the view."""

import pytest

from panto_ros.analysis import plots
from panto_ros.config import load_catenary


class _Axes:
    """Records the spans and lines a plot draws."""

    def __init__(self):
        self.spans, self.lines = [], []

    def axvspan(self, a, b, **kw):
        self.spans.append((a, b))

    def axvline(self, x, **kw):
        self.lines.append(x)


def test_an_endless_lines_overlaps_and_supports_are_marked_where_the_view_is():
    geo = load_catenary('en50318_overlap').geometry().as_dict()
    assert geo['period'] == pytest.approx(840.0)
    ax = _Axes()
    plots._marks(ax, {k: v for k, v in geo.items() if k != 'droppers'}, 1000.0, 1900.0)
    # One period lists the overlaps at 0-180 and 420-600 m: in view, 840-1020 (cut at the
    # view's start), 1260-1440 and 1680-1860.
    assert ax.spans == [pytest.approx((1000.0, 1020.0)), pytest.approx((1260.0, 1440.0)),
                        pytest.approx((1680.0, 1860.0))]
    assert ax.lines == pytest.approx([1020.0 + 60.0 * i for i in range(15)])


def test_a_finite_lines_marks_are_its_own():
    geo = load_catenary('en50318_reference').geometry().as_dict()
    assert plots.tiled(geo, 100.0, 300.0) is geo
    ax = _Axes()
    plots._marks(ax, {k: v for k, v in geo.items() if k != 'droppers'}, 100.0, 300.0)
    assert ax.spans == [] and ax.lines == pytest.approx([120.0, 180.0, 240.0, 300.0])
