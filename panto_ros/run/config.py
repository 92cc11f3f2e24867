"""The run config: ``RunConfig``, its one table of checks (``FIELDS``) and its sources.

config/hil.yaml or a run config file (``load_run_config``), command-line options
(``apply_overrides``) and launch arguments (``config_from_launch_arguments``) all go
through ``check_value``, whose errors name the option, key or argument as the user
wrote it. The node parameter ranges come from panto_ros.nodes.params, so the run and
the nodes agree.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
import os
from pathlib import Path
from typing import Any, Mapping

from panto_ros import config as model_config
from panto_ros.nodes import params as node_params
from panto_ros.physics.params import ConfigError, ParamReader

NODE_MODULES = {
    'recorder': 'panto_ros.nodes.recorder',
    'quality_monitor': 'panto_ros.nodes.quality_monitor',
    'catenary': 'panto_ros.nodes.catenary',
    'pantograph_sim': 'panto_ros.nodes.pantograph_sim',
    'virtual_rig': 'panto_ros.nodes.virtual_rig',
    'rig_bridge': 'panto_ros.nodes.rig_bridge',
}
DEFAULT_RUN_CONFIG = 'hil.yaml'
MODES = node_params.MODES
#: Train speed (km/h): the range every node that takes a speed accepts.
SPEED_KMH_MAX = node_params.SPEED_KMH_RANGE[1]
#: Loop rate (Hz), the range both ends of the loop accept.
RATE_HZ_RANGE = node_params.RATE_HZ_RANGE
#: Where the rig hardware comes from with ``rig``: virtual_rig, or the rig's own drivers.
HARDWARE = ('virtual', 'external')

#: RunConfig field -> (type, limits). The one table behind the run config file, the
#: command-line options and the launch arguments. ``duration`` and ``bag`` may be None.
FIELDS: dict[str, tuple[type, dict]] = {}


def _limits(node: str, param: str, **extra) -> dict:
    """Return a node parameter's range as FIELDS limits, so the run and the node agree."""
    lo, hi = node_params.TABLES[node][param].range
    return {'minimum': lo, 'maximum': hi, **extra}


FIELDS.update({
    'pantograph': (str, {}),
    'catenary': (str, {}),
    'deviation': (str, {}),
    'seed': (int, {'minimum': 0, 'maximum': node_params.SEED_RANGE[1]}),
    # A run needs a moving train: 0 (the node's "model default") is refused here.
    'speed_kmh': (float, {'positive': True, 'maximum': SPEED_KMH_MAX}),
    'mode': (str, {'choices': MODES}),
    'rate_hz': (float, {'minimum': RATE_HZ_RANGE[0], 'maximum': RATE_HZ_RANGE[1]}),
    'substeps': (int, _limits('pantograph_sim', 'substeps')),
    'duration': (float, {'positive': True,
                         'maximum': _limits('pantograph_sim', 'duration_s')['maximum']}),
    'start_position': (float, {'nonneg': True,
                               'maximum': _limits('catenary', 'start_position')['maximum']}),
    'limit_profile': (str, {'choices': node_params.LIMIT_PROFILES}),
    'watchdog_s': (float, _limits('pantograph_sim', 'watchdog_s')),
    'watchdog_action': (str, {'choices': node_params.WATCHDOG_ACTIONS}),
    'realtime_priority': (int, {'minimum': 0, 'maximum': 99}),
    'record': (bool, {}),
    'bag': (str, {}),
    'overwrite': (bool, {}),
    'start_timeout': (float, {'positive': True, 'maximum': _limits(
        'pantograph_sim', 'start_timeout_s')['maximum']}),
    'network': (bool, {}),
    'pantographs': (int, _limits('catenary', 'pantographs')),
    'spacing': (float, _limits('catenary', 'spacing')),
    'rig': (str, {}),
    'hardware': (str, {'choices': HARDWARE}),
})
_OPTIONAL = ('duration', 'bag', 'rig', 'deviation', 'seed')


@dataclass
class RunConfig:
    """Everything a run needs beyond the shipped node parameter files."""

    pantograph: str = 'en50318_reference'
    catenary: str = 'simple'
    deviation: str | None = None  # geometry deviation file: the FE line as built
    seed: int | None = None  # its seed (None: the deviation file's own seed:)
    speed_kmh: float = 250.0
    mode: str = 'realtime'
    rate_hz: float = 1000.0
    substeps: int = 4
    duration: float | None = None
    start_position: float = 0.0
    limit_profile: str = 'en50367'
    watchdog_s: float = 0.05
    watchdog_action: str = 'zero_command'
    realtime_priority: int = 10
    record: bool = True
    bag: str | None = None
    overwrite: bool = False
    start_timeout: float = 120.0
    network: bool = False  # False: DDS discovery on this host only
    pantographs: int = 1  # on the line, each ``spacing`` m behind the one before
    spacing: float = 200.0
    rig: str | None = None  # rig config (config/rigs): the virtual rig in the loop
    hardware: str = 'virtual'  # with rig: 'external' leaves virtual_rig out
    params: dict = field(default_factory=dict)  # extra ROS parameters per node


