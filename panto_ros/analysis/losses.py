"""Which node's reader missed which samples of a run, why, and whether the bag is complete.

Every reader of a loop stream counts what it took and what it missed
(``panto_ros.nodes.common.ReaderLoss``: lost in transport, overwritten in its keep-last
history, sent before it had matched the writer) and puts the counts in its report and
/diagnostics. These functions turn those counts into the reasons of a verdict and the
table ``panto run`` prints, so a loss names its node, its stream and its place; and
they tell a listener's loss from a gap in the record: the bag is complete when the
recorder holds every sample that was sent (a step the catenary bridged sends no wire
state and no odometry: that is a reason of the catenary's, not a hole in the bag).
No ROS import.
"""

from __future__ import annotations

from typing import Any, Mapping

from panto_ros.analysis.verdict import number

#: The loop's streams, as the recorder names them (one pantograph).
LOOP_TOPICS = ('/contact_force', '/panhead/state', '/wire/excitation', '/train/odometry')


def cause(entry: Mapping[str, Any]) -> str:
    """Say where a reader's missed samples went, from its counts (empty when none)."""
    parts = []
    lost = int(entry.get('lost') or 0)
    depth = entry.get('depth')
    if lost:
        parts.append(f'{lost} lost in transport (message-lost event)')
    over = entry.get('overwritten')
    if over:
        parts.append(f'{over} overwritten in its reader (keep-last depth {depth}, backlog '
                     f'up to {entry.get("max_backlog")} at a take)')
    rest = int(entry.get('missed') or 0) - lost
    if over is None and rest > 0:
        parts.append(f'{rest} missing with no message-lost event (its keep-last depth '
                     f'{depth} overflowed)')
    before = int(entry.get('before_start') or 0)
    if before:
        parts.append(f'{before} sent before it had matched the writer (not listening yet)')
    return ', '.join(parts)


def missed(entry: Mapping[str, Any] | None) -> int:
    """Return the samples a reader did not take: missed while listening, and before."""
    if not entry:
        return 0
    return int(entry.get('missed') or 0) + int(entry.get('before_start') or 0)


def wire_sent(line: Mapping[str, Any] | None) -> int | None:
    """Return the wire states the catenary sent: one per sample, t0, and each re-send."""
    if not line:
        return None
    return int(number(line, 'samples')) + 1 + int(number(line, 'resent'))


def wire_entry(loop_readers: Mapping[str, Any] | None,
               line: Mapping[str, Any] | None) -> dict | None:
    """Return pantograph_sim's wire/excitation reader counts, ``missed`` from what was sent.

    The stamps cannot tell its misses (a bridged step sends no wire state), so they are
    the catenary's wire states less the ones it took.
    """
    entry = dict((loop_readers or {}).get('wire/excitation') or {})
    sent = wire_sent(line)
    if not entry or sent is None:
        return entry or None
    entry['missed'] = max(0, sent - int(entry.get('taken') or 0))
    entry['sent'] = sent
    return entry


def wire_reasons(loop: Mapping[str, Any] | None, line: Mapping[str, Any] | None,
                 where: str = 'pantograph_sim') -> list[str]:
    """Reasons for the wire states pantograph_sim's reader missed (diagnostics values)."""
    if not loop or not line or 'wire/excitation.taken' not in loop or \
            'contact_force.taken' not in line:
        return []  # (with several pantographs the catenary's counts are the line's)
    entry = {'taken': number(loop, 'wire/excitation.taken'),
             'lost': number(loop, 'wire/excitation.lost'),
             'depth': loop.get('wire/excitation.depth'),
             'max_backlog': loop.get('wire/excitation.max_backlog')}
    got = wire_entry({'wire/excitation': entry}, line)
    if not got or not got['missed']:
        return []
    return [f'{where}: {int(got["missed"])} of {got["sent"]} wire/excitation samples missed '
            f'by its reader: {cause(got)}']


def bag_status(recorder: Mapping[str, Mapping[str, Any]] | None, counts: Mapping[str, int],
               sent: Mapping[str, int | None]) -> dict:
    """Return whether the bag holds every sample that was sent of each loop stream.

    ``recorder``: the recorder's reader counts per topic (metadata.yaml
    ``reader_losses``); ``counts``: the messages the bag holds per topic; ``sent``: what
    the writers say they sent, where they know it (None: unknown). The record is
    complete when no reader of the recorder missed a sample and no known count is short.
    """
    missing = {}
    for topic in sorted(set(recorder or {}) | set(sent)):
        entry = (recorder or {}).get(topic)
        have = counts.get(topic)
        short = 0
        if sent.get(topic) is not None and have is not None:
            short = max(0, int(sent[topic]) - int(have))
        gone = max(missed(entry), short)
        if gone:
            if entry and missed(entry):
                why = cause(entry)
            elif entry:
                why = 'no gap its reader saw: lost after its last sample'
            else:
                why = 'no reader counts for it in metadata.yaml'
            missing[topic] = {'samples': gone, 'sent': sent.get(topic), 'why': why}
    return {'complete': not missing, 'missing': missing}


def recorder_reasons(bag: Mapping[str, Any]) -> list[str]:
    """Reasons for the loop samples the recorder missed (``bag_status``)."""
    out = []
    for topic, m in (bag.get('missing') or {}).items():
        of = f' of {m["sent"]}' if m.get('sent') is not None else ''
        out.append(f'recorder: {m["samples"]}{of} {topic.lstrip("/")} samples lost '
                   f'({m["why"]}): the bag is not complete')
    return out


def lines(losses: Mapping[str, Mapping[str, Any]] | None,
          bag: Mapping[str, Any] | None = None) -> list[str]:
    """Return the per-node, per-stream table ``panto run`` prints."""
    if not losses:
        return []
    out = ['samples per reader (node stream: taken, missed, where):']
    for node in sorted(losses):
        for topic, e in sorted((losses[node] or {}).items()):
            if not e:
                continue
            n = missed(e)
            backlog = e.get('max_backlog')
            out.append(f'  {node} {topic.lstrip("/")}: taken {e.get("taken")}, missed {n}'
                       + (f' ({cause(e)})' if n else '') + f'; depth {e.get("depth")}'
                       + (f', backlog max {backlog}' if backlog is not None else ''))
    if bag is not None:
        out.append('  bag: complete (every sample sent is recorded)' if bag.get('complete')
                   else '  bag: NOT complete: ' + '; '.join(
                       f'{t} lacks {m["samples"]}' for t, m in bag['missing'].items()))
    return out
