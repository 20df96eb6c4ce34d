"""Benchmarks (not tests): ``make bench`` runs them all in about seven minutes.

Prints one markdown table and writes it to ``bench/RESULTS.md`` with the machine (cores,
CPU, Python, numpy, BLAS, thread environment) and the analysis of the targets, and the
headline figures to ``bench/results.json``. Every figure is measured beside its baseline
in the same run. The parts, each its own module:

* ``machine``: the machine and its floor (vCPU stalls, a bare 1 ms sleep loop);
* ``core_step``: the control tick, 1 and 6 joints, against a per-joint loop and the
  step of before this issue;
* ``ros_loop``: the 1 kHz loop over ROS in real time (latency, late periods, CPU,
  memory) per executor design, lockstep speed, idle CPU;
* ``sim_speed``: offline simulation speed, 6 joints, the batched sec. 4.1 grid, and the
  six-axis robot (coupled plant, gravity feedforward) with the cost of each part;
* ``synthesis``: LMI solves, schedule builds, closed form, lookup;
* ``safety_gap``: the longest torque gap while hostile trajectories, goals and gains arrive
  (issue 11).

``python -m bench.run_all --ros-seconds 10`` shortens the real-time loop runs (60 s each
by default).
"""
from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

from fj_control.progress import progress

from . import (can_loop, core_step, floor, loops, machine, ros_loop, safety_gap, sim_speed,
               startup, synthesis)
from ._table import markdown

# DDS stays on this machine (each ROS child process also gets its own ROS_DOMAIN_ID)
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')

HERE = Path(__file__).resolve().parent
TARGETS = {'core_step_6j_us': 50.0, 'ros_p99_ms': 0.5, 'lockstep_rtf': 3.0, 'offline_rtf': 200.0}


def _med(a) -> float:
    return float(np.median(a))


def _p99(a) -> float:
    return float(np.percentile(a, 99))


def _spread(a, digits: int = 1) -> str:
    return f'min {min(a):.{digits}f}, max {max(a):.{digits}f}'


def _lockstep_medians() -> dict:
    out = {}
    for i, name in enumerate(ros_loop.BENCH_CONFIGS):    # 3 runs of 3 s: the VM is noisy
        runs = [ros_loop.lockstep(name, 3.0, 1.0, domain=180 + i) for _ in range(3)]
        median_run = sorted(runs, key=lambda r: r['realtime_factor'])[1]
        out[name] = dict(median_run, runs=[r['realtime_factor'] for r in runs])
    return out


def measure(ros_seconds: float) -> dict:
    t0 = time.monotonic()
    # the floor in each layout (bare 1 kHz rclpy timer, EventsExecutor, idle neighbours)
    # and the CAN layout as shipped (3 processes), shorter runs: the bench stays ~10 min
    short = min(ros_seconds, 20.0)
    steps = [
        ('machine', machine.describe), ('floor_stalls', lambda: machine.vcpu_stalls(3.0)),
        ('floor_sleep', lambda: machine.sleep_loop(3.0)),
        ('core', lambda: core_step.bench(ticks=10_000)), ('offline', sim_speed.offline),
        ('batched', sim_speed.batched), ('robot', sim_speed.robot_loop),
        ('robot_numpy', lambda: sim_speed.robot_loop(plant_kernel='numpy')),
        ('profile', sim_speed.profile), ('synthesis', synthesis.bench),
        ('startup', lambda: startup.gain_server(domain=168)),
        ('callbacks', lambda: ros_loop.callback_cost(5000)),
        ('idle', lambda: {f'{ex} {spin}': ros_loop.idle_cpu(ex, spin, 4.0, domain=170 + i)
                          for i, (ex, spin) in enumerate(ros_loop.IDLE_CASES)}),
        ('lockstep', _lockstep_medians),
        ('loop', lambda: {name: ros_loop.run(name, ros_seconds, domain=190 + i)
                          for i, name in enumerate(ros_loop.BENCH_CONFIGS)}),
        ('safety_gap', lambda: safety_gap.run(domain=175)),
        # issue 16: the CAN layouts (separate, composed; GC and FIFO option sets) beside
        # their floors (bench.loops)
        ('loops', lambda: loops.measure(short, domain=140)),
        ('floor_1p', lambda: floor.run(1, short, domain=151)),
        ('can_cycle', can_loop.cycle_cost),
    ]
    out = {}
    with progress(total=len(steps), desc='bench', unit='part') as bar:   # on a terminal only
        for key, run in steps:
            bar.set_postfix_str(key)
            out[key] = run()
            bar.update()
    out['floor'] = {'1p': out.pop('floor_1p'), **out['loops']['floor']}
    if '2p_fifo' not in out['floor']:
        out['floor']['2p_fifo'] = floor.run(2, short, domain=154, realtime=50)
    out['can_loop'] = out['loops']['can']['separate']
    out['wall_s'] = time.monotonic() - t0
    return out


