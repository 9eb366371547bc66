"""``colcon build`` of the package (from the files a clone has) puts every node executable where
``ros2 run`` looks and package.xml, config and launch files where
``get_package_share_directory`` looks; an installed executable runs."""
import ast
import os
from pathlib import Path
import shutil
import subprocess
import sys

import pytest

ROOT = Path(__file__).resolve().parents[1]
COLCON = Path(sys.executable).with_name('colcon')

pytestmark = pytest.mark.slow


def _node_names() -> list[str]:
    tree = ast.parse((ROOT / 'setup.py').read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Assign) and getattr(node.targets[0], 'id', '') == 'NODES':
            return [ast.literal_eval(e).split('=')[0].strip() for e in node.value.elts]
    raise AssertionError('setup.py has no NODES list')


def _clone_files() -> list[str]:
    """What a clone holds: tracked files plus new, not ignored ones (this checkout's work)."""
    out = subprocess.run(['git', 'ls-files', '--cached', '--others', '--exclude-standard'],
                         cwd=ROOT, check=True, capture_output=True, text=True).stdout.split()
    return [f for f in out if (ROOT / f).is_file()]


@pytest.fixture(scope='module')
def install(tmp_path_factory):
    if not COLCON.is_file():
        pytest.skip('colcon is not installed in this environment (requirements.txt pins it)')
    ws = tmp_path_factory.mktemp('ws')
    src = ws / 'src' / 'lct_ff'
    for f in _clone_files():
        if f.startswith(('test/', 'docs/', 'scripts/', '.github/')):
            continue
        (src / f).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / f, src / f)
    env = dict(os.environ)
    res = subprocess.run([str(COLCON), 'build', '--packages-select', 'lct_ff'], cwd=ws,
                         env=env, capture_output=True, text=True, timeout=300)
    log = res.stdout + res.stderr
    err = ws / 'log' / 'latest_build' / 'lct_ff' / 'stderr.log'
    if err.is_file():
        log += err.read_text()
    assert res.returncode == 0, log[-4000:]
    return ws / 'install' / 'lct_ff'


def test_every_node_executable_is_where_ros2_run_looks(install):
    lib = install / 'lib' / 'lct_ff'
    names = _node_names()
    assert {'adcs_source', 'gyro_driver', 'gyro_calibrator', 'attitude_propagator',
            'fsm_commander'} <= set(names)
    for name in names:
        exe = lib / name
        assert exe.is_file() and os.access(exe, os.X_OK), f'{exe} missing or not executable'


def test_package_xml_config_and_launch_are_in_share(install):
    share = install / 'share' / 'lct_ff'
    assert (share / 'package.xml').is_file()
    for cfg in ('bench.yaml', 'adcs_source.yaml', 'gyro_driver.yaml', 'gyro_calibrator.yaml',
                'calibration.yaml', 'attitude_propagator.yaml', 'fsm.yaml',
                'fsm_commander.yaml'):
        assert (share / 'config' / cfg).is_file(), cfg
    assert (share / 'launch' / 'bench.launch.py').is_file()
    assert (install / 'share' / 'ament_index' / 'resource_index' / 'packages' / 'lct_ff').is_file()


def test_share_directory_is_found_through_the_ament_index(install):
    code = ('from ament_index_python.packages import get_package_share_directory as g; '
            'print(g("lct_ff"))')
    env = dict(os.environ, AMENT_PREFIX_PATH=str(install))
    out = subprocess.run([sys.executable, '-c', code], env=env, check=True,
                         capture_output=True, text=True).stdout.strip()
    assert Path(out) == install / 'share' / 'lct_ff'


