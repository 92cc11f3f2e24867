"""Model configuration files: YAML in, validated physics objects out.

The I/O edge of the physics core: the core builds from mappings, this module finds and
reads the files. One file per pantograph (``config/pantographs/NAME.yaml``), per
catenary (``config/catenaries/NAME.yaml``) and per rig (``config/rigs/NAME.yaml``)::

    model: lumped            # which class builds it (see the physics registries)
    source: >-               # where every number comes from (required)
      ...
    parameters:  # the model's own keys
      ...

A line as built rather than as designed takes a geometry deviation file
(``config/deviations/NAME.yaml``, :mod:`panto_ros.physics.catenary.deviation`) and a
seed: ``load_catenary(name, deviation=..., seed=...)``.

A name is looked up in the shipped config folder; anything with a ``/`` or a
``.yaml`` suffix is read as a path. Errors name the file and the key.
"""

from __future__ import annotations

import os
from pathlib import Path
import sys
from typing import Any

import yaml

from panto_ros.physics import catenary as _catenary
from panto_ros.physics import pantograph as _pantograph
from panto_ros.physics.catenary import deviation as _deviation
from panto_ros.physics.params import ConfigError, ParamReader, build_registered
from panto_ros.physics.rig.config import RigConfig, rig_from_mapping

PACKAGE = 'panto_ros'
KINDS = ('pantographs', 'catenaries', 'deviations')
#: The FE line whose window of spans follows the pantographs (``model: fem`` with
#: ``line.repeat`` or ``window.moving``): its own class, picked here by the loader.
MOVING_WINDOW_FEM = ('panto_ros.physics.catenary.window', 'MovingWindowFem')
#: Parameters naming a file or folder, per ``model:``; a relative one is relative to
#: the config folder (config/), and is made absolute here before the model is built.
PATH_PARAMETERS = {
    ('pantographs', 'modal'): (('aero', 'tables'),),
}


def share_dir() -> Path:
    """Return the share folder: the source tree when run from a checkout."""
    here = Path(__file__).resolve().parent.parent
    if (here / 'package.xml').is_file() and (here / 'config').is_dir():
        return here
    candidates = []
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        if prefix:
            candidates.append(Path(prefix) / 'share' / PACKAGE)
    candidates.append(Path(sys.prefix) / 'share' / PACKAGE)
    for cand in candidates:
        if (cand / 'config').is_dir():
            return cand
    raise ConfigError(f'cannot find the {PACKAGE} share folder (looked in '
                      f'{", ".join(str(c) for c in candidates)}); reinstall with '
                      f'"pip install ." (an editable install drops data files)')


def config_dir() -> Path:
    """Folder holding the shipped configs."""
    return share_dir() / 'config'


def available(kind: str) -> list[str]:
    """Names of the shipped configs of ``kind`` (one of ``KINDS``)."""
    return sorted(p.stem for p in (config_dir() / kind).glob('*.yaml'))


def resolve(kind: str, name_or_path: str | os.PathLike) -> Path:
    """Path of a config given by shipped name or by path."""
    text = os.fspath(name_or_path)
    if '/' in text or text.endswith(('.yaml', '.yml')):
        path = Path(text)
    else:
        path = config_dir() / kind / f'{text}.yaml'
        if not path.is_file():
            raise ConfigError(f'no {kind[:-1] if kind != "catenaries" else "catenary"} '
                              f'config named {text!r}; shipped: {available(kind)}')
    if not path.is_file():
        raise ConfigError(f'{path}: no such file')
    return path


def read_yaml(path: str | os.PathLike) -> Any:
    """Parse a YAML file, turning syntax errors into a ConfigError naming the file."""
    path = Path(path)
    try:
        with open(path, encoding='utf-8') as f:
            return yaml.safe_load(f)
    except yaml.YAMLError as exc:
        mark = getattr(exc, 'problem_mark', None)
        where = f'{path}:{mark.line + 1}:{mark.column + 1}' if mark else str(path)
        raise ConfigError(f'{where}: broken YAML: {getattr(exc, "problem", exc)}') from None
    except OSError as exc:
        raise ConfigError(f'{path}: cannot read: {exc.strerror}') from None


def _model_file(kind: str, name_or_path, overrides: dict | None):
    path = resolve(kind, name_or_path)
    top = ParamReader(read_yaml(path), str(path))
    model = top.string('model')
    top.string('source')
    top.string('name', '')
    top.string('description', '')
    params = dict(top.section('parameters').data)
    top.done()
    for key, value in (overrides or {}).items():
        _set_dotted(params, key, value, str(path))
    for keys in PATH_PARAMETERS.get((kind, model), ()):
        _resolve_path(params, keys)
    return path, model, ParamReader(params, f'{path}: parameters')


