#!/usr/bin/env python3
"""Mutation smoke check over lct_ff/core: do the fast core tests notice a wrong operator?

Each mutant changes one site of one ``lct_ff/core/*.py`` file (``a + b`` -> ``a - b`` and
back, ``*`` <-> ``/``, ``<`` <-> ``<=``, ``>`` <-> ``>=``, ``==`` <-> ``!=``, a numeric constant
``c`` -> ``c + 1``, ``return x`` -> ``return -x``), picked at random (``--seed``) from every
such site. The mutated file is written into a temporary copy of the checkout (the checkout
itself is never touched) and that module's tests run there with a time limit. A mutant is
*killed* when a test fails, *survived* when they all pass, *timeout* when they run past
``--timeout-factor`` times the unmutated run. Survivors are places where a wrong line would
go unnoticed: read each one (some are equivalent mutants, e.g. a tolerance constant).

    python scripts/mutation_smoke.py --sample 40 --seed 0 [--json out.json] [--module mekf]

Prints killed / survived / timeouts, the kill rate, and every survivor as file:line.
"""
from __future__ import annotations

import argparse
import ast
import json
import os
from pathlib import Path
import random
import shutil
import subprocess
import sys
import tempfile
import time

from tqdm import tqdm

ROOT = Path(__file__).resolve().parents[1]
CORE = 'lct_ff/core'

#: the tests that exercise each core module (fast ones: the Case 2 bench runs of test_mekf
#: take minutes and are left out)
TESTS = {
    'allan': ['test/test_allan.py'],
    'auto': ['test/test_identification.py', '-k', 'auto'],
    'bias_state': ['test/test_gyro_calibrator_runtime.py'],
    'calibration': ['test/test_calibration.py'],
    'frames': ['test/test_frames.py'],
    'harmonic': ['test/test_mekf_independent.py', 'test/test_identification.py'],
    'fsm': ['test/test_fsm.py'],
    'mekf': ['test/test_mekf_independent.py', 'test/test_mekf.py',
             'test/test_attitude_motion.py', '-k', 'not case2 and not offline_twin'],
    'mekf_batch': ['test/test_mekf_independent.py', 'test/test_mekf.py',
                   'test/test_attitude_motion.py', '-k', 'not case2 and not offline_twin'],
    'mekf_config': ['test/test_mekf_independent.py', 'test/test_mekf.py',
                    'test/test_attitude_motion.py', '-k', 'not case2 and not offline_twin'],
    'metrics': ['test/test_metrics.py'],
    'mounting': ['test/test_mounting.py'],
    'online_bias': ['test/test_online_bias.py'],
    'pat': ['test/test_pat.py'],
    'patterns': ['test/test_patterns.py'],
    'propagation': ['test/test_propagation.py'],
    'qpd': ['test/test_pat.py'],
    'quaternion': ['test/test_quaternion.py'],
    'spectral': ['test/test_identification.py'],
    'staleness': ['test/test_staleness.py'],
    'tuning': ['test/test_identification.py'],
    'validation': ['test/test_calibration.py', 'test/test_mekf_independent.py'],
}

_SWAP_BIN = {ast.Add: ast.Sub, ast.Sub: ast.Add, ast.Mult: ast.Div, ast.Div: ast.Mult}
_SWAP_CMP = {ast.Lt: ast.LtE, ast.LtE: ast.Lt, ast.Gt: ast.GtE, ast.GtE: ast.Gt,
             ast.Eq: ast.NotEq, ast.NotEq: ast.Eq}


def _docstring_ids(tree) -> set:
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
                out.add(id(body[0].value))
    return out


def _candidates(tree):
    """(node, kind) of every mutable site, in ast.walk order (stable for a given text)."""
    for node in ast.walk(tree):
        if isinstance(node, ast.BinOp) and type(node.op) in _SWAP_BIN:
            yield node, f'{type(node.op).__name__}->{_SWAP_BIN[type(node.op)].__name__}'
        elif isinstance(node, ast.AugAssign) and type(node.op) in _SWAP_BIN:
            yield node, f'{type(node.op).__name__}=->{_SWAP_BIN[type(node.op)].__name__}='
        elif isinstance(node, ast.Compare) and type(node.ops[0]) in _SWAP_CMP:
            yield node, f'{type(node.ops[0]).__name__}->{_SWAP_CMP[type(node.ops[0])].__name__}'
        elif (isinstance(node, ast.Constant) and type(node.value) in (int, float)):
            yield node, f'{node.value!r}->{node.value!r}+1'
        elif (isinstance(node, ast.Return) and node.value is not None
              and not (isinstance(node.value, ast.Constant)
                       and (node.value.value is None or isinstance(node.value.value, (bool, str))))
              and not isinstance(node.value, (ast.Tuple, ast.Dict, ast.List, ast.JoinedStr))):
            yield node, 'return x->return -x'


