#!/usr/bin/env python3
"""
Step overshoot at full speed on the three boards: counts past the target and past a limit.

Every case is the first move after ENABLE, at the board's full speed (3000 counts/s, the
prototype's cable speed on the sim board), watched until it has settled:

- ``mock``: the mock board's logic (:class:`hedra_driver.board.BoardLogic` over the DC
  motor plant, 1 kHz, on a simulated clock), gains kp 0.01 / 0.03 × ki 0 / 0.05, a steady
  load of 0, ±0.1 or ±0.2 of stall torque (the mock board's ``load`` command), steps of 40,
  400, 3000 and -3000 counts; and steps to max_pos 2500 / min_pos -1500 with loads of 0 and
  0.15 pulling toward the limit.
- ``sim``: the sim board's logic over the MuJoCo prototype (:class:`hedra_sim.sim_board.
  SimRobot`, 250 Hz as ``hedra-sim-board`` runs), five IK poses in a row from ENABLE, then
  each cable motor to a travel limit 300 counts away (the unwinding ones pulled toward it by
  their tendons); ki 0.05 (paper_sim's bringup gains) and 0 (the prototype's).
- ``firmware``: the simulated-plant firmware in simavr (its runner started through
  :class:`hedra_common.board_process.BoardProcess`, real-time paced, polled over the pty in
  board time), motors to max_pos 2500, 1200, min_pos -1500 and +40, gains (0.01, 0),
  (0.03, 0), (0.01, 0.05), with no load and with a 320 mA load (0.2 of stall) pulling each
  motor along (the runner's ``load`` command).

- ``mock-pty`` and ``sim-pty``: the executables ``hedra-mock-board`` (4 motors, as
  ``firmware``, loads of 0 and 0.2 of stall torque with its ``load`` command) and
  ``hedra-sim-board --profile prototype`` (the IK poses of ``sim`` from ENABLE, ki 0.05 and
  0) in their own processes, started through ``BoardProcess`` and polled over the pty in
  board time (STATUS ``uptime_ms``) as fast as the link answers: what a host sees.

Prints one line per board and case: the largest count past a target (mid-range targets)
and past a travel limit.  To measure other code, put its packages first on PYTHONPATH and
give its firmware with ``--elf``.

Run: ``source scripts/env.sh && flock /tmp/bench.lock python bench/driver_overshoot_bench.py``
"""

import argparse
import datetime
import math
import os
import platform
import subprocess
import sys
import tempfile
import time

from hedra_common.board_process import BoardProcess
from hedra_driver import protocol as p
from hedra_driver.board import BoardLogic
from hedra_driver.plant import DCMotorPlant
import serial

HERE = os.path.dirname(os.path.abspath(__file__))
FIRMWARE = os.path.join(HERE, '..', 'src', 'hedra_driver', 'firmware')
RUNNER = os.path.join(FIRMWARE, 'simrunner', 'hedra_simavr')
SIM_ELF = os.path.join(FIRMWARE, 'build-sim', 'hedra_board.elf')


def _request(board, msg, t):
    frame = p.FrameParser().feed(p.encode(msg, 1))[0]
    return p.decode(p.FrameParser(2048).feed(board.handle(frame, t))[0])


def mock_step(distance, kp, ki, load, limits=(-50000, 50000)):
    """Return the counts the first full-speed move after ENABLE goes past ``distance``."""
    plant = DCMotorPlant()
    plant.external_load = load
    board = BoardLogic([plant], now=0.0)
    _request(board, p.SetGains(p.ALL_MOTORS, kp, ki, 0.0, 1.0), 0.0)
    _request(board, p.SetLimits(0, *limits, 3000, 2000), 0.0)
    _request(board, p.Enable(1), 0.0)
    _request(board, p.SetTargets((distance,)), 0.0)
    way = 1 if distance > 0 else -1
    past, t = -10 ** 9, 0.0
    for tick in range(int((abs(distance) / 3000.0 + 3.0) * 1000)):
        t += 0.001
        board.advance(t)
        if tick % 20 == 0:
            _request(board, p.GetStatus(), t)  # feeds the watchdog
        past = max(past, way * (board.motors[0].position - distance))
    return past


