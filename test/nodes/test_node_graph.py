"""The three nodes in the ROS graph as launch_ros starts them and users remap them.

Each installed executable is started with ``-r __node:=NAME -r __ns:=/NS
--params-file FILE`` (as ``launch_ros`` passes a ``Node(name=, namespace=,
parameters=[file])``), with an edited copy of its shipped parameter file, or
with node-specific remaps (``<node>:from:=to``). A probe node in this process
checks through the rclpy graph API and the node's parameter services that the
process shows exactly one node with the asked name, that each topic and
service moved where it was asked, and that the file's values were applied.
"""

from __future__ import annotations

import re
import time

import pytest
import yaml
from rcl_interfaces.srv import GetParameters
from rclpy.parameter import parameter_value_to_python

START_TIMEOUT = 30.0


def shipped_parameters(install_prefix, executable: str) -> dict:
    path = install_prefix / "share" / "contwrench_ros" / "config" / f"{executable}.yaml"
    document = yaml.safe_load(path.read_text())
    assert list(document) == ["/**"], f"{path}: keys {list(document)}"
    return document["/**"]["ros__parameters"]


def edited_file(tmp_path, install_prefix, executable: str, changes: dict):
    """A copy of the shipped file of ``executable`` with ``changes``, still under ``/**``."""
    parameters = shipped_parameters(install_prefix, executable)
    parameters.update(changes)
    path = tmp_path / f"{executable}.yaml"
    path.write_text(yaml.safe_dump({"/**": {"ros__parameters": parameters}}))
    return path


def get_parameters(ros_node, node_path: str, names: list[str]) -> dict:
    """Values of ``names`` from the ``get_parameters`` service of ``node_path``."""
    client = ros_node.node.create_client(GetParameters, f"{node_path}/get_parameters")
    try:
        assert ros_node.spin_until(client.service_is_ready, timeout=START_TIMEOUT), \
            f"no {node_path}/get_parameters service"
        future = client.call_async(GetParameters.Request(names=names))
        assert ros_node.spin_until(future.done, timeout=10.0), f"{node_path}: no answer"
        return {name: parameter_value_to_python(value)
                for name, value in zip(names, future.result().values)}
    finally:
        ros_node.node.destroy_client(client)


def nodes_in(ros_node, namespace: str) -> list[str]:
    return sorted(name for name, ns in ros_node.node.get_node_names_and_namespaces()
                  if ns == namespace)


def services(ros_node) -> set[str]:
    return {name for name, _ in ros_node.node.get_service_names_and_types()}


# executable -> (non-default file values, topics it subscribes, topics it publishes, its services)
GRAPH = {
    "wrench_estimator": (
        {"frame_id": "arm_base", "max_wrench_force": 12.5, "filter_cutoff": 7.0},
        ["joint_forces", "configuration"],
        ["wrench", "wrench_filtered", "performance_index", "diagnostics", "~/tare_offset"],
        ["~/tare", "~/clear_tare"]),
    "haptic_bridge": (
        {"max_force": 1.0, "frame_id": "mtm", "start_enabled": True},
        ["wrench", "performance_index"],
        ["haptic/feedback", "diagnostics"],
        ["~/enable"]),
    "load_cell_sim": (
        {"scenario": "sweep", "rate": 500.0, "tick_rate": 500.0},
        [],
        ["joint_forces", "configuration", "wrench_truth", "diagnostics"],
        []),
}


def resolve(name: str, namespace: str, node: str) -> str:
    if name.startswith("~/"):
        return f"{namespace}/{node}/{name[2:]}"
    return name if name.startswith("/") else f"{namespace}/{name}"


