"""``ros2 launch panto_ros panto_ros.launch.py`` exits with panto run's exit code.

launch itself cannot: ``LaunchService.run`` returns 0, or 1 when an exception reached
its loop (launch 3.4.3, ``launch_service.py`` ``run_async``; a process's exit code and
a Shutdown event's reason are not passed on, and Ctrl-C returns 0: ros2/launch#780).
So the launch file, once every node has exited, computes panto run's code
(``run.outcome.conclude``), logs it, keeps it here (``set_exit``) and raises ``LaunchExit``
when it is not 0: launch logs that and returns 1, non-zero in any runner. ``ros2
launch`` then calls the ``postlaunch`` of every ``ros2launch.option`` extension; this
package registers ``ExitCode`` (setup.py entry point), whose postlaunch exits with the
kept code, so the shell sees 3 for a trip as with ``panto run``.
"""

from __future__ import annotations

try:  # present wherever ros2 launch is; the plain base below otherwise
    from ros2launch.option import OptionExtension as _Base
except ImportError:  # pragma: no cover - ros2launch is what loads this class
    _Base = object

_pending: dict[str, object] = {}


class LaunchExit(RuntimeError):
    """Raised from the launch file's last exit handler: the run's code is not 0."""

    def __init__(self, code: int, text: str):
        super().__init__(f'panto_ros: exit {code}: {text}')
        self.code = code


def set_exit(code: int, text: str) -> None:
    """Keep the run's exit code for ``ExitCode.postlaunch`` (0 clears it)."""
    _pending.clear()
    if code:
        _pending.update(code=int(code), text=text)


def pending() -> int | None:
    """Return the kept exit code, None if there is none."""
    code = _pending.get('code')
    return int(code) if code is not None else None


class ExitCode(_Base):
    """ros2launch option extension: ``ros2 launch`` exits with the kept code."""

    NAME = None
    EXTENSION_POINT_VERSION = '0.1'

    def add_arguments(self, parser, cli_name, *, argv=None):
        """Add no option."""

    def prestart(self, args):
        """Forget a code from an earlier launch in this process."""
        _pending.clear()

    def prelaunch(self, launch_description, args):
        """Leave the launch description as it is."""
        return (launch_description,)

    def postlaunch(self, launch_return_code, args):
        """Exit with the run's code when the launch file kept one."""
        code = pending()
        _pending.clear()
        if code is not None:
            raise SystemExit(code)
