"""Contact-line models and the registry that builds them from config files."""

from __future__ import annotations

from panto_ros.physics.catenary.base import Catenary, LineGeometry
from panto_ros.physics.params import ConfigError, ParamReader, build_registered

#: ``model:`` value -> (module, class). Modules are imported only when used.
MODELS = {
    'simple': ('panto_ros.physics.catenary.simple', 'SimpleCatenary'),
    'fem': ('panto_ros.physics.catenary.fem', 'FemCatenary'),
    'modal_window': ('panto_ros.physics.catenary.realtime', 'ModalWindowCatenary'),
}


#: Why the models that take no geometry deviation (deviation.py) do not.
NO_DEVIATION = {
    'simple': "a point stiffness has no wire whose shape could deviate (its "
              "'irregularity:' parameters add a random height profile instead)",
    'modal_window': 'its modes are those of the ideal line, computed once and reused by '
                    'every window along an endless track',
}


def build(model: str, params: ParamReader, name: str = '', deviation=None) -> Catenary:
    """Build the catenary class registered for ``model`` from ``params``.

    ``deviation`` (:class:`.deviation.Deviation`) builds the line as built, not as
    designed; only the FE line takes one (finite, or as its moving window: the loader
    builds that, panto_ros.config), the others refuse it by name.
    """
    if deviation is None:
        return build_registered(MODELS, 'catenary', model, params, name)
    if model in NO_DEVIATION:
        raise ConfigError(f'{params.where}: the {model!r} catenary model does not take a '
                          f'geometry deviation ({deviation.where}): {NO_DEVIATION[model]}; '
                          'use the finite FE line (model: fem)')
    return build_deviated(MODELS, model, params, name, deviation)


def build_deviated(models: dict, model: str, params: ParamReader, name: str,
                   deviation) -> Catenary:
    """Build ``model`` of ``models`` with a geometry deviation (see :func:`build`)."""
    if model not in models:
        return build_registered(models, 'catenary', model, params, name)  # names it
    import importlib
    module, cls = models[model]
    obj = getattr(importlib.import_module(module), cls).from_params(params, name,
                                                                    deviation=deviation)
    params.done()
    return obj


__all__ = ['MODELS', 'Catenary', 'LineGeometry', 'build']
