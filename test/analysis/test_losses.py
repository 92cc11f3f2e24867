"""Which reader missed what: the words, the bag's completeness, pantograph_sim's wire."""

from panto_ros.analysis import losses
from panto_ros.nodes.common import ReaderLoss


def _taken(loss: ReaderLoss, seqs) -> None:
    for s in seqs:
        loss.took({'publication_sequence_number': s})


def test_sequence_gaps_split_into_lost_overwritten_and_before_start():
    loss = ReaderLoss('contact_force', 1000)
    _taken(loss, [4, 5, 6, 10, 11, 20])  # 3 before, gaps of 3 and 8
    loss.backlog(7)
    loss.backlog(3)
    loss.on_lost(type('Info', (), {'total_count': 5})())
    d = loss.as_dict()
    assert (d['taken'], d['before_start'], d['lost'], d['overwritten'], d['missed']) == \
        (6, 3, 5, 6, 11)
    assert d['max_backlog'] == 7 and d['writers'] == 1
    assert loss.cause() == ('5 lost in transport (message-lost event), 6 overwritten in its '
                            'reader (keep-last depth 1000, backlog up to 7 at a take), 3 sent '
                            'before it had matched the writer (not listening yet)')
    # A new writer (its sequence starts again) is not a gap.
    _taken(loss, [1, 2])
    assert loss.as_dict()['writers'] == 2 and loss.as_dict()['missed'] == 11


def test_a_reader_without_sequence_numbers_counts_from_the_stamps():
    loss = ReaderLoss('contact_force', 5)
    for t in range(10):
        loss.took(None, t)
    loss.stamp_gap(4)
    d = loss.as_dict()
    assert d['overwritten'] is None and d['before_start'] is None and d['max_backlog'] is None
    assert d['missed'] == 4
    assert losses.cause(d) == ('4 missing with no message-lost event (its keep-last depth 5 '
                               'overflowed)')


def test_the_bag_is_complete_when_the_recorder_holds_what_was_sent():
    full = {'missed': 0, 'before_start': 0, 'taken': 11}
    bag = losses.bag_status({'/contact_force': full, '/train/odometry': full},
                            {'/contact_force': 11, '/train/odometry': 8},
                            {'/contact_force': 11})
    assert bag == {'complete': True, 'missing': {}}  # odometry the line never sent
    short = losses.bag_status({'/contact_force': full}, {'/contact_force': 9},
                              {'/contact_force': 11})
    assert not short['complete']
    assert short['missing']['/contact_force']['samples'] == 2
    assert losses.recorder_reasons(short) == [
        'recorder: 2 of 11 contact_force samples lost (no gap its reader saw: lost after its '
        'last sample): the bag is not complete']
    gap = losses.bag_status({'/wire/excitation': {'missed': 3, 'lost': 3, 'overwritten': 0,
                                                  'before_start': 0, 'depth': 10000}},
                            {'/wire/excitation': 100}, {})
    assert gap['missing']['/wire/excitation'] == {
        'samples': 3, 'sent': None, 'why': '3 lost in transport (message-lost event)'}


def test_pantograph_sims_wire_misses_are_what_the_catenary_sent_less_what_it_took():
    loop = {'wire/excitation.taken': '8640', 'wire/excitation.lost': '0',
            'wire/excitation.depth': '100'}
    line = {'samples': '8640', 'resent': '0', 'contact_force.taken': '8640'}
    assert losses.wire_reasons(loop, line) == [
        'pantograph_sim: 1 of 8641 wire/excitation samples missed by its reader: 1 missing '
        'with no message-lost event (its keep-last depth 100 overflowed)']
    assert losses.wire_reasons(dict(loop, **{'wire/excitation.taken': '8641'}), line) == []
    # Several pantographs: the catenary's counts are the line's, not one pantograph's.
    assert losses.wire_reasons(loop, {'samples': '8640', 'resent': '0'}) == []


def test_the_table_names_node_stream_and_cause():
    text = losses.lines({'catenary': {'contact_force': {
        'taken': 8630, 'missed': 10, 'lost': 0, 'overwritten': None, 'depth': 5,
        'max_backlog': None}}}, {'complete': True, 'missing': {}})
    assert text[1] == ('  catenary contact_force: taken 8630, missed 10 (10 missing with no '
                       'message-lost event (its keep-last depth 5 overflowed)); depth 5')
    assert text[2] == '  bag: complete (every sample sent is recorded)'
