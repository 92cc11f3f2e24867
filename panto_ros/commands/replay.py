"""``panto replay BAG``: publish a recorded bag with its original timing and /clock.

Like ``ros2 bag play`` for what this project needs: every recorded message is published
as its recorded CDR bytes, in log-time order, spaced by the recorded receive times
divided by ``--rate``, with the QoS the recorded publishers offered. ``/clock`` is the
recorded one (a lockstep run) or one synthesized from the bag time; ``--clock`` and
``--no-clock`` choose. Damaged chunks are skipped with a warning; ``--strict`` refuses a
damaged bag. docs/bags.md, "Replaying a bag", gives the details. Exit status: 0 played,
2 bad option or unreadable bag, 3 damaged bag with ``--strict``, 130 interrupted.
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings

from panto_ros.bag import BagError, BagReader, BagRecoveryWarning, msgdefs

#: Exit status of ``--strict`` for a damaged bag.
EXIT_DAMAGED = 3


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the replay options."""
    parser.add_argument('bag', help='bag folder (metadata.yaml + .mcap) or .mcap file')
    parser.add_argument('--rate', type=float, default=1.0,
                        help='playback speed factor (2 = twice as fast; default 1)')
    parser.add_argument('--topics', nargs='+', metavar='TOPIC',
                        help='replay only these topics (default: all)')
    parser.add_argument('--loop', action='store_true', help='start again at the end')
    parser.add_argument('--clock', action=argparse.BooleanOptionalAction, default=None,
                        help='--clock: publish the bag time on /clock; --no-clock: nothing '
                             'on /clock (default: the recorded /clock if the bag has one, '
                             'else the bag time)')
    parser.add_argument('--clock-hz', type=float, default=100.0,
                        help='/clock rate while waiting between messages (default 100)')
    parser.add_argument('--wait-for-subscribers', type=int, default=0, metavar='N',
                        help='before playing, wait until every topic has N subscribers')
    parser.add_argument('--wait-timeout', type=float, default=10.0, metavar='S',
                        help='give up waiting for subscribers after S seconds (default 10)')
    parser.add_argument('--delay', type=float, default=0.0, metavar='S',
                        help='sleep S seconds after creating the publishers')
    parser.add_argument('--strict', action='store_true',
                        help=f'check every chunk first and refuse to play a damaged bag '
                             f'(exit {EXIT_DAMAGED}); without it damaged chunks are skipped '
                             f'with a warning')


def _offer(profiles: list[dict]) -> dict:
    """Return the profile to offer: the recorded one if all publishers agreed."""
    keys = ('reliability', 'durability', 'deadline', 'liveliness', 'liveliness_lease_duration')
    if profiles and all(all(p[k] == profiles[0][k] for k in keys) for p in profiles):
        return profiles[0]
    return {'reliability': 'reliable', 'durability': 'volatile'}


def _qos(profile: dict):
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    reliability = (ReliabilityPolicy.BEST_EFFORT if profile['reliability'] == 'best_effort'
                   else ReliabilityPolicy.RELIABLE)
    durability = (DurabilityPolicy.TRANSIENT_LOCAL
                  if profile['durability'] == 'transient_local' else DurabilityPolicy.VOLATILE)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=reliability,
                      durability=durability)


class Player:
    """Publishers for the bag's topics and the playback loop."""

    def __init__(self, node, reader: BagReader, topics: list[str], clock: bool):
        from rosgraph_msgs.msg import Clock
        self.node = node
        self.reader = reader
        self.topics = topics
        self.pubs = {}
        for topic in topics:
            cls = msgdefs.python_class(reader.topic_type(topic))
            self.pubs[topic] = node.create_publisher(
                cls, topic, _qos(_offer(reader.offered_qos(topic))))
        self.clock_pub = None
        if clock:
            self.clock_pub = node.create_publisher(Clock, '/clock', _qos(
                {'reliability': 'reliable', 'durability': 'volatile'}))
            self._clock_msg = Clock()
        self.last_clock = None
        self.published = 0

    def publish_clock(self, t_ns: int) -> None:
        """Publish /clock = ``t_ns`` if it is ahead of the last one."""
        if self.clock_pub is None or (self.last_clock is not None and t_ns <= self.last_clock):
            return
        self._clock_msg.clock.sec, self._clock_msg.clock.nanosec = divmod(int(t_ns), 10**9)
        self.clock_pub.publish(self._clock_msg)
        self.last_clock = t_ns

    def wait_for_subscribers(self, n: int, timeout: float) -> bool:
        """Wait until every topic publisher has ``n`` subscribers (False on timeout)."""
        deadline = time.monotonic() + timeout
        while any(p.get_subscription_count() < n for p in self.pubs.values()):
            if time.monotonic() > deadline:
                return False
            time.sleep(0.01)
        return True

    def play_once(self, rate: float, clock_period: float) -> None:
        """Publish every message once with its recorded spacing divided by ``rate``."""
        start_wall = None
        start_bag = 0
        self.last_clock = None  # each pass starts the clock again
        for topic, _, log, data in self.reader.messages(self.topics):
            if start_wall is None:
                start_wall, start_bag = time.monotonic(), log
            target = start_wall + (log - start_bag) / rate / 1e9
            while (now := time.monotonic()) < target:
                if self.clock_pub is not None:
                    self.publish_clock(start_bag + int((now - start_wall) * rate * 1e9))
                time.sleep(min(target - now, clock_period))
            self.publish_clock(log)
            self.pubs[topic].publish(data)
            self.published += 1

    def flush(self, timeout_s: float = 5.0) -> bool:
        """Wait until reliable subscribers acknowledged what was sent (``timeout_s`` in all)."""
        from rclpy.duration import Duration
        deadline = time.monotonic() + timeout_s
        acked = True
        for pub in list(self.pubs.values()) + ([self.clock_pub] if self.clock_pub else []):
            left = max(0.0, deadline - time.monotonic())
            acked = pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9))) and acked
        return acked


