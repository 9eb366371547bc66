"""``ros2 run lct_ff <node>`` and ``ros2 launch lct_ff bench.launch.py`` after the README's
set-up (a pip install, as ``scripts/setup.sh`` makes it, with ``scripts/ament_links.py``): the
ament layout those tools read, checked on a real pip install into a prefix, and the real tools
run against it where they are installed.

The ROS 2 command-line tools (ros2cli, launch, launch_ros) are not on PyPI. The tests that run
them need a venv that has them: ``LCT_FF_ROS2CLI_VENV=DIR`` (``DIR/bin/ros2``; docs/nodes.md,
"With the ROS 2 tools", says how to build one); without it they skip and say so. The colcon
layout is test_colcon.py's.
"""
import ast
import os
from pathlib import Path
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from ros_helpers import ROOT
import yaml

pytestmark = pytest.mark.slow

ROS2CLI_ENV = 'LCT_FF_ROS2CLI_VENV'


def _node_names() -> list[str]:
    tree = ast.parse((ROOT / 'setup.py').read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Assign) and getattr(node.targets[0], 'id', '') == 'NODES':
            return [ast.literal_eval(e).split('=')[0].strip() for e in node.value.elts]
    raise AssertionError('setup.py has no NODES list')


def _copy_clone(dest: Path) -> Path:
    """What a clone holds (tracked files plus new, not ignored ones) copied to ``dest``."""
    out = subprocess.run(['git', 'ls-files', '--cached', '--others', '--exclude-standard'],
                         cwd=ROOT, check=True, capture_output=True, text=True).stdout.split()
    for f in out:
        if (ROOT / f).is_file() and not f.startswith(('test/', '.github/')):
            (dest / f).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / f, dest / f)
    return dest


