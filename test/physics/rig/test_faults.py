"""The virtual rig's faults: their settings, what a faulty rig publishes, the truth."""

import math

import pytest

from panto_ros.config import load_pantograph
from panto_ros.physics.rig.plant import (
    FAULTS,
    Fault,
    FaultInjector,
    RigSample,
    Truth,
    VirtualRig,
    check_fault,
)

DT = 1e-3


def sample(n: int, force: float = 100.0, cell: float = 90.0, z: float = 0.03) -> RigSample:
    return RigSample(n * DT, cell + n, z, 0.01 * n, 0.0, force, z + 0.001, n)


def play(fault: Fault, n: int, **kw) -> tuple[FaultInjector, list[list]]:
    """Feed samples 1..n; return the injector and, per sample, what went out."""
    inj = FaultInjector(fault)
    return inj, [inj.process(sample(i, **kw)) for i in range(1, n + 1)]


@pytest.mark.parametrize('kind, at, value, since, message', [
    ('load_cel_stale', 0.0, 0.0, 'start', "fault 'load_cel_stale' is unknown; known: "
     '"" (none), load_cell_stale'),
    ('stuck', -1.0, 0.0, 'start', 'fault_at_s must be a time >= 0 s'),
    ('burst', 1.0, 0.0, 'start', "fault 'burst' needs fault_value: how long samples are "
     'withheld (s, > 0)'),
    ('stall', 1.0, -0.03, 'start', "fault 'stall' needs fault_value"),
    ('offset_drift', 1.0, 0.0, 'start', "fault 'offset_drift' needs fault_value: the drift "
     'rate'),
    ('stuck', 1.0, 2.0, 'start', "fault 'stuck' takes no fault_value, got 2.0"),
    ('', 4.0, 0.0, 'start', 'fault_at_s and fault_value need a fault'),
    ('stall', 1.0, math.nan, 'start', 'fault_value must be finite'),
    ('stall', 1.0, 0.03, 'loop', "fault_from 'loop' is not one of start, contact"),
])
def test_bad_fault_settings_name_the_parameter(kind, at, value, since, message):
    assert message in check_fault(kind, at, value, since)
    with pytest.raises(ValueError, match='fault'):
        Fault(kind, at, value, since)


def test_sound_fault_settings():
    assert check_fault('', 0.0, 0.0) is None
    for kind in FAULTS:
        value = {'offset_drift': -5.0, 'burst': 0.005, 'stall': 0.03}.get(kind, 0.0)
        assert check_fault(kind, 4.0, value, 'contact') is None, kind


def test_no_fault_publishes_every_sample_unchanged():
    inj, out = play(Fault(), 50)
    assert [len(o) for o in out] == [1] * 50
    assert [o[0].load_cell for o in out] == [90.0 + n for n in range(1, 51)]
    assert all(o[0].state and o[0].imu for o in out)
    assert inj.began is None and not inj.stuck


@pytest.mark.parametrize('kind, value, check', [
    ('load_cell_stale', 0.0, lambda o, s: o.load_cell is None and o.state),
    ('nan_force', 0.0, lambda o, s: math.isnan(o.load_cell) and o.state),
    ('sign_flip', 0.0, lambda o, s: o.load_cell == -s.load_cell),
    ('state_dropped', 0.0, lambda o, s: not o.state and o.load_cell == s.load_cell),
    ('offset_drift', 5.0, lambda o, s: o.load_cell == pytest.approx(
        s.load_cell + 5.0 * (s.t - 0.02), abs=1e-12)),
    ('stuck', 0.0, lambda o, s: o.load_cell == s.load_cell and o.state),
])
def test_single_stream_faults_last_from_the_onset(kind, value, check):
    inj, out = play(Fault(kind, 0.02, value), 60)
    for n, o in enumerate(out, start=1):
        assert len(o) == 1
        s = o[0].sample
        if n < 20:
            assert o[0].load_cell == s.load_cell and o[0].state, (kind, n)
        else:
            assert check(o[0], s), (kind, n, o[0])
    assert inj.began == pytest.approx(0.02)
    assert inj.stuck == (kind == 'stuck')


def test_sign_flip_from_the_start():
    inj, out = play(Fault('sign_flip'), 3)
    assert [o[0].load_cell for o in out] == [-91.0, -92.0, -93.0]
    assert inj.onset == 0.0 and inj.began == pytest.approx(DT)