def run_mock():
    """Print the mock board's worst overshoot per gain set and load."""
    rows = []
    for kp in (0.01, 0.03):
        for ki in (0.0, 0.05):
            for load in (0.0, 0.1, -0.1, 0.2, -0.2):
                past = max(mock_step(d, kp, ki, load) for d in (40, 400, 3000, -3000))
                rows.append(past)
                print(f'mock      kp {kp:<4} ki {ki:<4} load {load:+.1f}  '
                      f'past target {past:3d}', flush=True)
    limit = []
    for ki in (0.0, 0.05):
        for load in (0.0, 0.15):
            hi = mock_step(2500, 0.01, ki, -load, (-1500, 2500))
            lo = mock_step(-1500, 0.01, ki, load, (-1500, 2500))
            limit.append(max(hi, lo))
            print(f'mock      kp 0.01 ki {ki:<4} load {load:.2f} toward the limit  '
                  f'past limit {max(hi, lo):3d}', flush=True)
    return max(rows), max(limit)


def run_sim(ki, loop_hz=250):
    """Print the sim board's worst overshoot over five IK poses and a limit step."""
    from hedra_ik.solver import IKSolver
    from hedra_sim.sim_board import SimRobot
    solver = IKSolver('prototype')
    world = SimRobot('prototype')
    logic = BoardLogic(world.plants, loop_hz=loop_hz, tick_hook=world.tick, now=0.0)
    now = [0.0]

    def send(msg):
        return _request(logic, msg, now[0])

    def move(targets):
        start = [m.position for m in logic.motors]
        send(p.SetTargets(tuple(targets)))
        worst = {i: -10 ** 9 for i in motors}
        for step in range(300):
            now[0] += 0.01
            send(p.GetStatus()) if step % 5 == 0 else logic.advance(now[0])
            for i in motors:
                way = 1 if targets[i] >= start[i] else -1
                worst[i] = max(worst[i], way * (logic.motors[i].position - targets[i]))
        return worst

    for _ in range(2):
        now[0] += 0.1
        send(p.GetStatus())
    cal = world.calibration
    motors = [a.motor for a in cal.cable_actuators()]
    speeds = {a.motor: int(a.speed_to_counts(a.max_cable_speed)) for a in cal.cable_actuators()}
    for a in cal.cable_actuators():
        send(p.SetLimits(a.motor, *a.count_limits, speeds[a.motor], 2000))
    send(p.SetGains(p.ALL_MOTORS, 0.01, ki, 0.0, 1.0))
    send(p.Enable(p.mask_of(range(len(world.plants)))))
    by = cal.by_name()
    past = []
    for bend, direction in [(20.0, 30.0), (45.0, 30.0), (30.0, 200.0), (10.0, 100.0),
                            (0.0, 0.0)]:
        goal = solver.solve_shape(math.radians(bend), math.radians(direction), 0.0, 0.0)
        targets = [0] * len(world.plants)
        for name, length in goal.actuator_rest_lengths.items():
            targets[by[name].motor] = by[name].length_to_counts(length)
        past.append(move(targets))
    targets = [m.position for m in logic.motors]
    for a in cal.cable_actuators():
        i = a.motor
        way = 1 if i == 1 else -1  # a1 winds, a0 and a2 unwind (pulled by their tendons)
        targets[i] += way * 300
        lo, hi = a.count_limits
        send(p.SetLimits(i, *((lo, targets[i]) if way > 0 else (targets[i], hi)), speeds[i],
                         2000))
    limit = move(targets)
    first = max(past[0].values())
    later = max(max(w.values()) for w in past[1:])
    print(f'sim       ki {ki:<4} {loop_hz} Hz  first move after ENABLE past target {first:3d}, '
          f'four more {later:3d}, past limit {max(limit.values()):3d}', flush=True)
    return max(first, later), max(limit.values())


