"""``panto run``: the whole HIL loop as ROS 2 processes, recorded to a bag.

Starts recorder, quality_monitor, catenary and pantograph_sim (with ``--rig``:
virtual_rig and rig_bridge in its place; with ``--hardware external`` no virtual_rig:
the rig's own drivers publish the hardware topics, and the run names those that have
no publisher yet while the bridge waits for them) as separate processes
(``panto_ros.run.outcome.run``), runs for ``--duration`` simulated seconds (default: the
rest of the line), stops them in order, prints the quality report and the loop timing.

Exit codes: 0 the run finished; 1 a node died or failed (named), the run timed out, or
the recorder left no bag; 2 a configuration error (a bad option, a broken model file,
a value outside a node's parameter range, an existing bag), found before any node
starts, with nothing written; 3 (``--rig``) the rig's safety envelope tripped or its
e-stop was pressed: the rig parked, the trip and its cause are printed, recorded on
``rig/status`` in the bag and written to ``rig_report.json`` beside it; 7 (``--rig``)
the rig tripped and NOT parked: the measured actuator state did not confirm the park,
the actuator position is unknown; 4 the run
finished but its verdict is degraded (the watchdog tripped, samples were lost or
bridged, more than 1 % of the ticks overran, a foreign peer on the domain: the reasons
are in the report) unless ``--allow-degraded``; 5 the recorder could not write the bag
(the partial bag stays readable); 6 the ROS domain already carries a panto_ros run
(nothing started; choose another ROS_DOMAIN_ID); 130 interrupted by SIGINT (Ctrl-C);
143 stopped by SIGTERM (128 + 15, the shell convention). Interrupted or not, the nodes
are stopped in order and the bag is closed. ``ros2 launch panto_ros
panto_ros.launch.py`` ends with the same codes (``panto_ros.run.outcome.conclude``).

DDS: the nodes discover peers on this host only (ROS_AUTOMATIC_DISCOVERY_RANGE=
LOCALHOST) unless ``--network`` is given; the run says which. Choose the domain with
ROS_DOMAIN_ID.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
import shutil
import sys
import tempfile

from panto_ros.physics.params import ConfigError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the options of ``panto run``."""
    parser.add_argument('--config', metavar='FILE',
                        help='run config (default: the shipped config/hil.yaml)')
    parser.add_argument('--duration', type=float, metavar='S',
                        help='simulated seconds (default: the rest of the line)')
    parser.add_argument('--mode', choices=('realtime', 'lockstep'),
                        help='realtime (monotonic-clock ticks) or lockstep (deterministic)')
    parser.add_argument('--bag', metavar='DIR',
                        help='bag folder to write (default: panto_run_<UTC time>)')
    parser.add_argument('--overwrite', action='store_true',
                        help='replace an existing bag folder')
    parser.add_argument('--no-record', dest='record', action='store_false', default=None,
                        help='do not start the recorder (reports still go to --bag)')
    parser.add_argument('--pantograph', metavar='NAME', help='pantograph config name or path')
    parser.add_argument('--catenary', metavar='NAME', help='catenary config name or path')
    parser.add_argument('--deviation', metavar='FILE',
                        help='geometry deviation of the line as built: shipped name '
                             '(config/deviations, e.g. psd_5mm) or YAML path; the FE line, '
                             'stepped whole (no moving window); past its end, lockstep '
                             'repeats its spans as built and realtime refuses')
    parser.add_argument('--seed', type=int, metavar='N',
                        help="seed of the deviation's random parts (overrides its seed:)")
    parser.add_argument('--rig', metavar='NAME',
                        help='run the virtual rig (rig config: config/rigs name or path, e.g. '
                             'virtual) and rig_bridge in place of pantograph_sim; exit 3 '
                             'if its envelope trips, 7 if it then did not park')
    parser.add_argument('--hardware', choices=('virtual', 'external'),
                        help="with --rig: 'virtual' (default) starts virtual_rig; 'external' "
                             "does not: the rig's own drivers publish rig/load_cell and "
                             'rig/actuator/state, and the bridge waits for them')
    parser.add_argument('--speed', type=float, metavar='KMH', help='train speed (km/h)')
    parser.add_argument('--rate', type=float, metavar='HZ', help='loop rate (Hz)')
    parser.add_argument('--pantographs', type=int, metavar='N',
                        help='pantographs on the line (default 1): one pantograph_sim and '
                        'quality_monitor each, topics under pantograph_i/')
    parser.add_argument('--spacing', type=float, metavar='M',
                        help='distance between consecutive pantographs (m, default 200)')
    parser.add_argument('--start-timeout', type=float, metavar='S',
                        help='give up if the loop has not closed after S wall seconds')
    parser.add_argument('--timeout', type=float, metavar='S',
                        help='wall-clock limit of the whole run (default: from duration)')
    parser.add_argument('--network', action='store_true', default=None,
                        help='let DDS discovery reach other hosts (default: this host only; '
                        'see the README on network safety)')
    parser.add_argument('--allow-degraded', action='store_true',
                        help='exit 0 even when the verdict is degraded (watchdog, lost or '
                        'bridged samples, overruns, a foreign peer); the report still says '
                        'degraded')
    parser.add_argument('--quiet', action='store_true',
                        help="do not echo the nodes' log lines (errors are still shown)")


