"""Golden values: every validation row's computed value, pinned with a tolerance.

A row's status compares it with the paper; a ``deviation`` row is one the paper's
number is known to miss, so its status cannot catch a regression. The golden file
pins what each row computes today, so any change of a model shows up: ``panto
validate --golden FILE`` fails every row that moved, and the test suite does the same
with ``test/validation/golden.json``. Updating the file is a deliberate act:
``panto validate --update-golden test/validation/golden.json`` (a per-row tolerance
already in the file is kept).

File form: ``{"rows": {case: {"computed": value, "status": status, "rel_tol": r,
"abs_tol": a}}}``; numbers agree when ``|c - g| <= max(rel_tol |g|, abs_tol)``
(element-wise for lists), strings and ``null`` exactly.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

#: Default tolerance of a pinned number: far above round-off of the BLAS or the
#: platform, far below any change of a model input.
REL_TOL = 1e-6
ABS_TOL = 1e-9


def _agree(value, pinned, rel_tol: float, abs_tol: float) -> bool:
    if isinstance(pinned, list) or isinstance(value, list):
        return (isinstance(pinned, list) and isinstance(value, list)
                and len(pinned) == len(value)
                and all(_agree(v, p, rel_tol, abs_tol) for v, p in zip(value, pinned)))
    numeric = (int, float)
    if (isinstance(pinned, numeric) and isinstance(value, numeric)
            and not isinstance(pinned, bool) and not isinstance(value, bool)):
        if not (math.isfinite(pinned) and math.isfinite(value)):
            return (math.isnan(pinned) and math.isnan(value)) or pinned == value
        return abs(value - pinned) <= max(rel_tol * abs(pinned), abs_tol)
    return value == pinned


def load(path) -> dict:
    """Return the pinned rows of a golden file, by case name."""
    with open(path, encoding='utf-8') as f:
        data = json.load(f)
    return data['rows']


def check_row(row, pinned: dict | None) -> str:
    """Return why ``row`` differs from its pinned entry, or '' when it agrees."""
    if pinned is None:
        return 'not in the golden file'
    if row.status != pinned['status']:
        return f'status {row.status}, pinned {pinned["status"]}'
    if not _agree(row.computed, pinned['computed'], pinned.get('rel_tol', REL_TOL),
                  pinned.get('abs_tol', ABS_TOL)):
        return (f'computed {row.computed!r} moved from the pinned {pinned["computed"]!r} '
                f'(rel_tol {pinned.get("rel_tol", REL_TOL):g}, '
                f'abs_tol {pinned.get("abs_tol", ABS_TOL):g})')
    return ''


def compare(rows, golden: dict, complete: bool = True) -> dict:
    """Return ``{case: reason}`` for every row that differs from ``golden``.

    ``complete``: every validation case was run, so a pinned row that is missing from
    ``rows`` counts as a difference too.
    """
    out = {}
    for row in rows:
        why = check_row(row, golden.get(row.case))
        if why:
            out[row.case] = why
    if complete:
        seen = {row.case for row in rows}
        out.update({name: 'pinned, but not computed' for name in golden if name not in seen})
    return out


def write(path, rows, old: dict | None = None) -> None:
    """Write ``rows`` as the golden file, keeping the tolerances ``old`` gives a row."""
    old = old or {}
    pinned = {}
    for row in rows:
        if row.case in pinned:
            raise ValueError(f'two validation rows are named {row.case!r}')
        prev = old.get(row.case, {})
        pinned[row.case] = {'computed': row.computed, 'status': row.status,
                            'rel_tol': prev.get('rel_tol', REL_TOL),
                            'abs_tol': prev.get('abs_tol', ABS_TOL)}
    # one row per line, so that a review of an update reads row by row
    lines = [f'  {json.dumps(name)}: {json.dumps(entry)}' for name, entry in pinned.items()]
    about = json.dumps('computed value of every panto validate row; update only with '
                       'panto validate --update-golden FILE')
    text = '{\n "about": ' + about + ',\n "rows": {\n' + ',\n'.join(lines) + '\n }\n}\n'
    Path(path).write_text(text, encoding='utf-8')
