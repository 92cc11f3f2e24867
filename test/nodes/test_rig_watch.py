"""A wrong actuator model degrades a rig run end to end: rig report, run verdict, the bag.

``panto run --rig`` in lockstep over DDS; the bridge is told a 1 ms actuator and
virtual_rig, through the run config's ``params``, simulates a 2 ms one (the two nodes
read their rig configs apart). virtual_rig echoes the command it applied (the joint
'wire_segment/command' of rig/actuator/state), which times the watch: in lockstep every
command acts from the sample it answers (latency 0 ticks, none late).
"""

from __future__ import annotations

import json

import pytest
import yaml

from panto_ros import cli
from panto_ros.bag import BagReader
from panto_ros.nodes.common import WARN

from .conftest import Output, panto
from .test_rig_run import rig_yaml


def level(st) -> int:
    """Return a diagnostic level as an int (rclpy gives bytes, the bag's decoder may not)."""
    lv = getattr(st, 'level', st)
    return ord(lv) if isinstance(lv, bytes) else int(lv)


# A lockstep run over DDS, 26 s: out of CI's 15 minutes. CI pins the same verdict in
# batch (test/physics/rig/test_watch.py: a 1 ms wrong model degraded, with the echo too).
@pytest.mark.acceptance
def test_a_1_ms_wrong_actuator_degrades_the_run_and_the_bag(domain, tmp_path, capsys):
    # 1 ms / 60 Hz, the taylor predictor; a quicker approach and settle (the loop closes
    # 5 s after the start rather than 11).
    told = rig_yaml(tmp_path, **{'ramps.approach_velocity': 0.2, 'ramps.settle_time': 0.2,
                                 'ramps.settle_band': 10.0})
    data = yaml.safe_load(open(told))
    data['actuator']['delay'] = 0.002
    true = tmp_path / 'true_rig.yaml'
    true.write_text(yaml.safe_dump(data))
    run_cfg = tmp_path / 'run.yaml'
    run_cfg.write_text(yaml.safe_dump({'params': {'virtual_rig': {'rig': str(true)}}}))
    bag = tmp_path / 'bag'
    # 3.5 s: the watch judges its estimates from 3 s after the loop closed.
    proc = panto('run', '--config', str(run_cfg), '--rig', told, '--mode', 'lockstep',
                 '--catenary', 'simple', '--bag', str(bag), '--duration', '3.5')
    out = Output(proc)
    proc.wait(timeout=400)
    out.join()
    text = out.text()
    assert proc.returncode == 4, text  # EXIT_DEGRADED
    assert 'rig models: actuator delay 2.00 ms (config 1.00)' in text, text
    rep = json.loads((bag / 'rig_report.json').read_text())
    assert rep['run_complete'] and not rep['tripped'], rep
    act = rep['model_watch']['actuator']
    assert act['command_timing'] == 'echo', act
    lat = rep['command_latency']
    assert lat['commands'] > 3000 and lat['late'] == 0 and lat['superseded'] == 0, lat
    assert lat['p50_ticks'] == lat['max_ticks'] == 0 and lat['unmatched_echoes'] <= 1, lat
    assert 'rig commands: 0.0% of' in text and "(timed by the rig's command echo)" in text
    assert abs(act['median_delay_ms'] - 2.0) < 0.05, act
    assert abs(act['median_natural_hz'] - 60.0) < 0.6, act
    why = [r for r in rep['degraded_reasons'] if r.startswith('actuator model:')]
    assert len(why) == 1 and 'the rig config states 1.00 ms, off by -1.00 ms' in why[0], rep
    quality = json.loads((bag / 'quality_report.json').read_text())
    assert quality['verdict'] == 'degraded' and not quality['passed']
    assert f'rig_bridge: {why[0]}' in quality['reasons'], quality['reasons']
    # /diagnostics in the bag: the bridge's estimate against the configured model, and
    # the WARN with the reason once it is judged.
    with BagReader(bag) as r:
        dec = r.decoder('/diagnostics')
        mine = [st for _, _, _, data in r.messages(['/diagnostics'])
                for st in dec(data).status if 'rig_bridge' in st.name]
    values = [{kv.key: kv.value for kv in st.values} for st in mine]
    fitted = [v for v in values if 'actuator_delay_ms' in v]
    assert fitted, values[-1:]
    assert abs(float(fitted[-1]['actuator_delay_ms']) - 2.0) < 0.05, fitted[-1]
    assert float(fitted[-1]['actuator_delay_configured_ms']) == 1.0
    assert fitted[-1]['command_timing'] == 'echo', fitted[-1]
    assert float(fitted[-1]['command_latency_max_ms']) == 0.0, fitted[-1]
    warned = [st for st in mine if level(st) == level(WARN) and
              'degraded: actuator model' in st.message and 'off by -1.00 ms' in st.message]
    assert warned, [st.message for st in mine]
    # panto analyze of the bag reads it from the bridge's last rig/status.
    cli.main(['analyze', str(bag), '--no-progress', '--json'])
    doc = json.loads(capsys.readouterr().out)
    assert doc['verdict'] == 'degraded' and doc['passed'] is False, doc
    assert f'rig_bridge: {why[0]}' in doc['reasons'], doc['reasons']
