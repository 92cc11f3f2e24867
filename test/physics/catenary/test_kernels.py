"""The FE line's compiled step (kernels.py) against the LAPACK path, and without numba."""

import json
import subprocess
import sys

import numpy as np
import pytest

from panto_ros.config import load_catenary, load_pantograph
from panto_ros.physics.catenary import fem, kernels
from panto_ros.physics.simulation import simulate, simulate_monolithic

SHORT = {'spans.number': 3, 'evaluation_spans': [1, 2]}
SPEED = 300 / 3.6


def _runs(use_kernels: bool, monkeypatch) -> tuple[np.ndarray, ...]:
    monkeypatch.setattr(fem, 'USE_KERNELS', use_kernels)
    panto = load_pantograph('en50318_reference')
    # Partitioned (a prescribed force: the compiled active set) and monolithic.
    r = simulate(panto, load_catenary('en50318_reference', SHORT), speed=SPEED,
                 distance=100.0, dt=1e-3)
    cat = load_catenary('en50318_reference', SHORT)
    h = simulate_monolithic(cat, load_pantograph('en50318_reference'), speed=SPEED,
                            dt=1e-3, x0=0.0, x1=100.0)
    return r.force, r.wire_z, h['force'], h['wire_z'], cat.u


def test_compiled_step_is_the_lapack_step_to_round_off(monkeypatch):
    pytest.importorskip('numba', reason='numba is not installed: only the LAPACK path runs')
    assert kernels.load()
    slack = []
    active_set_force = kernels.active_set_force

    def counted(*args):
        out = active_set_force(*args)
        slack.append(out[0].size)
        return out

    monkeypatch.setattr(kernels, 'active_set_force', counted)
    compiled = _runs(True, monkeypatch)
    lapack = _runs(False, monkeypatch)
    for a, b in zip(compiled, lapack):
        assert a.shape == b.shape
        scale = np.abs(b).max()
        assert np.abs(a - b).max() <= 1e-9 * scale
    # The compiled active set ran and found slack droppers.
    assert max(slack, default=0) > 0


def test_without_numba_the_line_runs_on_lapack():
    # A fresh interpreter where `import numba` fails as if it were not installed.
    code = (
        "import sys, json\n"
        "sys.modules['numba'] = None\n"
        "from panto_ros.config import load_catenary, load_pantograph\n"
        "from panto_ros.physics.catenary import fem, kernels\n"
        "from panto_ros.physics.simulation import simulate\n"
        f"r = simulate(load_pantograph('en50318_reference'), load_catenary("
        f"'en50318_reference', {SHORT!r}), speed={SPEED!r}, distance=30.0, dt=1e-3)\n"
        "print(json.dumps([kernels.AVAILABLE, fem.USE_KERNELS, kernels.predict is None,"
        " 'numba' in sys.modules and sys.modules['numba'] is not None,"
        " r.force.tolist()]))\n")
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    available, use, no_kernel, imported, force = json.loads(out.stdout.splitlines()[-1])
    assert (available, use, no_kernel, imported) == (False, False, True, False)
    ref = simulate(load_pantograph('en50318_reference'),
                   load_catenary('en50318_reference', SHORT), speed=SPEED, distance=30.0,
                   dt=1e-3)
    assert np.abs(np.array(force) - ref.force).max() <= 1e-9 * np.abs(ref.force).max()


def test_a_numba_that_fails_to_import_leaves_the_lapack_path(monkeypatch):
    monkeypatch.setattr(kernels, 'predict', None)
    monkeypatch.setattr(kernels, 'AVAILABLE', True)
    monkeypatch.setattr(fem, 'USE_KERNELS', True)
    monkeypatch.setitem(sys.modules, 'numba', None)   # import numba raises ImportError
    assert kernels.load() is False
    assert kernels.AVAILABLE is False
    cat = load_catenary('en50318_reference', SHORT)
    cat.reset(0.0, 100.0)
    cat.prepare(1e-3)
    assert fem.USE_KERNELS is False
    cat.step(1e-3, 0.05, 100.0)
    assert np.isfinite(cat.wire()[0])
