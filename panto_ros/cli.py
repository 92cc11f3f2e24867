"""The ``panto`` command: one subcommand per module in :mod:`panto_ros.commands`."""

from __future__ import annotations

import argparse
import importlib
import sys

from panto_ros.physics.params import ConfigError

#: subcommand -> (module, one-line help). Modules are imported only when used.
COMMANDS = {
    'modes': ('panto_ros.commands.modes', 'natural frequencies and mode shapes of a pantograph'),
    'simulate': ('panto_ros.commands.simulate', 'batch pantograph-catenary run + quality report'),
    'run': ('panto_ros.commands.run', 'the whole HIL loop as ROS 2 processes, recorded to MCAP'),
    'validate': ('panto_ros.commands.validate', 'reproduce the published numbers'),
    'frf': ('panto_ros.commands.frf', 'panhead frequency response as a rig measures it'),
    'analyze': ('panto_ros.commands.analyze', 'quality report and plots from a bag'),
    'replay': ('panto_ros.commands.replay', 'publish a recorded bag with its timing'),
    'sweep': ('panto_ros.commands.sweep', 'parameter studies on the batch simulator'),
    'rig': ('panto_ros.commands.rig', 'rig in the loop: fidelity, identify, excite, frf, fit'),
}


def build_parser() -> argparse.ArgumentParser:
    """Build the argument parser with every available subcommand."""
    parser = argparse.ArgumentParser(prog='panto', description=__doc__)
    sub = parser.add_subparsers(dest='command', metavar='COMMAND')
    sub.required = True
    for name, (module, text) in COMMANDS.items():
        try:
            mod = importlib.import_module(module)
        except ModuleNotFoundError as exc:
            if exc.name == module:
                continue
            raise
        p = sub.add_parser(name, help=text, description=text)
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``panto``."""
    args = build_parser().parse_args(argv)
    try:
        return int(args._run(args) or 0)
    except ConfigError as exc:
        print(f'panto {args.command}: configuration error: {exc}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        # The reader of a pipe (e.g. `panto frf ... | head`) left: not an error.
        sys.stderr.close()
        return 0


if __name__ == '__main__':
    sys.exit(main())