def test_burst_withholds_then_publishes_all_at_once_with_their_stamps():
    inj, out = play(Fault('burst', 0.1, 0.005), 200)
    assert [len(o) for o in out[99:106]] == [0, 0, 0, 0, 0, 6, 1]
    released = out[104]
    assert [o.sample.n for o in released] == [100, 101, 102, 103, 104, 105]
    assert [o.load_cell for o in released] == [190.0 + k for k in range(6)]
    assert all(len(o) == 1 for o in out[:99] + out[105:])
    assert inj.withheld == 5 and inj.dropped == 0
    # Every sample went out once, in stamp order.
    sent = [o.sample.n for batch in out for o in batch]
    assert sent == list(range(1, 201))


def test_stall_drops_the_samples_and_resumes_fresh():
    inj, out = play(Fault('stall', 0.1, 0.03), 200)
    assert all(len(o) == 0 for o in out[99:129])
    assert [o.sample.n for o in out[129]] == [130]
    sent = [o.sample.n for batch in out for o in batch]
    assert sent == list(range(1, 100)) + list(range(130, 201))
    assert inj.dropped == 30 and inj.withheld == 0


def test_onset_counted_from_the_first_contact():
    inj = FaultInjector(Fault('load_cell_stale', 0.05, since='contact'))
    out = [inj.process(sample(n, force=0.0)) for n in range(1, 101)]
    assert all(o[0].load_cell is not None for o in out) and inj.onset is None
    out = [inj.process(sample(n, force=50.0)) for n in range(101, 300)]
    assert inj.contact_t == pytest.approx(0.101) and inj.onset == pytest.approx(0.151)
    gone = [n for n, o in zip(range(101, 300), out) if o[0].load_cell is None]
    assert gone[0] == 151 and gone[-1] == 299
    rep = inj.report()
    assert rep['fault'] == 'load_cell_stale' and rep['onset_s'] == pytest.approx(0.151)
    assert rep['began_s'] == pytest.approx(0.151) and rep['first_contact_s'] == \
        pytest.approx(0.101)


def test_stuck_actuator_holds_the_segment_whatever_the_command(rig):
    vr = VirtualRig(load_pantograph('en50318_reference'), rig, DT)
    vr.reset(0.05)
    for _ in range(100):
        s = vr.step(0.049)
    assert s.z == pytest.approx(0.049, abs=1e-6)  # it follows while it works
    vr.stuck = True
    z = s.z
    forces = []
    for u in (0.0, -0.1, 0.2) * 100:
        s = vr.step(u)
        forces.append(s.contact_force)
        assert s.z == z and s.v == 0.0 and s.a == 0.0
    assert s.t == pytest.approx(0.4)
    # The pantograph still presses on the seized segment (below its stop at 0.1 m).
    assert min(forces) > 20.0


def test_truth_keeps_the_largest_force_and_the_end():
    t = Truth(force_limit=350.0)
    for n, f in enumerate([0.0, 120.0, 351.5, 80.0, 0.0]):
        t.add(RigSample(n * DT, 0.0, 0.1 - 0.01 * n, -0.3 + 0.1 * n, 0.0, f, 0.1, n),
              after=n >= 3)
    r = t.report()
    assert r['samples'] == 5
    assert r['max_contact_force_n'] == 351.5 and r['max_contact_force_t_s'] == 2 * DT
    assert r['max_contact_force_after_onset_n'] == 80.0
    assert r['max_segment_speed_mps'] == pytest.approx(0.3)
    assert r['max_segment_speed_after_onset_mps'] == pytest.approx(0.1)
    assert r['final_segment_z_m'] == pytest.approx(0.06) and r['final_contact_force_n'] == 0.0
    assert r['over_force_limit_count'] == 1
    assert r['over_force_limit_longest_s'] == pytest.approx(DT)
    assert Truth().report()['max_contact_force_n'] is None


def test_truth_times_the_force_over_the_limit():
    t = Truth(force_limit=350.0)
    forces = [100.0] * 5 + [360.0] * 30 + [100.0] * 5 + [400.0] * 12 + [100.0]
    for n, f in enumerate(forces):
        t.add(RigSample(n * DT, 0.0, 0.0, 0.0, 0.0, f, 0.0, n))
    r = t.report()
    assert r['over_force_limit_count'] == 2
    assert r['over_force_limit_longest_s'] == pytest.approx(0.030)
    assert r['max_contact_force_n'] == 400.0 and r['max_contact_force_t_s'] == \
        pytest.approx(0.040)
