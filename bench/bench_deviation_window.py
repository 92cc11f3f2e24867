"""Cost of a geometry deviation on the endless FE line's moving window (batch, no nodes).

The EN 50318 pantograph at 300 km/h on the endless EN 50318 FE line (line.repeat, the
26-span window) from 800 m over 1200 m (20 shifts), 1 ms: the ideal line, the shipped
``psd_5mm`` without its dropper-position errors (heights and dropper lengths: each
window a copy of the ideal one's sharing its factors) and ``psd_5mm`` whole (each
window meshed and factorised at the shift into it), seed 3. Each catenary step is
timed (time.perf_counter); the steps in which the window shifts are reported apart.

    OPENBLAS_NUM_THREADS=1 PYTHONPATH=. python bench/bench_deviation_window.py
"""

from statistics import median
import tempfile
import time

import numpy as np
from threadpoolctl import threadpool_limits
import yaml

from panto_ros.config import load_catenary, load_pantograph, load_raw
from panto_ros.physics.simulation import simulate


def timed_run(deviation) -> dict:
    kw = {} if deviation is None else {'deviation': deviation, 'seed': 3}
    cat = load_catenary('en50318_reference', {'line.repeat': True}, **kw)
    ticks, shifted = [], []
    for name in ('step_multi', 'coupled_step'):   # step() goes through step_multi()
        call = getattr(cat, name)

        def timed(*args, _call=call, **kwargs):
            before = cat.shifts
            t = time.perf_counter()
            out = _call(*args, **kwargs)
            ticks.append(time.perf_counter() - t)
            shifted.append(cat.shifts != before)
            return out
        setattr(cat, name, timed)
    panto = load_pantograph('en50318_reference')
    t = time.perf_counter()
    simulate(panto, cat, speed=300 / 3.6, x0=800.0, distance=1200.0)
    wall = time.perf_counter() - t
    ticks, shifted = np.array(ticks), np.array(shifted)
    return {'shifts': cat.shifts, 'W': cat.W, 'wall': wall,
            'tick_us': 1e6 * median(ticks[~shifted]),
            'shift_ms': [1e3 * v for v in ticks[shifted]]}


def main() -> None:
    spec = load_raw('deviations', 'psd_5mm')
    spec['droppers'].pop('position_error')
    with tempfile.NamedTemporaryFile('w', suffix='.yaml', delete=False) as f:
        yaml.safe_dump(spec, f)
    cases = (('ideal', None), ('psd_5mm, no position errors', f.name), ('psd_5mm', 'psd_5mm'))
    with threadpool_limits(1):
        for label, dev in cases:
            r = timed_run(dev)
            s = r['shift_ms']
            print(f"{label}: W {r['W']}, {r['shifts']} shifts, run {r['wall']:.2f} s wall; "
                  f"step median {r['tick_us']:.0f} us; shift steps median {median(s):.1f} ms, "
                  f'max {max(s):.1f} ms, min {min(s):.1f} ms')


if __name__ == '__main__':
    main()