# ----------------------------------------------------------------------- table ---

def table(m: dict) -> str:
    rows = [('figure', 'value', 'spread', 'baseline (same run)', 'note')]
    for (n, mode), t in m['core'].items():
        vec, prev, loop = t['vectorised'], t['previous'], t['per_joint']
        rows.append((f'core step, {n} joint{"s" if n > 1 else ""}, {mode} [us]',
                     f'{_med(vec):.1f}', f'p99 {_p99(vec):.1f}',
                     f'per-joint loop {_med(loop):.1f} (p99 {_p99(loop):.1f}); '
                     f'previous step {_med(prev):.1f}',
                     f'{_med(loop) / _med(vec):.2f}x the loop, {_med(prev) / _med(vec):.2f}x '
                     f'the previous'))
    off = m['offline']
    rows.append(('offline sim, 6 joints at 1 kHz, tick by tick [x real time]',
                 f'{_med(off["today"]):.1f}', _spread(off['today']),
                 f'numpy kernels {_med(off["numpy"]):.1f}; previous steps '
                 f'{_med(off["previous"]):.1f}',
                 f'3 runs of 2 s; compiled (numba) kernels, bit-identical to numpy'))
    rows.append(('offline sim, 6 joints at 1 kHz, fused loop [x real time]',
                 f'{_med(off["fused"]):.0f}', _spread(off['fused'], 0),
                 f'numpy kernels {_med(off["numpy"]):.1f} '
                 f'({_med(off["fused"]) / _med(off["numpy"]):.0f}x)',
                 f'run_closed_loop, one compiled call; target {TARGETS["offline_rtf"]:g}'))
    b = m['batched']
    rows.append((f'offline sec. 4.1 grid, batched ({b["cases"]} joints) [joint-s per s]',
                 f'{_med(b["joint_sim_s_per_wall_s"]):.0f}',
                 _spread(b['joint_sim_s_per_wall_s']), '-',
                 f'{b["sim_s"]:.1f} s simulated in {_med(b["wall_s"]):.2f} s wall'))
    rows.append((f'offline sec. 4.1 grid, fused loop ({b["fused_cases"]} joints, no ppi_ff) '
                 f'[joint-s per s]', f'{_med(b["fused_joint_sim_s_per_wall_s"]):.0f}',
                 _spread(b['fused_joint_sim_s_per_wall_s'], 0),
                 f'experiment.simulate {_med(b["joint_sim_s_per_wall_s"]):.0f}',
                 'run_closed_loop, incl. building controller, references and plant'))
    if 'robot' in m:
        r = m['robot']
        rows.append(('offline six-axis robot, coupled plant + gravity feedforward, compiled '
                     'loop [x real time]',
                     f'{r["rtf"]:.1f}', '1 run of 1 s',
                     f'previous path (pinocchio aba, tick by tick) {r["aba_rtf"]:.1f}; '
                     f'decoupled joints {r["decoupled_rtf"]:.1f}; numpy plant step '
                     f'{m["robot_numpy"]["aba_rtf"]:.1f} '
                     f'(plant {_med(m["robot_numpy"]["plant"]):.0f} us)',
                     'previous path per tick: '
                     + ', '.join(f'{k} {_med(r[k]):.1f} us (p99 {_p99(r[k]):.1f})'
                                 for k in ('gravity', 'controller', 'plant'))))
    base = m['lockstep']['single']['realtime_factor']
    for name, r in m['lockstep'].items():
        cpu = ', '.join(f'{k} {v:.0f} %' for k, v in r['cpu_percent'].items())
        rows.append((f'lockstep over ROS, {name} [x real time]', f'{r["realtime_factor"]:.2f}',
                     _spread(r['runs'], 2) + f' (3 runs of 3 s); {r["ticks_per_s"]:.0f} ticks/s',
                     f'single {base:.2f} ({r["realtime_factor"] / base:.1f}x)'
                     if name != 'single' else '-', f'CPU {cpu}; {r["resends"]} resends'))
    for name, r in m['loop'].items():
        lat, t2t = r['latency_ms'], r['tick_to_torque_ms']
        cpu = ', '.join(f'{k} {v:.0f} %' for k, v in r['cpu_percent'].items())
        rss = ', '.join(f'{k} {v:.0f} MB' for k, v in r['peak_rss_mb'].items())
        gcs = sum(sum(g['count']) for g in r['gc'].values())
        single = m['loop']['single']
        rows.append((f'ROS loop 1 kHz, {name}: encoder->torque [ms]', f'p50 {lat["p50"]:.3f}',
                     f'p99 {lat["p99"]:.3f}, p99.9 {lat["p999"]:.2f}, max {lat["max"]:.1f}',
                     f'single: p50 {single["latency_ms"]["p50"]:.3f}, p99 '
                     f'{single["latency_ms"]["p99"]:.3f}, late {single["late"]}'
                     if name != 'single' else '-',
                     f'late {r["late"]} of {r["periods"]} ({r["missing"]} never came); '
                     f'tick->torque p99 {t2t["p99"]:.3f}; CPU {cpu}; peak RSS {rss}; '
                     f'{gcs} GC passes'))
    names = {'controller': 'controller encoder callback', 'plant_tick': 'plant real-time tick',
             'plant_torque': 'plant torque callback'}
    for key, c in m['callbacks'].items():
        rows.append((f'{names[key]}, in process, no DDS wait [us]', f'{c["p50"]:.1f}',
                     f'p99 {c["p99"]:.1f}', '-', 'called directly: conversions, servo or '
                     'plant step, publishes'))
    executors = {'single': 'SingleThreadedExecutor', 'events': 'EventsExecutor'}
    for key, cpu in m['idle'].items():
        executor, spin = key.split()
        how = 'spin_once(timeout) loop, as the nodes\' main' if spin == 'once' \
            else 'blocking executor.spin()'
        rows.append((f'idle controller process, {executors[executor]}, {how} [% of a core]',
                     f'{cpu:.1f}', '-', '-', 'no traffic at all'))
    s = m['synthesis']
    rows += [
        ('LMI solve at fixed gamma (one grid point) [ms]', f'{_med(s["lmi_solve_us"]) / 1e3:.2f}',
         f'p99 {_p99(s["lmi_solve_us"]) / 1e3:.2f}',
         f'closed form {_med(s["closed_form_us"]):.2f} us', 'cvxpy + Clarabel, 4 vertices'),
        ('robust_design (min gamma + gain: 2 solves) [ms]',
         f'{_med(s["robust_design_us"]) / 1e3:.2f}', f'p99 {_p99(s["robust_design_us"]) / 1e3:.2f}',
         '-', 'the exact gain at one pose'),
        (f'schedule build, 6 joints x {s["grid_points"]} points [s]',
         f'{_med(s["schedule_build_6j_s"]):.2f}',
         f'{_spread(s["schedule_build_6j_s"], 2)}; '
         f'first (cold) {s["schedule_build_6j_cold_s"]:.2f}',
         '-', f'with robust_ff\'s (ScheduleSet.build, at start-up) '
         f'{_med(s["schedule_set_build_6j_s"]):.2f} s'),
        ('scheduled-gain lookup, one joint [us]', f'{_med(s["lookup_us"]):.2f}',
         f'p99 {_p99(s["lookup_us"]):.2f}', '-',
         f'gain table of 6 joints {_med(s["table_6j_us"]):.1f} us'),
    ]
    for label, g in m.get('safety_gap', {}).items():
        rows.append((f'torque gap, hostile trajectories, separate processes, {label} '
                     f'[periods]', f'{max(g["20000_names"], g["100000_points"]):.0f}',
                     f'20,000 names {g["20000_names"]:.0f}; 100,000 points '
                     f'{g["100000_points"]:.0f}', f'quiet window {g["quiet"]:.0f}',
                     'longest interval between torque messages; target <= 5 (issue 11); '
                     'not on the trajectory topic: oversized encoders '
                     f'{g.get("encoders_2300000_positions", float("nan")):.0f} / '
                     f'{g.get("encoders_1000000_names", float("nan")):.0f}, a 100,000-point '
                     f'action goal {g.get("action_goal_100000_points", float("nan")):.0f}, '
                     f'oversized gains {g.get("gains_2000000_values", float("nan")):.0f} / '
                     f'{g.get("gains_300000_labels", float("nan")):.0f}'))
    for key, f in m['floor'].items():
        fifo = ', SCHED_FIFO 50 + gc.freeze' if f['realtime'] else ''
        rows.append((f'floor: bare 1 kHz timer, {f["processes"]} process(es){fifo} [ms late]',
                     f'p50 {f["p50_ms"]:.3f}', f'p99 {f["p99_ms"]:.3f}, max {f["max_ms"]:.1f}',
                     '-', f'late (> T/2) {f["late"]} of {f["periods"]}; {f["lost"]} lost'))
    c, fc = m['can_loop'], m['floor']['3p']
    ratio = (f'{c["late"] / fc["late"]:.1f}x' if fc['late'] else 'floor 0')
    rows.append(('CAN loop 1 kHz, 3 processes: encoder->torque at the bridge [ms]',
                 f'p50 {c["latency_ms"]["p50"]:.3f}', f'p99 {c["latency_ms"]["p99"]:.3f}',
                 f'floor (3 processes): p99 {fc["p99_ms"]:.3f}, late {fc["late"]}',
                 f'late {c["late"]} of {c["periods"]} ({ratio} the floor); '
                 f'old torques {c["counters"].get("old_torques", 0)}; bridge cycle '
                 f'{m["can_cycle"]["p50_us"]:.0f} us p50'))
    floors = {'single': '2p', 'events': '2p', 'combined_single': '1p',
              'combined_events': '1p', 'events_fifo': '2p_fifo'}
    for name, key in floors.items():
        if name not in m['loop']:
            continue
        r, fl = m['loop'][name], m['floor'][key]
        rows.append((f'ROS loop {name} / its floor', f'late {r["late"]} / {fl["late"]}',
                     f'p99 {r["latency_ms"]["p99"]:.3f} / {fl["p99_ms"]:.3f} ms', '-',
                     f'late x{r["late"] / max(fl["late"], 1):.1f}; p99 +'
                     f'{r["latency_ms"]["p99"] - fl["p99_ms"]:.2f} ms'))
    g = m['startup']
    rows.append(('gain server start: Popen to first gains, schedule cache warm [s]',
                 f'{g["warm"]["first_gains_s"]:.2f}',
                 f'node log: {g["warm"]["node_reported_s"]:.2f} s from its process start '
                 f'({g["warm"]["source"]})',
                 f'cold (empty cache, synthesis) {g["cold"]["first_gains_s"]:.2f}',
                 f'cache_file {g["cache_file"]["first_gains_s"]:.2f}; target 1 s'))
    st, sl = m['floor_stalls'], m['floor_sleep']
    rows.append(('machine floor: vCPU stalls > 0.5 ms, both CPUs busy [per s]',
                 ', '.join(f'{x["gaps_over_0.5ms_per_s"]:.0f}' for x in st),
                 'longest ' + ', '.join(f'{x["longest_ms"]:.0f} ms' for x in st), '-',
                 'time lost ' + ', '.join(f'{x["lost_percent"]:.1f} %' for x in st)))
    rows.append(('machine floor: 1 ms sleep, wake-up lateness [ms]', f'p50 {sl["p50_ms"]:.3f}',
                 f'p99 {sl["p99_ms"]:.3f}, max {sl["max_ms"]:.1f}', '-',
                 f'{sl["over_0.5ms"]} of {sl["periods"]} wake-ups > 0.5 ms late'))
    return markdown(rows)


