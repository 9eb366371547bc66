"""Parameters a person can trust: every params file is checked before the
node starts. A bad value in any file, a missing or unparsable file: exit 2 with one line
naming the file, the parameter and what was expected, no traceback. A name the node does not
declare: a warning with the closest declared name; ``--strict-params`` makes it exit 2."""
from pathlib import Path
import subprocess
import sys

import pytest
from ros_helpers import ROOT, NodeProcess, child_env

from lct_ff.ros.params import ParamsFileError, check_params_files
from lct_ff.ros.runner import declared_params


def _nodes(*names):
    import importlib
    out = []
    for name in names:
        mod = importlib.import_module(f'lct_ff.nodes.{name}')
        cls = next(c for c in vars(mod).values()
                   if isinstance(c, type) and getattr(c, 'NODE_NAME', None) == name)
        out.append((name, declared_params(cls)))
    return out


def _file(tmp_path, text, name='p.yaml'):
    path = tmp_path / name
    path.write_text(text)
    return str(path)


GOOD = 'gyro_driver:\n  ros__parameters:\n    rate_hz: 200.0\n'


@pytest.mark.parametrize('text, match', [
    ('gyro_driver:\n  ros__parameters:\n    rate_hz: "fast"\n',
     r"parameter 'rate_hz' of node 'gyro_driver' = 'fast': expected a float"),
    ('gyro_driver:\n  ros__parameters:\n    rate_hz: 200\n',
     r"'rate_hz' .* = 200: expected a float \(write it with a decimal point\)"),
    ('gyro_driver:\n  ros__parameters:\n    rate_hz: 5000.0\n',
     r"parameter 'rate_hz' = 5000.0 is above the maximum 1000.0"),
    ('gyro_driver:\n  ros__parameters:\n    backend: [1, 2]\n',
     r"'backend' .* = \[1, 2\]: expected a string"),
    ('/**:\n  ros__parameters:\n    seed: 1.5\n', r"'seed' .* = 1.5: expected an integer"),
    ('/**:\n  ros__parameters:\n    use_sim_time: 1\n', None),      # rclpy's own: not ours
    ('gyro_driver:\n  ros__parameters:\n    rate_hz: .nan\n', r"'rate_hz' must be finite"),
    ('gyro_driver:\n  ros__parameters:\n    rate_hz: 2e2\n', None),     # rcl reads a float
    ('gyro_driver:\n  ros__parameters: 3\n', r"'ros__parameters' of 'gyro_driver' must map"),
    ('- a\n- b\n', r"expected '<node name>: ros__parameters"),
    ('gyro_driver: [\n', r'not valid YAML at line 2, column 1'),
    # launch_ros writes a list from a launch file's parameters dict as a python/tuple
    ('gyro_driver:\n  ros__parameters:\n    offset_rad_s: !!python/tuple\n    - 0.001\n'
     '    - 0.0\n    - -0.002\n', None),
    ('gyro_driver:\n  ros__parameters:\n    offset_rad_s: !!python/tuple\n    - 0.001\n'
     '    - 0.0\n', r"'offset_rad_s' must have 3 elements"),
    ('gyro_driver:\n  ros__parameters:\n    offset_rad_s: !!python/object:os.system\n'
     '    - 0.0\n', r'not valid YAML at line 3'),                # any other tag stays refused
    ('', None),
])
def test_second_file_checked_like_the_first(tmp_path, text, match):
    argv = ['x', '--ros-args', '--params-file', _file(tmp_path, GOOD, 'a.yaml'),
            '--params-file', _file(tmp_path, text, 'b.yaml')]
    if match is None:
        assert check_params_files(argv, _nodes('gyro_driver')) == []
        return
    with pytest.raises(ParamsFileError, match=match) as info:
        check_params_files(argv, _nodes('gyro_driver'))
    assert str(info.value).startswith(str(tmp_path / 'b.yaml') + ': ')
    assert '\n' not in str(info.value)


