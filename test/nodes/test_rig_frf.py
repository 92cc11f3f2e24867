"""rig_bridge's frf task over real DDS: the pantograph's stepped sine through the segment.

In lockstep the node's measurement equals the batch run of the same procedure
(``loop.frf_session``) to rounding, and the batch ``panto rig frf`` path
(``pantograph_id.run_virtual``, static contact placed rather than approached) within
the stated tolerance; the bridge parks (measured) and writes the file ``panto rig fit``
reads. A stop of the stepped sine ends it tripped, parked, and with no file.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from .test_rig import QUICK, procs, rig_file  # noqa: F401 (procs: a fixture)

#: A quick rig (noise off, so the node and the batch see the same load cell): short
#: tare, a park 10 mm above the panhead's stop and fast ramps, at 500 Hz.
FAST = {'load_cell.noise_rms': 0.0, 'ramps.tare_samples': 100, 'ramps.park': 0.11,
        'ramps.approach_velocity': 0.2, 'ramps.park_velocity': 0.2, 'ramps.settle_time': 0.2}
RATE = 500.0
#: Three frequencies between the frame's and the contact spring's modes, 3 mm: about
#: 7 s of rig time.
SHORT = {'frf_fmin': 5.0, 'frf_fmax': 7.0, 'frf_points': 3, 'frf_max_amplitude': 0.003}
#: |D_node / D_batch - 1| against the batch path (measured 2.4e-3 at 5 Hz, where the
#: frame's slow mode still rings from the approach, and < 2e-4 above).
BATCH_TOLERANCE = 0.01


def frf_nodes(procs, rig, tmp_path, frf):  # noqa: F811
    """Run virtual_rig and rig_bridge's frf task in lockstep; return rc, output, report."""
    out_file, report = tmp_path / 'm.yaml', tmp_path / 'bridge.json'
    _, vr_out = procs('virtual_rig', f'rig:={rig}', 'mode:=lockstep', f'rate_hz:={RATE}')
    bridge, out = procs('rig_bridge', f'rig:={rig}', 'mode:=lockstep', f'rate_hz:={RATE}',
                        'task:=frf', 'autostart:=true', 'exit_when_parked:=true',
                        'exit_on_trip:=true', f'frf_path:={out_file}',
                        f'report_path:={report}', *(f'{k}:={v!r}' for k, v in frf.items()))
    bridge.wait(timeout=60)
    return bridge.returncode, out.text() + vr_out.text(), json.loads(report.read_text()), \
        out_file


def plan_of(frf):
    from panto_ros.physics.rig import pantograph_id as pid
    return pid.default_plan(0.0, frf['frf_fmin'], frf['frf_fmax'], frf['frf_points'],
                            max_amplitude=frf['frf_max_amplitude'])


def test_lockstep_frf_equals_the_batch_path(domain, probe, procs, tmp_path):  # noqa: F811
    from panto_ros.config import load_pantograph, load_rig, read_yaml
    from panto_ros.physics.rig import loop
    from panto_ros.physics.rig import pantograph_id as pid
    rig = rig_file(tmp_path, **{**QUICK, **FAST})
    rc, text, rep, out_file = frf_nodes(procs, rig, tmp_path, SHORT)
    assert rc == 0, text
    assert not rep['tripped'] and rep['parked'] and rep['task'] == 'frf', rep
    assert rep['frf']['complete'] and rep['frf']['written'], rep['frf']
    assert rep['park_measured_m'] == pytest.approx(0.11, abs=0.002)
    meas = pid.FrfMeasurement.from_dict(read_yaml(out_file))
    assert meas.info['path'] == 'rig_bridge, frf task, lockstep'
    assert list(meas.freqs) == pytest.approx([5.0, np.sqrt(35.0), 7.0])
    assert meas.settled.all()

    dt = 1.0 / RATE
    session = loop.frf_session(load_pantograph('en50318_reference'), load_rig(rig),
                               plan_of(SHORT), dt=dt)
    same = session['measurement']
    assert session['parked'] and session['trip'] is None
    assert meas.samples == same.samples
    np.testing.assert_allclose(meas.stiffness, same.stiffness, rtol=1e-9)
    assert meas.static_force == pytest.approx(same.static_force, abs=1e-9)
    batch = pid.run_virtual(load_pantograph('en50318_reference'), load_rig(rig),
                            plan_of(SHORT), dt=dt)
    ratio = meas.stiffness / batch.stiffness
    assert np.max(np.abs(ratio - 1.0)) < BATCH_TOLERANCE, ratio
    assert meas.static_force == pytest.approx(batch.static_force, abs=0.2)
    assert 'frf done: 3 frequencies' in text and 'parked: measured' in text


