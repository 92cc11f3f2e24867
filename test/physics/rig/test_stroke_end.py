"""The simulated pantograph's modelled stroke end (issue 9: it travelled 14.7 m)."""

import numpy as np
import pytest

from panto_ros.config import load_pantograph
from panto_ros.physics.contact import PenaltyContact
from panto_ros.physics.simulation import PantographSide


@pytest.mark.parametrize('force', [-1000.0, 1000.0])
def test_a_sustained_command_stops_at_the_stroke_end(force):
    p = load_pantograph('en50318_reference')
    lo, hi = p.stroke_end[:2]
    side = PantographSide(p, PenaltyContact(), 1e-3)
    side.start(0.0, 0.0)
    frame = []
    for _ in range(5000):  # 5 s
        side.advance(10.0, 0.0, force)  # the wire far above: no contact
        frame.append(side.x[0])
    frame = np.array(frame)
    end = hi if force > 0 else lo
    # Without the stops the frame spring (50 N/m) would put it 20 m away.
    assert np.max(np.abs(frame)) < abs(end) + 0.05
    assert frame[-1] == pytest.approx(end + force / p.stroke_end[2], abs=0.01)


def test_the_stroke_end_changes_nothing_inside_the_stroke():
    from panto_ros.config import load_catenary
    from panto_ros.physics.pantograph.lumped import LumpedPantograph
    from panto_ros.physics.simulation import simulate
    p = load_pantograph('en50318_reference')
    free = LumpedPantograph(p.masses, p.stiffness, p.damping, p.static_force,
                            body_names=p.dof_names)
    a = simulate(p, load_catenary('simple'), speed=250 / 3.6, distance=100.0)
    b = simulate(free, load_catenary('simple'), speed=250 / 3.6, distance=100.0)
    # Exact: the same model code in this process; inside the stroke the stop adds 0.0,
    # which changes no bit (a stop that acts inside the stroke would).
    assert np.array_equal(a.force, b.force)


# --- every other model (issue 9: the stroke ends of the lagrange, modal, multibody and
# lumped monorail pantographs) --------------------------------------------------------

DT = 1e-3
STEPS = 5000  # 5 s of sustained command, the wire far above (no contact)


def _hold(p, force):
    """Return the stroke coordinate and head height each tick under ``force``, and the side."""
    side = PantographSide(p, PenaltyContact(), DT)
    side.start(0.0, 0.0)
    coord = np.empty(STEPS)
    head = np.empty(STEPS)
    for i in range(STEPS):
        side.advance(10.0, 0.0, force)
        coord[i] = _coordinate(p, side.x)
        head[i] = side.head()[0]
    return coord, head, side


def _coordinate(p, x):
    if p.name == 'hs_modal':
        return p.head(x)[0]  # the physical head displacement the modes represent
    return float(x[0])  # frame (lumped), lower-arm angle (lagrange), lift angle (multibody)


def _without_stroke_end(name, tmp_path):
    """Load the shipped config with its ``stroke_end`` key taken out (absent: no stop)."""
    import yaml

    from panto_ros import config
    raw = config.load_raw('pantographs', name)
    raw['parameters'].pop('stroke_end')
    path = tmp_path / f'{name}.yaml'
    path.write_text(yaml.safe_dump(raw))
    p = load_pantograph(path)
    assert p.stroke_end is None
    return p


# (config, command N, the free model's least excursion beyond the stroke end in the
# stroke coordinate, allowed dynamic penetration in that coordinate, allowed head
# overshoot (m) beyond where the stops put it). The modal model's airbag alone holds the
# default 1000 N limit at 0.36 m, inside its 1 m stroke, so it is driven with 10 kN.
CASES = [
    ('monorail', -1000.0, 5.0, 0.05, 0.15),
    ('monorail', 1000.0, 5.0, 0.05, 0.15),
    ('ec160_lagrange', -1000.0, 1.0, 0.03, 0.2),
    ('ec160_lagrange', 1000.0, 1.0, 0.03, 0.2),
    ('hs_modal', -10000.0, 1.0, 0.1, 0.1),
    ('hs_modal', 10000.0, 1.0, 0.1, 0.1),
]


@pytest.mark.parametrize('name, force, free_beyond, penetration, overshoot', CASES)
def test_every_model_stops_a_sustained_command_at_its_stroke_end(
        name, force, free_beyond, penetration, overshoot, tmp_path):
    p = load_pantograph(name)
    lo, hi, k = p.stroke_end[:3]
    coord, head, side = _hold(p, force)
    free_coord, free_head, _ = _hold(_without_stroke_end(name, tmp_path), force)
    end = hi if force > 0 else lo
    # Without the stop the model leaves its stroke far behind: metres for the lumped
    # monorail (10 m, 100 N/m frame) and the modal head (3 m at 10 kN); for the
    # lagrange arm, through the roof (alpha < 0, head 2 m down) or over the toggle.
    beyond = np.max(free_coord - hi) if force > 0 else np.max(lo - free_coord)
    assert beyond > free_beyond
    assert lo - penetration < np.min(coord) and np.max(coord) < hi + penetration
    # The head stays where the stops put it, give or take its suspension's travel.
    head_lo, head_hi = _head_at_stops(p)
    assert head_lo - overshoot < np.min(head) and np.max(head) < head_hi + overshoot
    assert np.max(np.abs(head)) < 1.2
    # Settled on the stop: its penetration is the static load over its stiffness.
    assert coord[-1] == pytest.approx(_settled(p, side, force, end), abs=1e-4)
    assert abs(coord[-1] - end) < 0.02


