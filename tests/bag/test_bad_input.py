"""Bad bags and bad arguments: one line on stderr, exit status 1, never a traceback."""
from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from facet0_ros.bag.cli import main as bag_main
from facet0_ros.bag.definitions import type_description_hash
from facet0_ros.bag.metadata import TopicInfo
from facet0_ros.bag.writer import BagWriter


def small_bag(path: Path, **custom: str) -> Path:
    with BagWriter(path, custom_data=custom) as writer:
        writer.add_topic(TopicInfo("/task/instruction", "std_msgs/msg/String"))
    return path


def edit_metadata(bag: Path, **changes: object) -> Path:
    raw = yaml.safe_load((bag / "metadata.yaml").read_text())
    raw["rosbag2_bagfile_information"].update(changes)
    (bag / "metadata.yaml").write_text(yaml.safe_dump(raw))
    return bag


def forged_hash(bag: Path) -> Path:
    """The bag as if recorded with another std_msgs/String: its hash differs in metadata.yaml and
    in every channel record of the data file."""
    real = type_description_hash("std_msgs/msg/String").encode()
    fake = b"RIHS01_" + b"0" * 64
    for path in (bag / "metadata.yaml", next(bag.glob("*.mcap"))):
        path.write_bytes(path.read_bytes().replace(real, fake))
    return bag


CASES = {
    "missing bag": (lambda d: ["info", str(d / "nope")], "no such bag"),
    "not mcap": (
        lambda d: ["info", str(_write(d / "x.mcap", b"not an mcap file at all"))],
        "not an MCAP file (bad magic)",
    ),
    "empty dir": (lambda d: ["info", str(_mkdir(d / "empty"))], "no metadata.yaml and 0 .mcap files"),
    "bad yaml": (
        lambda d: ["info", str(_write_yaml(small_bag(d / "b"), "rosbag2_bagfile_information: [unclosed"))],
        "not valid YAML",
    ),
    "future version": (
        lambda d: ["info", str(edit_metadata(small_bag(d / "b"), version=12))],
        "rosbag2 metadata version 12",
    ),
    "sqlite bag": (
        lambda d: ["info", str(edit_metadata(small_bag(d / "b"), storage_identifier="sqlite3"))],
        "only 'mcap' bags",
    ),
    "unknown topic": (lambda d: ["play", str(small_bag(d / "b")), "--topics", "/nope"], "/nope not in bag"),
    "other contract": (
        lambda d: ["play", str(small_bag(d / "b", facet0_contract_version="99"))],
        "contract version 99",
    ),
    "other definitions": (
        lambda d: ["play", str(forged_hash(small_bag(d / "b")))],
        "another definition of std_msgs/msg/String",
    ),
    "bad remap": (lambda d: ["play", str(small_bag(d / "b")), "--remap", "/a=/b"], "not of the form FROM:=TO"),
    "bad rate": (lambda d: ["play", str(small_bag(d / "b")), "--rate", "0"], "rate = 0.0, allowed range"),
    "bad regex": (lambda d: ["record", "-o", str(d / "r"), "-e", "(unclosed"], "is not a valid regular expression"),
    "output exists": (
        lambda d: ["record", "-o", str(small_bag(d / "b")), "/ft/wrench", "--duration", "0.1"],
        "already exists and is not empty",
    ),
    "reindex non-bag": (lambda d: ["reindex", str(d / "nope")], "no such bag"),
}


def _write(path: Path, data: bytes) -> Path:
    path.write_bytes(data)
    return path


def _mkdir(path: Path) -> Path:
    path.mkdir()
    return path


def _write_yaml(bag: Path, text: str) -> Path:
    (bag / "metadata.yaml").write_text(text)
    return bag


@pytest.mark.parametrize("case", sorted(CASES))
def test_bad_input_gives_one_line_and_non_zero_exit(tmp_path: Path, capsys, case: str) -> None:
    argv, expected = CASES[case]
    code = bag_main(argv(tmp_path))
    err = capsys.readouterr().err
    assert code == 1
    assert err.startswith("facet0 bag ") and expected in err, err
    assert err.count("\n") == 1 and "Traceback" not in err