# ----------------------------------------------------------------- headline ---

def headline(m: dict) -> dict:
    core6 = m['core'][(6, 'robust')]
    loop = m['loop'][ros_loop.HEADLINE]
    best_lockstep = max(m['lockstep'].values(), key=lambda r: r['realtime_factor'])
    out = {
        'core_step_6j_us_median': _med(core6['vectorised']),
        'core_step_6j_baseline_us_median': _med(core6['per_joint']),
        'ros_loop_latency_p50_ms': loop['latency_ms']['p50'],
        'ros_loop_latency_p99_ms': loop['latency_ms']['p99'],
        'ros_loop_late_periods': loop['late'],
        'ros_loop_periods': loop['periods'],
        'lockstep_ros_realtime_factor': best_lockstep['realtime_factor'],
        'offline_realtime_factor': _med(m['offline']['today']),
        'schedule_build_6j_s': _med(m['synthesis']['schedule_build_6j_s']),
        # more, all numbers
        'core_step_6j_us_p99': _p99(core6['vectorised']),
        'core_step_6j_previous_us_median': _med(core6['previous']),
        'core_step_6j_robust_ff_us_median': _med(m['core'][(6, 'robust_ff')]['vectorised']),
        'core_step_1j_us_median': _med(m['core'][(1, 'robust')]['vectorised']),
        'core_step_1j_baseline_us_median': _med(m['core'][(1, 'robust')]['per_joint']),
        'offline_previous_realtime_factor': _med(m['offline']['previous']),
        'offline_numpy_realtime_factor': _med(m['offline']['numpy']),
        'offline_fused_realtime_factor': _med(m['offline']['fused']),
        'offline_batched_joint_s_per_s': _med(m['batched']['joint_sim_s_per_wall_s']),
        'offline_batched_fused_joint_s_per_s':
            _med(m['batched']['fused_joint_sim_s_per_wall_s']),
        'robot_coupled_realtime_factor': m['robot']['rtf'],
        'robot_coupled_aba_realtime_factor': m['robot']['aba_rtf'],
        'robot_coupled_max_link_difference_rad': m['robot']['max_link_difference_rad'],
        'robot_decoupled_realtime_factor': m['robot']['decoupled_rtf'],
        'robot_gravity_feedforward_us_median': _med(m['robot']['gravity']),
        'robot_coupled_plant_step_us_median': _med(m['robot']['plant']),
        'robot_coupled_numpy_plant_realtime_factor': m['robot_numpy']['aba_rtf'],
        'robot_coupled_numpy_plant_step_us_median': _med(m['robot_numpy']['plant']),
        'robot_controller_step_us_median': _med(m['robot']['controller']),
        'lmi_solve_ms_median': _med(m['synthesis']['lmi_solve_us']) / 1e3,
        'closed_form_gain_us_median': _med(m['synthesis']['closed_form_us']),
        'schedule_set_build_6j_s': _med(m['synthesis']['schedule_set_build_6j_s']),
        'schedule_build_6j_cold_s': m['synthesis']['schedule_build_6j_cold_s'],
        'gain_lookup_us_median': _med(m['synthesis']['lookup_us']),
        'schedule_store_hit_6j_s': m['synthesis']['schedule_store_hit_6j_s'],
        'gain_server_first_gains_cold_s': m['startup']['cold']['first_gains_s'],
        'gain_server_first_gains_warm_s': m['startup']['warm']['first_gains_s'],
        'gain_server_first_gains_warm_node_log_s': m['startup']['warm']['node_reported_s'],
        'gain_server_warm_cache_hit': m['startup']['warm']['cache_hit'],
        'gain_server_first_gains_cache_file_s': m['startup']['cache_file']['first_gains_s'],
        'floor_sleep_wakeups_over_0_5ms': m['floor_sleep']['over_0.5ms'],
        'floor_sleep_wakeups': m['floor_sleep']['periods'],
        'bench_wall_s': m['wall_s'],
        # the floor of the two-process layout (as ros_loop's headline) and the CAN layout
        'floor_late_periods': m['floor']['2p']['late'],
        'floor_p50_ms': m['floor']['2p']['p50_ms'],
        'floor_p99_ms': m['floor']['2p']['p99_ms'],
        'floor_periods': m['floor']['2p']['periods'],
        'floor_can_late_periods': m['floor']['3p']['late'],
        'floor_can_p99_ms': m['floor']['3p']['p99_ms'],
        'floor_can_periods': m['floor']['3p']['periods'],
        'floor_fifo_late_periods': m['floor']['2p_fifo']['late'],
        'floor_fifo_p99_ms': m['floor']['2p_fifo']['p99_ms'],
        'floor_single_late_periods': m['floor']['1p']['late'],
        'floor_single_p99_ms': m['floor']['1p']['p99_ms'],
        'can_loop_late_periods': m['can_loop']['late'],
        'can_loop_p50_ms': m['can_loop']['latency_ms']['p50'],
        'can_loop_p99_ms': m['can_loop']['latency_ms']['p99'],
        'can_loop_periods': m['can_loop']['periods'],
        'can_loop_old_torques': m['can_loop']['counters'].get('old_torques', 0),
        'can_bridge_cycle_us_median': m['can_cycle']['p50_us'],
    }
    for label, g in m.get('safety_gap', {}).items():
        key = label.replace(' intake, limit ', '_').replace(',', '').replace(' ', '_')
        for window, value in g.items():
            if window != 'torques':
                out[f'safety_gap_{key}_{window}_periods'] = value
    for name, r in m['loop'].items():
        out[f'ros_loop_{name}_latency_p50_ms'] = r['latency_ms']['p50']
        out[f'ros_loop_{name}_latency_p99_ms'] = r['latency_ms']['p99']
        out[f'ros_loop_{name}_latency_max_ms'] = r['latency_ms']['max']
        out[f'ros_loop_{name}_late_periods'] = r['late']
        out[f'ros_loop_{name}_periods'] = r['periods']
        for role, cpu in r['cpu_percent'].items():
            out[f'ros_loop_{name}_cpu_{role}_percent'] = cpu
        for role, rss in r['peak_rss_mb'].items():
            out[f'ros_loop_{name}_peak_rss_{role}_mb'] = rss
    for name, r in m['lockstep'].items():
        out[f'lockstep_{name}_realtime_factor'] = r['realtime_factor']
    if 'loops' in m:
        out.update(loops.headline(m['loops']))
    for key, cpu in m['idle'].items():
        out[f'idle_cpu_{key.replace(" ", "_")}_percent'] = cpu
    return out


