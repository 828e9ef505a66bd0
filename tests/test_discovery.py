"""The doctor's rules on hand-made discovery graphs (the live cases against a stock rclpy node are in
test_ros2_interop.py): each fault it claims to flag, and silence where nothing is wrong."""

from __future__ import annotations

from real.discovery import (
    DomainGraph,
    Endpoint,
    Participant,
    diagnose,
    receive_buffer_findings,
    ros_topic_name,
    ros_type_name,
)

IMAGE = "sensor_msgs::msg::dds_::Image_"


def endpoint(kind: str, topic: str, type_name: str = IMAGE, reliability: str = "best_effort",
             durability: str = "volatile", owner: str = "a") -> Endpoint:
    return Endpoint(kind, "rt" + topic, type_name, reliability, durability, 5, f"{owner}-{kind}-{topic}", owner)


def graph(*endpoints: Endpoint, domain_id: int = 0) -> DomainGraph:
    owners = {e.participant for e in endpoints} or {"a"}
    return DomainGraph(domain_id, {o: Participant(o, f"proc {o}") for o in owners}, list(endpoints))


def codes(findings) -> set[tuple[str, str]]:
    return {(f.code, f.topic) for f in findings}


def test_ros_names_on_the_wire_map_back_to_ros_names():
    assert ros_topic_name("rt/camera/depth") == "/camera/depth" and ros_topic_name("rq/x/getRequest") is None
    assert ros_type_name(IMAGE) == "sensor_msgs/msg/Image" and ros_type_name("sensor_msgs_msg_ImageRaw") is None


def test_a_matching_publisher_and_subscriber_give_no_finding():
    g = graph(endpoint("publisher", "/d", owner="a"), endpoint("subscriber", "/d", owner="b"))
    assert diagnose(g, ["/d"], check_buffers=False) == []


def test_each_qos_and_type_fault_is_named_with_its_topic():
    g = graph(endpoint("publisher", "/d", owner="a"),
              endpoint("subscriber", "/d", reliability="reliable", owner="b"),
              endpoint("publisher", "/t", durability="volatile", owner="a"),
              endpoint("subscriber", "/t", durability="transient_local", owner="b"),
              endpoint("publisher", "/x", "sensor_msgs_msg_ImageRaw", owner="a"),
              endpoint("subscriber", "/x", owner="b"),
              endpoint("subscriber", "/lonely", owner="b"))
    found = codes(diagnose(g, check_buffers=False))
    assert found == {("reliability", "/d"), ("durability", "/t"), ("type_mismatch", "/x"), ("not_ros_type", "/x"),
                     ("no_publisher", "/lonely")}


def test_the_wanted_topics_on_another_domain_are_an_error_that_names_the_domain():
    here = graph(domain_id=0)
    here.participants = {}
    there = graph(endpoint("publisher", "/camera/depth/image_rect_raw", owner="robot"), domain_id=7)
    findings = diagnose(here, ["/camera/depth/image_rect_raw"], {0: here, 7: there}, check_buffers=False)
    wrong = [f for f in findings if f.code == "wrong_domain"]
    assert len(wrong) == 1 and wrong[0].level == "error" and "--domain-id 7" in wrong[0].text


def test_small_udp_receive_buffers_are_flagged_and_large_ones_are_not(tmp_path):
    (tmp_path / "rmem_default").write_text("212992\n")
    (tmp_path / "rmem_max").write_text("212992\n")
    small = receive_buffer_findings(tmp_path)
    assert len(small) == 1 and "208 KiB" in small[0].text and "sysctl" in small[0].text
    (tmp_path / "rmem_default").write_text(str(16 * 1024 * 1024))
    assert receive_buffer_findings(tmp_path) == []