def test_installed_executable_runs(install, tmp_path):
    # a parameter error exits with status 2 and names the parameter: the installed entry
    # point, its package and its imports all work
    site = next((install / 'lib').glob('python3*/site-packages'))
    env = dict(os.environ, PYTHONPATH=str(site), AMENT_PREFIX_PATH=str(install))
    res = subprocess.run([str(install / 'lib' / 'lct_ff' / 'attitude_propagator'),
                          '--ros-args', '-p', 'method:=rk4'], env=env, cwd=tmp_path,
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 2, res.stderr[-2000:]
    assert "'method'" in res.stderr
    assert str(site) in subprocess.run(
        [sys.executable, '-c', 'import lct_ff, sys; print(lct_ff.__file__)'], env=env,
        cwd=tmp_path, capture_output=True, text=True).stdout


def _launch_table(name: str):
    tree = ast.parse((ROOT / 'launch' / 'bench.launch.py').read_text())
    return next(ast.literal_eval(n.value) for n in ast.walk(tree)
                if isinstance(n, ast.Assign) and getattr(n.targets[0], 'id', '') == name)


def test_launch_file_starts_the_bench_graph():
    # launch_ros is not on PyPI: check the file's node table against the bench graph
    from lct_ff.bench import GRAPH
    table = _launch_table('NODES')
    assert [(name, list(files)) for name, files in table] == \
        [(s.name, list(s.config)) for s in GRAPH]
    assert set(_node_names()) >= {name for name, _ in table}


def test_launch_file_manages_exactly_the_lifecycle_nodes():
    # the launch file brings up through the transitions the nodes that are lifecycle nodes,
    # as lct-ff bench does (NodeSpec.managed), and every one of them is one
    import importlib

    from lct_ff.bench import GRAPH
    from lct_ff.ros.lifecycle import ManagedNode
    managed = {s.name for s in GRAPH if s.managed}
    assert set(_launch_table('MANAGED')) == managed
    for s in GRAPH:
        cls = getattr(importlib.import_module(s.module), s.class_name)
        assert issubclass(cls, ManagedNode) == (s.name in managed), s.name


def test_launch_file_loads_what_the_bench_calibration_sets():
    # the launch reads config/bench_calibration.yaml itself (it may not import lct_ff): the
    # same nodes and parameters as lct-ff bench loads (the values: test_ros2_tools.py)
    from lct_ff.bench.calibration import CALIBRATED
    assert _launch_table('CALIBRATED') == CALIBRATED


def test_real_ros2_tools_find_the_colcon_install(install):
    # the ROS 2 command-line tools are not on PyPI: only where LCT_FF_ROS2CLI_VENV names a
    # venv with them (test_ros2_tools.py runs them against the pip install)
    venv = os.environ.get('LCT_FF_ROS2CLI_VENV')
    if not venv or not (Path(venv) / 'bin' / 'ros2').is_file():
        pytest.skip('set LCT_FF_ROS2CLI_VENV to a venv with the ROS 2 command-line tools '
                    '(docs/nodes.md, "With the ROS 2 tools")')
    env = {k: v for k, v in os.environ.items()
           if k not in ('PYTHONPATH', '_ROS_WHEELS_BOOTSTRAP_COMPLETE', 'VIRTUAL_ENV')}
    env.update(PATH=f'{Path(venv) / "bin"}:{env.get("PATH", "")}',
               AMENT_PREFIX_PATH=f'{install}:{venv}')
    ros2 = str(Path(venv) / 'bin' / 'ros2')
    res = subprocess.run([ros2, 'pkg', 'executables', 'lct_ff'], env=env, capture_output=True,
                         text=True, timeout=60)
    # colcon installs the CLI's entry point beside the nodes' (setup.cfg's install_scripts)
    assert sorted(res.stdout.split('\n')[:-1]) == sorted(
        f'lct_ff {n}' for n in _node_names() + ['lct-ff'])
    res = subprocess.run([ros2, 'pkg', 'prefix', 'lct_ff'], env=env, capture_output=True,
                         text=True, timeout=60)
    assert res.stdout.strip() == str(install)
    # the installed launch file loads under the real launch_ros and declares its arguments
    res = subprocess.run([ros2, 'launch', 'lct_ff', 'bench.launch.py', '--show-args'], env=env,
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    assert all(f"'{a}'" in res.stdout for a in ('epoch_ns', 'rate_hz', 'use_sim_time'))