def _head_at_stops(p):
    lo, hi = p.stroke_end[:2]
    if p.name == 'ec160_lagrange':
        y = -p.M6 * p.g / p.ks  # the head hanging on its suspension, no contact
        return p.head_height(lo, y), p.head_height(hi, y)
    return lo, hi  # frame or modal head: the head rests on it


def _settled(p, side, force, end):
    """Return the static position on the stop ``end`` under ``force`` (stop as a spring)."""
    k = p.stroke_end[2]
    if p.name == 'monorail':
        # frame spring and stop share the static uplift and the command
        return (p.static_force + force + k * end) / (p.stiffness[0] + k)
    if p.name == 'hs_modal':
        kk = p.K + k * np.outer(p.phi, p.phi)
        load = p.modal_load(side.t) + p.phi * (p.F0 + force + k * end)
        return float(p.phi @ np.linalg.solve(kk, load))
    # lagrange: the drive, weights, frame spring and command moment on alpha at the stop
    y = -p.M6 * p.g / p.ks
    qa, _ = p.generalised_forces(0.0, end, y, 0.0, force)
    return end + qa / k


@pytest.mark.parametrize('force', [-10000.0, -1000.0, 1000.0])
def test_the_multibody_lift_angle_stays_between_its_stops(force):
    # The metro linkage has had its stops since it was built (config 'stops', lift angle
    # in degrees: housed at 0, below the toggle at 54.5 deg). The rope's 8.75 kN lift
    # carries it to the upper stop whatever the default 1000 N limit allows; lowering it
    # onto the housed stop takes a command beyond the rope force.
    p = load_pantograph('metro_multibody')
    lo, hi = p.theta_lo, p.theta_hi
    coord, head, _ = _hold(p, force)
    end = lo if force < p.f0 else hi
    assert lo - 0.02 < np.min(coord) and np.max(coord) < hi + 0.02
    assert coord[-1] == pytest.approx(end, abs=5e-3)
    head_end = p._rigid_head(end) - p.working_height
    assert head[-1] == pytest.approx(head_end, abs=0.02)
    assert np.min(head) > p._rigid_head(lo) - p.working_height - 0.2
    assert np.max(head) < p._rigid_head(hi) - p.working_height + 0.2


@pytest.mark.parametrize('name', ['monorail', 'ec160_lagrange', 'hs_modal'])
def test_a_stroke_end_changes_nothing_inside_the_stroke(name, tmp_path):
    from panto_ros.config import load_catenary
    from panto_ros.physics.simulation import simulate
    a = simulate(load_pantograph(name), load_catenary('simple'), speed=250 / 3.6,
                 distance=100.0)
    b = simulate(_without_stroke_end(name, tmp_path), load_catenary('simple'),
                 speed=250 / 3.6, distance=100.0)
    assert np.array_equal(a.force, b.force)  # exact: the same code, a stop adding 0.0
    assert np.ptp(a.force) > 1.0  # the runs are dynamic, not a resting head


def test_every_shipped_pantograph_has_a_stroke_end():
    from panto_ros import config
    for name in config.available('pantographs'):
        params = config.load_raw('pantographs', name)['parameters']
        assert 'stroke_end' in params or 'stops' in params, name  # stops: multibody
        p = load_pantograph(name)
        assert getattr(p, 'stroke_end', None) is not None or p.name == 'metro_multibody'
        assert 'stroke end' in config.load_raw('pantographs', name)['source'].lower() \
            or 'end stops' in config.load_raw('pantographs', name)['source'], name


@pytest.mark.parametrize('name, bad, match', [
    ('ec160_lagrange', {'stroke_end.lower': 0.7}, 'working angle'),
    ('ec160_lagrange', {'stroke_end.stiffness': 0.0}, 'stiffness'),
    ('hs_modal', {'stroke_end.upper': -0.1}, 'lower -1 < 0 < upper'),
    ('hs_modal', {'stroke_end.damping': -1.0}, 'damping'),
])
def test_a_bad_stroke_end_names_the_file_and_key(name, bad, match):
    from panto_ros.physics.params import ConfigError
    with pytest.raises(ConfigError, match=match) as err:
        load_pantograph(name, bad)
    assert f'{name}.yaml' in str(err.value)


@pytest.mark.parametrize('force', [-10000.0, 10000.0])
def test_the_exact_stepper_hands_the_modal_stop_to_runge_kutta(force):
    from panto_ros.physics.integrate import LinearStepper
    p = load_pantograph('hs_modal', {'aero.tunnel_entry_s': -1.0})  # open air: linear
    coord, head, side = _hold(p, force)
    assert isinstance(side.stepper, LinearStepper)
    end = p.stroke_end[1] if force > 0 else p.stroke_end[0]
    assert np.max(np.abs(coord)) < 1.1
    assert coord[-1] == pytest.approx(_settled(p, side, force, end), abs=1e-4)
