"""``lct-ff bag recover`` keeps what a run needs to be re-run: the recovered bag of a file cut
at several points carries the embedded ``lct_ff.parameters`` and regresses with them."""
from __future__ import annotations

import shutil

import pytest
from test_regress import BAG

from lct_ff.bag import bag_info
from lct_ff.bag.reader import read_metadata, recover, recover_bag_dir
from lct_ff.cli import main as cli_main

PARAMS = 'lct_ff.parameters'


def _cut(tmp_path, fraction: float):
    """A copy of the shipped bag's file truncated to ``fraction`` of its size (the tail of a
    writer killed mid-chunk: no summary, a torn last chunk)."""
    src = next(BAG.glob('*.mcap'))
    data = src.read_bytes()
    cut = tmp_path / f'cut_{int(fraction * 100)}.mcap'
    cut.write_bytes(data[:int(len(data) * fraction)])
    return cut


@pytest.mark.ros
@pytest.mark.timeout(120)
@pytest.mark.parametrize('fraction', [0.3, 0.55, 0.8, 0.97])
def test_recovered_bag_keeps_parameters_and_regresses_with_them(tmp_path, capsys, fraction):
    embedded = read_metadata(BAG, PARAMS)
    assert embedded
    cut = _cut(tmp_path, fraction)
    # the torn file itself: its parameters are still readable (written before any chunk)
    assert read_metadata(cut, PARAMS) == embedded
    report = recover(cut, tmp_path / 'rec')
    assert PARAMS in report.metadata and 'metadata kept: lct_ff.parameters' in report.format()
    assert read_metadata(tmp_path / 'rec', PARAMS) == embedded
    full = bag_info(BAG).message_count
    got = bag_info(tmp_path / 'rec').message_count
    # every complete chunk kept, and the cut really lost something
    assert 0 < got < full
    assert got >= 0.5 * fraction * full, (got, full)
    rc = cli_main(['regress', str(tmp_path / 'rec')])
    out = capsys.readouterr().out
    assert rc == 0, out
    assert 'PASS: every output within tolerance' in out
    assert 'parameters: parameters embedded in the bag' in out


def test_recover_bag_dir_keeps_parameters(tmp_path):
    bag = tmp_path / 'bag'
    shutil.copytree(BAG, bag)
    f = next(bag.glob('*.mcap'))
    data = f.read_bytes()
    f.write_bytes(data[:len(data) // 2])
    (reports,) = recover_bag_dir(bag)
    assert PARAMS in reports.metadata
    assert read_metadata(bag, PARAMS) == read_metadata(BAG, PARAMS)
    # the repaired file has a summary again: the indexed reader finds the record
    from mcap.reader import make_reader
    with open(f, 'rb') as fh:
        names = [m.name for m in make_reader(fh).iter_metadata()]
    assert PARAMS in names and 'rosbag2' in names
