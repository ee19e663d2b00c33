"""The shared fixtures of conftest.py work over real DDS.

No project executable is needed: ``launch_node`` is exercised with a small
rclpy script written into ``tmp_path``.
"""

from __future__ import annotations

import json
import os
import textwrap
import uuid
from pathlib import Path

import pytest

DISCOVERY_TIMEOUT = 30.0  # s; a bound on waiting, not a speed requirement

TALKER_SCRIPT = textwrap.dedent('''
    """Publish this node's parameters and environment as JSON on `chatter`.

    It stops as the package's nodes do (nodes/runner.py): rclpy's signal handlers are not installed,
    SIGINT and SIGTERM set an event the spin loop checks. With rclpy's handlers, a SIGINT that shuts
    the context down between the loop's check and its wait set ends ``rclpy.spin`` in an RCLError
    ("the given context is not valid"), exit 1: a race of rclpy's, not of the fixture tested here.
    """
    import json
    import os
    import signal
    import threading

    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions
    from std_msgs.msg import String


    def main():
        rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
        stop = threading.Event()
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: stop.set())
        node = rclpy.create_node("fixture_talker_default")
        values = {
            "greeting": node.declare_parameter("greeting", "none").value,
            "count": node.declare_parameter("count", 0).value,
            "enabled": node.declare_parameter("enabled", False).value,
            "gains": list(node.declare_parameter("gains", [0.0]).value),
            "names": list(node.declare_parameter("names", ["x"]).value),
            "from_file": node.declare_parameter("from_file", 0).value,
            "domain": os.environ.get("ROS_DOMAIN_ID"),
            "range": os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE"),
            "node_name": node.get_name(),
        }
        publisher = node.create_publisher(String, "chatter", 10)
        node.create_timer(0.1, lambda: publisher.publish(String(data=json.dumps(values))))
        print("talker ready", flush=True)
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        try:
            while not stop.is_set() and rclpy.ok():
                executor.spin_once(timeout_sec=0.05)
        except ExternalShutdownException:
            pass
        finally:
            executor.shutdown(timeout_sec=1.0)
            node.destroy_node()
            rclpy.try_shutdown()
        print("talker stopped cleanly", flush=True)


    if __name__ == "__main__":
        main()
''')


def _unique_topic(stem: str) -> str:
    return f"{stem}_{uuid.uuid4().hex[:8]}"


@pytest.fixture
def talker_script(tmp_path: Path) -> Path:
    path = tmp_path / "fixture_talker.py"
    path.write_text(TALKER_SCRIPT)
    return path


def test_session_environment_confines_dds():
    assert os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert 1 <= int(os.environ["ROS_DOMAIN_ID"]) <= 101


@pytest.mark.parametrize("value, text", [
    (True, "true"),
    (False, "false"),
    (3, "3"),
    (0.25, "0.25"),
    ("plain_name", "plain_name"),
    ("/tmp/robot.yaml", "/tmp/robot.yaml"),
    ("true", "'true'"),
    ("1e-3", "'1e-3'"),
    ("a: b", "'a: b'"),
    ("", "''"),
    ("it's", "'it''s'"),
    (["seg1_b1", "seg1_b2"], "[seg1_b1, seg1_b2]"),
    ([1, 2.5], "[1.0, 2.5]"),
    ([True, False], "[true, false]"),
    ([1, 2], "[1, 2]"),
])
def test_format_value_matches_ros_syntax(launch_node, value, text):
    assert launch_node.format_value(value) == text


def test_format_value_rejects_dicts(launch_node):
    with pytest.raises(TypeError, match="unsupported ROS parameter"):
        launch_node.format_value({"a": 1})


def test_ros_node_two_nodes_in_one_context_exchange_messages(ros_node):
    from std_msgs.msg import String

    topic = _unique_topic("fixture_loop")
    received = ros_node.collect(topic, String)
    talker = ros_node.create_node("fixture_loop_talker")
    publisher = talker.create_publisher(String, topic, 10)

    assert ros_node.spin_until(lambda: publisher.get_subscription_count() > 0,
                               DISCOVERY_TIMEOUT)
    for i in range(3):
        publisher.publish(String(data=f"hello {i}"))
    assert ros_node.spin_until(lambda: len(received) >= 3, DISCOVERY_TIMEOUT)
    assert [m.data for m in received[:3]] == ["hello 0", "hello 1", "hello 2"]


def test_spin_until_returns_false_on_timeout(ros_node):
    calls = []
    assert ros_node.spin_until(lambda: calls.append(1) and False, timeout=0.2) is False
    assert len(calls) >= 2  # checked before spinning and again at the deadline


def test_launch_node_runs_script_with_parameters_over_dds(
        launch_node, ros_node, talker_script, tmp_path):
    from std_msgs.msg import String

    topic = _unique_topic("fixture_chatter")
    params_file = tmp_path / "talker.yaml"
    params_file.write_text("/**:\n  ros__parameters:\n    from_file: 7\n")
    received = ros_node.collect(topic, String)

    proc = launch_node(
        str(talker_script),
        parameters={"greeting": "true", "count": 3, "enabled": True,
                    "gains": [1, 2.5], "names": ["seg1_b1", "seg1_b2"]},
        params_file=str(params_file),
        ros_args=["-r", f"chatter:={topic}"],
        node_name="fixture_talker",
    )
    assert ros_node.spin_until(lambda: received or proc.poll() is not None,
                               DISCOVERY_TIMEOUT), launch_node.read_log(proc)
    assert received, f"talker exited with {proc.returncode}:\n{launch_node.read_log(proc)}"

    values = json.loads(received[0].data)
    assert values == {
        "greeting": "true", "count": 3, "enabled": True, "gains": [1.0, 2.5],
        "names": ["seg1_b1", "seg1_b2"], "from_file": 7,
        "domain": os.environ["ROS_DOMAIN_ID"], "range": "LOCALHOST",
        "node_name": "fixture_talker",
    }
    # node names travel on their own discovery topic, which may lag the data
    assert ros_node.spin_until(lambda: "fixture_talker" in ros_node.node.get_node_names(),
                               DISCOVERY_TIMEOUT), ros_node.node.get_node_names()


def test_launch_node_stop_interrupts_cleanly_and_keeps_log(launch_node, ros_node, talker_script):
    from std_msgs.msg import String

    topic = _unique_topic("fixture_stop")
    received = ros_node.collect(topic, String)
    proc = launch_node(str(talker_script), ros_args=["-r", f"chatter:={topic}"])
    assert ros_node.spin_until(lambda: received or proc.poll() is not None,
                               DISCOVERY_TIMEOUT), launch_node.read_log(proc)

    assert launch_node.stop(proc) == 0, launch_node.read_log(proc)
    log = launch_node.read_log(proc)
    assert "talker ready" in log and "talker stopped cleanly" in log
    assert Path(proc.log_path).parent.name == "node_logs"


def test_launch_node_passes_extra_environment(launch_node, tmp_path):
    script = tmp_path / "print_env.py"
    script.write_text("import os\nprint('VALUE=' + os.environ['CONTWRENCH_FIXTURE_PROBE'])\n")
    proc = launch_node(str(script), env={"CONTWRENCH_FIXTURE_PROBE": "42"})
    assert proc.wait(timeout=60) == 0
    assert "VALUE=42" in launch_node.read_log(proc)
