"""Bags: the recorder, writer, reader, reindexer, player, info and trial plot (rosbag2 MCAP layout)."""
from facet0_ros.bag.errors import BagError
from facet0_ros.bag.metadata import BagMetadata, FileInfo, TopicInfo
from facet0_ros.bag.player import PlaybackResult, Player, PlayerConfig
from facet0_ros.bag.reader import BagMessage, BagReader
from facet0_ros.bag.recorder import (
    Recorder,
    RecorderConfig,
    RecordingCore,
    TopicSelection,
    TopicStats,
)
from facet0_ros.bag.reindex import reindex
from facet0_ros.bag.writer import BagWriter, WriterConfig

__all__ = [
    "BagError", "BagMessage", "BagMetadata", "BagReader", "BagWriter", "FileInfo", "PlaybackResult", "Player",
    "PlayerConfig", "Recorder", "RecorderConfig", "RecordingCore", "TopicInfo", "TopicSelection", "TopicStats",
    "WriterConfig", "reindex",
]
