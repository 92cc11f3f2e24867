"""Stroke ends of a pantograph model: stiff damped stops on its stroke coordinate.

The coordinate is the frame of a lumped chain, the lower-arm angle of the Lagrange
model, the head displacement of the modal one.

The values are an assumption of each config (no source gives them); they keep a
sustained command from driving the simulated panhead metres away (issue 9) and lie
where the validated runs never reach them. A config gives them as
``stroke_end: {lower, upper, stiffness, damping}``.
"""

from __future__ import annotations

from panto_ros.physics.params import ConfigError, ParamReader


def read_stroke_end(p: ParamReader) -> tuple[float, float, float, float] | None:
    """Read a config's optional ``stroke_end`` section: (lower, upper, stiffness, damping)."""
    if not p.has('stroke_end'):
        return None
    s = p.section('stroke_end')
    out = (s.number('lower'), s.number('upper'), s.number('stiffness', positive=True),
           s.number('damping', nonneg=True))
    s.done()
    return out


def checked_stroke_end(stroke_end, working: float, what: str, unit: str,
                       error: type[Exception] = ConfigError):
    """Return ``stroke_end`` as floats, or None; ``lower < working < upper`` is required.

    ``what`` names the working value and ``unit`` the coordinate in the message
    (e.g. "0" and "(m from the working height)").
    """
    if stroke_end is None:
        return None
    lo, hi, k, c = (float(v) for v in stroke_end)
    if not lo < working < hi:
        raise error(f'stroke_end: lower {lo:g} < {what} < upper {hi:g} {unit} is required')
    if not (k > 0 and c >= 0):
        raise error('stroke_end: stiffness must be > 0 and damping >= 0')
    return lo, hi, k, c


def one_sided_stop(x: float, v: float, stroke_end) -> float:
    """Generalised force of the stops at (x, v): zero between them, never pulling."""
    lo, hi, k, c = stroke_end
    if x < lo:
        f = -k * (x - lo) - c * v
        return f if f > 0.0 else 0.0
    if x > hi:
        f = -k * (x - hi) - c * v
        return f if f < 0.0 else 0.0
    return 0.0
