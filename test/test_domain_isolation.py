"""The test suite's domain picker skips a ROS domain that another process has nodes in or has claimed."""
from __future__ import annotations

import itertools
import subprocess
import sys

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


def test_picker_skips_a_domain_another_test_run_has_claimed(domain_picker):
    free = next(d for d in range(domain_picker.first, 233) if d not in domain_picker.taken)
    holder = subprocess.Popen([sys.executable, "-c", (
        "import fcntl, sys, time\n"
        f"f = open({str(domain_picker.claim_dir / f'graspseg_ros_domain_{free}.lock')!r}, 'a+')\n"
        "fcntl.flock(f, fcntl.LOCK_EX)\nprint('held', flush=True)\ntime.sleep(60)\n")],
        stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        assert not domain_picker.claim(free)
        picked = domain_picker.next_domain_id(itertools.count(free - domain_picker.first))
        assert picked != free and domain_picker.claim(picked)  # the claim is this process's own now
    finally:
        holder.kill()
        holder.wait()