# ------------------------------------------------------------------ the text ---

def machine_text(m: dict) -> str:
    d = m['machine']
    env = ', '.join(f'{k}={v}' for k, v in d['env'].items())
    return (f'{d["cores"]} cores ({d["cores_usable"]} usable), {d["cpu_model"]}, Linux '
            f'{d["kernel"]}; Python {d["python"]}, numpy {d["numpy"]} ({d["blas"]}), rclpy '
            f'{d["rclpy"]}; environment: {env}')


def analysis(m: dict, h: dict) -> str:
    core = h['core_step_6j_us_median']
    loop = m['loop']
    head = loop[ros_loop.HEADLINE]
    best = min(loop.values(), key=lambda r: r['latency_ms']['p99'])
    sl, stalls, cb = m['floor_sleep'], m['floor_stalls'], m['callbacks']
    off, offp = h['offline_realtime_factor'], h['offline_previous_realtime_factor']
    lock = max(m['lockstep'].items(), key=lambda kv: kv[1]['realtime_factor'])
    gc_passes = sum(sum(g['count']) for r in loop.values() for g in r['gc'].values())
    gc_text = ('No garbage-collector pass ran in any window.' if gc_passes == 0 else
               f'{gc_passes} garbage-collector passes ran in the windows (longest '
               f'{max(max(g["max_ms"]) for r in loop.values() for g in r["gc"].values()):.1f} '
               f'ms).')
    expected = head['duration_s'] * 1000

    def verdict(ok: bool) -> str:
        return 'met' if ok else 'missed'

    def lat(r: dict) -> str:
        return (f'p50 {r["latency_ms"]["p50"]:.3f} ms, p99 {r["latency_ms"]["p99"]:.3f} ms, '
                f'{r["late"]} late of {r["periods"]}, {_cpu(r)}')
    return f'''## Targets

* **Core step, 6 joints <= 50 us median: {verdict(core <= TARGETS["core_step_6j_us"])}.**
  {core:.1f} us (mode robust; robust_ff {h["core_step_6j_robust_ff_us_median"]:.1f} us)
  against {h["core_step_6j_previous_us_median"]:.1f} us for the step of before this issue
  and {h["core_step_6j_baseline_us_median"]:.1f} us for the per-joint loop, same run. What
  is left is about 50 numpy calls per tick at ~0.4 us each: call overhead, not arithmetic.
  Fewer calls means fusing operations, and every fusion changes the rounding: a compiled
  (N, 8, 13) matrix of the linear part, probed from the readable code, took 10.6 us but
  moved 400 cells of the sec. 4.1 table, by up to 13 % (a 1e-16 difference flips a 20-bit
  encoder count now and then, and the residual is a limit cycle of such counts). So
  "results unchanged to 1e-9" means bit-identical, and at that bar this is about the floor
  short of compiled code. For one joint the per-joint loop
  ({h["core_step_1j_baseline_us_median"]:.1f} us)
  beats numpy ({h["core_step_1j_us_median"]:.1f} us): a Python float operation costs
  ~50 ns, a numpy call ~400 ns.
* **ROS loop, p99 <= 0.5 ms: {verdict(head["latency_ms"]["p99"] <= TARGETS["ros_p99_ms"])}
  by {head["latency_ms"]["p99"] - TARGETS["ros_p99_ms"]:.2f} ms as shipped
  ({head["latency_ms"]["p99"] / TARGETS["ros_p99_ms"]:.1f}x), by
  {best["latency_ms"]["p99"] - TARGETS["ros_p99_ms"]:.2f} ms in the best design; no late
  period in {head["duration_s"]:g} s: missed, {100 * head["late"] / head["periods"]:.1f} % of
  periods late as shipped, {100 * best["late"] / best["periods"]:.1f} % at best.** Two
  processes as shipped now
  (EventsExecutor): {lat(head)}; with the SingleThreadedExecutor of before:
  {lat(loop["single"])}. Best design here, {best["config"]}: {lat(best)}. The machine sets
  the floor: a bare Python loop sleeping 1 ms wakes more than 0.5 ms late {sl["over_0.5ms"]}
  times in {sl["periods"]} (p99 {sl["p99_ms"]:.2f} ms, max {sl["max_ms"]:.0f} ms), and a
  busy loop loses its CPU for more than 0.5 ms
  {" and ".join(f'{x["gaps_over_0.5ms_per_s"]:.0f}' for x in stalls)} times a second
  (longest {" and ".join(f'{x["longest_ms"]:.0f}' for x in stalls)} ms; the VM's host,
  invisible as steal time). Even the plant's 1 kHz timer misses ticks
  ({head["periods"]} periods counted of {expected:.0f}). {gc_text} The work per tick is
  small beside that: controller callback p50 {cb["controller"]["p50"]:.0f} us, plant tick
  {cb["plant_tick"]["p50"]:.0f} us, torque callback {cb["plant_torque"]["p50"]:.0f} us
  (called directly); the rest of the {head["latency_ms"]["p50"]:.2f} ms p50 is two DDS hops
  and four thread wake-ups (one process, where Fast DDS delivers in the publishing thread:
  {loop["combined_events"]["latency_ms"]["p50"]:.2f} ms). What would close it: real or
  isolated cores (an RT kernel; not a VM), the controller in the drive's process with the
  EventsExecutor (combined_events), or the 1 kHz path in C++ with Python for trajectories
  and gains.
* **Lockstep over ROS >= 3x real time:
  {verdict(lock[1]["realtime_factor"] >= TARGETS["lockstep_rtf"])}**
  with {lock[0]}: {lock[1]["realtime_factor"]:.2f}x
  ({", ".join(f'{k} {v["realtime_factor"]:.2f}x' for k, v in m["lockstep"].items())}).
  Two processes pay two DDS hops and wake-ups per tick; one process with the
  SingleThreadedExecutor pays a wait-set rebuild per callback. ``fj-sim`` (one process,
  SingleThreadedExecutor; ``bringup/sim.py`` is not a file of this issue) gets the
  combined_events figure by passing ``executor=EventsExecutor(context=...)`` to
  ``spin_until_stopped``.
* **Offline >= 200x real time, 6 joints: missed,
  {TARGETS["offline_rtf"] / off:.0f}x short.**
  {off:.1f}x ({offp:.1f}x before this issue), i.e. ~{1e3 / off:.0f} us per tick for the
  controller and four exact plant substeps. 200x is met only by batching: the sec. 4.1
  grid as one batch runs
  {h["offline_batched_joint_s_per_s"]:.0f} joint-seconds per second. Why: a tick makes
  ~50 numpy calls in the controller and ~35 in the plant (per substep: friction ramp,
  input, ``einsum``), ~0.4 us each whatever the number of joints; 200x leaves 5 us per
  tick. Merging the four substeps into one period matrix (friction per substep only near
  zero speed) is exact in arithmetic but not in rounding, and rounding alone moves the
  results: summing the plant's 4x4 product in another order (nothing else changed) moved
  592 cells of ``joint_step.csv`` by up to 23 % (residual, overshoot: limit cycles of
  encoder counts). What would close it: compiled code for the loop (numba, not a
  dependency here, or a C extension; its bits would need the same check), or batching.
  cProfile of the 6-joint loop, by own time:

```
{m["profile"]}
```
'''