def _pip_install(python: str, tmp: Path) -> Path:
    """``scripts/setup.sh``'s install step into a prefix: a normal pip install of a copy of
    the tree, then the ament links."""
    src = _copy_clone(tmp / 'src')
    prefix = tmp / 'prefix'
    subprocess.run([python, '-m', 'pip', '--disable-pip-version-check', 'install', '-q',
                    '--no-deps', '--no-build-isolation', '--prefix', str(prefix), str(src)],
                   check=True, capture_output=True, text=True, timeout=300)
    res = subprocess.run([python, str(ROOT / 'scripts' / 'ament_links.py'), str(prefix)],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    assert f'{len(_node_names())} nodes in {prefix / "lib" / "lct_ff"}' in res.stdout
    return prefix


def _site(prefix: Path) -> Path:
    return next((prefix / 'lib').glob('python3*/site-packages'))


@pytest.fixture(scope='module')
def prefix(tmp_path_factory):
    return _pip_install(sys.executable, tmp_path_factory.mktemp('pip'))


def test_pip_install_has_the_ament_layout(prefix):
    names = _node_names()
    lib = prefix / 'lib' / 'lct_ff'
    assert sorted(p.name for p in lib.iterdir()) == sorted(names)
    for name in names:
        exe = lib / name
        assert exe.is_symlink() and os.readlink(exe) == f'../../bin/{name}'
        assert exe.resolve() == (prefix / 'bin' / name).resolve() and os.access(exe, os.X_OK)
    assert not (lib / 'lct-ff').exists()                     # the CLI is not a node
    share = prefix / 'share' / 'lct_ff'
    assert (prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' / 'lct_ff') \
        .is_file()
    assert (share / 'package.xml').read_text() == (ROOT / 'package.xml').read_text()
    assert sorted(p.name for p in (share / 'config').glob('*.yaml')) == \
        sorted(p.name for p in (ROOT / 'config').glob('*.yaml'))
    assert (share / 'launch' / 'bench.launch.py').read_text() == \
        (ROOT / 'launch' / 'bench.launch.py').read_text()


def test_linked_executable_runs_and_the_share_directory_is_found(prefix, tmp_path):
    env = dict(os.environ, PYTHONPATH=str(_site(prefix)), AMENT_PREFIX_PATH=str(prefix))
    res = subprocess.run([str(prefix / 'lib' / 'lct_ff' / 'attitude_propagator'),
                          '--ros-args', '-p', 'method:=rk4'], env=env, cwd=tmp_path,
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and "'method'" in res.stderr, res.stderr[-2000:]
    code = ('from ament_index_python.packages import get_package_share_directory as g; '
            'print(g("lct_ff"))')
    out = subprocess.run([sys.executable, '-c', code], env=env, check=True,
                         capture_output=True, text=True).stdout.strip()
    assert Path(out) == prefix / 'share' / 'lct_ff'


def test_ament_links_refuses_a_prefix_without_the_package(tmp_path):
    res = subprocess.run([sys.executable, str(ROOT / 'scripts' / 'ament_links.py'),
                          str(tmp_path)], capture_output=True, text=True, timeout=60)
    assert res.returncode == 2
    marker = tmp_path / 'share' / 'ament_index' / 'resource_index' / 'packages' / 'lct_ff'
    assert res.stderr.strip() == (f'ament_links: {marker} is missing: not a pip install of '
                                  'lct_ff with its data files')


# ------------------------------------------------------------------ the real ROS 2 tools
@pytest.fixture(scope='module')
def tools(tmp_path_factory):
    """(ros2 executable, environment) of the real ROS 2 tools against a pip install of this
    checkout made with the tools' own Python, as a user of that venv would have it."""
    venv = os.environ.get(ROS2CLI_ENV)
    if not venv:
        pytest.skip(f'the ROS 2 command-line tools are not on PyPI: set {ROS2CLI_ENV} to a '
                    'venv that has them (docs/nodes.md, "With the ROS 2 tools")')
    ros2 = Path(venv) / 'bin' / 'ros2'
    if not ros2.is_file():
        pytest.skip(f'{ROS2CLI_ENV}={venv} has no bin/ros2')
    prefix = _pip_install(str(Path(venv) / 'bin' / 'python'), tmp_path_factory.mktemp('tools'))
    env = {k: v for k, v in os.environ.items()
           if k not in ('PYTHONPATH', '_ROS_WHEELS_BOOTSTRAP_COMPLETE', 'VIRTUAL_ENV')}
    env.update(PATH=f'{Path(venv) / "bin"}:{env.get("PATH", "")}',
               AMENT_PREFIX_PATH=f'{prefix}:{venv}', PYTHONPATH=str(_site(prefix)),
               ROS_LOG_DIR=str(tmp_path_factory.mktemp('ros_log')),
               RCUTILS_COLORIZED_OUTPUT='0')
    yield str(ros2), env
    # the verbs started the ros2 daemon (as they do for a user); it would outlive the tests
    subprocess.run([str(ros2), 'daemon', 'stop'], env=env, capture_output=True, timeout=60)


def _ros2(tools, *args, timeout=60.0) -> subprocess.CompletedProcess:
    ros2, env = tools
    return subprocess.run([ros2, *args], env=env, capture_output=True, text=True,
                          timeout=timeout, cwd=ROOT)


def _start(tools, *args, log: Path) -> subprocess.Popen:
    ros2, env = tools
    return subprocess.Popen([ros2, *args], env=env, stdout=open(log, 'w'),
                            stderr=subprocess.STDOUT, cwd=ROOT, start_new_session=True)


def _until(cond, timeout_s: float, what: str, proc=None, log=None):
    deadline = time.monotonic() + timeout_s
    while True:
        value = cond()
        if value:
            return value
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f'exited with {proc.returncode} while waiting for {what}:\n'
                                 + (log.read_text()[-3000:] if log else ''))
        if time.monotonic() > deadline:
            raise AssertionError(f'timed out after {timeout_s} s waiting for {what}'
                                 + (':\n' + log.read_text()[-3000:] if log else ''))
        time.sleep(0.2)


def _ctrl_c(proc: subprocess.Popen, timeout_s: float = 30.0) -> int:
    """SIGINT to the process group, as a terminal's Ctrl-C (``ros2 run`` forwards nothing
    itself when the group is signalled)."""
    os.killpg(proc.pid, signal.SIGINT)
    try:
        return proc.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        raise AssertionError(f'no exit {timeout_s} s after SIGINT') from None


NOISE = ('FATAL', 'Traceback', 'Error occurred at', 'has died')


def test_ros2_pkg_executables_lists_every_node(tools):
    res = _ros2(tools, 'pkg', 'executables', 'lct_ff')
    assert res.returncode == 0, res.stderr
    assert sorted(res.stdout.split('\n')[:-1]) == sorted(f'lct_ff {n}' for n in _node_names())


def test_ros2_run_gyro_driver_then_ctrl_c(tools, tmp_path):
    log = tmp_path / 'run.log'
    proc = _start(tools, 'run', 'lct_ff', 'gyro_driver', '--ros-args', '--params-file',
                  'config/gyro_driver.yaml', log=log)
    try:
        # one step (autostart): active and publishing
        _until(lambda: '[gyro_driver]: active' in log.read_text(), 60.0, 'the driver active',
               proc, log)
        res = _ros2(tools, 'lifecycle', 'get', '/gyro_driver')
        assert res.stdout.strip() == 'active [3]', res.stdout + res.stderr
        res = _ros2(tools, 'topic', 'echo', '--once', '/gyro/rate_raw', timeout=60.0)
        assert res.returncode == 0 and 'frame_id: gyro' in res.stdout, res.stderr
        res = _ros2(tools, 'param', 'get', '/gyro_driver', 'autostart')
        assert res.stdout.strip() == 'Boolean value is: True', res.stdout + res.stderr
    finally:
        code = _ctrl_c(proc)
    out = log.read_text()
    assert code == 0, out[-3000:]
    assert [line for line in out.splitlines() if any(n in line for n in NOISE)] == []


def test_ros2_launch_bench_lifecycle_and_ctrl_c(tools, tmp_path):
    log = tmp_path / 'launch.log'
    proc = _start(tools, 'launch', 'lct_ff', 'bench.launch.py', log=log)
    try:
        # launch brings the managed nodes up through configure and activate
        for name in ('adcs_source', 'gyro_driver', 'fsm_commander'):
            _until(lambda n=name: f'[{n}]: active' in log.read_text(), 120.0,
                   f'{name} activated by launch', proc, log)
        res = _ros2(tools, 'lifecycle', 'nodes')
        assert sorted(res.stdout.split()) == ['/adcs_source', '/fsm_commander', '/gyro_driver']
        # the bench's calibration is loaded, as lct-ff bench loads it (not the nominal mount)
        cal = yaml.safe_load((ROOT / 'config' / 'bench_calibration.yaml').read_text())
        for node, name in (('fsm_commander', 'fsm_from_body'), ('gyro_calibrator', 'static_c'),
                           ('gyro_calibrator', 'static_b_rad_s')):
            res = _ros2(tools, 'param', 'get', f'/{node}', name)
            head, _, values = res.stdout.strip().partition(': ')
            assert head == 'Double values are', res.stdout + res.stderr
            np.testing.assert_allclose(ast.literal_eval(values),
                                       cal[node]['ros__parameters'][name], rtol=1e-12, atol=0)
        res = _ros2(tools, 'lifecycle', 'set', '/fsm_commander', 'deactivate')
        assert res.stdout.strip() == 'Transitioning successful', res.stdout + res.stderr
        _until(lambda: 'mirror parked at [0.0, 0.0] deg mechanical (DAC [32768.0, 32768.0])'
               in log.read_text(), 30.0, 'the mirror parked', proc, log)
        res = _ros2(tools, 'lifecycle', 'get', '/fsm_commander')
        assert res.stdout.strip() == 'inactive [2]'            # launch does not undo it
    finally:
        code = _ctrl_c(proc, 60.0)
    out = log.read_text()
    assert code == 0, out[-3000:]
    assert out.count('process has finished cleanly') == 6, out[-3000:]
    assert [line for line in out.splitlines() if any(n in line for n in NOISE)] == []
