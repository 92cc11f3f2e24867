"""virtual_rig as a rig that is not what the bridge is told (issue 22), over real DDS.

In lockstep the node equals the batch loop run with the same true rig and pantograph
(``loop.session(..., true_rig=...)`` on the perturbed pantograph), and its log and its
report say what it simulates.
"""

from __future__ import annotations

import json

from geometry_msgs.msg import WrenchStamped
import numpy as np
import pytest

from panto_ros.nodes.common import LOCKSTEP_QOS, stamp_ns

from .test_rig import QUICK, Recorder, procs, rig_file  # noqa: F401 (procs: a fixture)

V = 250 / 3.6

#: name -> (virtual_rig overrides, pantograph factors, the bridge's rig file changes)
VARIANTS = {
    # An actuator identified 1 ms fast and 10 Hz high, and the pantograph off
    # its model.
    'wrong': ({'actuator_delay_s': 0.002, 'actuator_natural_hz': 50.0,
               'head_mass_factor': 1.15,
               'head_stiffness_factor': 0.8, 'frame_damping_factor': 2.0}, {}),
    # A fast actuator with a heavy segment (the bridge told so).
    'fast': ({'actuator_natural_hz': 400.0, 'segment_mass_kg': 3.0},
             {'actuator.natural_frequency': 400.0, 'segment.mass': 3.0}),
}


# Acceptance runs (CI stays under 15 minutes): in CI the wrong rig over DDS is
# test_rig_watch's (virtual_rig told another actuator), the fast rig test_rig_command's.
@pytest.mark.acceptance
@pytest.mark.parametrize('variant', list(VARIANTS))
def test_lockstep_wrong_rig_equals_batch(domain, probe, procs, tmp_path, variant):  # noqa: F811
    from panto_ros.config import load_catenary, load_pantograph, load_rig
    from panto_ros.physics.rig import loop
    from panto_ros.physics.rig.plant import perturbed_pantograph, stage_factors, wrong_rig
    overrides, told_changes = VARIANTS[variant]
    # The Smith predictor: on a wrong actuator the Taylor scheme rings (force s.d. 35 N)
    # and grows the last-bit differences between the node's stamps and the batch's
    # summed sub-steps to newtons within 300 samples.
    # The open-loop pantograph observer: the pinned one (head_from_force) on this wrong
    # rig grows the same last-bit differences from 1e-12 N to 19 N within 300 samples
    # (measured); its lockstep equality with the exact rig is test_rig.py's.
    quick = {**QUICK, 'load_cell.noise_rms': 0.0, 'compensation.predictor': 'model',
             'compensation.head_from_force': False}
    model = ['catenary:=simple', 'speed_kmh:=250.0', 'pantograph:=en50318_reference']
    sim_file = rig_file(tmp_path, 'sim', **quick)
    told_file = rig_file(tmp_path, 'told', **{**quick, **told_changes})
    report = tmp_path / 'virtual_rig.json'
    steps = 300
    forces = Recorder(probe, WrenchStamped, 'contact_force', LOCKSTEP_QOS)
    rig_proc, rig_out = procs('virtual_rig', f'rig:={sim_file}', 'mode:=lockstep',
                              f'report_path:={report}',
                              *(f'{k}:={v!r}' for k, v in overrides.items()))
    procs('catenary', 'catenary:=simple', 'speed_kmh:=250.0', 'mode:=lockstep',
          f'speed_ramp_m:={load_rig(told_file).speed_ramp}')
    bridge, out = procs('rig_bridge', f'rig:={told_file}', 'mode:=lockstep', 'autostart:=true',
                        f'duration_s:={steps / 1000}', 'exit_when_parked:=true', *model)
    bridge.wait(timeout=120)
    assert bridge.returncode == 0, out.text()
    rig_proc.terminate()
    rig_proc.wait(timeout=20)
    got = {stamp_ns(m.header.stamp): m.wrench.force.z for m in forces.items}
    node_forces = np.array([got[round(n * 1e6)] for n in range(1, steps + 1)])

    pantograph = load_pantograph('en50318_reference')  # the bridge's model
    factors = stage_factors(pantograph, (overrides.get('head_mass_factor', 1.0),
                                         overrides.get('head_stiffness_factor', 1.0), 1.0),
                            (1.0, 1.0, overrides.get('frame_damping_factor', 1.0)))
    true_rig = wrong_rig(load_rig(sim_file), delay=overrides.get('actuator_delay_s'),
                         natural_hz=overrides.get('actuator_natural_hz'),
                         segment_mass=overrides.get('segment_mass_kg'))
    on_rig = perturbed_pantograph(load_pantograph('en50318_reference'), factors)
    batch = loop.session(on_rig, load_catenary('simple'), load_rig(told_file), speed=V,
                         steps=steps, true_rig=true_rig,
                         line_copy=load_catenary('simple'), pantograph_model=pantograph)
    assert np.max(np.abs(node_forces - batch['force'])) < 1e-9 * 120.0
    assert got[0] == pytest.approx(batch['t0_force'], abs=1e-9)
    # ... and not the batch loop of the rig file the virtual rig was given, as it is:
    # the overrides acted.
    plain = loop.session(load_pantograph('en50318_reference'), load_catenary('simple'),
                         load_rig(sim_file), speed=V, steps=steps,
                         line_copy=load_catenary('simple'))
    assert np.max(np.abs(plain['force'] - batch['force'])) > 0.1

    rep = json.loads(report.read_text())['simulated']
    a = true_rig.actuator
    assert (rep['actuator_delay_s'], rep['actuator_natural_hz'], rep['segment_mass_kg']) == \
        (a.delay, a.natural_hz, true_rig.segment_mass)
    assert rep['pantograph_factors'] == factors
    rig_out.join()
    text = rig_out.text()
    assert "the simulated rig is not the rig config 'sim'" in text, text
    if factors:
        assert "the simulated pantograph is 'en50318_reference' off from its config" in text
        assert 'masses.1 x1.15, stiffness.1 x0.8, damping.0 x2' in text, text