#: RunConfig field -> the option that sets it (for the error messages).
OPTIONS = {
    'duration': '--duration', 'mode': '--mode', 'bag': '--bag', 'pantograph': '--pantograph',
    'catenary': '--catenary', 'speed_kmh': '--speed', 'rate_hz': '--rate',
    'start_timeout': '--start-timeout', 'record': '--no-record', 'network': '--network',
    'overwrite': '--overwrite', 'pantographs': '--pantographs', 'spacing': '--spacing',
    'rig': '--rig', 'hardware': '--hardware', 'deviation': '--deviation', 'seed': '--seed',
}
_ARGS = {'speed_kmh': 'speed', 'rate_hz': 'rate'}


def _config(args):
    """Build the run config from the file and the options; errors name the option."""
    from panto_ros.run.config import apply_overrides, load_run_config
    cfg = load_run_config(args.config)
    values = {name: getattr(args, _ARGS.get(name, name), None) for name in OPTIONS}
    for flag in ('overwrite', 'network'):
        values[flag] = True if values[flag] else None
    apply_overrides(cfg, values, OPTIONS)
    if args.timeout is not None and not (math.isfinite(args.timeout) and args.timeout > 0):
        raise ConfigError(f'--timeout must be a finite number > 0, got {args.timeout!r}')
    return cfg


def print_results(plan, out=sys.stdout, *, loop: dict | None = None,
                  report: dict | None = None) -> dict | None:
    """Print the monitor's report and the loop timing; return the quality report.

    ``loop`` and ``report`` default to the files the plan names.
    """
    from panto_ros.nodes.quality_monitor import format_report
    from panto_ros.run.outcome import read_json
    rep = report if report is not None else read_json(plan.report_path)
    loop = loop if loop is not None else read_json(plan.loop_report_path)
    if loop:
        text = (f'loop: {loop.get("mode")}, {loop.get("steps")} steps '
                f'({loop.get("sim_time", 0):.3f} s simulated) in '
                f'{loop.get("wall_time", 0):.3f} s wall')
        if loop.get('mode') == 'realtime':
            j = loop.get('jitter_us') or {}
            text += (f'; overruns {loop.get("overruns")} of {loop.get("ticks")} ticks '
                     f'({100 * (loop.get("overrun_rate") or 0):.3f} %), jitter p50 '
                     f'{_us(j.get("p50"))} p99 {_us(j.get("p99"))} max {_us(j.get("max"))}')
        else:
            text += f'; {loop.get("steps_per_wall_s") or 0:.0f} steps/s'
        d = loop.get('loop_delay_us') or {}
        text += f'; loop delay p50 {_us(d.get("p50"))} p99 {_us(d.get("p99"))}'
        if loop.get('rejected_commands'):
            text += f'; {loop["rejected_commands"]} actuator commands refused'
        print(text, file=out)
    if rep and rep.get('pantographs'):
        for part in rep['pantographs']:
            where = 'leading' if part['index'] == 1 else \
                f'{abs(part["offset_m"]):g} m behind pantograph 1'
            print(f'pantograph {part["index"]} ({where}):', file=out)
            print(format_report(part), file=out)
        if 'verdict' in rep:
            print(f'run verdict: {rep["verdict"].upper()} (every pantograph judged)', file=out)
            for r in rep.get('reasons') or []:
                print(f'  degraded: {r}', file=out)
        print(f'report: {plan.report_path}', file=out)
    elif rep:
        print(format_report(rep), file=out)
        print(f'report: {plan.report_path}', file=out)
    if rep and rep.get('losses'):
        from panto_ros.analysis.losses import lines
        for text in lines(rep['losses'], rep.get('bag')):
            print(text, file=out)
    else:
        print(f'panto run: no quality report at {plan.report_path}', file=out)
    return rep


