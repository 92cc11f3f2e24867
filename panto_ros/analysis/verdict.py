"""The verdict of a run: passed, failed, degraded or no data, with the reasons (issue 11).

A limit check is only as good as the samples under it. A run is **degraded**, and its
report does not pass whatever the limit checks say, when:

- realtime: the watchdog tripped (the pantograph ran on a stale wire state and applied
  its ``watchdog_action``), the loop slipped (it fell ``max_lag_ticks`` behind and
  dropped the backlog), or more than ``OVERRUN_LIMIT`` of the ticks overran;
- the catenary bridged steps over lost contact-force samples, refused non-finite
  forces, restarted, or reached the end of the line;
- the samples a listener holds (the monitor's, or the bag's) are fewer than the steps
  the pantograph took: every step is one contact_force sample (plus t0) and one
  train/odometry sample;
- a foreign publisher (another run's node) or a second node with a panto_ros name was
  on the domain.

A lockstep run whose watchdog tripped only waited for the catenary (lockstep moves on
arriving answers alone, so the data equal ``panto simulate``'s): that is a note, not a
reason. Losses without SCHED_FIFO are reasons like any others; the report adds that
the loop ran with normal scheduling.

A run with a rig is **tripped** when rig_bridge tripped (its envelope or the e-stop):
the trip, from the latched ``rig/status`` JSON in the bag or from ``rig_report.json``,
outweighs every other verdict, and the report says whether the park was measured
(``rig_outcome``, ``apply_rig``).

The inputs are the pantograph_sim loop figures (loop_report.json, or the values of its
``pantograph_sim: loop`` diagnostics) and the catenary's ``catenary: line``
diagnostics values, both as mappings whose values may be strings (DiagnosticStatus
values are). The quality monitor, ``panto analyze`` (from the /diagnostics and the
stamps in the bag) and ``panto run`` all judge with these functions, so one run gets
one set of reasons. No ROS import.
"""

from __future__ import annotations

from typing import Any, Mapping

#: Share of realtime ticks that may overrun before the run is degraded. The same 1 %
#: raises pantograph_sim's WARN diagnostic; the realtime target is 0.1 % (README).
OVERRUN_LIMIT = 0.01

def peer_key(name: str, namespace: str = '') -> str | None:
    """Return the key a loop peer's /diagnostics status is kept under, or None.

    'loop' for the ``pantograph_sim: loop`` status of the pantograph in ``namespace``
    (``pantograph_2/pantograph_sim: loop`` for ``/pantograph_2``: the N pantographs of a
    run share /diagnostics, and each monitor judges its own), 'line' for the one
    catenary's ``catenary: line``. The quality monitor keeps them live, panto analyze
    from the bag.
    """
    ns = namespace.strip('/')
    if name == (f'{ns}/' if ns else '') + 'pantograph_sim: loop':
        return 'loop'
    if name == 'catenary: line':
        return 'line'
    return None

#: Verdict values.
PASSED, FAILED, DEGRADED, NO_DATA = 'passed', 'failed', 'degraded', 'no data'
#: A rig run whose bridge tripped: its samples end in a hold and a park, not a run.
TRIPPED = 'tripped'
#: How a tripped rig run's park stands: measured at park, measured not to be there (the
#: actuator position is unknown), or not stated by the record.
PARKED, NOT_PARKED, PARK_NOT_STATED = 'parked', 'not parked', 'not stated'
#: rig_bridge's exit code for a trip whose park the measured state did not confirm.
BRIDGE_NOT_PARKED = 7


def number(values: Mapping[str, Any] | None, key: str, default: float = 0.0) -> float:
    """Return ``values[key]`` as a float (diagnostic values are strings)."""
    if not values or values.get(key) in (None, '', 'None'):
        return default
    try:
        return float(values[key])
    except (TypeError, ValueError):
        return default


def flag(values: Mapping[str, Any] | None, key: str) -> bool:
    """Return whether ``values[key]`` is true (True or the string 'True')."""
    v = (values or {}).get(key)
    return v is True or str(v).lower() == 'true'