def _resolve_path(params: dict, keys: tuple[str, ...]) -> None:
    """Make the path at ``params[keys[0]][keys[1]]...`` relative to the config folder."""
    node = params
    for key in keys[:-1]:
        if not isinstance(node.get(key), dict):
            return  # missing or malformed: the model's own reader names the error
        node[key] = _copy(node[key])
        node = node[key]
    value = node.get(keys[-1])
    if isinstance(value, str) and value and not os.path.isabs(value):
        node[keys[-1]] = str(config_dir() / value)


def _set_dotted(params: dict, key: str, value: Any, where: str) -> None:
    """Apply an override such as ``masses.1`` or ``dropper.stiffness``."""
    parts = key.split('.')
    node: Any = params
    for i, part in enumerate(parts):
        last = i == len(parts) - 1
        if isinstance(node, list):
            try:
                idx = int(part)
                if idx < 0:
                    raise IndexError(part)  # not Python's count from the end
                node[idx]  # noqa: B018 - bounds check
            except (ValueError, IndexError):
                raise ConfigError(f'{where}: override {key!r}: no element {part!r} (a list '
                                  f'index is 0 to {len(node) - 1})') from None
            if last:
                node[idx] = value
            else:
                node = node[idx]
        elif isinstance(node, dict):
            if part not in node:
                raise ConfigError(f'{where}: override {key!r}: unknown parameter {part!r}; '
                                  f'known: {sorted(node)}')
            if last:
                node[part] = value
            else:
                node[part] = _copy(node[part])
                node = node[part]
        else:
            raise ConfigError(f'{where}: override {key!r}: {part!r} is not a section')