def analysis_floor(m: dict, h: dict) -> str:
    """Issue 16: each loop against the floor of its layout, the fast simulator, start-up."""
    f2, f3, ff = m['floor']['2p'], m['floor']['3p'], m['floor']['2p_fifo']
    c, head = m['can_loop'], m['loop'][ros_loop.HEADLINE]

    def against(late: int, p99: float, f: dict) -> str:
        ok = late <= 1.5 * f['late'] and p99 <= f['p99_ms'] + 0.2
        return (f'{late} late ({late / max(f["late"], 1):.1f}x the floor\'s {f["late"]}), p99 '
                f'{p99:.3f} ms (floor {f["p99_ms"]:.3f} ms): {"met" if ok else "missed"}')
    can = (against(c['late'], c['latency_ms']['p99'], f3) if c['periods'] else
           f'not measurable: the bridge never went operational ({c["counters"]})')
    off = m['offline']
    return f'''## Issue 16: against the floor, the fast simulator, start-up

* **Floor** (bare 1 kHz rclpy timer, EventsExecutor, same process layout; lateness of a
  callback past one period after the previous, late = more than half a period):
  2 processes {f2["late"]} late of {f2["periods"]} (p99 {f2["p99_ms"]:.3f} ms), 3 processes
  {f3["late"]} (p99 {f3["p99_ms"]:.3f} ms), 2 processes at SCHED_FIFO 50 with gc.freeze
  {ff["late"]} (p99 {ff["p99_ms"]:.3f} ms).
* **Two-process loop as shipped** vs its floor: {against(head["late"], head["latency_ms"]["p99"], f2)}.
  With SCHED_FIFO + gc.freeze (events_fifo) vs the FIFO floor:
  {against(m["loop"]["events_fifo"]["late"], m["loop"]["events_fifo"]["latency_ms"]["p99"], ff)
   if "events_fifo" in m["loop"] else "not run"}.
* **CAN layout** (gain server, controller, bridge with simulated drives; 3 processes):
  {can}. The bridge's cycle with the simulated drives costs {m["can_cycle"]["p50_us"]:.0f} us
  (p50, p99 {m["can_cycle"]["p99_us"]:.0f} us), called directly; by own time:

```
{m["can_cycle"]["profile"]}
```
* **Offline, 6 joints**: tick by tick {_med(off["today"]):.1f}x real time with the compiled
  kernels, {_med(off["numpy"]):.1f}x with the numpy ones; the fused compiled loop
  {_med(off["fused"]):.0f}x (target 200x: {"met" if _med(off["fused"]) >= 200 else "missed"}).
  Coupled six-axis robot {h["robot_coupled_realtime_factor"]:.1f}x (target 20x), the whole
  loop compiled (``fj_plant_sim.robot_loop``; link angles within
  {h["robot_coupled_max_link_difference_rad"]:.0e} rad of the previous path). The previous
  path, tick by tick, {h["robot_coupled_aba_realtime_factor"]:.1f}x: per tick the
  coupled plant {h["robot_coupled_plant_step_us_median"]:.0f} us (pinocchio ``aba`` 16 times,
  the RK4 arithmetic compiled; the numpy step
  {h["robot_coupled_numpy_plant_step_us_median"]:.0f} us, whole loop
  {h["robot_coupled_numpy_plant_realtime_factor"]:.1f}x), the controller
  {h["robot_controller_step_us_median"]:.0f} us and the gravity feedforward
  {h["robot_gravity_feedforward_us_median"]:.0f} us (5 gravity evaluations); 20x leaves
  50 us for everything.
* **Gain server start-up** (Popen to first gains): {m["startup"]["warm"]["first_gains_s"]:.2f} s
  with its schedule cache warm (target 1 s:
  {"met" if m["startup"]["warm"]["first_gains_s"] <= 1.0 else "missed"}; the node logs
  {m["startup"]["warm"]["node_reported_s"]:.2f} s from its process start, the rest is
  DDS discovery), {m["startup"]["cache_file"]["first_gains_s"]:.2f} s from ``cache_file``,
  {m["startup"]["cold"]["first_gains_s"]:.2f} s cold (empty cache: every LMI solved).
'''