def loop_reasons(loop: Mapping[str, Any] | None) -> tuple[list[str], list[str]]:
    """Return (reasons, notes) from pantograph_sim's loop figures."""
    if not loop:
        return [], ['no loop figures from pantograph_sim: loop health not checked']
    reasons, notes = [], []
    realtime = str(loop.get('mode')) == 'realtime'
    trips = int(number(loop, 'watchdog_trips'))
    if trips and realtime:
        reasons.append(f'watchdog tripped {trips} time(s): {int(number(loop, "stale_ticks"))} '
                       'ticks ran on a stale wire state')
    elif trips:
        notes.append(f'watchdog tripped {trips} time(s) in lockstep: the loop waited for the '
                     'catenary, the data are unaffected')
    if realtime:
        ticks, overruns = number(loop, 'ticks'), number(loop, 'overruns')
        if ticks and overruns / ticks > OVERRUN_LIMIT:
            reasons.append(f'{int(overruns)} of {int(ticks)} ticks overran '
                           f'({100 * overruns / ticks:.2f} % > {100 * OVERRUN_LIMIT:g} %)')
        slips = int(number(loop, 'slips'))
        if slips:
            reasons.append(f'the loop slipped {slips} time(s) (fell behind its schedule and '
                           'dropped the backlog)')
    bad = int(number(loop, 'bad_wire'))
    if bad:
        reasons.append(f'{bad} unusable wire states ignored by pantograph_sim')
    if loop.get('foreign'):
        reasons.append(f'pantograph_sim: {loop["foreign"]}')
    return reasons, notes


def line_reasons(line: Mapping[str, Any] | None) -> tuple[list[str], list[str]]:
    """Return (reasons, notes) from the catenary's diagnostics values."""
    if not line:
        return [], ['no diagnostics from the catenary: bridged steps not checked']
    reasons = []
    for key, text in (('gaps', 'steps bridged by the catenary over lost contact_force '
                               'samples'),
                      ('refused_nonfinite', 'non-finite contact forces refused by the '
                                            'catenary'),
                      ('refused_end_of_line', 'steps refused at the end of the line'),
                      ('restarts', 'restarts of the line (contact_force at t0 again)'),
                      ('refused_foreign', "contact_force samples refused as another run's")):
        n = int(number(line, key))
        if n:
            reasons.append(f'{n} {text}')
    if line.get('foreign'):
        reasons.append(f'catenary: {line["foreign"]}')
    return reasons, []


def sample_reasons(steps: int | None, force: int, odometry: int, where: str) -> list[str]:
    """Compare a listener's unique samples with the steps taken (t0 has no odometry)."""
    if steps is None:
        return []
    out = []
    for topic, have, want in (('contact_force', force, steps + 1),
                              ('train/odometry', odometry, steps)):
        if have < want:
            out.append(f'{where}: {want - have} of {want} {topic} samples lost')
        elif have > want:
            out.append(f'{where}: {have - want} more {topic} samples than the {steps} steps '
                       '(another run on the domain?)')
    return out


def scheduling_note(loop: Mapping[str, Any] | None, reasons: list[str]) -> list[str]:
    """Say that a degraded realtime run had no SCHED_FIFO, when that is so."""
    sched = str((loop or {}).get('scheduling') or '')
    if reasons and str((loop or {}).get('mode')) == 'realtime' and \
            not sched.startswith('SCHED_FIFO'):
        why = sched if sched not in ('', 'normal') else \
            'SCHED_FIFO not asked: realtime_priority 0'
        return [f'the loop ran with normal scheduling ({why}); SCHED_FIFO needs root or '
                'CAP_SYS_NICE (README)']
    return []


def judge(checks: list[dict] | None, samples: int, reasons: list[str]) -> dict[str, Any]:
    """Return the verdict fields: ``verdict``, ``passed``, ``degraded``, ``checks_passed``.

    ``passed`` is True only when there are samples, every limit check passes and there
    is no reason to doubt the samples.
    """
    checks_passed = bool(checks) and all(c['passed'] for c in checks)
    if not samples or not checks:
        verdict = NO_DATA
    elif reasons:
        verdict = DEGRADED
    else:
        verdict = PASSED if checks_passed else FAILED
    return {'verdict': verdict, 'passed': verdict == PASSED, 'degraded': bool(reasons),
            'reasons': list(reasons), 'checks_passed': checks_passed}


def rig_outcome(statuses: list[Mapping[str, Any]] | None = None,
                report: Mapping[str, Any] | None = None) -> dict[str, Any] | None:
    """Return the rig's outcome from its ``rig/status`` messages or its report.

    ``statuses``: the decoded rig/status JSON objects in recorded order (keys 'phase',
    'trip' (None or {'code', 'reason', 't', 'value', 'limit'}), 'parked' (True, False or
    None: measured at park), 'actuator' ('parked', 'unknown', ...)). ``report``:
    rig_bridge's rig_report.json ('trips', and the same 'parked' and 'actuator').
    The trip is the first one (the cause; later statuses repeat it); the park is the
    last word on it. None when there is neither (not a rig run).
    """
    if not statuses and not report:
        return None
    trips, phase, last = [], None, {}
    if statuses:
        for st in statuses:
            trip = st.get('trip')
            if trip and (not trips or trip != trips[-1]):
                trips.append(dict(trip))
        last = statuses[-1]
        phase = last.get('phase')
    if report:
        trips = [{k: v for k, v in t.items() if k != 'wall_time'}
                 for t in report.get('trips') or []] or trips
        last = report
        phase = report.get('phase', phase)
    parked, actuator = last.get('parked'), last.get('actuator')
    code = (report or {}).get('exit_code')
    if parked is False or actuator == 'unknown' or code == BRIDGE_NOT_PARKED:
        park = NOT_PARKED
    elif parked is True or actuator == 'parked':
        park = PARKED
    else:
        park = PARK_NOT_STATED
    return {'tripped': bool(trips), 'trip': trips[0] if trips else None,
            'trips': len(trips), 'phase': phase, 'parked': parked, 'actuator': actuator,
            'park': park}


