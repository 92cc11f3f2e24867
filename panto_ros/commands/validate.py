"""``panto validate``: every reproduction of a published number, side by side.

Per row: the paper's value, the computed value, the tolerance and a status,
``reproduced``, ``deviation`` (outside tolerance, with the documented reason) or
``failed`` (outside it unexplained, or the case could not run). Exits 1 on any
``failed``. ``--golden FILE`` also fails every row whose computed value moved from the
one pinned in FILE (:mod:`panto_ros.validation.golden`), deviations included;
``--update-golden FILE`` writes the rows as the new pins (all cases only).
"""

from __future__ import annotations

import json
import sys

from panto_ros import validation
from panto_ros.validation import golden


def add_arguments(parser) -> None:
    """Add this command's options."""
    parser.add_argument('cases', nargs='*', metavar='CASE',
                        help='case names or prefixes (default: all), e.g. ec160 en50318')
    parser.add_argument('--json', action='store_true', help='print a JSON list of rows')
    parser.add_argument('--list', action='store_true', help='list the cases and exit')
    pins = parser.add_mutually_exclusive_group()
    pins.add_argument('--golden', metavar='FILE',
                      help='also fail every row whose computed value moved from FILE '
                           '(e.g. test/validation/golden.json)')
    pins.add_argument('--update-golden', metavar='FILE',
                      help='pin the computed value of every row in FILE (a deliberate act: '
                           'review the diff); needs all cases')


def _fmt(value) -> str:
    if isinstance(value, float):
        return f'{value:.6g}'
    if isinstance(value, list):
        return '[' + ', '.join(_fmt(v) for v in value) + ']'
    return str(value)


def run(args) -> int:
    """Run the selected cases and print the rows."""
    try:
        cases = validation.select(args.cases)
    except KeyError as exc:
        print(f'panto validate: {exc.args[0]}', file=sys.stderr)
        return 2
    if args.list:
        for c in cases:
            print(f'{c.name:28s} {c.description}')
        return 0
    if args.update_golden and args.cases:
        print('panto validate: --update-golden pins every row; give no CASE',
              file=sys.stderr)
        return 2
    pinned = None
    if args.golden:
        try:
            pinned = golden.load(args.golden)
        except (OSError, ValueError, KeyError) as exc:
            print(f'panto validate: --golden {args.golden}: {exc}', file=sys.stderr)
            return 2
    rows = []
    for case in cases:
        if not args.json:
            print(f'# {case.name}: {case.description}', file=sys.stderr, flush=True)
        rows.extend(validation.run_case(case))
    if args.update_golden and not _pin(args.update_golden, rows):
        return 2
    if pinned is not None:
        _judge_against_pins(rows, pinned, complete=not args.cases)
    _print_rows(rows, args.json)
    return 1 if any(r.status == 'failed' for r in rows) else 0


def _pin(path: str, rows: list) -> bool:
    """Write ``rows`` as the new pins in ``path`` (its tolerances kept); False on error."""
    old = {}
    try:
        old = golden.load(path)
    except (OSError, ValueError, KeyError):
        pass  # a new file: default tolerances
    try:
        golden.write(path, rows, old)
    except (OSError, ValueError) as exc:
        print(f'panto validate: --update-golden {path}: {exc}', file=sys.stderr)
        return False
    print(f'# pinned {len(rows)} rows in {path}', file=sys.stderr)
    return True


def _judge_against_pins(rows: list, pinned, complete: bool) -> None:
    """Fail every row whose value moved from its pin, and every pinned row missing."""
    moved = golden.compare(rows, pinned, complete=complete)
    for r in rows:
        if r.case in moved:
            r.status = 'failed'
            r.note = (f'{r.note}; ' if r.note else '') + f'golden: {moved[r.case]}'
    for name in moved.keys() - {r.case for r in rows}:
        rows.append(validation.Row(name, '', None, '', 'failed',
                                   f'golden: {moved[name]}'))


def _print_rows(rows: list, as_json: bool) -> None:
    """Print the rows as JSON or as a table with the counts per status."""
    if as_json:
        print(json.dumps([r.as_dict() for r in rows], indent=2))
        return
    w = max([len(r.case) for r in rows] + [4])
    print(f'{"case":{w}}  {"reference":>14}  {"computed":>14}  {"tolerance":>10}  status')
    for r in rows:
        print(f'{r.case:{w}}  {_fmt(r.reference):>14}  {_fmt(r.computed):>14}  '
              f'{r.tolerance:>10}  {r.status}' + (f'  ({r.note})' if r.note else ''))
    counts = {s: sum(r.status == s for r in rows) for s in
              ('reproduced', 'deviation', 'failed')}
    print(f'{counts["reproduced"]} reproduced, {counts["deviation"]} deviation(s), '
          f'{counts["failed"]} failed')