def _copy(value):
    if isinstance(value, dict):
        return {k: _copy(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_copy(v) for v in value]
    return value


def load_pantograph(name_or_path, overrides: dict | None = None):
    """Build a pantograph model from a shipped name or a YAML path.

    Parameters
    ----------
    name_or_path : str or os.PathLike
        A shipped config name (``config/pantographs/NAME.yaml``, e.g.
        ``'en50318_reference'``), or a path: anything with a ``/`` or a ``.yaml`` /
        ``.yml`` suffix.
    overrides : dict, optional
        Dotted parameter keys to replace before the model is built, e.g.
        ``{'masses.1': 8.0, 'static_force': 120.0}``; list indices count from 0.

    Returns
    -------
    Pantograph
        The model the file's ``model:`` key names, named after the file's stem.

    Raises
    ------
    ConfigError
        Unknown name, missing or broken file, unknown or invalid parameter or override;
        the message names the file and the key.
    """
    path, model, params = _model_file('pantographs', name_or_path, overrides)
    return _pantograph.build(model, params, Path(path).stem)


def load_catenary(name_or_path, overrides: dict | None = None, deviation=None,
                  seed: int | None = None):
    """Build a catenary model from a shipped name or a YAML path.

    Parameters
    ----------
    name_or_path : str or os.PathLike
        A shipped config name (``config/catenaries/NAME.yaml``, e.g. ``'simple'``), or
        a path: anything with a ``/`` or a ``.yaml`` / ``.yml`` suffix.
    overrides : dict, optional
        Dotted parameter keys to replace before the model is built, e.g.
        ``{'dropper.stiffness': 1e5}``; list indices count from 0.
    deviation : str or os.PathLike, optional
        A geometry deviation file (shipped name in ``config/deviations`` or a path), see
        :func:`load_deviation`; the line is then built as built, not as designed.
    seed : int, optional
        The seed of the deviation's random parts (overrides the file's ``seed:``).

    Returns
    -------
    Catenary
        The model the file's ``model:`` key names, named after the file's stem.

    Raises
    ------
    ConfigError
        Unknown name, missing or broken file, unknown or invalid parameter or override;
        the message names the file and the key.
    """
    path, model, params = _model_file('catenaries', name_or_path, overrides)
    dev = None
    if deviation is not None:
        dev = load_deviation(deviation, seed)
    elif seed is not None:
        raise ConfigError(f'{path}: a seed ({seed}) without a deviation file: the seed draws '
                          'a deviation; give one (--deviation FILE)')
    if model == 'fem' and _moving_window(params):
        # The moving window takes the deviation of the track spans each window holds
        # (window.py); it refuses measured heights that end before the line does.
        models = {**_catenary.MODELS, 'fem': MOVING_WINDOW_FEM}
        if dev is not None:
            return _catenary.build_deviated(models, model, params, Path(path).stem, dev)
        return build_registered(models, 'catenary', model, params, Path(path).stem)
    return _catenary.build(model, params, Path(path).stem, deviation=dev)


def load_deviation(name_or_path, seed: int | None = None):
    """Read a geometry deviation file and draw it with ``seed``.

    The file (``config/deviations/NAME.yaml`` or a path) gives a vertical deviation of
    the contact wire (a PSD, or measured heights inline or in a CSV file of
    ``x_m,dz_m`` rows, relative to the config folder unless absolute) and dropper
    errors; see :mod:`panto_ros.physics.catenary.deviation`. Returns a ``Deviation``.
    """
    path = resolve('deviations', name_or_path)
    data = read_yaml(path)
    if not isinstance(data, dict):
        raise ConfigError(f'{path}: a deviation file is a mapping')
    table = None
    vertical = data.get('vertical')
    heights = vertical.get('heights') if isinstance(vertical, dict) else None
    if isinstance(heights, dict) and isinstance(heights.get('file'), str):
        table = _read_heights_csv(heights['file'], path)
    return _deviation.from_spec(data, seed, str(path), Path(path).stem, heights=table)


def _read_heights_csv(name: str, where: Path):
    """Read a CSV of measured heights: rows ``x_m,dz_m``; ``#`` comments, one header."""
    csv_path = Path(name) if os.path.isabs(name) else config_dir() / name
    if not csv_path.is_file():
        raise ConfigError(f'{where}: vertical.heights.file: no such file {csv_path}')
    xs, dzs, seen = [], [], False
    with open(csv_path, encoding='utf-8') as f:
        for n, line in enumerate(f, start=1):
            text = line.split('#', 1)[0].strip()
            if not text:
                continue
            cells = [c.strip() for c in text.split(',')]
            try:
                values = [float(c) for c in cells]
            except ValueError:
                if not seen:  # the header
                    seen = True
                    continue
                raise ConfigError(f'{csv_path}:{n}: not two numbers (x_m,dz_m): '
                                  f'{text!r}') from None
            seen = True
            if len(values) != 2:
                raise ConfigError(f'{csv_path}:{n}: expected 2 columns (x_m,dz_m), got '
                                  f'{len(values)}')
            xs.append(values[0])
            dzs.append(values[1])
    return xs, dzs


def _moving_window(params: ParamReader) -> bool:
    """Whether an FE line asks for a moving window: ``line.repeat`` or ``window.moving``.

    Only a literal ``true`` counts; any other value is left to the model's reader, which
    names it as an error.
    """
    def flag(section: str, key: str) -> bool:
        value = params.data.get(section)
        return isinstance(value, dict) and value.get(key) is True
    line = params.data.get('line')
    if isinstance(line, dict) and 'overlap' in line:
        return False  # tension sections joined by overlaps: each section whole (overlap.py)
    return flag('line', 'repeat') or flag('window', 'moving')


def load_rig(name_or_path) -> RigConfig:
    """Read a rig config: a shipped name (``config/rigs/NAME.yaml``) or a YAML path.

    Raises
    ------
    ConfigError
        Unknown name, missing or broken file, unknown, missing or inconsistent value;
        the message names the file and the key.
    """
    path = resolve('rigs', name_or_path)
    return rig_from_mapping(read_yaml(path), str(path), Path(path).stem)


def load_raw(kind: str, name_or_path) -> dict:
    """Return the parsed file, for tools that show or copy a config."""
    return read_yaml(resolve(kind, name_or_path))


__all__ = ['ConfigError', 'available', 'config_dir', 'load_catenary', 'load_deviation',
           'load_pantograph', 'load_raw', 'load_rig', 'read_yaml', 'resolve', 'share_dir']


#: First lines of a ``panto rig frf`` measurement file (the batch path's and rig_bridge's).
FRF_HEADER = ('# Written by `panto rig frf`: the response at the segment, force on the '
              "pantograph\n# up (panto frf's sign), complex values as re and im; fit it "
              'with `panto rig fit`.\n')


def write_frf_measurement(path: str | os.PathLike, data: dict) -> None:
    """Write a stepped-sine measurement (``FrfMeasurement.as_dict()``) as YAML, atomically.

    A file there means a complete test: a partial one is never left under its name.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    text = yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=99)
    tmp = path.with_name(path.name + '.tmp')
    tmp.write_text(FRF_HEADER + text, encoding='utf-8')
    os.replace(tmp, path)