def sites(module: str) -> list[tuple[str, int, int, str]]:
    """(module, index, line, kind) of every site of ``lct_ff/core/<module>.py``."""
    tree = ast.parse((ROOT / CORE / f'{module}.py').read_text())
    return [(module, i, getattr(n, 'lineno', 0), kind)
            for i, (n, kind) in enumerate(_candidates(tree))]


def mutate(text: str, index: int) -> str:
    """The module's source with site ``index`` mutated (ast.unparse: comments are dropped,
    the behaviour of every other line is kept)."""
    tree = ast.parse(text)
    for i, (node, _) in enumerate(_candidates(tree)):
        if i != index:
            continue
        if isinstance(node, (ast.BinOp, ast.AugAssign)):
            node.op = _SWAP_BIN[type(node.op)]()
        elif isinstance(node, ast.Compare):
            node.ops[0] = _SWAP_CMP[type(node.ops[0])]()
        elif isinstance(node, ast.Constant):
            node.value = node.value + 1
        elif isinstance(node, ast.Return):
            node.value = ast.UnaryOp(op=ast.USub(), operand=node.value)
        return ast.unparse(ast.fix_missing_locations(tree))
    raise IndexError(f'site {index} not found')


def _run_tests(tree: Path, module: str, timeout_s: float | None) -> tuple[str, float]:
    env = dict(os.environ, PYTHONPATH=str(tree), PYTHONDONTWRITEBYTECODE='1')
    cmd = [sys.executable, '-m', 'pytest', '-x', '-q', '-p', 'no:cacheprovider',
           '-p', 'no:randomly', *TESTS[module]]
    t0 = time.monotonic()
    try:
        r = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True,
                           timeout=timeout_s)
    except subprocess.TimeoutExpired:
        return 'timeout', time.monotonic() - t0
    dt = time.monotonic() - t0
    if r.returncode == 0:
        return 'survived', dt
    return 'killed', dt


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--sample', type=int, default=40, help='mutants to run (default 40)')
    ap.add_argument('--seed', type=int, default=0, help='seed of the sample (default 0)')
    ap.add_argument('--module', action='append', choices=sorted(TESTS),
                    help='only these core modules (repeatable; default all)')
    ap.add_argument('--timeout-factor', type=float, default=4.0,
                    help='a mutant times out after this many times the clean run (default 4)')
    ap.add_argument('--json', type=Path, help='write the result here')
    a = ap.parse_args(argv)
    if a.sample < 1:
        ap.error(f'--sample must be >= 1, got {a.sample}')
    modules = a.module or sorted(TESTS)
    every = [s for m in modules for s in sites(m)]
    picked = random.Random(a.seed).sample(every, min(a.sample, len(every)))
    picked.sort()
    print(f'{len(every)} sites in {len(modules)} modules of {CORE}; {len(picked)} sampled '
          f'(seed {a.seed})')
    with tempfile.TemporaryDirectory(prefix='lct_ff_mut_') as tmp:
        tree = Path(tmp) / 'tree'
        shutil.copytree(ROOT, tree, ignore=shutil.ignore_patterns(
            '.git', '.venv', '__pycache__', '*.mcap', 'build', 'install', 'log', '.ruff_cache'))
        clean = {}
        for m in sorted({s[0] for s in picked}):
            outcome, dt = _run_tests(tree, m, None)
            if outcome != 'survived':
                print(f'the unmutated tests of {m} fail: fix them first', file=sys.stderr)
                return 1
            clean[m] = dt
        results = []
        for m, i, line, kind in tqdm(picked, unit='mutant'):
            path = tree / CORE / f'{m}.py'
            original = path.read_text()
            try:
                path.write_text(mutate(original, i))
                outcome, dt = _run_tests(tree, m, a.timeout_factor * clean[m] + 10.0)
            finally:
                path.write_text(original)
            results.append({'file': f'{CORE}/{m}.py', 'line': line, 'mutation': kind,
                            'outcome': outcome, 'seconds': round(dt, 1)})
    n = {k: sum(r['outcome'] == k for r in results) for k in ('killed', 'survived', 'timeout')}
    # a timeout is a detected mutant (the tests did not pass), counted apart
    rate = (n['killed'] + n['timeout']) / len(results)
    print(f'killed {n["killed"]}, survived {n["survived"]}, timeouts {n["timeout"]} of '
          f'{len(results)}: kill rate {100 * rate:.0f} %')
    for r in results:
        if r['outcome'] == 'survived':
            print(f'  survived  {r["file"]}:{r["line"]}  {r["mutation"]}')
    if a.json:
        a.json.write_text(json.dumps({'seed': a.seed, 'sample': len(results), **n,
                                      'kill_rate': rate, 'results': results}, indent=1))
    return 0


if __name__ == '__main__':
    sys.exit(main())