@pytest.mark.parametrize("executable", sorted(GRAPH))
def test_started_as_launch_ros_starts_it(executable, launch_node, ros_node, tmp_path,
                                         install_prefix):
    changes, subscribed, published, own_services = GRAPH[executable]
    namespace, name = "/arm1/left", f"my_{executable}"
    params = edited_file(tmp_path, install_prefix, executable, changes)
    proc = launch_node(executable, node_name=name, params_file=params,
                       ros_args=["-r", f"__ns:={namespace}"])
    node = ros_node.node
    first = resolve(published[0], namespace, name)
    assert ros_node.spin_until(lambda: node.count_publishers(first) > 0,
                               timeout=START_TIMEOUT), launch_node.read_log(proc)
    ros_node.spin_for(1.0)  # let discovery settle: a second node would show up by now
    assert nodes_in(ros_node, namespace) == [name], node.get_node_names_and_namespaces()
    others = [n for n, _ in node.get_node_names_and_namespaces()
              if n == executable or n.endswith("_input")]
    assert not others, node.get_node_names_and_namespaces()
    for topic in subscribed:
        assert node.count_subscribers(resolve(topic, namespace, name)) == 1, topic
        assert node.count_subscribers(topic if topic.startswith("/") else "/" + topic) == 0
    for topic in published:
        assert node.count_publishers(resolve(topic, namespace, name)) == 1, topic
    assert {resolve(s, namespace, name) for s in own_services} <= services(ros_node)
    values = get_parameters(ros_node, f"{namespace}/{name}", list(changes))
    assert values == changes
    assert launch_node.stop(proc) == 0


# executable -> node-specific remaps from:=to and the topics that must then exist
REMAPS = {
    "wrench_estimator": {"joint_forces": "/actuation/loads", "configuration": "/actuation/psi",
                         "wrench": "/tip/wrench", "~/tare": "/tip/tare"},
    "haptic_bridge": {"wrench": "/tip/wrench", "performance_index": "/tip/chi",
                      "haptic/feedback": "/mtm/force"},
    "load_cell_sim": {"joint_forces": "/actuation/loads", "configuration": "/actuation/psi",
                      "wrench_truth": "/truth"},
}


@pytest.mark.parametrize("executable", sorted(REMAPS))
def test_node_specific_remaps_reach_every_topic(executable, launch_node, ros_node):
    _, subscribed, published, own_services = GRAPH[executable]
    remaps = REMAPS[executable]
    ros_args = []
    for source, target in remaps.items():
        ros_args += ["-r", f"{executable}:{source}:={target}"]
    # a rule for another node must not apply
    ros_args += ["-r", "someone_else:diagnostics:=/wrong"]
    proc = launch_node(executable, ros_args=ros_args)
    node = ros_node.node
    assert ros_node.spin_until(lambda: node.count_publishers("/diagnostics") > 0,
                               timeout=START_TIMEOUT), launch_node.read_log(proc)
    ros_node.spin_for(1.0)
    assert nodes_in(ros_node, "/").count(executable) == 1
    for topic in subscribed:
        target = remaps.get(topic)
        if target is not None:
            assert node.count_subscribers(target) == 1, (topic, target)
            assert node.count_subscribers("/" + topic) == 0, topic
        else:
            assert node.count_subscribers("/" + topic) == 1, topic
    for topic in published:
        target = remaps.get(topic, resolve(topic, "", executable))
        assert node.count_publishers(target) == 1, (topic, target)
    for service in own_services:
        assert remaps.get(service, resolve(service, "", executable)) in services(ros_node)
    assert node.count_publishers("/wrong") == 0
    assert launch_node.stop(proc) == 0


def test_global_remap_and_node_rename_move_the_polled_inputs(launch_node, ros_node):
    proc = launch_node("wrench_estimator", node_name="est",
                       ros_args=["-r", "joint_forces:=/loads", "-r", "est:configuration:=/psi"])
    node = ros_node.node
    assert ros_node.spin_until(lambda: node.count_subscribers("/loads") == 1
                               and node.count_subscribers("/psi") == 1,
                               timeout=START_TIMEOUT), launch_node.read_log(proc)
    assert node.count_subscribers("/joint_forces") == 0
    assert node.count_subscribers("/configuration") == 0
    assert ros_node.spin_until(lambda: "est" in nodes_in(ros_node, "/"), timeout=10.0)
    assert "wrench_estimator" not in nodes_in(ros_node, "/")
    assert launch_node.stop(proc) == 0


