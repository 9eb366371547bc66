"""The bench's printed report and its JSON summary file."""
from __future__ import annotations

import json
from pathlib import Path

__all__ = ['format_summary', 'write_json']


def format_summary(s: dict) -> str:
    """A readable table of a :func:`run_bench` summary."""
    place = s.get('placement') or {}
    where = (f', chain on CPU {",".join(map(str, place["chain_cpus"]))}'
             if place.get('chain_cpus') else '')
    where += (f', SCHED_FIFO {place["rt_priority"]} requested' if place.get('rt_priority')
              else ', normal scheduling')
    if s.get('competing_load'):
        where += f', beside {s["competing_load"]} CPU-bound process(es)'
    where += ', no hand-off' if place.get('handoff') is False else ''
    if place.get('cpu_wakeup_latency_us') is not None:
        where += f', CPU wake-up latency ≤ {place["cpu_wakeup_latency_us"]} µs'
    lines = [f'lct_ff simulated bench — {s.get("mode")} ({s.get("executor")} executor{where}), '
             f'{s["duration_s"]:g} s',
             '',
             f'{"topic":<18} {"nominal Hz":>10} {"rate Hz":>9} {"count":>7} {"lost":>5} '
             f'{"dup":>4} {"age p50/p99 ms":>16}',
             '-' * 75]
    for topic, e in s['topics'].items():
        nominal = f'{e["nominal_hz"]:g}' if e.get('nominal_hz') else '-'
        lat = e.get('latency_ms') or {}
        age = f'{lat["median"]:.2f}/{lat["p99"]:.2f}' if lat else '-'
        lines.append(f'{topic:<18} {nominal:>10} {e["rate_hz"]:>9.2f} {e["count"]:>7} '
                     f'{e.get("lost", "-")!s:>5} {e["duplicates"]:>4} {age:>16}')
    for topic, who in (s.get('foreign_publishers') or {}).items():
        lines.append(f'WARNING: {topic} also published by {", ".join(who)} (not this graph): '
                     f'its figures mix two graphs')
    lines += ['', 'lost between nodes: ' + ', '.join(
        f'{k}: {v}' for k, v in s['chain_lost'].items())]
    rmse = s.get('rmse_alpha_deg')
    off = s.get('rmse_alpha_offline_deg')
    lines.append('pointing error RMSE α (/lct/attitude vs /truth/attitude): '
                 + (f'{rmse:.6f} deg' if rmse is not None else 'n/a')
                 + f' over {s.get("rmse_alpha_samples")} samples'
                 + (f'; offline simulation of the same scenario/seed: {off:.6f} deg'
                    if off is not None else ''))
    match = s.get('offline_match') or {}
    if match.get('samples'):
        lines.append(f'per-sample agreement with the offline estimate: '
                     f'{100 * match["fraction_equal_1e-9_rad"]:.2f} % of {match["samples"]} '
                     f'samples within 1e-9 rad, largest difference '
                     f'{match["max_difference_deg"]:.2e} deg')
        if 'published_before_update' in match:
            lines.append(f'  of which published before their ADCS update reached the '
                         f'propagator (on the previous arc, as the offline twin of that arc): '
                         f'{match["published_before_update"]} in {match["late_arcs"]} arcs '
                         f'(up to {match["longest_late_run_s"]:.3f} s after the update); '
                         f'other differences: {match["other_differences"]}')
    lines.append(f'FSM commands (whole run, by the commander): {s.get("fsm_commands")}, '
                 f'saturated (a limit shaped the command): {s.get("fsm_saturated")}, '
                 f'withheld as stale (older than max_command_age_s, never sent): '
                 f'{s.get("stale_commands_withheld")}')
    lat = s.get('latency_ms') or {}
    if lat:
        lines.append(f'latency gyro stamp -> FSM command sent (in fsm_commander): median '
                     f'{lat["median"]:.2f} ms, p99 {lat["p99"]:.2f} ms, max {lat["max"]:.2f} ms'
                     f' over {int(lat.get("n") or 0)} commands')
    cpu = s.get('cpu_percent_of_one_core') or {}
    if cpu:
        lines.append('CPU (% of one core): ' + ', '.join(f'{k} {v:.1f}' for k, v in cpu.items())
                     + f'; total {s.get("cpu_percent_total", 0):.1f}')
    rt = {n: d.get('values', {}).get('realtime') for n, d in sorted(s.get('nodes', {}).items())
          if d.get('values', {}).get('realtime')}
    if rt:
        lines.append('real time (as granted): ' + '; '.join(f'{n} {v}' for n, v in rt.items()))
    if s.get('loadavg'):
        lines.append(f'load average at the end of the run (1 5 15 min): {s["loadavg"]}')
    lines.append('node health: ' + ', '.join(
        f'{n} {d["level"]} ({d["message"]})' for n, d in sorted(s.get('nodes', {}).items())))
    return '\n'.join(lines)


def write_json(summary: dict, path: Path) -> None:
    """The summary as indented JSON (values JSON cannot hold as their ``str``)."""
    Path(path).write_text(json.dumps(summary, indent=2, sort_keys=False, default=str) + '\n')