def print_rig(plan, rep: dict | None, out=sys.stdout) -> None:
    """Print rig_bridge's report: tare, closed-loop steps, the trip and its cause."""
    if not rep:
        print(f'panto run: no rig report at {plan.rig_report_path}', file=out)
        return
    tare = rep.get('tare_n')
    print(f'rig: {rep.get("rig")}, tare {tare:.2f} N, ' if tare is not None else
          f'rig: {rep.get("rig")}, ', end='', file=out)
    if rep.get('task') == 'frf':
        frf = rep.get('frf') or {}
        done = 'complete' if frf.get('complete') else 'not complete'
        print(f'frf task {done}, phase {rep.get("phase")}', file=out)
    else:
        print(f'{rep.get("loop_steps") or 0} closed-loop steps, phase {rep.get("phase")}',
              file=out)
    for trip in rep.get('trips') or []:
        print(f'rig TRIPPED ({trip.get("code")}) at t={trip.get("t", 0):.3f} s: '
              f'{trip.get("reason")}', file=out)
    watched = _watched(rep.get('model_watch'))
    if watched:
        print(watched, file=out)
    from panto_ros.analysis import verdict
    rig = verdict.rig_outcome(report=rep)
    if rig and rig['tripped']:
        print({verdict.PARKED: 'rig parked (measured)',
               verdict.NOT_PARKED: 'rig NOT parked: actuator position unknown',
               verdict.PARK_NOT_STATED: 'rig park: not stated by the rig report'}[rig['park']],
              file=out)
    print(f'rig report: {plan.rig_report_path}', file=out)


def _watched(watch: dict | None) -> str:
    """Return one line on the bridge's models as the run measured them ('' before any fit)."""
    act = (watch or {}).get('actuator') or {}
    if not act.get('fits'):
        return ''
    text = (f"rig models: actuator delay {act['delay_ms']:.2f} ms (config "
            f"{act['configured_delay_ms']:.2f}), natural frequency {act['natural_hz']:.1f} Hz "
            f"(config {act['configured_natural_hz']:g})")
    if act.get('median_delay_ms') is not None:
        text += (f"; judged on the median {act['median_delay_ms']:.2f} ms, "
                 f"{act['median_natural_hz']:.1f} Hz")
    text += {'echo': " (timed by the rig's command echo)",
             'sends': ' (timed by the sends)'}.get(act.get('command_timing'), '')
    pan = watch.get('pantograph') or {}
    if pan.get('relative_error') is not None:
        text += (f"; pantograph model off by {pan['rms_error_n']:.2f} N rms, "
                 f"{100 * pan['relative_error']:.0f} % of s")
    lat = watch.get('command_latency')
    if lat and lat.get('late_fraction') is not None:
        text += (f"\nrig commands: {lat['late_fraction']:.1%} of {lat['commands']} late "
                 f"(missed the rig's tick they were meant for; {lat['superseded']} never "
                 f"applied), latency p50 {lat['p50_ticks']} / p99 {lat['p99_ticks']} / max "
                 f"{lat['max_ticks']} ticks (in time: {lat['on_time_ticks']})")
    for note in watch.get('notes') or []:
        text += f'\nrig models, note: {note}'
    return text


def _us(v) -> str:
    return 'n/a' if v is None else f'{v:.0f} us'


def run(args) -> int:
    """Run the HIL loop; see the module docstring for the exit codes."""
    from panto_ros.run import domain, exits, outcome
    from panto_ros.run import plan as run_plan
    cfg = _config(args)
    workdir = Path(tempfile.mkdtemp(prefix='panto_run_'))
    try:
        plan = run_plan.plan_run(cfg, workdir)
        print(f'panto run: {plan.mode}, {cfg.pantograph} on {cfg.catenary} at '
              f'{cfg.speed_kmh:g} km/h, {plan.duration:.3f} s simulated ({plan.steps} steps '
              f'at {cfg.rate_hz:g} Hz); bag {plan.bag if cfg.record else "(not recorded)"}',
              flush=True)
        print(f'panto run: {plan.discovery}', flush=True)
        for note in plan.notes:
            print(f'panto run: {note}', flush=True)

        def echo(line: str) -> None:
            if not args.quiet or '[ERROR]' in line or '[WARN]' in line or 'Traceback' in line:
                print(line, flush=True)

        try:
            result = outcome.run(plan, timeout=args.timeout, echo=echo,
                                 allow_degraded=args.allow_degraded)
        except domain.DomainBusy as exc:
            print(f'panto run: error: {exc}', file=sys.stderr, flush=True)
            return exits.EXIT_DOMAIN_BUSY
        if result.outcome is exits.Outcome.DIED and args.quiet:
            tail = result.tails.get(result.node, [])[-10:]
            if tail:
                print('\n'.join(f'  [{result.node}] {t}' for t in tail), file=sys.stderr)
        print_results(plan, loop=result.loop_report, report=result.report)
        if plan.rig_report_path is not None:
            print_rig(plan, result.rig_report)
        if result.bag is not None:
            print(f'bag: {result.bag}')
        return result.exit_code
    finally:
        shutil.rmtree(workdir, ignore_errors=True)
