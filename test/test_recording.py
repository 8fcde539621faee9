"""``hedra-bringup --record FILE``: the graph's own run written as rosbag2-compatible MCAP."""

import os
import signal
import time

import pytest

pytest.importorskip('rclpy')
import hedra_bringup.graph  # noqa: E402,F401  (fails loudly when not built)
from graph_support import read_until, run_mock_bringup  # noqa: E402


def test_bringup_record_writes_every_hedra_topic_until_stopped(tmp_path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    path = tmp_path / 'bringup.mcap'
    proc = run_mock_bringup(tmp_path, '--record', str(path))
    try:
        read_until(proc, 'hedra-bringup: running', 90.0)
        time.sleep(4.0)
        os.killpg(proc.pid, signal.SIGINT)
        out = read_until(proc, 'hedra-bringup: stopped', 30.0)
        assert proc.wait(timeout=15.0) == 0, out
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert 'hedra-bringup: recorded ' in out and str(path) in out
    with open(path, 'rb') as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        last = {}
        for _, channel, _, msg in reader.iter_decoded_messages():
            last[channel.topic] = msg
    types = {ch.topic: summary.schemas[ch.schema_id].name for ch in summary.channels.values()}
    assert types['/hedra/board_status'] == 'hedra_msgs/msg/BoardStatus'
    assert types['/hedra/joint_states'] == 'sensor_msgs/msg/JointState'
    assert types['/diagnostics'] == 'diagnostic_msgs/msg/DiagnosticArray'
    assert last['/hedra/board_status'].driver_state == 'IDLE'
    assert list(last['/hedra/board_status'].motor_names)[:3] == ['a0', 'a1', 'a2']
