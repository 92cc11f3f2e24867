"""The rig bridge's shadow line must be a line it can predict on and restore.

The ``line`` and ``model`` predictors (compensation.LinePredictor) step a copy of the
catenary over the horizon and restore it from a shallow copy of its attributes, which
is a snapshot only for a model that reassigns its state at each step (``simple``, the
modal window: ``SHALLOW_SNAPSHOT``). The FE line updates its arrays in place: there the
predictions corrupted the shadow (a lockstep rig run read s 263 N and max 1489 N), so
such a line is refused with the reason, by the predictor, rig_bridge and the plan.
"""

import pytest

from panto_ros.cli import main
from panto_ros.config import load_catenary
from panto_ros.physics.params import ConfigError
from panto_ros.physics.rig.compensation import LinePredictor
from panto_ros.physics.simulation import CatenarySide

SPEED = 250 / 3.6


def _restored_apart(name: str) -> float:
    """Step a line with and without predictions restored from a shallow snapshot (m)."""
    a, b = (CatenarySide(load_catenary(name), SPEED, 1e-3, 0.0) for _ in range(2))
    a.start(120.0)
    b.start(120.0)
    apart = 0.0
    for k in range(50):
        force = 120.0 + 10.0 * (k % 7 - 3)
        saved, n = dict(vars(a.catenary)), a.n
        for _ in range(20):
            a.advance(force + 30.0)
        vars(a.catenary).clear()
        vars(a.catenary).update(saved)
        a.n = n
        apart = max(apart, abs(a.advance(force)[0] - b.advance(force)[0]))
    return apart


def test_a_shallow_snapshot_restores_only_the_lines_that_say_so():
    # The reason for the refusal: pinned, so that a model that changes how it keeps
    # its state changes its SHALLOW_SNAPSHOT with it.
    for name in ('simple', 'en50318_modal_window'):
        assert load_catenary(name).SHALLOW_SNAPSHOT
        assert _restored_apart(name) == 0.0, name
    assert not load_catenary('en50318_reference').SHALLOW_SNAPSHOT
    assert _restored_apart('en50318_reference') > 1e-3


def test_the_line_predictor_refuses_the_fe_line_with_the_reason():
    with pytest.raises(ConfigError, match="FemCatenary 'en50318_reference' updates its "
                                          'state in place'):
        LinePredictor(load_catenary('en50318_reference'), SPEED, 1e-3)
    LinePredictor(load_catenary('simple'), SPEED, 1e-3)


@pytest.mark.parametrize('catenary, message', [
    ('en50318_reference', "--rig virtual on catenary 'en50318_reference' (model 'fem') with "
                          "rig_bridge's 'model' predictor: refused"),
    # its own refusal comes first: a line with overlaps takes one simulated pantograph
    ('en50318_overlap', 'a line with overlaps (two contact wires under'),
])
def test_a_rig_run_on_an_fe_line_exits_2_before_any_node(tmp_path, monkeypatch, capsys,
                                                         catenary, message):
    monkeypatch.chdir(tmp_path)
    assert main(['run', '--rig', 'virtual', '--catenary', catenary, '--duration', '2',
                 '--bag', str(tmp_path / 'bag')]) == 2
    err = capsys.readouterr().err
    assert message in err, err
    assert list(tmp_path.iterdir()) == []
