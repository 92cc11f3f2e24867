"""A rig and a pantograph that are not what the bridge is told (issue 22), in batch."""

import numpy as np
import pytest

from panto_ros.config import load_catenary, load_pantograph
from panto_ros.physics.rig import loop
from panto_ros.physics.rig.plant import perturbed_pantograph, stage_factors, wrong_rig

V = 250 / 3.6
PAN = 'en50318_reference'
#: The issue's case: head mass +15 %, head stiffness -20 %, frame damping x2.
ISSUE_CASE = {'masses.head': 1.15, 'stiffness.head': 0.8, 'damping.frame': 2.0}


def test_perturbed_pantograph_scales_each_stage():
    base = load_pantograph('dsa380_three_mass')  # bottom-up: lower_frame, upper_frame, head
    out = perturbed_pantograph(base, {'masses.head': 1.15, 'stiffness.1': 0.8,
                                      'damping.*': 2.0, 'masses.lower_frame': 0.5})
    np.testing.assert_allclose(out.masses, [2.9, 6.0, 7.12 * 1.15])
    np.testing.assert_allclose(out.stiffness, [0.1, 14100.0 * 0.8, 9430.0])
    np.testing.assert_allclose(out.damping, [140.0, 0.0, 0.0])  # a zero stays zero
    assert out.static_force == base.static_force and out.stroke_end == base.stroke_end
    np.testing.assert_allclose(base.masses, [5.8, 6.0, 7.12])  # the original is untouched
    # The model itself changed, not only its arrays: the head's mode moved.
    assert out.linear_mck()[0][2, 2] == pytest.approx(7.12 * 1.15)
    for bad, culprit in (({'mass.head': 1.1}, 'mass.head'), ({'masses.roof': 1.1}, 'roof'),
                         ({'masses.head': 0.0}, 'masses.head'), ({'masses.7': 2}, '7')):
        with pytest.raises(ValueError, match=culprit):
            perturbed_pantograph(base, bad)
    with pytest.raises(ValueError, match='lumped'):
        perturbed_pantograph(load_pantograph('ec160_lagrange'), {'masses.head': 1.1})


def test_stage_factors_and_wrong_rig(rig):
    pan = load_pantograph(PAN)  # frame, head
    assert stage_factors(pan) == {}
    assert stage_factors(pan, (1.15, 0.8, 1.0), (1.0, 1.0, 2.0)) == {
        'masses.1': 1.15, 'stiffness.1': 0.8, 'damping.0': 2.0}
    r = wrong_rig(rig, delay=0.003, natural_hz=400.0, segment_mass=3.0)
    assert (r.actuator.delay, r.actuator.natural_hz, r.segment_mass) == (0.003, 400.0, 3.0)
    assert r.actuator.damping == rig.actuator.damping and r.limits == rig.limits
    assert wrong_rig(rig) is rig


def test_head_from_force_needs_a_lumped_model(rig):
    from panto_ros.physics.contact import PenaltyContact
    from panto_ros.physics.rig.actuator import Actuator
    from panto_ros.physics.rig.compensation import PantographPredictor
    assert rig.head_from_force  # the shipped rig's
    with pytest.raises(ValueError, match='head_from_force'):
        PantographPredictor(load_pantograph('ec160_lagrange'), PenaltyContact(), 1e-3,
                            Actuator(rig.actuator, 2.5e-4), pin_head=True)


def _case(rig, factors, **kw):
    return loop.wrong_rig_run(load_pantograph(PAN),
                              perturbed_pantograph(load_pantograph(PAN), factors),
                              load_catenary('simple'), loop.fidelity_case_rig(rig, 0.005, 40.0)
                              .with_values(**kw), speed=V)


def test_the_issue_case_holds_with_the_head_from_force_and_trips_without(rig):
    # Bridge told the config's pantograph; on the rig: head mass +15 %, head stiffness
    # -20 %, frame damping x2. Measured (5 ms / 40 Hz, simple, 250 km/h): with the
    # open-loop model s +190 % and a contact_chatter trip at 3.8 s.
    out = _case(rig, ISSUE_CASE)
    assert out['would_trip'] is None, out['would_trip']
    assert abs(out['truth']['s']) < 5.0 and abs(out['truth']['fm']) < 0.5, out['truth']
    assert abs(out['reported']['s']) < 2.0, out['reported']
    bare = _case(rig, ISSUE_CASE, head_from_force=False)
    assert bare['would_trip'] is not None and abs(bare['truth']['s']) > 20.0, bare['truth']


@pytest.mark.parametrize('factor', [0.7, 1.3])
def test_a_panhead_off_by_thirty_percent_stays_stable(rig, factor):
    # The loop's one sensitive parameter, at both ends of the +/-30 % row (measured:
    # s -0.09 % at 0.7, +0.33 % at 1.3; with the open-loop model 1.3 trips at 1.8 s).
    out = _case(rig, {'masses.head': factor})
    assert out['would_trip'] is None, out['would_trip']
    assert abs(out['truth']['s']) < 5.0, out['truth']


def test_wrong_rig_parameters_are_checked():
    from panto_ros.nodes import params
    ok = {'actuator_delay_s': 0.003, 'actuator_natural_hz': 400.0, 'segment_mass_kg': 3.0,
          'head_mass_factor': 1.15, 'actuator_damping': -1.0}
    assert params.validate('virtual_rig', ok) == []
    for name, value in (('actuator_delay_s', -0.5), ('actuator_natural_hz', 0.0),
                        ('segment_mass_kg', -0.2), ('head_mass_factor', 0.0),
                        ('frame_damping_factor', 11.0)):
        errors = params.validate('virtual_rig', {name: value})
        assert len(errors) == 1 and name in errors[0], (name, errors)
    assert all(params.VIRTUAL_RIG[n].read_only for n in ok)
