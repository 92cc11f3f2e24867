"""``panto run --rig``: the virtual rig in the whole loop; a trip exits 3, in the bag."""

from __future__ import annotations

import json

import yaml

from panto_ros.bag import BagReader

from .conftest import ROOT, Output, panto

#: Ramps that bring a test run to its loop and back sooner: parked 20 mm above the
#: virtual pantograph's stop, out at twice the speed, shorter hold and settle. Half the
#: rig steps of the shipped ramps (9.6k against 14.2k for 0.5 s of loop).
QUICK_RAMPS = {'park': 0.12, 'park_velocity': 0.1, 'hold_time': 0.1, 'settle_time': 0.2}


def rig_yaml(tmp_path, **changes) -> str:
    """Write a rig config that closes its loop quickly in lockstep; return its path."""
    data = yaml.safe_load((ROOT / 'config' / 'rigs' / 'virtual.yaml').read_text())
    data['actuator'].update(delay=0.001, natural_frequency=60.0)
    data['compensation']['predictor'] = 'taylor'
    data['ramps'].update(QUICK_RAMPS, tare_samples=100)
    for key, value in changes.items():
        section, _, k = key.partition('.')
        data[section][k] = value
    path = tmp_path / 'rig.yaml'
    path.write_text(yaml.safe_dump(data))
    return str(path)


def run(tmp_path, rig, *extra):
    bag = tmp_path / 'bag'
    proc = panto('run', '--rig', rig, '--mode', 'lockstep', '--catenary', 'simple',
                 '--bag', str(bag), *extra)
    out = Output(proc)
    proc.wait(timeout=300)
    out.join()
    return proc.returncode, out.text(), bag


def test_rig_run_records_the_loop(domain, tmp_path):
    code, text, bag = run(tmp_path, rig_yaml(tmp_path), '--duration', '0.5')
    assert code == 0, text
    rep = json.loads((bag / 'rig_report.json').read_text())
    assert rep['loop_steps'] == 500 and rep['run_complete'] and not rep['tripped'], rep
    quality = json.loads((bag / 'quality_report.json').read_text())
    assert quality['whole']['samples'] >= 500
    with BagReader(bag) as r:
        topics = r.topics()
        assert topics['/contact_force'][1] >= 501
        assert '/rig/status' in topics and '/rig/actuator/command' in topics


def test_trip_exits_3_and_is_in_the_bag_and_the_report(domain, tmp_path):
    # A force limit below the panhead's ringing as it lands on the segment: trips in
    # the approach, every time.
    rig = rig_yaml(tmp_path, **{'limits.force_max': 125.0, 'limits.force_time': 0.01})
    code, text, bag = run(tmp_path, rig, '--duration', '0.5')
    assert code == 3, text
    assert 'rig TRIPPED (force)' in text and 'TRIP force' in text
    rep = json.loads((bag / 'rig_report.json').read_text())
    assert rep['tripped'] and rep['trips'][0]['code'] == 'force'
    with BagReader(bag) as r:
        dec = r.decoder('/rig/status')
        statuses = [json.loads(dec(data).data) for _, _, _, data in r.messages('/rig/status')]
    trips = [s['trip'] for s in statuses if s['trip']]
    assert trips and trips[0]['code'] == 'force' and 'above 125' in trips[0]['reason']


def test_rig_plan(tmp_path):
    from panto_ros.nodes import params
    from panto_ros.run.config import RunConfig
    from panto_ros.run.plan import RIG_FINISHER, plan_run
    plan = plan_run(RunConfig(rig='virtual', duration=2.0, bag=str(tmp_path / 'bag')),
                    tmp_path / 'params')
    names = [s.name for s in plan.nodes]
    assert names == ['recorder', 'quality_monitor', 'catenary', 'virtual_rig', 'rig_bridge']
    assert plan.finishers == (RIG_FINISHER,) and plan.stop_order[0] == 'rig_bridge'
    bridge = plan.node('rig_bridge').parameters
    assert bridge['autostart'] and bridge['exit_on_trip'] and bridge['duration_s'] == 2.0
    assert 'contact_force>=3' in bridge['wait_for'] and 'rig/status>=1' in bridge['wait_for']
    assert plan.node('catenary').parameters['speed_ramp_m'] == 50.0
    for spec in plan.nodes:
        assert params.validate(spec.name, spec.parameters) == [], spec.name
    # Realtime: virtual_rig's tick thread one above the loop's processes (SCHED_FIFO 10),
    # as a rig keeps its own time; lockstep: normal scheduling.
    assert plan.node('virtual_rig').env['PANTO_RT_PRIORITY'] == '10'
    assert plan.node('virtual_rig').parameters['realtime_priority'] == 11
    lock = plan_run(RunConfig(rig='virtual', mode='lockstep', duration=2.0,
                              bag=str(tmp_path / 'bag')), tmp_path / 'lock')
    assert 'realtime_priority' not in lock.node('virtual_rig').parameters