def test_missing_file(tmp_path):
    with pytest.raises(ParamsFileError, match=r'nope.yaml: params file not found$'):
        check_params_files(['--params-file', str(tmp_path / 'nope.yaml')],
                           _nodes('gyro_driver'))


def test_undeclared_names_warn_with_the_closest_declared_one(tmp_path):
    path = _file(tmp_path, 'gyro_driver:\n  ros__parameters:\n    rate_hx: 200.0\n'
                           '    zzz_unrelated: 1\n'
                           '/**:\n  ros__parameters:\n    scenario: paper\n'   # shared: quiet
                           'fsm_commander:\n  ros__parameters:\n    rate_hx: 1.0\n')
    warnings = check_params_files(['--params-file', path], _nodes('gyro_driver'))
    assert warnings == [
        f"{path}: node 'gyro_driver' declares no parameter 'rate_hx'; did you mean 'rate_hz'?",
        f"{path}: node 'gyro_driver' declares no parameter 'zzz_unrelated'"]
    with pytest.raises(ParamsFileError, match=r"'rate_hx'; did you mean 'rate_hz'\? "
                                              r'\(--strict-params\)'):
        check_params_files(['--params-file', path], _nodes('gyro_driver'), strict=True)


def test_backend_parameters_are_declared_names(tmp_path):
    path = _file(tmp_path, 'gyro_driver:\n  ros__parameters:\n    serial_port: /dev/ttyX\n'
                           'fsm_commander:\n  ros__parameters:\n    serial_baudrate: 115200\n'
                           'adcs_source:\n  ros__parameters:\n    hexapod_port: 5001\n')
    nodes = _nodes('gyro_driver', 'fsm_commander', 'adcs_source')
    assert check_params_files(['--params-file', path], nodes, strict=True) == []
    bad = _file(tmp_path, 'adcs_source:\n  ros__parameters:\n    hexapod_port: 0\n', 'b.yaml')
    with pytest.raises(ParamsFileError, match=r"'hexapod_port' = 0 is below the minimum 1"):
        check_params_files(['--params-file', bad], nodes)


@pytest.mark.parametrize('key, applies', [
    ('gyro_driver', False), ('/lab/gyro_driver', True), ('lab/gyro_driver', True),
    ('/*/gyro_driver', True), ('/**', True), ('/other/gyro_driver', False)])
def test_sections_match_the_node_name_with_its_namespace(tmp_path, key, applies):
    path = _file(tmp_path, f'{key}:\n  ros__parameters:\n    rate_hz: "fast"\n')
    argv = ['--ros-args', '-r', '__ns:=/lab', '--params-file', path]
    if applies:
        with pytest.raises(ParamsFileError, match='rate_hz'):
            check_params_files(argv, _nodes('gyro_driver'))
    else:
        assert check_params_files(argv, _nodes('gyro_driver')) == []


def test_the_shipped_configs_pass_strictly():
    import glob
    names = ['adcs_source', 'gyro_driver', 'gyro_calibrator', 'attitude_propagator',
             'fsm_commander', 'recorder', 'player', 'pat']
    nodes = _nodes(*names)
    # not params files: the bench calibration (read by the bench, checked by
    # test_bench_calibration.py) and the as-built plant (the optical head's plant_file,
    # checked by test_plant.py)
    not_params = {ROOT / 'config' / 'bench_calibration.yaml', ROOT / 'config' / 'plant.yaml'}
    for path in sorted(glob.glob(str(ROOT / 'config' / '*.yaml'))):
        if Path(path) in not_params:
            continue
        argv = ['--params-file', path]
        for name, specs in nodes:
            # a file names the nodes it configures; bench.yaml also a 'bench' block
            check_params_files(argv, [(name, specs)], strict=True)


# --------------------------------------------------------------------------------------------
# real node processes
# --------------------------------------------------------------------------------------------
def _run(args, timeout_s=60.0):
    return subprocess.run([sys.executable, '-m', 'lct_ff.nodes.gyro_driver', *args],
                          cwd=ROOT, env=child_env(), capture_output=True, text=True,
                          timeout=timeout_s)