class _Link:
    """A host on the runner's pty: numbered requests, replies matched by SEQ."""

    def __init__(self, path):
        self.ser = serial.Serial(path, 115200, timeout=0.01, write_timeout=2.0)
        self.parser = p.FrameParser()
        self.seq = 0

    def request(self, msg, timeout=2.0):
        self.seq = self.seq % 255 + 1
        self.ser.write(p.encode(msg, self.seq))
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for frame in self.parser.feed(self.ser.read(max(1, self.ser.in_waiting))):
                if frame.seq == self.seq and (frame.type != p.HELLO or msg.TYPE == p.HELLO_REQ):
                    return p.decode(frame)
        raise RuntimeError(f'no reply to {type(msg).__name__}')


def _poll(link, targets, seconds):
    """Poll STATUS for ``seconds`` of board time; return the counts past each target."""
    peak = [-10 ** 9] * len(targets)
    st = link.request(p.GetStatus())
    t_end = st.uptime_ms + int(seconds * 1000)
    while st.uptime_ms < t_end:  # board time, polled as fast as the link answers
        st = link.request(p.GetStatus())
        for i, (m, t) in enumerate(zip(st.motors, targets)):
            peak[i] = max(peak[i], (m.position - t) if t >= 0 else (t - m.position))
    return peak, st


def pty_case(cmd, kp, ki, loads, load_line):
    """
    Return (past target, past limit) of the 4-motor case on the board process ``cmd``.

    ``loads`` is the load of a motor pulling it along its move, ``load_line(m, value)`` the
    board's command that sets it (value signed: positive opposes positive motion).
    """
    targets = (2500, 1200, -1500, 40)
    board = BoardProcess(cmd, stderr=subprocess.DEVNULL)
    try:
        link = _Link(board.path)
        link.request(p.HelloReq(), timeout=5.0)
        for m, t in enumerate(targets):  # a load pulling each motor along its move
            if loads and not board.command(load_line(m, -loads if t > 0 else loads)):
                raise RuntimeError(f'{cmd[0]}: no load command (rebuild it: make firmware)')
        link.request(p.SetLimits(p.ALL_MOTORS, -1500, 2500, 3000, 2000))
        link.request(p.SetGains(p.ALL_MOTORS, kp, ki, 0.0, 0.3))
        link.request(p.Enable(0xF))
        link.request(p.SetTargets(targets))
        peak, _ = _poll(link, targets, 3.0)
        link.ser.close()
    finally:
        board.stop()
    return max(peak[1], peak[3]), max(peak[0], peak[2])


def firmware_case(elf, kp, ki, load):
    """Return (past target, past limit) of one firmware run (``load`` in mA)."""
    return pty_case([RUNNER, '--quiet', '--control', '-', elf], kp, ki, load,
                    lambda m, v: f'load {m} {v}')


def run_mock_pty():
    """Print the mock-board executable's worst overshoot per gain set and load."""
    worst = [-10 ** 9, -10 ** 9]
    cmd = [sys.executable, '-m', 'hedra_driver.mock_board']
    for load in (0.0, 0.2):
        for kp, ki in ((0.01, 0.0), (0.03, 0.0), (0.01, 0.05)):
            target, limit = pty_case(cmd, kp, ki, load, lambda m, v: f'load {m} {v}')
            worst = [max(worst[0], target), max(worst[1], limit)]
            print(f'mock-pty  kp {kp:<4} ki {ki:<4} load {load:.1f}     past target '
                  f'{target:3d}, past limit {limit:3d}', flush=True)
    return tuple(worst)


