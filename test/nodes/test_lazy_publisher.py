"""PublishWhenSubscribed: nothing serialized while nobody subscribes, messages once somebody does (real DDS)."""
from __future__ import annotations

from contwrench_ros.nodes.lazy_publisher import PublishWhenSubscribed


def test_a_secondary_topic_is_published_only_while_it_has_a_subscriber_read_every_refresh(ros_node):
    from std_msgs.msg import Float64

    node = ros_node.node
    now = [0.0]
    inner = node.create_publisher(Float64, "lazy_probe", 10)
    pub = PublishWhenSubscribed(inner, refresh_s=0.1, clock=lambda: now[0])
    msg = Float64(data=1.5)
    assert pub.publish(msg) is False and pub.skipped == 1  # nobody listens: not published
    received = ros_node.collect("lazy_probe", Float64)
    assert ros_node.spin_until(lambda: inner.get_subscription_count() > 0, timeout=60.0)
    now[0] = 0.05  # the count is not read again before refresh_s has passed
    assert pub.publish(msg) is False and pub.skipped == 2
    now[0] = 0.1
    assert pub.publish(msg) is True
    assert ros_node.spin_until(lambda: len(received) > 0, timeout=60.0)
    assert received[-1].data == 1.5 and pub.topic_name.endswith("lazy_probe")
