"""Repair a bag whose recorder died: rewrite its MCAP file with a summary and index built from the
readable chunks, and regenerate metadata.yaml from what the file holds."""
from __future__ import annotations

import os
import shutil
from dataclasses import replace
from pathlib import Path

from facet0_ros.bag.metadata import BagMetadata, write_metadata
from facet0_ros.bag.reader import BagReader
from facet0_ros.bag.writer import BagWriter, WriterConfig

_SCRATCH = ".reindex"


def reindex(bag: Path, config: WriterConfig = WriterConfig()) -> BagMetadata:
    """Rewrite ``bag`` (a directory or .mcap file) in place; returns the new metadata.

    Messages past the last complete record are gone for good; everything before it is kept with its
    log and publish times. The original file is replaced only once the new one is complete.
    """
    reader = BagReader(Path(bag))
    found = reader.metadata()
    scratch = reader.bag_dir / _SCRATCH
    shutil.rmtree(scratch, ignore_errors=True)
    writer = BagWriter(scratch, config, custom_data=found.custom_data, file_name=reader.mcap_path.name)
    try:
        for topic in found.topics:
            writer.add_topic(replace(topic, message_count=0))
        for message in reader.messages():
            writer.write(message.topic, message.data, message.log_time_ns, message.publish_time_ns)
        metadata = writer.close()
        os.replace(scratch / reader.mcap_path.name, reader.mcap_path)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    write_metadata(reader.bag_dir, metadata)
    return metadata