def check_value(name: str, value: Any, label: str | None = None) -> Any:
    """Check one RunConfig value against ``FIELDS``; errors name ``label`` (the option).

    Returns the value as its field's type (an int for a float field becomes a float).
    """
    label = label or name
    kind, lim = FIELDS[name]
    if value is None and name in _OPTIONAL:
        return None
    if kind is float or kind is int:
        ok = not isinstance(value, bool) and isinstance(value, (int, float) if kind is float
                                                         else int)
        if not ok:
            raise ConfigError(f'{label} must be {"a number" if kind is float else "an integer"}'
                              f', got {value!r}')
        value = kind(value)
        if not math.isfinite(value):
            raise ConfigError(f'{label} must be a finite number, got {value!r}')
        lo = 0 if lim.get('positive') or lim.get('nonneg') else lim.get('minimum')
        hi = lim.get('maximum')
        low_ok = lo is None or (value > lo if lim.get('positive') else value >= lo)
        if not (low_ok and (hi is None or value <= hi)):
            left = '(' if lim.get('positive') else '['
            if hi is None:
                want = f'> {lo:g}' if lim.get('positive') else f'>= {lo:g}'
            else:
                want = f'in {left}{lo:g}, {hi:g}]'
            raise ConfigError(f'{label} must be {want}, got {value:g}')
        return value
    if not isinstance(value, kind):
        what = 'true or false' if kind is bool else 'a string'
        raise ConfigError(f'{label} must be {what}, got {value!r}')
    if lim.get('choices') and value not in lim['choices']:
        raise ConfigError(f'{label} must be one of {", ".join(lim["choices"])}, '
                          f'got {value!r}')
    return value


def parse_value(name: str, text: str, label: str | None = None) -> Any:
    """Parse a launch argument's text as field ``name`` and check it."""
    label = label or name
    kind = FIELDS[name][0]
    text = text.strip()
    if kind is bool:
        if text.lower() not in ('true', 'false'):
            raise ConfigError(f'{label} must be true or false, got {text!r}')
        return text.lower() == 'true'
    if kind in (float, int):
        try:
            value = kind(text)
        except ValueError:
            raise ConfigError(f'{label} must be {"a number" if kind is float else "an integer"}'
                              f', got {text!r}') from None
        return check_value(name, value, label)
    return check_value(name, text, label)


def check_run_config(cfg: RunConfig) -> RunConfig:
    """Check every field of ``cfg`` (errors name the field); return it."""
    for name in FIELDS:
        setattr(cfg, name, check_value(name, getattr(cfg, name)))
    for node in cfg.params:
        if node not in NODE_MODULES:
            raise ConfigError(f'params: unknown node {node!r}; known: {sorted(NODE_MODULES)}')
    return cfg


def apply_overrides(cfg: RunConfig, values: Mapping[str, Any],
                    labels: Mapping[str, str] | None = None) -> RunConfig:
    """Set ``values`` (field -> value; None: keep) on ``cfg``, each checked.

    ``labels`` names each field as the user wrote it (``--speed``) in the errors.
    """
    for name, value in values.items():
        if name not in FIELDS:
            raise ConfigError(f'unknown run setting {name!r}; known: {", ".join(FIELDS)}')
        if value is not None:
            setattr(cfg, name, check_value(name, value, (labels or {}).get(name, name)))
    return cfg


def load_run_config(path: str | os.PathLike | None = None) -> RunConfig:
    """Read a run config (default: the shipped config/hil.yaml); errors name the key."""
    if path is None:
        path = model_config.config_dir() / DEFAULT_RUN_CONFIG
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f'{path}: no such run config')
    p = ParamReader(model_config.read_yaml(path), str(path))
    values = {name: check_value(name, p.data[name], f'{path}: {name!r}')
              for name in FIELDS if p.has(name)}
    params = dict(p.section('params', {}).data)
    p.done()
    for node, extra in params.items():
        if node not in NODE_MODULES:
            raise ConfigError(f'{path}: params: unknown node {node!r}; known: '
                              f'{sorted(NODE_MODULES)}')
        if not isinstance(extra, dict):
            raise ConfigError(f'{path}: params: {node}: expected a mapping of parameters, '
                              f'got {extra!r}')
    return RunConfig(**values, params=params)




#: The launch file's arguments (launch/panto_ros.launch.py): RunConfig fields, each
#: empty by default, which keeps the run config's value (config/hil.yaml or ``config``).
LAUNCH_ARGUMENTS = {
    'config': 'run config file (default: the shipped config/hil.yaml)',
    'mode': 'realtime or lockstep',
    'pantograph': 'pantograph config name or path',
    'catenary': 'catenary config name or path',
    'deviation': 'geometry deviation file (config/deviations name or path): the FE line as '
                 'built',
    'seed': "seed of the deviation's random parts (default: the file's seed:)",
    'speed_kmh': 'train speed (km/h)',
    'rate_hz': 'loop rate (Hz)',
    'duration': 'simulated seconds (default: the rest of the line)',
    'bag': 'bag folder written by the recorder (default: panto_run_<UTC time>)',
    'record': 'true: start the recorder',
    'overwrite': 'true: replace an existing bag folder',
    'network': 'true: DDS discovery beyond this host (default: this host only)',
    'pantographs': 'pantographs on the line (namespaced pantograph_i/)',
    'spacing': 'metres between consecutive pantographs',
    'rig': 'rig config (config/rigs): virtual_rig and rig_bridge replace pantograph_sim',
}




def config_from_launch_arguments(values: Mapping[str, str]) -> RunConfig:
    """Return the run config of launch argument texts (name -> text; empty: the config's).

    The launch file's path to ``plan_run``: the same checks and defaults as ``panto
    run``, with errors naming the launch argument.
    """
    values = dict(values)
    cfg = load_run_config(values.pop('config', '') or None)
    unknown = sorted(set(values) - set(FIELDS))
    if unknown:
        raise ConfigError(f'unknown launch argument(s) {unknown}; known: '
                          f'{", ".join(LAUNCH_ARGUMENTS)}')
    return apply_overrides(cfg, {name: parse_value(name, text,
                                                   f'launch argument {name}:={text}')
                                 for name, text in values.items() if text.strip()})