def _cpu(r: dict) -> str:
    return 'CPU ' + ', '.join(f'{k} {v:.0f} %' for k, v in r['cpu_percent'].items())


CHANGES = '''## What changed for performance (results unchanged, bit for bit)

* ``JointController.step``: the same operations in the same order, minus work that cannot
  change a bit: coefficient products precomputed where the formula evaluates them first
  (``(1 - m) r``, ``J_m r``, ``-limit``, the columns of k); ``np.clip`` replaced by
  ``minimum(maximum())``; the anti-windup and fault branches only when a torque saturates
  or is non-finite; and, when no joint uses robust_ff (``feedforward = 0``), the tracking
  terms that are multiplied by zero left out (guarded: a non-finite reference or estimate
  takes the full path, where ``0 x inf`` faults the joint as before). The derived numbers
  are rebuilt when any design array changes (in place or replaced; one identity check and
  one memcmp per tick).
* ``JointPlant.step``: ``np.clip`` -> ``minimum(maximum())``, ``nan_to_num`` only when a
  torque is not finite.
* ``Servo``: cheaper finiteness checks (a finite sum settles it), ``sanitise_torque`` and
  the state table without ``np.clip``/``column_stack`` overhead.
* Nodes: controller and plant ``main()`` spin the EventsExecutor (via
  ``spin_until_stopped``'s ``spin_once`` loop: idle ~2 % of a core; its blocking
  ``spin()`` takes 100 %, see the idle rows); the plant publishes the encoders before the
  link state; steady time from ``time.monotonic`` (the same CLOCK_MONOTONIC) instead of
  building an rclpy ``Time``.

Proof: every ``make bench`` asserts, before timing, that today's controller step gives the
same bits as the previous one (``bench.reference_step``) over 2,000 closed-loop ticks, 1
and 6 joints, both modes. (The plant's step was checked the same way until its friction
became implicit -- a change of the model, not of speed; "previous" plant timings are the
old smoothed-friction step.) When the changes were made, ``fj-experiment joint-step``
(``joint_step.csv``) and ``fj-sim joint-step`` (``joint_step_ros.csv``) were byte-identical
to runs with the previous files, and the test suite passed;
``test/test_joint_controller_paths.py`` pins that a joint's bits (and faults on non-finite
input) do not depend on which path its batch takes, and that edited design arrays are used.
'''


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__.split('\n')[0], formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog='examples:\n  make bench                                  # the whole bench, ~10 min\n'
               '  .venv/bin/python -m bench.run_all --ros-seconds 20\n\n'
               'exit status: 0 done, 1 a part failed, 2 bad usage')
    parser.add_argument('--ros-seconds', type=float, default=60.0,
                        help='duration of each real-time ROS loop run [s] (default 60)')
    args = parser.parse_args(argv)
    m = measure(args.ros_seconds)
    text = table(m)
    h = headline(m)
    print(text)
    print(f'\n(bench took {m["wall_s"]:.0f} s)')
    (HERE / 'RESULTS.md').write_text(
        f'# Benchmark results\n\nCommand: `make bench` ({args.ros_seconds:g} s per real-time '
        f'ROS loop run; took {m["wall_s"]:.0f} s)\n\nMachine: {machine_text(m)}\n\n{text}\n\n'
        f'{analysis(m, h)}\n{analysis_floor(m, h)}\n## The CAN layouts against their floors '
        f'(bench.loops)\n\n{loops.table(m["loops"])}\n\n{CHANGES}')
    (HERE / 'results.json').write_text(json.dumps(h, indent=2) + '\n')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
