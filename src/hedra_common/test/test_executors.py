"""make_executor chooses by argument, then HEDRA_EXECUTOR; spin and run_node end cleanly."""

import signal
import subprocess
import sys
import threading

from hedra_common.executors import executor_kind, make_executor, spin
import pytest
import rclpy


@pytest.fixture
def context():
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    yield ctx
    rclpy.try_shutdown(context=ctx)


def test_kind_from_argument_then_environment(context, monkeypatch):
    monkeypatch.delenv('HEDRA_EXECUTOR', raising=False)
    assert executor_kind(make_executor(context=context)) == 'events', 'the default'
    assert executor_kind(make_executor('single', context=context)) == 'single'
    monkeypatch.setenv('HEDRA_EXECUTOR', 'single')
    assert executor_kind(make_executor(context=context)) == 'single'
    assert executor_kind(make_executor('events', context=context)) == 'events', 'argument wins'
    monkeypatch.setenv('HEDRA_EXECUTOR', 'multi')
    with pytest.raises(ValueError, match="HEDRA_EXECUTOR='multi'"):
        make_executor(context=context)


@pytest.mark.parametrize('kind', ['events', 'single'])
def test_spin_runs_timers_and_ends_on_stop_and_on_shutdown(context, kind):
    node = rclpy.create_node('spin_probe', context=context)
    ticks = threading.Event()
    node.create_timer(0.01, ticks.set)
    executor = make_executor(kind, context=context)
    executor.add_node(node)
    stop = threading.Event()
    thread = threading.Thread(target=spin, args=(executor, context, stop))
    thread.start()
    assert ticks.wait(10.0), 'a timer ran'
    stop.set()
    thread.join(10.0)
    assert not thread.is_alive(), 'stop ended the spin'
    thread = threading.Thread(target=spin, args=(executor, context))
    thread.start()
    rclpy.shutdown(context=context)
    thread.join(10.0)
    assert not thread.is_alive(), 'shutdown ended the spin'
    executor.shutdown()
    node.destroy_node()


def test_spin_raises_a_callback_failure_while_running(context):
    node = rclpy.create_node('spin_fail', context=context)

    def fail():
        raise RuntimeError('boom')
    node.create_timer(0.01, fail)
    executor = make_executor('single', context=context)
    executor.add_node(node)
    with pytest.raises(RuntimeError, match='boom'):
        spin(executor, context)
    executor.shutdown()
    node.destroy_node()


RUN_NODE = '''
import sys, rclpy
from hedra_common.executors import HandOverExecutor, make_executor, run_node
kind = sys.argv[1]
def factory():
    if kind == 'refuse':
        raise ValueError('profile: no such robot')
    node = rclpy.create_node('run_node_probe')
    node.create_timer(0.02, lambda: print('TICK', flush=True))
    return node
executors = {'handover': lambda: HandOverExecutor(num_threads=2)}
run_node('probe_node', factory, executors.get(kind, make_executor))
'''


@pytest.mark.parametrize('kind', ['events', 'handover'])
def test_run_node_spins_until_ctrl_c_and_ends_quietly(kind):
    proc = subprocess.Popen([sys.executable, '-c', RUN_NODE, kind], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == 'TICK', 'its timer runs'
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30.0)
    finally:
        proc.kill()
    assert proc.returncode == 0 and err == '', err


def test_run_node_refuses_in_one_line():
    done = subprocess.run([sys.executable, '-c', RUN_NODE, 'refuse'], capture_output=True,
                          text=True, timeout=60.0)
    assert done.returncode == 1
    assert done.stderr == 'probe_node: refusing to start: profile: no such robot\n'
