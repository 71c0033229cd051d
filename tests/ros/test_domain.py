"""A cell keeps to its own ROS domain on this host, and a second cell refuses a domain that has one."""
from __future__ import annotations

import os
import subprocess
import sys

import pytest
import rclpy

from facet0_ros.plumbing.domain import DomainBusy, choose_domain


def test_the_users_domain_is_used_and_discovery_stays_on_this_host_unless_they_set_a_range():
    env = {"ROS_DOMAIN_ID": "42"}
    assert choose_domain(env, probe=lambda domain: {"facet0_topic_echo"}) == 42
    assert env == {"ROS_DOMAIN_ID": "42", "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    env = {"ROS_DOMAIN_ID": "42", "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"}
    choose_domain(env, probe=lambda domain: set())
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SUBNET"


def test_a_domain_with_a_cell_on_it_is_refused_naming_it():
    with pytest.raises(DomainBusy, match=r"ROS_DOMAIN_ID=42 already has a cell on it \(nodes \['cell_sim'\]"):
        choose_domain({"ROS_DOMAIN_ID": "42"}, probe=lambda domain: {"cell_sim", "probe"})


def test_with_no_domain_set_the_run_picks_a_free_one_and_says_which():
    busy = {d for d in range(1, 102) if d != 7}
    said: list[str] = []
    env: dict[str, str] = {}
    assert choose_domain(env, probe=lambda d: {"someone"} if d in busy else set(), say=said.append) == 7
    assert env["ROS_DOMAIN_ID"] == "7" and "using ROS_DOMAIN_ID=7 (free" in said[0]


def test_a_second_run_on_the_domain_of_a_running_cell_refuses_to_start(ros, tmp_path):
    ros.add(rclpy.create_node("cell_sim", context=ros.context))
    result = subprocess.run([sys.executable, "-m", "facet0_ros.commands.cli", "run", "--task", "ram", "--mode",
                             "lockstep", "--runs-dir", str(tmp_path)], capture_output=True, text=True, timeout=60,
                            env={**os.environ})
    assert result.returncode == 2
    assert f"ROS_DOMAIN_ID={os.environ['ROS_DOMAIN_ID']} already has a cell on it" in result.stderr
    assert not list(tmp_path.iterdir())
