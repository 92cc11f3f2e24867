"""ros2 launch's exit code: the launch file keeps panto run's, the option extension exits."""

from importlib import metadata

import pytest

from panto_ros import launch_exit


def test_postlaunch_exits_with_the_kept_code():
    ext = launch_exit.ExitCode()
    launch_exit.set_exit(3, 'the rig tripped (estop: e-stop requested on rig/estop)')
    assert launch_exit.pending() == 3
    with pytest.raises(SystemExit) as exc:
        ext.postlaunch(1, None)
    assert exc.value.code == 3
    assert launch_exit.pending() is None  # used once
    ext.postlaunch(0, None)  # nothing kept: ros2 launch's own code stands
    launch_exit.set_exit(7, 'not parked')
    launch_exit.set_exit(0, 'finished')  # a later run that ended well clears it
    ext.postlaunch(0, None)
    launch_exit.set_exit(5, 'x')
    ext.prestart(None)  # a new launch in the same process forgets an old code
    ext.postlaunch(0, None)
    err = launch_exit.LaunchExit(7, 'the rig tripped and NOT parked')
    assert isinstance(err, RuntimeError) and err.code == 7
    assert str(err) == 'panto_ros: exit 7: the rig tripped and NOT parked'


def test_ros2_launch_finds_the_extension():
    installed = [ep for ep in metadata.entry_points(group='ros2launch.option')
                 if ep.value == 'panto_ros.launch_exit:ExitCode']
    if not installed:
        pytest.skip('panto_ros is not installed (pip install .): no entry points')
    pytest.importorskip('ros2launch', reason='ros2launch is not installed (shared/ros2-tools)')
    from ros2launch.option import get_option_extensions
    found = get_option_extensions()
    assert any(isinstance(e, launch_exit.ExitCode) for e in found.values()), found