def rig_text(rig: Mapping[str, Any]) -> str:
    """Return one sentence on a tripped rig: the trip's code and reason, and the park."""
    trip = rig.get('trip') or {}
    at = trip.get('t')
    text = (f'the rig tripped ({trip.get("code", "?")}: {trip.get("reason", "no reason")}'
            + (f', t={float(at):.3f} s' if isinstance(at, (int, float)) else '') + ')')
    if rig.get('park') == NOT_PARKED:
        return text + ' and NOT parked: actuator position unknown'
    if rig.get('park') == PARKED:
        return text + '; the rig parked (measured)'
    return text + '; the record does not say whether the park was measured'


def apply_rig(out: dict[str, Any], rig: Mapping[str, Any] | None) -> dict[str, Any]:
    """Make ``out`` (verdict fields) say TRIPPED when ``rig`` tripped; add ``rig``.

    A trip outweighs the limit checks and the other reasons (kept as they are): the
    samples end in a hold and a park, so the run is neither passed nor failed.
    """
    if rig is None:
        return out
    out['rig'] = dict(rig)
    if rig.get('tripped'):
        out.update(verdict=TRIPPED, passed=False, tripped=rig_text(rig),
                   not_parked=rig.get('park') == NOT_PARKED)
    elif rig.get('park') == NOT_PARKED:
        # No trip, but the park at the end was not confirmed: nothing about the run
        # can pass while the actuator's position is unknown.
        out.update(verdict=TRIPPED, passed=False, not_parked=True,
                   tripped='the rig did not confirm its park at the end of the run: '
                           'actuator position unknown')
    return out


def report_lines(info: dict) -> list[str]:
    """Return the verdict, its reasons and notes as the printed reports show them."""
    lines = [f'  verdict: {info["verdict"].upper()}'
             + (' (the limit checks alone would '
                f'{"pass" if info.get("checks_passed") else "fail"})'
                if info.get('verdict') == DEGRADED or (
                    info.get('verdict') == TRIPPED and info.get('checks_passed')) else '')]
    if info.get('tripped'):
        lines.append(f'    tripped: {info["tripped"]}')
    lines += [f'    degraded: {r}' for r in info.get('reasons', [])]
    lines += [f'    note: {note}' for note in info.get('notes', [])]
    return lines


#: Order in which one pantograph's verdict decides a run of several: a tripped rig ends
#: the run, a degraded one makes the whole run's samples doubtful, a failed one fails it,
#: one without data leaves it unjudged.
_WORST_FIRST = (TRIPPED, DEGRADED, FAILED, NO_DATA, PASSED)


def combine(parts: list[Mapping[str, Any] | None]) -> dict[str, Any]:
    """Return the verdict fields of a run of several pantographs from theirs.

    ``parts`` are the pantographs' reports in order (index 1 first; None for one that
    wrote none, which counts as no data). The run passes only when every pantograph
    passes: the trailing pantograph is the one that fails where the leading one passes
    (EN 50367 judges each collector), so the leading one's verdict alone would report
    a pass for a run that failed. Reasons name their pantograph.
    """
    verdicts, reasons, notes, checks_ok = [], [], [], True
    for i, p in enumerate(parts, start=1):
        v = (p or {}).get('verdict') or NO_DATA
        verdicts.append(v)
        reasons += [f'pantograph {i}: {r}' for r in (p or {}).get('reasons') or []]
        checks_ok = checks_ok and bool((p or {}).get('checks_passed'))
        if p is None:
            notes.append(f'pantograph {i}: no quality report')
    run = next(v for v in _WORST_FIRST if v in verdicts) if verdicts else NO_DATA
    notes.append('verdict of the run over its ' + str(len(parts)) + ' pantographs: ' +
                 ', '.join(f'pantograph {i} {v}' for i, v in enumerate(verdicts, start=1)))
    return {'verdict': run, 'passed': run == PASSED, 'degraded': run == DEGRADED,
            'reasons': reasons, 'checks_passed': checks_ok, 'run_notes': notes}
