"""Give a pip install of lct_ff the layout ``ros2 run`` and ``ros2 launch`` read.

``python scripts/ament_links.py PREFIX`` (``scripts/setup.sh`` runs it on ``.venv``): pip puts
the node scripts in ``PREFIX/bin``, but ros2run and launch_ros look for an executable of
package ``lct_ff`` in ``PREFIX/lib/lct_ff/`` (the ament layout a colcon build makes, from
``setup.cfg``). This makes ``PREFIX/lib/lct_ff/<node> -> ../../bin/<node>`` for every node
entry point of the installed distribution (the CLI ``lct-ff`` is not a node) and removes links
there whose script is gone. The package marker
(``share/ament_index/resource_index/packages/lct_ff``), ``share/lct_ff/package.xml``, config and
launch files come from setup.py's ``data_files``; this checks they are there and exits 2 naming
the first one missing.

Links rather than ``data_files`` entries: colcon installs the same entry points into
``lib/lct_ff`` itself (``setup.cfg``), and a data file of that name would clash with them.
"""
from __future__ import annotations

import glob
import os
from pathlib import Path
import sys

PACKAGE = 'lct_ff'
CLI = 'lct-ff'


def node_scripts(prefix: Path) -> list[str]:
    """Console scripts of the lct_ff distribution installed under ``prefix`` (the nodes)."""
    from importlib.metadata import distributions
    sites = glob.glob(str(prefix / 'lib' / 'python3*' / 'site-packages'))
    for dist in distributions(path=sites):
        if dist.metadata['Name'] and dist.metadata['Name'].replace('-', '_') == PACKAGE:
            return sorted(ep.name for ep in dist.entry_points
                          if ep.group == 'console_scripts' and ep.name != CLI)
    raise SystemExit(f'ament_links: no {PACKAGE} distribution under {prefix} '
                     f'(site-packages: {sites or "none"}); install it first')


def link(prefix: Path) -> list[str]:
    """Make the links; returns the node names linked."""
    missing = [p for p in (prefix / 'share' / 'ament_index' / 'resource_index' / 'packages'
                           / PACKAGE, prefix / 'share' / PACKAGE / 'package.xml',
                           prefix / 'share' / PACKAGE / 'config',
                           prefix / 'share' / PACKAGE / 'launch') if not p.exists()]
    if missing:
        print(f'ament_links: {missing[0]} is missing: not a pip install of {PACKAGE} with its '
              f'data files', file=sys.stderr)
        raise SystemExit(2)
    names = node_scripts(prefix)
    lib = prefix / 'lib' / PACKAGE
    lib.mkdir(parents=True, exist_ok=True)
    for name in names:
        if not (prefix / 'bin' / name).is_file():
            print(f'ament_links: {prefix / "bin" / name} is missing', file=sys.stderr)
            raise SystemExit(2)
        dest = lib / name
        if dest.is_symlink() or dest.exists():
            dest.unlink()
        # relative: the prefix can move (a copied venv) and the link still holds
        dest.symlink_to(Path('..') / '..' / 'bin' / name)
    for old in lib.iterdir():
        if old.is_symlink() and old.name not in names:
            old.unlink()              # a node that is no longer installed
    return names


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print('usage: ament_links.py PREFIX', file=sys.stderr)
        return 2
    prefix = Path(argv[1]).resolve()
    names = link(prefix)
    print(f'[setup] ros2 run / ros2 launch: {len(names)} nodes in '
          f'{os.path.join(prefix, "lib", PACKAGE)}')
    return 0


if __name__ == '__main__':
    sys.exit(main(sys.argv))