@pytest.mark.parametrize("preset", ["xu_simaan_2010", "one_segment"])
def test_shipped_estimator_file_works_with_every_preset(preset, launch_node, ros_node,
                                                        install_prefix):
    config = install_prefix / "share" / "contwrench_ros" / "config"
    # the shipped file first, then the user's robot (a later -p overrides the file)
    proc = launch_node("wrench_estimator", ros_args=[
        "--params-file", str(config / "wrench_estimator.yaml"),
        "-p", f"robot_file:={config / f'{preset}.yaml'}", "-r", "__ns:=/robot"])
    node = ros_node.node
    assert ros_node.spin_until(lambda: node.count_subscribers("/robot/joint_forces") > 0,
                               timeout=START_TIMEOUT), launch_node.read_log(proc)
    # the start-up line comes after the subscriptions
    assert ros_node.spin_until(
        lambda: f"estimating the wrench of '{preset}'" in launch_node.read_log(proc),
        timeout=10.0), launch_node.read_log(proc)
    assert proc.poll() is None
    # [] in the file: the parameters hold the robot's own names
    from contwrench_ros.core.robot import load_robot
    robot = load_robot(config / f"{preset}.yaml")
    names = get_parameters(ros_node, "/robot/wrench_estimator",
                           ["joint_names", "configuration_names"])
    assert names == {"joint_names": list(robot.joint_names),
                     "configuration_names": list(robot.configuration_names)}
    assert launch_node.stop(proc) == 0


@pytest.mark.parametrize("executable, changes, words", [
    ("wrench_estimator", {"max_wrench_forse": 10.0}, "max_wrench_forse"),
    ("wrench_estimator", {"max_wrench_force": "ten"}, "max_wrench_force"),
    ("haptic_bridge", {"max_forces": 1.0}, "max_forces"),
    ("haptic_bridge", {"max_force": 1}, "max_force"),
    ("load_cell_sim", {"scenarios": "table3"}, "scenarios"),
    ("load_cell_sim", {"rate": "fast"}, "rate"),
])
def test_bad_parameter_file_stops_the_node(executable, changes, words, launch_node, tmp_path,
                                           install_prefix):
    params = edited_file(tmp_path, install_prefix, executable, changes)
    proc = launch_node(executable, params_file=params, node_name="renamed",
                       ros_args=["-r", "__ns:=/ns"])
    assert proc.wait(timeout=START_TIMEOUT) == 2
    log = launch_node.read_log(proc)
    assert "invalid configuration" in log and words in log, log
    assert "Traceback" not in log, log


ERROR_LINE = re.compile(r"\[ERROR\]|Traceback|Failed to publish|Exception")


def _stop_with(proc, sig) -> int:
    import os
    os.killpg(proc.pid, sig)
    try:
        return proc.wait(timeout=5.0)
    except Exception:
        os.killpg(proc.pid, 9)
        return proc.wait()


@pytest.mark.parametrize("signame", ["SIGINT", "SIGTERM"])
def test_every_node_stops_cleanly_while_busy(signame, launch_node, ros_node):
    """Stopped at 1 kHz traffic, each node exits 0 within 5 s without an ERROR line."""
    import signal
    from geometry_msgs.msg import WrenchStamped
    from rclpy.qos import qos_profile_sensor_data

    sig = getattr(signal, signame)
    sim = launch_node("load_cell_sim", parameters={"scenario": "table3"})
    estimator = launch_node("wrench_estimator")
    bridge = launch_node("haptic_bridge", parameters={"start_enabled": True})
    feedback = ros_node.collect("haptic/feedback", WrenchStamped, 10)
    wrenches = ros_node.collect("wrench", WrenchStamped, qos_profile_sensor_data)
    assert ros_node.spin_until(lambda: len(wrenches) > 500 and len(feedback) > 500,
                               timeout=60.0), (len(wrenches), len(feedback))
    codes = {}
    for proc in (estimator, bridge, sim):  # inputs still flowing when each stops
        started = time.monotonic()
        codes[proc.label] = (_stop_with(proc, sig), time.monotonic() - started)
    for proc in (estimator, bridge, sim):
        code, seconds = codes[proc.label]
        log = launch_node.read_log(proc)
        assert code == 0 and seconds < 5.0, (proc.label, code, seconds, log)
        bad = [line for line in log.splitlines() if ERROR_LINE.search(line)]
        assert not bad, (proc.label, bad)