@pytest.mark.acceptance
def test_a_stop_of_the_sine_trips_parks_and_writes_nothing(domain, probe, procs,  # noqa: F811
                                                           tmp_path):
    # 5, 7.7, then 12 Hz: the jump to 12 Hz, by the contact spring's mode (13 Hz),
    # outgrows the amplitude's forecast and the force leaves the band of sure contact
    # (batch: at t = 8.6 s, 19.9 N of the static 118.4 N).
    frf = {**SHORT, 'frf_fmax': 12.0}
    rig = rig_file(tmp_path, **{**QUICK, **FAST})
    rc, text, rep, out_file = frf_nodes(procs, rig, tmp_path, frf)
    assert rc == 3, text
    assert rep['tripped'] and rep['trips'][0]['code'] == 'frf_stopped', rep['trips']
    assert 'the contact may not hold' in rep['trips'][0]['reason']
    assert rep['parked'] and rep['actuator'] == 'parked', rep
    assert not out_file.exists()
    assert not rep['frf']['complete'] and not rep['frf']['written']
    assert rep['frf']['not_written_because'].startswith('tripped (frf_stopped)')


@pytest.mark.acceptance
@pytest.mark.parametrize('mode', ['lockstep', 'realtime'])
def test_panto_rig_frf_over_virtual_rig_recovers_the_natural_frequencies(domain, tmp_path,
                                                                         capsys, mode):
    # The README's procedure on the shipped virtual rig (0.5 N noise, the default band,
    # 1 kHz): panto rig frf --hardware virtual, then panto rig fit. About 110 s of wall
    # time each. Measured (2026-12-24): lockstep -0.67 / +0.04 % (residual 0.77 %),
    # realtime -1.17 / -0.47 % (2.9 %: virtual_rig applies an answer that came within
    # its period from the sample it answers, a period before the bridge dates it; the
    # batch run with that dating gives the same 3.5 %).
    from panto_ros.cli import main
    from panto_ros.config import load_pantograph
    from panto_ros.physics.modes import modal_analysis
    out, fitted = tmp_path / 'm.yaml', tmp_path / 'on_rig.yaml'
    code = main(['rig', 'frf', str(out), '--hardware', 'virtual', '--mode', mode,
                 '--rig', 'virtual', '--quiet'])
    rep = json.loads((tmp_path / 'm_bag' / 'rig_report.json').read_text())
    # virtual_rig plays no fault here: samples that came late and together are this
    # computer's stall of virtual_rig (a 9 ms one degraded 3 of 3 attempts in a loaded
    # acceptance run, 2026-12-24), as a stall of the bridge is its stall of the bridge.
    bursts = [b for b in rep['bursts'] if b['samples'] >= 3]
    if mode == 'realtime' and code != 0 and (rep['stalls'] or bursts):
        # A stall degrades (exit 4, the file written and saying so) or trips (no file):
        # never a measurement that claims a clean run.
        assert code == 4 or (code == 3 and rep['parked'] and not out.exists()), rep
        stalled = [f'the realtime bridge {len(rep["stalls"])} time(s), up to '
                   f'{max(s["length_ms"] for s in rep["stalls"]):.0f} ms'] if rep['stalls'] \
            else []
        if bursts:
            stalled.append(f'virtual_rig {len(bursts)} time(s), its samples up to '
                           f'{max(b["length_ms"] for b in bursts):.0f} ms late')
        pytest.skip(f'this computer stalled {" and ".join(stalled)} (exit {code}: '
                    f'{rep["trips"] or rep["degraded_reasons"]})')
    assert code == 0, capsys.readouterr()
    assert rep['parked'] and not rep['tripped'] and rep['frf']['written'], rep
    capsys.readouterr()
    assert main(['rig', 'fit', str(out), '-o', str(fitted), '--json']) == 0
    fit = json.loads(capsys.readouterr().out)
    truth = modal_analysis(load_pantograph('en50318_reference'))[0]
    assert fit['virtual_pantograph_natural_frequencies_hz'] == pytest.approx(list(truth))
    assert max(abs(e) for e in fit['natural_frequency_errors_pct']) < 2.0, fit
    assert fit['residual']['rms_log_magnitude'] < 0.05, fit['residual']
    load_pantograph(str(fitted))  # what the bridge's pantograph parameter then takes