@pytest.mark.ros
@pytest.mark.parametrize('text, expect', [
    ('gyro_driver:\n  ros__parameters:\n    rate_hz: "fast"\n',
     "parameter 'rate_hz' of node 'gyro_driver' = 'fast': expected a float"),
    (None, 'params file not found'),
    ('gyro_driver: [\n', 'not valid YAML at line 2'),
])
def test_process_exits_2_with_one_line(tmp_path, text, expect):
    second = tmp_path / 'second.yaml'
    if text is not None:
        second.write_text(text)
    r = _run(['--ros-args', '--params-file', 'config/gyro_driver.yaml',
              '--params-file', str(second)])
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert lines == [f'gyro_driver: error: {second}: {lines[0].split(": ", 3)[-1]}']
    assert expect in lines[0] and 'Traceback' not in r.stderr + r.stdout


#: a gyro_driver process that gets SIGINT just before rclpy.init installs its handler
_SIGINT_DURING_SET_UP = """
import os, signal, sys
import rclpy
from lct_ff.nodes.gyro_driver import main
init = rclpy.init
def interrupted_init(*args, **kwargs):
    os.kill(os.getpid(), signal.SIGINT)    # delivered here, in the main thread
    return init(*args, **kwargs)
rclpy.init = interrupted_init
sys.exit(main(['gyro_driver', '--ros-args', '-p', 'epoch_ns:=-1']))
"""


@pytest.mark.ros
def test_sigint_before_rclpy_init_stops_the_node_cleanly():
    """A SIGINT that comes while the node sets up, before rclpy installs its handler (here:
    just before ``rclpy.init``), is the orderly stop: exit 0 before spinning, no traceback. It
    used to be swallowed, and the node spun on (a loaded host delays the set-up enough for a
    test's SIGINT, sent once the params-file warning is out, to land there)."""
    try:
        r = subprocess.run([sys.executable, '-c', _SIGINT_DURING_SET_UP], cwd=ROOT,
                           env=child_env(), capture_output=True, text=True, timeout=60)
    except subprocess.TimeoutExpired as exc:
        raise AssertionError(f'the node spun on after the SIGINT: {exc.stderr}') from None
    assert r.returncode == 0, r.stdout + r.stderr
    assert 'spinning' not in r.stdout + r.stderr and 'Traceback' not in r.stderr, r.stderr


@pytest.mark.ros
def test_process_warns_on_a_misspelt_name_and_strict_exits_2(tmp_path):
    typo = tmp_path / 'typo.yaml'
    typo.write_text('gyro_driver:\n  ros__parameters:\n    rate_hx: 100.0\n')
    r = _run(['--strict-params', '--ros-args', '--params-file', str(typo)])
    assert r.returncode == 2
    assert r.stderr.strip() == (f"gyro_driver: error: {typo}: node 'gyro_driver' declares no "
                                "parameter 'rate_hx'; did you mean 'rate_hz'? (--strict-params)")
    node = NodeProcess('gyro_driver', ['config/gyro_driver.yaml', typo],
                       overrides={'epoch_ns': -1}, log_dir=tmp_path)
    try:
        from ros_helpers import poll_until
        assert poll_until(lambda: 'waiting' in node.output() or 'backend' in node.output()
                          or 'did you mean' in node.output(), 60.0)
        assert poll_until(lambda: "did you mean 'rate_hz'?" in node.output(), 30.0)
    finally:
        assert node.stop() == 0, node.output()
    assert f"gyro_driver: warning: {typo}: node 'gyro_driver' declares no parameter " \
           "'rate_hx'; did you mean 'rate_hz'?" in node.output()


@pytest.mark.ros
def test_bad_ros_argument_exits_2_with_one_line():
    r = _run(['--ros-args', '-p', 'frame_id:='])
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        "gyro_driver: error: Failed to parse ROS arguments: Couldn't parse parameter override "
        "rule: '-p frame_id:='. Error: error not set"]
