"""The test suite's domain picker skips a ROS domain that another process already has nodes in."""
from __future__ import annotations

import itertools

import rclpy


def test_probe_sees_a_node_of_another_participant_and_the_picker_skips_its_domain(domain_picker):
    domain = domain_picker.next_domain_id()
    assert domain_picker.foreign_nodes(domain) == []  # just picked: free
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain)
    squatter = rclpy.create_node("squatter", context=context)
    try:
        assert "squatter" in domain_picker.foreign_nodes(domain, wait_s=5.0)
        domain_picker.taken.discard(domain)  # offer the busy domain to the picker first
        picked = domain_picker.next_domain_id(itertools.count(domain - domain_picker.first))
        assert picked != domain
        assert domain_picker.foreign_nodes(picked) == []
    finally:
        squatter.destroy_node()
        rclpy.try_shutdown(context=context)