def run_sim_pty(ki, tmp):
    """Print the sim-board executable's worst overshoot over the IK poses from ENABLE."""
    from hedra_driver.mapping import load_calibration
    from hedra_ik.solver import IKSolver
    solver = IKSolver('prototype')
    path = os.path.join(tmp, 'calibration.yaml')
    board = BoardProcess([sys.executable, '-m', 'hedra_sim.sim_board', '--profile', 'prototype',
                          '--write-calibration', path], stderr=subprocess.DEVNULL,
                         start_timeout=120.0)
    try:
        cal = load_calibration(path)
        link = _Link(board.path)
        hello = link.request(p.HelloReq(), timeout=5.0)
        cables = cal.cable_actuators()
        for a in cables:
            link.request(p.SetLimits(a.motor, *a.count_limits,
                                     int(a.speed_to_counts(a.max_cable_speed)), 2000))
        link.request(p.SetGains(p.ALL_MOTORS, 0.01, ki, 0.0, 1.0))
        link.request(p.Enable(p.mask_of(range(hello.motor_count))))
        past = []
        for bend, direction in [(20.0, 30.0), (45.0, 30.0), (30.0, 200.0), (10.0, 100.0),
                                (0.0, 0.0)]:
            goal = solver.solve_shape(math.radians(bend), math.radians(direction), 0.0, 0.0)
            st = link.request(p.GetStatus())
            start = [m.position for m in st.motors]
            targets = list(start)
            for a in cables:
                targets[a.motor] = a.length_to_counts(goal.actuator_rest_lengths[a.name])
            link.request(p.SetTargets(tuple(targets)))
            way = [1 if t >= s0 else -1 for t, s0 in zip(targets, start)]
            worst = -10 ** 9
            st = link.request(p.GetStatus())
            t_end = st.uptime_ms + 3000
            while st.uptime_ms < t_end:
                st = link.request(p.GetStatus())
                for a in cables:
                    i = a.motor
                    worst = max(worst, way[i] * (st.motors[i].position - targets[i]))
            past.append(worst)
        link.ser.close()
    finally:
        board.stop()
    print(f'sim-pty   ki {ki:<4} 250 Hz  first move after ENABLE past target {past[0]:3d}, '
          f'four more {max(past[1:]):3d}', flush=True)
    return max(past), None


def run_firmware(elf):
    """Print the firmware's worst overshoot per gain set and load."""
    worst = [-10 ** 9, -10 ** 9]
    for load in (0, 320):
        for kp, ki in ((0.01, 0.0), (0.03, 0.0), (0.01, 0.05)):
            target, limit = firmware_case(elf, kp, ki, load)
            worst = [max(worst[0], target), max(worst[1], limit)]
            print(f'firmware  kp {kp:<4} ki {ki:<4} load {load:3d} mA  past target '
                  f'{target:3d}, past limit {limit:3d}', flush=True)
    return tuple(worst)


def main():
    """Measure the boards named by ``--boards`` and print the summary."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--boards', default='mock,sim,firmware,mock-pty,sim-pty',
                    help='comma-separated: mock, sim, firmware, mock-pty, sim-pty')
    ap.add_argument('--elf', default=SIM_ELF, help='simulated-plant firmware to run')
    args = ap.parse_args()
    print(f'# {datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC, '
          f'{platform.node()}, {os.cpu_count()} CPUs, load {os.getloadavg()[0]:.2f}',
          flush=True)
    summary = {}
    boards = args.boards.split(',')
    if 'mock' in boards:
        summary['mock'] = run_mock()
    if 'sim' in boards:
        sims = [run_sim(0.05), run_sim(0.0)]
        summary['sim'] = (max(s[0] for s in sims), max(s[1] for s in sims))
    if 'firmware' in boards:
        summary['firmware'] = run_firmware(args.elf)
    if 'mock-pty' in boards:
        summary['mock-pty'] = run_mock_pty()
    if 'sim-pty' in boards:
        with tempfile.TemporaryDirectory() as tmp:
            sims = [run_sim_pty(0.05, tmp), run_sim_pty(0.0, tmp)]
        summary['sim-pty'] = (max(s[0] for s in sims), None)
    for name, (target, limit) in summary.items():
        print(f'{name:9s} worst: {target} counts past a target' +
              (f', {limit} past a travel limit' if limit is not None else ''))
    print(f'# load at the end {os.getloadavg()[0]:.2f}')


if __name__ == '__main__':
    main()