def _warn(message, category, filename, lineno, file=None, line=None) -> None:
    """Print bag warnings (damaged chunks, recovery) as one line each, no source line."""
    print(f'panto replay: warning: {message}', file=sys.stderr)


def run(args: argparse.Namespace) -> int:
    """Replay the bag; 0 at the end, 130 on Ctrl-C, 2 on a bad bag or option, 3 --strict."""
    if not args.rate > 0:
        print('panto replay: --rate must be > 0', file=sys.stderr)
        return 2
    with warnings.catch_warnings():
        warnings.simplefilter('always', BagRecoveryWarning)
        warnings.showwarning = _warn
        return _run(args)


def _run(args: argparse.Namespace) -> int:
    opened = _open_bag(args)
    if isinstance(opened, int):
        return opened
    reader, topics = opened
    synthesize = _clock_topics(args, reader, topics)

    import rclpy
    from rclpy.executors import ExternalShutdownException
    rclpy.init()
    node = None
    player = None
    rc = 0
    try:
        node = rclpy.create_node('panto_replay')
        player = Player(node, reader, topics, synthesize)
        _play(args, node, player)
    except (KeyboardInterrupt, ExternalShutdownException):
        rc = 130
    except BagError as exc:
        print(f'panto replay: {exc}', file=sys.stderr)
        rc = 2
    except Exception:
        if rclpy.ok():
            raise
        rc = 130  # a signal shut the context down under a publish call
    finally:
        if rc == 130:
            print(f'panto replay: interrupted after {player.published if player else 0} '
                  f'messages', file=sys.stderr)
        reader.close()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return rc


def _open_bag(args: argparse.Namespace):
    """Open the bag and check the topics asked for; (reader, topics), or an exit status."""
    try:
        reader = BagReader(args.bag)
        topics = list(args.topics) if args.topics else list(reader.topics())
        for t in topics:
            reader.topic_type(t)  # BagError listing the bag's topics if absent
        if args.strict and reader.verify():
            lost = reader.messages_lost
            print(f'panto replay: --strict: {args.bag} is damaged '
                  f'({len(reader.damage)} regions, '
                  f'{"an unknown number of" if lost is None else lost} messages lost); '
                  f'not playing it', file=sys.stderr)
            reader.close()
            return EXIT_DAMAGED
    except BagError as exc:
        print(f'panto replay: {exc}', file=sys.stderr)
        return 2
    return reader, topics


def _clock_topics(args: argparse.Namespace, reader: BagReader, topics: list[str]) -> bool:
    """Settle /clock among ``topics`` (in place); whether to synthesize it."""
    recorded_clock = '/clock' in reader.topics()
    synthesize = args.clock if args.clock is not None else not recorded_clock
    if '/clock' in topics and (args.clock is not None):
        topics.remove('/clock')  # --clock: ours replaces it; --no-clock: none at all
    elif recorded_clock and args.clock is None and args.topics:
        if '/clock' not in topics:
            topics.append('/clock')  # keep the recorded time line with a topic selection
    return synthesize


def _play(args: argparse.Namespace, node, player: Player) -> None:
    """Wait for subscribers, play the bag (``--loop``: again and again) and report."""
    if args.wait_for_subscribers > 0 and not player.wait_for_subscribers(
            args.wait_for_subscribers, args.wait_timeout):
        node.get_logger().warn(
            f'fewer than {args.wait_for_subscribers} subscribers after '
            f'{args.wait_timeout} s; playing anyway')
    if args.delay > 0:
        time.sleep(args.delay)
    period = 1.0 / args.clock_hz if args.clock_hz > 0 else 0.01
    passes = 0
    while True:
        player.play_once(args.rate, period)
        passes += 1
        if not args.loop:
            break
    if not player.flush():
        node.get_logger().warn('some reliable subscribers did not acknowledge every '
                               'message within 5 s')
    print(f'panto replay: published {player.published} messages from {args.bag} '
          f'({passes} pass{"es" if passes > 1 else ""})', file=sys.stderr)
    damage = player.reader.damage
    if damage:
        lost = player.reader.messages_lost
        print(f'panto replay: warning: {args.bag} is damaged: skipped '
              f'{sum(1 for d in damage if d.region == "chunk")} damaged chunks, '
              f'{"an unknown number of" if lost is None else lost} messages lost',
              file=sys.stderr)
